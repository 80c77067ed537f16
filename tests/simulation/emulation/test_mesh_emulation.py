"""The emulated mesh end to end, as root: three hosts on a line A-B-C (A-C out of range) plus
a ground station behind the Earth link, with ns-3 carrying every packet. Skipped, with the
reason, only where namespaces, /dev/net/tun or ns-3 are missing."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mob.simulation.emulation import netns
from mob.simulation.emulation.emulator import Mesh
from mob.simulation.emulation.scenario import EarthLinkSpec, line_scenario, run_id_for
from mob.simulation.emulation.topology_plot import draw_topology, hops_in_use
from tests.simulation.emulation.conftest import needs_mesh

pytestmark = needs_mesh

PROBE = [sys.executable, "-m", "mob.simulation.emulation.probe"]
SNAPSHOTS: list[dict] = []  # status snapshots taken by the tests, drawn after `down`


def _leftovers(run_dir: Path) -> list[str]:
    rid = run_id_for(run_dir)
    spaces = [n for n in netns.list_netns() if n.startswith(f"mob-{rid}-")]
    taps = [ln for ln in netns.links() if rid in ln]
    procs = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "mob.simulation.emulation." in cmd and str(run_dir) in cmd:
                procs.append(cmd)
    return spaces + taps + procs


@pytest.fixture(scope="module")
def mesh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Mesh]:
    run_dir = tmp_path_factory.mktemp("mesh")
    m = Mesh(run_dir)
    m.up(line_scenario(100.0, 3, earth=EarthLinkSpec(delay_s=2.5)))
    try:
        yield m
    finally:
        m.down()  # whatever a test did, nothing stays behind
        assert _leftovers(m.run_dir) == []


def _run(mesh: Mesh, host: str, args: list[str], timeout: float = 60) -> None:
    subprocess.run(mesh.exec_argv(host, [*PROBE, *args]), check=True, timeout=timeout)


def _spawn(mesh: Mesh, host: str, args: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(mesh.exec_argv(host, [*PROBE, *args]))


def _wait_file(path: Path, timeout: float = 15.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < end, f"{path} never appeared"
        time.sleep(0.05)


def _zenoh_delays(mesh: Mesh, out: Path) -> dict[str, list[dict]]:
    """A publishes 40 samples from A; B (1 hop) and C (2 hops, through B) record each one's
    delay."""
    out.mkdir(parents=True, exist_ok=True)
    subs = {
        h: _spawn(
            mesh,
            h,
            [
                "zenoh-sub",
                "--connect",
                "tcp/10.77.0.1:7447",
                "--duration",
                "9",
                "--out",
                str(out / f"{h}.json"),
            ],
        )
        for h in ("h1", "h2")
    }
    _run(
        mesh,
        "h0",
        [
            "zenoh-pub",
            "--listen",
            "tcp/10.77.0.1:7447",
            "--count",
            "40",
            "--interval",
            "0.1",
            "--warmup",
            "3",
            "--size",
            "512",
        ],
    )
    for p in subs.values():
        assert p.wait(timeout=30) == 0
    return {h: json.loads((out / f"{h}.json").read_text()) for h in subs}


def test_zenoh_reaches_c_through_b_with_more_delay_than_a_to_b(mesh: Mesh, tmp_path: Path) -> None:
    got = _zenoh_delays(mesh, tmp_path / "1")
    st = mesh.status()["mesh"]
    # the picture of this moment, for the capture test after `down` (taken before any check)
    SNAPSHOTS.append(
        {
            "label": "zenoh",
            "sim_time_s": st["sim_time_s"],
            "links": st["links"],
            "positions": {
                h["name"]: h["position"] for h in mesh.status()["hosts"] if h["position"]
            },
        }
    )
    links = {(ln["a"], ln["b"]): ln["up"] for ln in st["links"]}
    assert links == {("h0", "h1"): True, ("h0", "h2"): False, ("h1", "h2"): True}
    assert {r["seq"] for r in got["h1"]} == set(range(40))
    assert {r["seq"] for r in got["h2"]} == set(range(40))  # relayed: A and C are out of range
    # the floor of each path's delay: the second radio hop adds a frame's airtime to every
    # sample, while scheduling noise on a loaded 2-core machine only adds (CI once had C's
    # median under B's). One more measurement when the floors disagree: noise twice over would
    # be a real inversion.
    for attempt in (1, 2):
        d1 = min(r["delay_s"] for r in got["h1"])
        d2 = min(r["delay_s"] for r in got["h2"])
        if d2 > d1 or attempt == 2:
            break
        got = _zenoh_delays(mesh, tmp_path / "2")
    assert d2 > d1, (d1, d2, statistics.median(r["delay_s"] for r in got["h2"]))


def _ping(mesh: Mesh, to: str, count: int, tmp: Path, timeout: float = 0.5) -> list[dict]:
    out = tmp / f"ping-{time.monotonic_ns()}.json"
    _run(
        mesh,
        "h0",
        [
            "udp-ping",
            "--to",
            to,
            "--count",
            str(count),
            "--interval",
            "0.2",
            "--timeout",
            str(timeout),
            "--out",
            str(out),
        ],
        timeout=count * (timeout + 0.3) + 30,
    )
    return json.loads(out.read_text())


def test_moving_the_relay_away_cuts_the_flow_and_moving_it_back_restores_it(
    mesh: Mesh, tmp_path: Path
) -> None:
    ready = tmp_path / "echo.ready"
    echo = _spawn(mesh, "h2", ["udp-echo", "--bind", "10.77.0.3", "--ready", str(ready)])
    try:
        _wait_file(ready)
        before = _ping(mesh, "10.77.0.3", 10, tmp_path)
        assert sum(r["rtt_s"] is not None for r in before) >= 9
        mesh.move("h1", 100.0, 400.0, wait_s=5)
        time.sleep(0.5)
        cut = _ping(mesh, "10.77.0.3", 10, tmp_path)
        assert all(r["rtt_s"] is None for r in cut)
        mesh.move("h1", 100.0, 0.0, wait_s=5)
        # HWMP finds the path again: allow it a few seconds of peering and path requests
        end = time.monotonic() + 20
        while True:
            back = _ping(mesh, "10.77.0.3", 5, tmp_path)
            if sum(r["rtt_s"] is not None for r in back) >= 4 or time.monotonic() > end:
                break
        assert sum(r["rtt_s"] is not None for r in back) >= 4
    finally:
        echo.kill()
        echo.wait()


def test_the_earth_link_delays_each_way_and_a_blackout_drops_everything(
    mesh: Mesh, tmp_path: Path
) -> None:
    ready = tmp_path / "ground.ready"
    echo = _spawn(mesh, "ground", ["udp-echo", "--bind", "10.78.0.2", "--ready", str(ready)])
    try:
        _wait_file(ready)
        lit = _ping(mesh, "10.78.0.2", 4, tmp_path, timeout=8.0)
        rtts = [r["rtt_s"] for r in lit if r["rtt_s"] is not None]
        assert len(rtts) >= 3
        assert all(5.0 <= r < 6.0 for r in rtts), rtts  # 2.5 s each way, not less
        before = mesh.status()["earth"]["ground_to_lander"]["dropped_blackout"]
        mesh.blackout(6.0)
        dark = _ping(mesh, "10.78.0.2", 4, tmp_path, timeout=1.0)  # sent and due inside it
        assert all(r["rtt_s"] is None for r in dark)
        time.sleep(1.0)
        earth = mesh.status()["earth"]
        assert earth["lander_to_ground"]["dropped_blackout"] >= 4
        assert earth["ground_to_lander"]["dropped_blackout"] >= before
    finally:
        echo.kill()
        echo.wait()


def test_down_removes_everything_and_the_captures_show_the_relay(mesh: Mesh) -> None:
    mesh.down()
    assert _leftovers(mesh.run_dir) == []
    st = mesh.stats()
    assert st["complete"]
    # the Zenoh session of C to A (TCP, port 7447) crossed two radios on every packet
    c_to_a = [
        f
        for f in st["flows"]
        if f["src"] == "10.77.0.3" and f["dst"] == "10.77.0.1" and f["dport"] == 7447
    ]
    assert c_to_a and c_to_a[0]["hops_min"] == 2 and c_to_a[0]["delivered"] > 10
    b_to_a = [
        f
        for f in st["flows"]
        if f["src"] == "10.77.0.2" and f["dst"] == "10.77.0.1" and f["dport"] == 7447
    ]
    assert b_to_a and b_to_a[0]["hops_max"] == 1
    assert st["wire_bytes"] > st["management_bytes"] > 0
    assert mesh.down() == []  # idempotent
    # the picture of the Zenoh test's moment: C's traffic went through B, not straight to A
    snap = SNAPSHOTS[0]
    macs = json.loads((mesh.run_dir / "macs.json").read_text())
    t = snap["sim_time_s"]
    routes = hops_in_use(mesh.run_dir / "pcap", macs, t - 10.0, t)
    assert routes.get(("h2", "h1"), 0) > 0 and routes.get(("h1", "h0"), 0) > 0
    assert ("h2", "h0") not in routes and ("h0", "h2") not in routes
    png = draw_topology(mesh.resolved().scenario, snap, mesh.run_dir / "topology.png", routes)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_mesh_up_killed_half_way_is_removed_by_down(tmp_path: Path) -> None:
    run_dir = tmp_path / "killed"
    p = subprocess.Popen(
        [sys.executable, "-m", "mob", "mesh", "up", "--line", "2", "--run-dir", str(run_dir)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rid = run_id_for(run_dir)
    end = time.monotonic() + 60
    while not any(n.startswith(f"mob-{rid}-") for n in netns.list_netns()):
        assert time.monotonic() < end and p.poll() is None
        time.sleep(0.05)
    time.sleep(1.0)  # ns-3 is loading its bindings now
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert _leftovers(run_dir) != []
    Mesh(run_dir).down()
    assert _leftovers(run_dir) == []
