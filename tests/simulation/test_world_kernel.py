"""Issue 19: the compiled world step (`world_kernel`) gives the plain-Python step's floats.

Every run here is compared bit for bit (all metrics but the wall-clock decision times, and the
whole 1 Hz series) against the same run on the plain-Python path, which is the reference the
published tables were computed with.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation import connectivity_experiment as ce
from mob.simulation.backpropagation import BackPropagation
from mob.simulation.errors import SimulationParameterError
from mob.simulation.force_based import ForceBased
from mob.simulation.kinematics import RobotSpec
from mob.simulation.line_of_sight import line_of_sight, line_of_sight_numpy
from mob.simulation.shadow import TERRAIN_LEVELS
from mob.simulation.terrain import Terrain, TerrainParams, generate_terrain
from mob.simulation.two_ray import RadioParams
from mob.simulation.watch import Watch
from mob.simulation.world import World

SERIES = ("t", "reachable", "capacity_mbps", "total_distance_m", "tasks")
WALL_CLOCK = ("decision_ms_mean", "decision_ms_max")


def _world(level: str, scenario: int, run: int) -> tuple[ce.ConnectivityConfig, World, object]:
    cfg = ce.ConnectivityConfig(
        scenarios=scenario + 1, runs=run + 1, seed=0, terrain=TERRAIN_LEVELS[level]
    )
    scen = ce.cached_scenario(cfg, scenario)
    rng = np.random.default_rng(ce.derive_seed(cfg.seed, "run", scenario, run))
    starts = ce.START_OFFSETS + rng.normal(0.0, cfg.start_jitter_m, (4, 2))
    world = World(scen.terrain, cfg.radio, list(ce.TABLE_6_4), starts, dt=cfg.dt)
    return cfg, world, scen


def _run(
    level: str, scenario: int, run: int, approach: str, compiled: bool, duration: float = 600.0
) -> tuple[ce.RunMetrics, ce.RunSeries, World]:
    cfg, world, scen = _world(level, scenario, run)
    ctrl = ce._controller(approach, world, scen.waypoints, cfg)  # type: ignore[attr-defined]
    m, s = ce.run_controller(world, ctrl, duration, cfg.log_period_s, compiled=compiled)
    return m, s, world


def _same(a: tuple[ce.RunMetrics, ce.RunSeries, World], b: tuple[ce.RunMetrics, ce.RunSeries, World]) -> None:  # fmt: skip
    da, db = a[0].model_dump(), b[0].model_dump()
    for k in WALL_CLOCK:
        da.pop(k), db.pop(k)
    assert da == db
    for f in SERIES:
        assert np.array_equal(getattr(a[1], f), getattr(b[1], f)), f
    wa, wb = a[2], b[2]
    assert wa.t == wb.t
    assert np.array_equal(wa.fleet.pos, wb.fleet.pos)
    assert np.array_equal(wa.fleet.energy, wb.fleet.energy)
    assert np.array_equal(wa.seen_pos, wb.seen_pos)
    assert np.array_equal(wa.table.power_w, wb.table.power_w)
    assert np.array_equal(wa.comp, wb.comp)


@pytest.mark.parametrize("approach", ce.APPROACHES)
@pytest.mark.parametrize("level", ["low", "high"])
def test_a_compiled_run_is_the_python_run_bit_for_bit(level: str, approach: str) -> None:
    _same(_run(level, 0, 0, approach, True), _run(level, 0, 0, approach, False))


@settings(max_examples=6, deadline=None)
@given(
    scenario=st.integers(0, 40),
    run=st.integers(0, 9),
    approach=st.sampled_from(ce.APPROACHES),
    level=st.sampled_from(["low", "high"]),
)
def test_any_scenario_and_run_is_the_same_compiled(
    scenario: int, run: int, approach: str, level: str
) -> None:
    _same(
        _run(level, scenario, run, approach, True, 240.0),
        _run(level, scenario, run, approach, False, 240.0),
    )


def test_the_compiled_loop_skips_the_steps_where_the_controller_waits() -> None:
    # The point of the kernel: BP's on_step runs at a small fraction of the 6 000 steps.
    cfg, world, scen = _world("high", 1, 0)
    ctrl = BackPropagation(world, scen.waypoints, cfg.bp)
    calls = 0
    original = ctrl.on_step

    def counting() -> None:
        nonlocal calls
        calls += 1
        original()

    ctrl.on_step = counting  # type: ignore[method-assign]
    ce.run_controller(world, ctrl, 600.0, 1.0)
    assert world.t == pytest.approx(600.0)
    assert 0 < calls < 1000


def test_a_python_step_continues_from_the_kernel_state() -> None:
    # Half a run compiled, half on World.step: the same as a whole Python run.
    ref = _world("low", 2, 0)
    mixed = _world("low", 2, 0)
    ctrls = []
    for _cfg, world, scen in (ref, mixed):
        ctrls.append(ForceBased(world, scen.waypoints))
    ctrls[0].compiled = ctrls[1].compiled = False
    w_ref, w_mix = ref[1], mixed[1]
    kern = w_mix.kernel()
    for step in range(3000):
        ctrls[0].on_step()
        w_ref.step()
        ctrls[1].on_step()
        if step < 1500:
            kern.advance(1)
        else:
            w_mix.step()
    assert np.array_equal(w_ref.fleet.pos, w_mix.fleet.pos)
    assert np.array_equal(w_ref.table.up, w_mix.table.up)
    assert np.array_equal(w_ref.table.power_w, w_mix.table.power_w)
    assert np.array_equal(w_ref.fleet.odometer, w_mix.fleet.odometer)
    assert w_ref.t == w_mix.t


def _driving_world() -> World:
    ter = Terrain.flat(1200.0)
    specs = [RobotSpec(name="ro", speed_m_s=1.0), RobotSpec(name="r1", speed_m_s=2.0)]
    world = World(ter, RadioParams(), specs, [(0.0, -10.0), (10.0, 0.0)], dt=0.1)
    world.fleet.set_goal(0, (0.0, -300.0))
    return world


def test_the_kernel_stops_at_the_wake_time() -> None:
    world = _driving_world()
    kern = world.kernel()
    done = kern.advance(10_000, Watch(wake_t=5.0))
    # The first step always runs; the one whose on_step is due at t = 5.0 does not.
    assert done == 50
    assert world.t == pytest.approx(5.0)


def test_the_kernel_stops_when_the_science_rover_reaches_its_goal() -> None:
    world = _driving_world()
    done = world.kernel().advance(10_000, Watch(goal=(0.0, -30.0), goal_tol_m=1.0))
    assert float(np.hypot(*(world.fleet.pos[0] - (0.0, -30.0)))) <= 1.0 + 1e-6
    assert 180 <= done <= 200


def test_the_kernel_stops_when_reachability_changes() -> None:
    world = _driving_world()
    assert world.reach[1]
    done = world.kernel().advance(10_000, Watch(reach=True))
    # R_o drove out of the lander's range: the step after the link broke hands back.
    assert not world.reach[1]
    assert 0 < done < 3000


def test_the_kernel_stops_when_a_robot_stops() -> None:
    world = _driving_world()
    world.fleet.set_goal(0, (0.0, -20.0))
    done = world.kernel().advance(10_000, Watch(moving=True))
    assert not world.fleet.moving[0]
    assert done == 100  # 10 m at 0.1 m a step: the 100th arrives, the 101st is on_step's


def test_without_a_watch_the_kernel_runs_one_step() -> None:
    world = _driving_world()
    assert world.kernel().advance(500) == 1
    assert world.t == pytest.approx(0.1)


def test_the_kernel_refuses_a_large_world() -> None:
    ter = Terrain.flat(1200.0)
    specs = [RobotSpec(name=f"r{i}", speed_m_s=1.0) for i in range(12)]
    world = World(ter, RadioParams(), specs, [(float(i), 0.0) for i in range(12)])
    assert not world.kernel_eligible
    with pytest.raises(SimulationParameterError, match="world kernel"):
        world.kernel()


@pytest.fixture(scope="module")
def rough() -> Terrain:
    return generate_terrain(600.0, TerrainParams(seed=5))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 40),
    spread=st.sampled_from([0.5, 5.0, 60.0, 250.0]),
    off=st.booleans(),
)
def test_compiled_line_of_sight_is_the_numpy_profile(
    rough: Terrain, seed: int, m: int, spread: float, off: bool
) -> None:
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = rough.bounds
    pad = 40.0 if off else -5.0  # off: ends beyond the raster (clamped heights)
    a = rng.uniform((x0 - pad, y0 - pad), (x1 + pad, y1 + pad), (m, 2))
    b = a + rng.normal(0.0, spread, (m, 2))
    ha, hb = rng.uniform(0.05, 3.0, m), rng.uniform(0.05, 3.0, m)
    assert np.array_equal(
        line_of_sight(rough, a, b, ha, hb), line_of_sight_numpy(rough, a, b, ha, hb)
    )
    assert np.array_equal(
        line_of_sight(rough, a[0], b, 0.3, hb), line_of_sight_numpy(rough, a[0], b, 0.3, hb)
    )


def test_the_python_force_is_the_numpy_force() -> None:
    _cfg, world, scen = _world("high", 0, 0)
    ctrl = ForceBased(world, scen.waypoints)
    checked = 0
    for step in range(3000):
        ctrl.on_step()
        world.step()
        if step % 11 == 0:
            for k in range(2, world.n):
                assert np.array_equal(ctrl.force_on(k), ctrl.force_on_numpy(k))
                checked += 1
    assert checked > 800


def test_one_point_link_check_is_the_vectorised_one(rough: Terrain) -> None:
    world = World(rough, RadioParams(), list(ce.TABLE_6_4), ce.START_OFFSETS)
    mesh = world.mesh
    rng = np.random.default_rng(1)
    x0, y0, x1, y1 = rough.bounds
    seen = {True: 0, False: 0}
    for _ in range(400):
        a = rng.uniform((x0, y0), (x1, y1))
        b = a + rng.normal(0.0, 90.0, 2)
        for need_rate in (True, False):
            one = mesh.link_ok(a, b, 1, 0, need_rate=need_rate)
            # Two copies of the pair take the numpy path.
            two = mesh.link_ok(np.stack([a, a]), np.stack([b, b]), 1, 0, need_rate=need_rate)
            assert bool(one[0]) == bool(two[0]) == bool(two[1])
            seen[bool(one[0])] += 1
    assert seen[True] > 20 and seen[False] > 20
