"""What cannot heal ends the daemon cleanly: a full disk under the journal gives one line naming
the reason and exit code 3 (for a supervisor), never a daemon that runs on while it can record
nothing. A second daemon on the same state directory is refused before it touches anything."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.health.failure_policy import EXIT_UNHEALABLE
from mob.robot_client.ipfs.node import NodeStatus
from tests.robot_client.robot.daemon_helpers import make_robot, new_market, wait_until

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 4 MiB tmpfs (root only: CI runs as root)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    d = tmp_path / "disk"
    d.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(d)], check=True)
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill(d: Path) -> None:
    with open(d / "filler", "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass


def test_full_disk_exits_with_one_line_and_code_3(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, small_disk: Path, tmp_path: Path
) -> None:
    tc, _client = new_market(localnet)
    robot = make_robot(
        localnet, small_disk, "full", "j100_0003", tc.app_id, str(ipfs_node.api), (0.0, 0.0)
    )
    robot.log_dir = tmp_path  # the log must not share the full disk, or we could not read why
    robot.start()
    robot.wait_ready()
    _fill(small_disk)
    assert robot.proc is not None
    try:
        code = robot.proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        robot.stop()
        pytest.fail(f"the daemon kept running on a full disk:\n{robot.log_text()[-2000:]}")
    log = robot.log_text()
    assert code == EXIT_UNHEALABLE, log[-2000:]
    critical = [ln for ln in log.splitlines() if " CRITICAL " in ln]
    assert len(critical) == 1, log[-2000:]
    assert "disk full" in critical[0] or "cannot be written" in critical[0]
    assert "Traceback" not in log


def test_second_daemon_on_the_same_state_is_refused(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    tc, _client = new_market(localnet)
    robot = make_robot(
        localnet, tmp_path, "one", "j100_0003", tc.app_id, str(ipfs_node.api), (0.0, 0.0)
    )
    robot.start()
    try:
        first = robot.wait_ready()
        journal = robot.cfg.state_dir / "journal.sqlite"
        before = journal.stat().st_mtime_ns
        t0 = time.monotonic()
        second = subprocess.run(
            [
                sys.executable,
                "-m",
                "mob.robot_client.robot",
                str(robot.cfg.state_dir / "config.json"),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and "in use by another process" in lines[0], second.stderr
        assert f"pid {first.pid}" in lines[0]
        assert time.monotonic() - t0 < 30
        # the first daemon is unharmed and still owns the status file
        wait_until(lambda: robot.status().updated > time.time() - 5, 10, "first daemon ticking")
        assert robot.status().pid == first.pid and journal.stat().st_mtime_ns >= before
    finally:
        robot.stop()
    # once it has stopped, the same state starts again
    robot.start()
    try:
        assert robot.wait_ready().pid != first.pid
    finally:
        robot.stop()


def test_corrupt_journal_is_named_in_one_line_and_exit_3(tmp_path: Path) -> None:
    # no chain is contacted before the journal is opened: a dead algod address is fine
    from algosdk import account

    from mob.core.keys import write_key
    from mob.robot_client.robot.config import DaemonConfig

    sk, _addr = account.generate_account()  # type: ignore[no-untyped-call]
    d = tmp_path / "state"
    d.mkdir()
    (d / "journal.sqlite").write_bytes(b"this is not a sqlite database" * 100)
    cfg = DaemonConfig(
        datasheet="j100_0003",
        key_file=write_key(tmp_path / "owner.key", sk),
        state_dir=d,
        app_id=1234,
        algod_server="http://127.0.0.1:9",
        algod_token="a" * 64,
    )
    cfg_path = tmp_path / "config.json"
    cfg_path.write_text(cfg.model_dump_json())
    before = (d / "journal.sqlite").read_bytes()
    proc = subprocess.run(
        [sys.executable, "-m", "mob.robot_client.robot", str(cfg_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == EXIT_UNHEALABLE, proc.stderr
    critical = [ln for ln in proc.stderr.splitlines() if " CRITICAL " in ln]
    assert len(critical) == 1 and "journal is corrupt" in critical[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert (d / "journal.sqlite").read_bytes() == before  # nothing rewritten
