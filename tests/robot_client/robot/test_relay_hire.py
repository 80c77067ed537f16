"""A robot with a mesh scenario: it drives on the scenario's DEM (around its ridge, and its
reported position follows the path), and its relay planner decides - once per job, from the
positions it heard - whether a won task needs a relay and which cell the RELAY job names."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from pydantic import ValidationError

from mob.engine.datasheet import get_datasheet
from mob.engine.task import TaskKind
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot.config import DEFAULT_LANDER, DaemonConfig, RelayPolicy
from mob.robot_client.robot.executor import Frame, SimulatedDrive, execute_task
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.relay_hire import PEER_TTL_S, Peers, RelayHire, relay_cell
from mob.robot_client.robot.state import RobotStatusFile
from mob.simulation.emulation.radio_link import LinkModel, build_terrain
from mob.simulation.emulation.scenario import HostSpec, MeshScenario, Ridge, TerrainSpec
from tests.robot_client.robot.daemon_helpers import cell_near, latlon

RIDGE = Ridge(x0=55.0, y0=-5.0, x1=55.0, y1=90.0, height_m=15.0, width_m=6.0)
TERRAIN = TerrainSpec(kind="flat", size_m=600.0, ridges=[RIDGE])
FAR = cell_near(105.0, 30.0)  # behind the ridge, seen from the lander
FRAME = Frame(DEFAULT_LANDER)


def _scenario_file(tmp_path: Path) -> Path:
    scn = MeshScenario(
        name="ridge",
        hosts=[HostSpec(name="lander", role="lander"), HostSpec(name="r1", x=20.0)],
        terrain=TERRAIN,
    )
    p = tmp_path / "scenario.json"
    p.write_text(scn.model_dump_json())
    return p


def _on_ridge(x: float, y: float) -> bool:
    return abs(x - RIDGE.x0) <= RIDGE.width_m / 2 + 2.5 and RIDGE.y0 - 2.5 <= y <= RIDGE.y1 + 2.5


def test_the_drive_goes_around_the_ridge_and_its_progress_follows_the_path() -> None:
    ds = get_datasheet("j100_0003")
    terrain = build_terrain(TERRAIN)
    seen: list[tuple[float, float]] = []
    res = execute_task(
        ds,
        FRAME,
        (20.0, 20.0),
        FAR,
        TaskKind.IMAGE,
        time_scale=150.0,  # ~2 s of wall time: a progress report every 0.25 s
        terrain=terrain,
        on_progress=lambda _s, p: seen.append(p),
    )
    straight = math.dist((20.0, 20.0), FRAME.task_waypoints(FAR, TaskKind.IMAGE)[0])
    assert res.simulated
    assert res.distance_m > straight + 10  # the detour round an end of the ridge
    assert len(seen) >= 3
    assert not any(_on_ridge(*p) for p in seen)  # never through the wall
    # the procedural DEM has no ridge: the same drive is (nearly) straight
    flat = execute_task(ds, FRAME, (20.0, 20.0), FAR, TaskKind.IMAGE, time_scale=2000.0)
    assert flat.distance_m < res.distance_m - 10


def test_position_along_a_track_interpolates_and_clamps() -> None:
    d = SimulatedDrive(
        30.0,
        30.0,
        1.0,
        (10.0, 20.0),
        True,
        ((0.0, 0.0, 0.0), (10.0, 10.0, 0.0), (30.0, 10.0, 20.0)),
    )
    assert d.position_at(5.0, (0.0, 0.0)) == pytest.approx((5.0, 0.0))
    assert d.position_at(20.0, (0.0, 0.0)) == pytest.approx((10.0, 10.0))
    assert d.position_at(99.0, (0.0, 0.0)) == (10.0, 20.0)
    straight = SimulatedDrive(10.0, 10.0, 1.0, (10.0, 0.0), False, ())
    assert straight.position_at(5.0, (0.0, 0.0)) == pytest.approx((5.0, 0.0))


def test_peers_forget_the_silent_and_never_count_the_robot_itself() -> None:
    peers = Peers(FRAME, "ME")
    peers.heard_at("ME", *latlon(1.0, 1.0), now=0.0)
    peers.heard_at("A", *latlon(10.0, -5.0), now=0.0)
    peers.heard_at("B", *latlon(-3.0, 4.0), now=PEER_TTL_S)
    got = peers.positions(now=PEER_TTL_S)
    assert set(got) == {"A", "B"}
    assert got["A"] == pytest.approx((10.0, -5.0), abs=1e-3)
    assert set(peers.positions(now=PEER_TTL_S + 1.0)) == {"B"}


def _hire(tmp_path: Path, peers: list[tuple[float, float]]) -> RelayHire:
    cfg = DaemonConfig(
        datasheet="j100_0003",
        key_file=tmp_path / "k",
        state_dir=tmp_path,
        scenario=_scenario_file(tmp_path),
        relay=RelayPolicy(reserve_microalgo=10**9, hold_s=600.0),
    )
    journal = TxnJournal(tmp_path / "journal.sqlite")
    ctx: Any = SimpleNamespace(
        cfg=cfg,
        frame=FRAME,
        me=SimpleNamespace(address="ME"),
        ds=get_datasheet("j100_0003"),
        facts=Facts(journal),
    )
    st = RobotStatusFile(robot="r", address="ME", datasheet="j100_0003", pid=1, market=1)
    hire = RelayHire(ctx, st)
    hire._start = lambda s: None  # type: ignore[method-assign]  # the order: the daemon test
    for k, (x, y) in enumerate(peers):
        hire.peers.heard_at(f"P{k}", *latlon(x, y))
    return hire


def test_a_goal_behind_the_ridge_needs_a_relay_once_and_its_cell_links_both(
    tmp_path: Path,
) -> None:
    hire = _hire(tmp_path, [(0.0, 20.0), (-15.0, 5.0)])
    hire.before_drive(7, FAR, TaskKind.MAP, (20.0, 0.0))
    st = hire.status.relays[7]
    assert st.needed and st.point is not None and st.order == "relay-7" and st.peers == 2
    # the RELAY job's cell centre links to the lander and to the goal in the emulator's model
    scn = MeshScenario(
        hosts=[HostSpec(name="l", role="lander"), HostSpec(name="g"), HostSpec(name="r")],
        terrain=TERRAIN,
    )
    xy = FRAME.to_xy(*FRAME.grid.centre(st.cell))
    links = {(p.a, p.b): p.up for p in LinkModel(scn).losses([(0.0, 0.0), st.goal, xy])}
    assert links[(0, 2)] and links[(1, 2)] and not links[(0, 1)]
    # decided once: a second look (a restart) reads the journal, even with other peers
    hire2 = _hire(tmp_path, [])
    hire2.before_drive(7, FAR, TaskKind.MAP, (20.0, 0.0))
    assert hire2.status.relays[7] == st
    assert hire2.ctx.facts.relays() == {7: st}


def test_a_goal_in_reach_hires_nothing(tmp_path: Path) -> None:
    hire = _hire(tmp_path, [(0.0, 20.0)])
    near = cell_near(-12.0, 14.0)
    hire.before_drive(3, near, TaskKind.MAP, (20.0, 0.0))
    st = hire.status.relays[3]
    assert not st.needed and st.cell == "" and st.order == ""
    # kinds not in the policy are not checked at all
    hire.before_drive(4, FAR, TaskKind.PROCESS, (20.0, 0.0))
    assert 4 not in hire.status.relays


def test_relay_cell_falls_back_to_the_points_own_cell_when_none_links() -> None:
    scn = MeshScenario(
        hosts=[HostSpec(name="lander", role="lander"), HostSpec(name="r1")], terrain=TERRAIN
    )
    t = build_terrain(TERRAIN)
    point = (400.0, 400.0)  # out of everyone's reach
    assert relay_cell(FRAME, scn, t, point, (105.0, 30.0)) == FRAME.grid.cell(
        *FRAME.to_latlon(*point)
    )


def test_relay_policy_and_scenario_are_checked_before_anything_starts(tmp_path: Path) -> None:
    base: dict[str, Any] = {
        "datasheet": "j100_0003",
        "key_file": tmp_path / "k",
        "state_dir": tmp_path,
    }
    with pytest.raises(ValidationError, match="relay planning needs a scenario"):
        DaemonConfig(**base, relay=RelayPolicy(reserve_microalgo=1, hold_s=1.0))
    with pytest.raises(ValidationError, match="is not a file"):
        DaemonConfig(**base, scenario=tmp_path / "missing.toml")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValidationError, match="does not parse"):
        DaemonConfig(**base, scenario=bad)
    for kw in ({"reserve_microalgo": 0}, {"hold_s": 0.0}, {"kinds": []}, {"bid_window_s": 1}):
        with pytest.raises(ValidationError):
            RelayPolicy(**{"reserve_microalgo": 1, "hold_s": 1.0, **kw})
