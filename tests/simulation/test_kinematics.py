from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mob.simulation.errors import PlanningError, SimulationParameterError
from mob.simulation.kinematics import (
    Fleet,
    RobotSpec,
    drive_latlon,
    drive_waypoints,
    estimate_drive,
)
from mob.simulation.planner import Planner, path_length
from mob.simulation.terrain import Terrain

from .conftest import wall_terrain

HUSKY = RobotSpec(name="husky_ro", speed_m_s=1.0, energy_per_m=2.4)


def test_drive_waypoints_on_flat_ground_is_exact(flat: Terrain) -> None:
    wps = [(30.0, 0.0), (30.0, 40.0), (0.0, 0.0)]
    r = drive_waypoints(flat, HUSKY, (0.0, 0.0), wps, dt=0.1)
    assert r.waypoints_reached == 3
    assert r.distance_m == pytest.approx(30 + 40 + 50)
    assert r.energy_j == pytest.approx(2.4 * 120)
    assert r.time_s == pytest.approx(120.0, abs=3 * 0.1)
    assert r.final_position == pytest.approx((0.0, 0.0))


def test_time_limit_stops_the_drive(flat: Terrain) -> None:
    r = drive_waypoints(flat, HUSKY, (0, 0), [(100.0, 0.0), (200.0, 0.0)], time_limit_s=50.0)
    assert r.waypoints_reached == 0
    assert r.distance_m == pytest.approx(50.0, abs=0.2)


def test_energy_counts_the_climb() -> None:
    x = np.arange(41) * 5.0
    h = np.tile(x * math.tan(math.radians(10)), (41, 1))
    slope = Terrain(h, 5.0, 0.0, 0.0)
    r = drive_waypoints(slope, HUSKY, (10.0, 100.0), [(190.0, 100.0)])
    assert r.distance_m == pytest.approx(180.0)
    assert r.surface_distance_m == pytest.approx(180.0 / math.cos(math.radians(10)), rel=1e-3)
    assert r.energy_j == pytest.approx(2.4 * r.surface_distance_m)


def test_planner_goes_straight_when_clear_and_around_a_wall() -> None:
    flat = Terrain.flat(400.0)
    p = Planner(flat, 20.0)
    straight = p.plan((-100.0, 0.0), (100.0, 0.0))
    assert straight.shape == (2, 2)
    wall = wall_terrain(height=30.0, x=0.0, width_px=2)
    h = wall.heights.copy()
    h[-8:, :] = 0.0  # a gap at the north end
    gapped = Terrain(h, wall.resolution_m, wall.x0, wall.y0)
    pw = Planner(gapped, 20.0)
    path = pw.plan((-100.0, 0.0), (100.0, 0.0))
    assert path_length(path) > 300.0
    dense = np.concatenate(
        [a + (b - a) * np.linspace(0, 1, 50)[:, None] for a, b in itertools.pairwise(path)]
    )
    assert np.all(gapped.slope_at(dense) <= 20.0)
    r = estimate_drive(gapped, HUSKY, (-100.0, 0.0), [(100.0, 0.0)])
    assert r.distance_m == pytest.approx(path_length(path))


def test_unreachable_goal_raises() -> None:
    wall = wall_terrain(height=30.0, x=0.0, width_px=2)
    with pytest.raises(PlanningError, match="no traversable path"):
        Planner(wall, 20.0).plan((-100.0, 0.0), (100.0, 0.0))
    assert not bool(wall.reachable((-100.0, 0.0), np.array([[100.0, 0.0]]), 20.0)[0])


def test_fleet_steps_robots_at_their_speed_with_caps(flat: Terrain) -> None:
    specs = [HUSKY, RobotSpec(name="jackal", speed_m_s=2.0, energy_per_m=1.2)]
    fleet = Fleet(flat, specs, [(0.0, 0.0), (0.0, 10.0)])
    fleet.set_goal(0, (100.0, 0.0))
    fleet.set_goal(1, (100.0, 10.0))
    fleet.speed_cap[1] = 1.0  # e.g. capped by the slowest robot of a link path
    for _ in range(100):
        fleet.step(0.1)
    assert fleet.pos[0, 0] == pytest.approx(10.0)
    assert fleet.pos[1, 0] == pytest.approx(10.0)
    fleet.speed_cap[1] = np.inf
    for _ in range(100):
        fleet.step(0.1)
    assert fleet.pos[1, 0] == pytest.approx(30.0)
    assert fleet.odometer.tolist() == pytest.approx([20.0, 30.0])


def test_specs_from_datasheets_and_bad_input() -> None:
    from mob.engine.datasheet import get_datasheet

    spec = RobotSpec.from_datasheet(get_datasheet("jackal_r1"))
    assert spec.speed_m_s == 2.0 and spec.antenna.height_m == 0.3
    with pytest.raises(ValueError, match="speed_m_s"):
        RobotSpec(name="x", speed_m_s=0.0)
    with pytest.raises(SimulationParameterError, match="positions"):
        Fleet(Terrain.flat(100.0), [HUSKY], [(0, 0), (1, 1)])


def test_drive_in_selenographic_coordinates_through_the_local_frame(flat: Terrain) -> None:
    from mob.goldberg.local_frame import LocalTangentPlane

    frame = LocalTangentPlane(-89.5, 20.0)
    north = 100.0 / 1_737_400.0 * 180.0 / math.pi  # 100 m of latitude in degrees
    r = drive_latlon(flat, HUSKY, frame, (-89.5, 20.0), [(-89.5 + north, 20.0)])
    assert r.distance_m == pytest.approx(100.0, rel=1e-3)
    assert r.final_position[1] == pytest.approx(100.0, rel=1e-3)


def test_plain_python_fleet_step_matches_the_vectorised_one(monkeypatch, lunar) -> None:  # type: ignore[no-untyped-def]
    import mob.simulation.kinematics as kin

    specs = [RobotSpec(name=f"r{i}", speed_m_s=1.0 + i % 2) for i in range(4)]
    paths = [np.array([[0.0, 0.0], [120.0, 10.0 * k], [3.0, 4.0], [-90.0, 60.0]]) for k in range(4)]

    def run(limit: int) -> Fleet:
        monkeypatch.setattr(kin, "SMALL_FLEET", limit)
        f = Fleet(lunar, specs, np.zeros((4, 2)))
        for k in range(4):
            f.set_path(k, paths[k])
        f.speed_cap[2] = 0.5
        for _ in range(2500):
            f.step(0.1)
        return f

    a, b = run(8), run(0)
    assert np.allclose(a.pos, b.pos, atol=1e-9)
    assert np.allclose(a.odometer, b.odometer, rtol=1e-12)
    assert np.allclose(a.energy, b.energy, rtol=1e-12)
    assert a.moving.tolist() == b.moving.tolist()
