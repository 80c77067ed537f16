"""`mob robot fleet`: many robot agents in one process, each on the daemon's code path with its
own key, journal and lock. Three agents compete for a job as three daemons would; a kill -9 of
the fleet process after the award loses and duplicates nothing when it restarts; its state
directories refuse a second fleet; a bad config is one line naming the field."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.robot.state import read_status
from mob.scripts.cli import app
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
)

CELL = cell_xy(cell_near(-14.0, 9.0))


def _config(tmp_path: Path, robots: list[dict[str, Any]], **extra: Any) -> Path:
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"robots": robots, **extra}))
    return path


def _one_line(args: list[str]) -> str:
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1, res.output
    return lines[0]


def test_a_bad_fleet_config_is_one_line_naming_the_field(tmp_path: Path) -> None:
    key = tmp_path / "k.key"
    key.write_text("not used before validation\n")
    ok = {"datasheet": "j100_0003", "key_file": str(key), "state_dir": str(tmp_path / "a")}
    cases: list[tuple[Any, str]] = [
        ({"robots": []}, "robots"),
        ({"robots": [{**ok, "datasheet": "nope"}]}, "robots.0"),
        ({"robots": [ok, {**ok, "key_file": str(tmp_path / "k2.key")}]}, "robots[1].state_dir"),
        ({"robots": [ok, {**ok, "state_dir": str(tmp_path / "b")}]}, "robots[1].key_file"),
        ({"robots": [{**ok, "fault": "crash-after-funded"}]}, "robots[0].fault"),
        ({"robots": [{**ok, "poll_s": -1}]}, "robots.0.poll_s"),
        ({"robots": [ok], "extra": 1}, "extra"),
    ]
    for raw, field in cases:
        path = tmp_path / "f.json"
        path.write_text(json.dumps(raw))
        line = _one_line(["robot", "fleet", "--config", str(path)])
        assert line.startswith("error: --config") or "--config" in line, line
        assert field in line, (field, line)
    path.write_text("{not json")
    assert "--config" in _one_line(["robot", "fleet", "--config", str(path)])
    missing = {"robots": [{**ok, "key_file": str(tmp_path / "none.key")}]}
    path.write_text(json.dumps(missing))
    assert "robots.0.key_file" in _one_line(["robot", "fleet", "--config", str(path)])
    assert not (tmp_path / "a").exists()  # nothing was created


class FleetProcess:
    def __init__(self, config: Path, env: dict[str, str], log_dir: Path) -> None:
        self.config, self.env, self.log_dir = config, env, log_dir
        self.proc: subprocess.Popen[bytes] | None = None
        self.starts = 0

    def start(self) -> None:
        log = open(self.log_dir / f"fleet-{self.starts}.log", "wb")  # noqa: SIM115
        self.starts += 1
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mob", "robot", "fleet", "--config", str(self.config)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=self.env,
        )

    def log_text(self) -> str:
        return "\n".join(p.read_text(errors="replace") for p in sorted(self.log_dir.glob("*.log")))

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def market(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> Iterator[dict[str, Any]]:
    assert ipfs_node.api
    tc, client = new_market(localnet, step_bps=300)
    mk = lambda name, ds, at: make_robot(  # noqa: E731
        localnet, tmp_path, name, ds, tc.app_id, str(ipfs_node.api), at
    )
    robots = {
        "near": mk("near", "j100_0003", (CELL[0] - 2.0, CELL[1])),
        "rival": mk("rival", "j100_0003", (CELL[0] + 3.0, CELL[1])),
        "far": mk("far", "a200_0001", (30.0, -25.0)),
    }
    cfgs = [json.loads(r.cfg.model_dump_json()) for r in robots.values()]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    reads = str(tmp_path / "reads.json")
    fleet = FleetProcess(_config(tmp_path, cfgs, reads_file=reads), env, tmp_path)
    ipfs = IpfsClient(ipfs_node.api)
    buyer = Buyer(localnet.algod(), tc.app_id, client, ipfs=ipfs, orders_dir=tmp_path / "orders")
    try:
        yield {"tc": tc, "client": client, "robots": robots, "fleet": fleet, "buyer": buyer}
    finally:
        fleet.stop()
        ipfs.close()


def _ready(robots: dict[str, Any], pid: int) -> bool:
    try:
        return all(
            (st := read_status(r.cfg.state_dir)).pid == pid and st.state != "starting"
            for r in robots.values()
        )
    except Exception:  # a status file not written yet
        return False


@pytest.mark.timeout(300)
def test_three_agents_of_one_process_compete_and_survive_kill9(
    market: dict[str, Any], localnet: LocalnetHandle, tmp_path: Path
) -> None:
    fleet: FleetProcess = market["fleet"]
    robots = market["robots"]
    fleet.start()
    assert fleet.proc is not None
    pid = fleet.proc.pid
    wait_until(lambda: _ready(robots, pid), 60, "every agent of the fleet ready")
    # a second fleet on the same state directories is refused, in one line
    line = _one_line(["robot", "fleet", "--config", str(fleet.config)])
    assert "state_dir" in line and "one daemon per state directory" in line, line

    order = OrderRequest(
        cell=cell_near(*CELL),
        reserve_microalgo=400_000_000,
        bid_window_s=16,
        exec_window_s=120,
        review_window_s=8,
    )
    result: dict[str, Any] = {}
    t = threading.Thread(
        target=lambda: result.update(
            res=market["buyer"].run(order, policy=Policy.VERIFY, tidy=False)
        ),
        daemon=True,
    )
    t.start()
    tc = market["tc"]
    algod = localnet.algod()

    def funded() -> bool:  # the fresh Template's first job, once its Job app holds the escrow
        n = tc.job_counter()
        if n == 0 or not tc.job_exists(n):
            return False
        app = tc.job(n).job_app
        return bool(app) and JobClient(algod, app).state().status >= Status.FUNDED

    wait_until(funded, 90, "the job awarded and funded")
    fleet.proc.kill()  # kill -9 of every agent at once
    fleet.proc.wait()
    fleet.start()
    t.join(timeout=200)
    res = result["res"]
    assert res.outcome == "settled", (res, fleet.log_text()[-4000:])
    near = robots["near"]
    assert res.winner == near.address  # the lowest floor, as among three daemons
    assert res.verify_ok
    st = JobClient(algod, res.job_app).state()
    assert st.status == Status.SETTLED and st.nft == res.asset_id
    # nothing duplicated: one NFT minted, one job completed and paid once
    assert len(created_assets(localnet, near.address)) == 1
    rep = tc.reputation(near.address)
    assert rep is not None and (rep.completed, rep.earned) == (1, res.price_microalgo)
    assert fleet.proc.pid != pid
    wait_until(lambda: _ready(robots, fleet.proc.pid), 60, "the restarted fleet's agents")  # type: ignore[union-attr]
    wait_until(
        lambda: read_status(near.cfg.state_dir).jobs[res.job_id].outcome == "settled",
        30,
        "the winner's record settled",
    )
    fleet.stop()
    assert fleet.proc.returncode == 0, fleet.log_text()[-3000:]
    # the agents shared their reads: some were answered without a request to the node
    reads = json.loads((tmp_path / "reads.json").read_text())
    assert reads["rounds"] > 0 and reads["hits"] > 0 and reads["requests"] > 0, reads
