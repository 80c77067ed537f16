"""A relay (or image / process) job's hold time: from the order's spec to the robot's price
and execution; and the daemon's position report to a mesh emulator."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
from pydantic import ValidationError

from mob.engine.cost_model import stationary_profile
from mob.engine.datasheet import get_datasheet
from mob.engine.task import Task, TaskKind, TaskSpec
from mob.robot_client.customer import OrderRequest
from mob.robot_client.robot.config import DEFAULT_LANDER, DaemonConfig
from mob.robot_client.robot.executor import Frame, execute_task
from mob.simulation.emulation.positions import PositionReporter
from mob.simulation.errors import EmulationError
from tests.robot_client.robot.daemon_helpers import cell_near


def test_hold_goes_into_the_spec_and_only_where_a_robot_stays() -> None:
    cell = cell_near(10.0, 4.0)
    r = OrderRequest(kind=TaskKind.RELAY, cell=cell, reserve_microalgo=10**6, hold_s=600.0)
    assert json.loads(r.spec_bytes())["hold_s"] == 600.0
    plain = OrderRequest(kind=TaskKind.RELAY, cell=cell, reserve_microalgo=10**6)
    assert "hold_s" not in json.loads(plain.spec_bytes())
    assert r.spec_hash() != plain.spec_hash()
    with pytest.raises(ValidationError, match="hold_s"):
        OrderRequest(kind=TaskKind.MAP, cell=cell, reserve_microalgo=10**6, hold_s=5.0)
    with pytest.raises(ValidationError, match="hold_s"):
        OrderRequest(kind=TaskKind.RELAY, cell=cell, reserve_microalgo=10**6, hold_s=-1.0)


def test_the_hold_is_priced_and_executed_the_same() -> None:
    ds = get_datasheet("j100_0003")
    cell = cell_near(10.0, 4.0)
    spec = TaskSpec(stationary_time_s=300.0)
    p, t = stationary_profile(ds, Task(task_id="x", kind=TaskKind.RELAY, cell=cell, spec=spec))
    assert t == 300.0 and p == ds.relay_power_w
    res = execute_task(
        ds, Frame(DEFAULT_LANDER), (0.0, 0.0), cell, TaskKind.RELAY, time_scale=10_000, spec=spec
    )
    assert res.stationary_s == 300.0
    default = execute_task(
        ds, Frame(DEFAULT_LANDER), (0.0, 0.0), cell, TaskKind.RELAY, time_scale=10_000
    )
    assert default.stationary_s == 0.0
    assert res.energy_j == pytest.approx(default.energy_j + 300.0 * ds.relay_power_w)


def test_position_reports_reach_the_socket_at_least_twice_a_second(tmp_path: Path) -> None:
    path = tmp_path / "positions.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(2.0)
    where = [(1.0, 2.0)]
    rep = PositionReporter(path, "r1", lambda: where[0], rate_hz=4.0).start()
    try:
        t0 = time.monotonic()
        got = [json.loads(s.recv(4096)) for _ in range(4)]
        where[0] = (5.5, -3.0)
        while True:
            m = json.loads(s.recv(4096))
            if m["x"] == 5.5:
                break
        dt = time.monotonic() - t0
    finally:
        rep.stop()
        s.close()
    assert got[0] == {"host": "r1", "x": 1.0, "y": 2.0}
    assert m == {"host": "r1", "x": 5.5, "y": -3.0}
    assert dt < 5 * 0.5  # >= 2 Hz: five reports in under 2.5 s
    with pytest.raises(EmulationError, match="rate_hz"):
        PositionReporter(path, "r1", lambda: (0.0, 0.0), rate_hz=1.0)


def test_a_position_socket_needs_a_mesh_host(tmp_path: Path) -> None:
    base = {"datasheet": "j100_0003", "key_file": tmp_path / "k", "state_dir": tmp_path}
    with pytest.raises(ValidationError, match="go together"):
        DaemonConfig(**base, position_socket=tmp_path / "p.sock")
    with pytest.raises(ValidationError, match="mesh_host"):
        DaemonConfig(**base, position_socket=tmp_path / "p.sock", mesh_host="Bad Name")
    ok = DaemonConfig(**base, position_socket=tmp_path / "p.sock", mesh_host="r1")
    assert ok.mesh_host == "r1"
