"""BackPropagation, FBA and the experiment on hand-built scenarios with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mob.simulation import two_ray
from mob.simulation.backpropagation import BackPropagation, BPConfig
from mob.simulation.connectivity_experiment import TABLE_6_4, run_controller
from mob.simulation.force_based import FBA_SETS, ForceBased, spring_force
from mob.simulation.kinematics import RobotSpec
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams
from mob.simulation.world import World

RADIO = RadioParams()
ANT = Antenna()
OR = two_ray.rate_range_m(RADIO, ANT, ANT)
TR = two_ray.link_range_m(RADIO, ANT, ANT)
START = np.array([[0.0, -10.0], [10.0, 0.0], [-10.0, 0.0], [0.0, 10.0]])


class DriveOnly:
    """R_o drives its waypoints; nobody else moves (reference for the metrics)."""

    def __init__(self, world: World, waypoints: list[tuple[float, float]]) -> None:
        self.w = world
        self.wps = [np.asarray(p) for p in waypoints]
        self.tasks = 0
        self.decision_times_s: list[float] = []

    def on_step(self) -> None:
        f = self.w.fleet
        if not f.moving[0] and self.tasks < len(self.wps):
            if np.hypot(*(f.pos[0] - self.wps[self.tasks])) < 1e-6:
                self.tasks += 1
            if self.tasks < len(self.wps):
                f.set_goal(0, self.wps[self.tasks])


def test_straight_line_has_exactly_the_known_disconnections() -> None:
    # Relays fixed at 100, 200, 300 m east; R_o drives to 500 m, back to 0, out to 500 m.
    # The chain reaches 300 + TR (~444 m), so R_o is cut off exactly twice.
    terrain = Terrain.flat(1400.0)
    pos = [(5.0, 0.0), (100.0, 0.0), (200.0, 0.0), (300.0, 0.0)]
    world = World(terrain, RADIO, list(TABLE_6_4), pos, dt=0.5)
    ctrl = DriveOnly(world, [(500.0, 0.0), (0.0, 0.0), (500.0, 0.0)])
    m, s = run_controller(world, ctrl, 1600.0, 1.0)
    assert m.disconnections == 2
    assert m.tasks == 3
    assert m.total_distance_m == pytest.approx(495 + 500 + 500)
    # Time beyond the reach R = 300 + TR at 1 m/s: out and back on legs 1-2 (2 (500 - R) s),
    # then from x = R on leg 3 (which starts at t = 995 s) to the end of the run.
    reach_m = 300 + TR
    out = 2 * (500 - reach_m) + (1600 - (995 + reach_m))
    assert (1 - m.reachability) * 1601 == pytest.approx(out, abs=3.0)
    # Capacity is the weakest hop while connected: 100 m hops, or R_o's own hop when longer.
    assert m.min_capacity_mbps > 0 and m.mean_capacity_mbps > m.min_capacity_mbps
    assert s.reachable[0] and not s.reachable[-1]


def test_backpropagation_inserts_relays_and_never_disconnects() -> None:
    terrain = Terrain.flat(1200.0)
    world = World(terrain, RADIO, list(TABLE_6_4), START, dt=0.1)
    ctrl = BackPropagation(world, np.array([[330.0, 0.0]]), BPConfig())
    m, _ = run_controller(world, ctrl, 450.0)
    assert m.tasks == 1
    assert m.disconnections == 0 and m.reachability == 1.0
    assert ctrl.stats.relays_added == 2
    assert m.min_capacity_mbps >= RADIO.desired_rate_mbps - 1e-6
    # The two relays sit on sufficient-rate circles: ~OR apart down the chain to L.
    relays = sorted(world.fleet.pos[1:], key=lambda p: -p[0])
    near_ro = np.hypot(*(relays[0] - world.fleet.pos[0]))
    assert near_ro == pytest.approx(0.95 * OR, abs=1.0)
    assert np.hypot(*relays[1]) <= OR
    assert m.decisions >= 3  # R_o, then one call per relay


def test_backpropagation_skips_an_unreachable_chain() -> None:
    # 700 m is beyond what three relays can bridge: the chain is aborted, nobody gets lost.
    terrain = Terrain.flat(1600.0)
    world = World(terrain, RADIO, list(TABLE_6_4), START, dt=0.2)
    ctrl = BackPropagation(world, np.array([[700.0, 0.0]]), BPConfig())
    m, _ = run_controller(world, ctrl, 60.0)
    assert m.tasks == 0
    assert ctrl.stats.aborts == 1 and ctrl.science.skipped == 1
    assert m.reachability == 1.0


def test_slowest_robot_caps_the_link_path() -> None:
    terrain = Terrain.flat(1200.0)
    world = World(terrain, RADIO, list(TABLE_6_4), START, dt=0.1)
    faithful = BackPropagation(world, np.array([[250.0, 0.0]]), BPConfig())
    for _ in range(60):
        faithful.on_step()
        world.step()
    moving = np.flatnonzero(world.fleet.moving)
    assert len(moving) >= 2
    assert np.all(world.fleet.speed_cap[moving] == 1.0)  # the Husky's 1 m/s
    world2 = World(terrain, RADIO, list(TABLE_6_4), START, dt=0.1)
    improved = BackPropagation(world2, np.array([[250.0, 0.0]]), BPConfig(improved=True))
    for _ in range(60):
        improved.on_step()
        world2.step()
    relays = [k for k in np.flatnonzero(world2.fleet.moving) if k > 0]
    assert relays and np.all(np.isinf(world2.fleet.speed_cap[relays]))


def test_failsafe_returns_to_the_last_connected_position() -> None:
    terrain = Terrain.flat(1200.0)
    spec = [RobotSpec(name="ro", speed_m_s=1.0)]
    world = World(terrain, RADIO, spec, [(100.0, 0.0)], dt=0.1)
    ctrl = BackPropagation(world, np.zeros((0, 2)), BPConfig())
    world.fleet.set_goal(0, (400.0, 0.0))  # pushed out of range by something else
    for _ in range(int(120 / 0.1)):
        ctrl.on_step()
        world.step()
    x = float(world.fleet.pos[0, 0])
    assert x == pytest.approx(TR, abs=0.5)  # back at the edge of L's range
    assert bool(world.reach[1])


def test_spring_force_of_eq_6_5() -> None:
    ka, kr = 8000.0, 8000.0
    f = spring_force(np.array([50.0, OR, 130.0, TR]), ka, kr, OR, TR)
    assert f[0] == pytest.approx(kr * (1 / OR**2 - 1 / 50.0**2)) and f[0] < 0
    assert f[1] == pytest.approx(0.0, abs=1e-12)
    assert f[2] == pytest.approx(ka * (1 / 130.0**2 - 1 / TR**2)) and f[2] > 0
    assert f[3] == pytest.approx(0.0, abs=1e-12)
    assert [(c.k_a, c.k_r) for c in FBA_SETS.values()] == [
        (8000, 8000),
        (16000, 8000),
        (8000, 16000),
    ]


def test_fba_relays_spread_out_and_follow_the_rover() -> None:
    terrain = Terrain.flat(1200.0)
    world = World(terrain, RADIO, list(TABLE_6_4), START, dt=0.1)
    ctrl = ForceBased(world, np.array([[200.0, 0.0]]), FBA_SETS["FBA1"])
    m, _ = run_controller(world, ctrl, 300.0)
    assert m.tasks == 1
    relays = world.fleet.pos[1:]
    d = np.hypot(*(relays[:, None, :] - relays[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(3, 1)].min() > 20.0  # repulsion pushed the cluster apart
    assert relays[:, 0].max() > 50.0  # and someone was pulled toward R_o
    assert m.decisions == 300
