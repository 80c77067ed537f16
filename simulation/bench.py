"""Speed benchmarks of the simulation core (run by `mob bench sim`).

Every timing is the best of 3 repetitions (the machine is shared).

1. Real-time factor of a 600 s, 4-robot, 10 Hz run of the core (kinematics + link table +
   reachability + L-R_o capacity every step), against a naive baseline measured in the same
   run (per-pair Python loop, no LOS cache, networkx reachability and widest path).
2. The same 600 s with each connectivity controller (BP, BP+, FBA1) in the loop.
3. Time per step against fleet size, up to 1000 robots (k-d tree pruning above 48 nodes).
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import time
from collections.abc import Callable

import networkx as nx
import numpy as np
from pydantic import BaseModel

from mob.simulation import two_ray
from mob.simulation.connectivity_experiment import (
    START_OFFSETS,
    TABLE_6_4,
    ConnectivityConfig,
    _controller,
    make_scenario,
)
from mob.simulation.kinematics import RobotSpec
from mob.simulation.line_of_sight import line_of_sight
from mob.simulation.terrain import TerrainParams, generate_terrain
from mob.simulation.world import World

log = logging.getLogger(__name__)


class BenchRow(BaseModel):
    case: str
    steps: int
    seconds: float  # wall clock
    cpu_seconds: float  # this process only: what other jobs on a shared machine do not inflate
    us_per_step: float
    realtime_factor: float  # on wall clock
    realtime_factor_cpu: float
    ratio_vs_baseline: float | None = None


class ScalingRow(BaseModel):
    robots: int
    pairs_checked: float
    links_up: float
    ms_per_step: float
    realtime_factor_10hz: float


class BenchReport(BaseModel):
    seed: int
    load_average_1m: float  # other jobs on the machine slow every row down
    core: list[BenchRow]
    scaling: list[ScalingRow]


def _tour_world(seed: int) -> tuple[World, int]:
    cfg = ConnectivityConfig(seed=seed)
    sc = make_scenario(cfg, 0)
    world = World(sc.terrain, cfg.radio, list(TABLE_6_4), START_OFFSETS, dt=0.1)
    for k in range(4):
        # Every robot tours the scenario's waypoints (shifted), looping for the whole run.
        tour = np.vstack([sc.waypoints + 3.0 * k] * 3)
        world.fleet.set_path(k, np.vstack([world.fleet.pos[k], tour]))
    return world, 6000


def naive_step(world: World) -> tuple[bool, float]:
    """Baseline: the link table pair by pair in Python, then networkx reach and widest path."""
    pos = world.positions()
    g = nx.Graph()
    g.add_nodes_from(range(world.n))
    radio = world.radio
    for a in range(world.n):
        for b in range(a + 1, world.n):
            ta, tb = world.antennas[a], world.antennas[b]
            d = math.dist(pos[a], pos[b])
            p = float(
                two_ray.received_power_w(
                    d,
                    min(ta.transmit_power_w, tb.transmit_power_w),
                    ta.gain * tb.gain,
                    1.0,
                    ta.height_m,
                    tb.height_m,
                    ta.wavelength_m,
                )
            )
            if p < radio.threshold_w:
                continue
            if not bool(line_of_sight(world.terrain, pos[a], pos[b], ta.height_m, tb.height_m)[0]):
                continue
            c = radio.theoretical_to_real * radio.bandwidth_hz * math.log2(1 + p / radio.noise_w)
            g.add_edge(a, b, capacity=c)
    reach = nx.has_path(g, 0, 1)
    cap = 0.0
    if reach:
        tree = nx.maximum_spanning_tree(g, weight="capacity")
        path = nx.shortest_path(tree, 0, 1)
        cap = min(tree[u][v]["capacity"] for u, v in itertools.pairwise(path))
    return reach, cap


def _measure(repeat: int, prepare: Callable[[], Callable[[], None]]) -> tuple[float, float]:
    """(wall, cpu) seconds of the callable `prepare()` returns (set-up is not timed), each the
    minimum of `repeat` runs: the least disturbed by other jobs on a shared machine."""
    walls, cpus = [], []
    for _ in range(repeat):
        run = prepare()
        w0, c0 = time.perf_counter(), time.process_time()
        run()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def _row(case: str, steps: int, wall: float, cpu: float, base: float | None) -> BenchRow:
    sim_s = steps * 0.1
    return BenchRow(
        case=case,
        steps=steps,
        seconds=wall,
        cpu_seconds=cpu,
        us_per_step=wall / steps * 1e6,
        realtime_factor=sim_s / wall,
        realtime_factor_cpu=sim_s / cpu if cpu > 0 else math.inf,
        ratio_vs_baseline=None if base is None else base / wall,
    )


def _core_run(seed: int, steps: int) -> Callable[[], None]:
    world, _ = _tour_world(seed)

    def run() -> None:
        for _ in range(steps):
            world.step()
            world.capacity_to(1)

    return run


def _baseline_run(seed: int, steps: int) -> Callable[[], None]:
    world, _ = _tour_world(seed)

    def run() -> None:
        for _ in range(steps):
            world.fleet.step(world.dt)
            world.t += world.dt
            naive_step(world)

    return run


def _experiment_run(name: str, cfg: ConnectivityConfig, steps: int) -> Callable[[], None]:
    sc = make_scenario(cfg, 0)
    world = World(sc.terrain, cfg.radio, list(TABLE_6_4), START_OFFSETS, dt=cfg.dt)
    ctrl = _controller(name, world, sc.waypoints, cfg)

    def run() -> None:
        for _ in range(steps):
            ctrl.on_step()
            world.step()
            world.capacity_to(1)

    return run


def bench_core(seed: int = 0, baseline_steps: int = 600, repeat: int = 3) -> list[BenchRow]:
    steps = 6000
    scale = steps / baseline_steps
    bw, bc = _measure(repeat, lambda: _baseline_run(seed, baseline_steps))
    bw, bc = bw * scale, bc * scale
    rows = [
        _row(
            f"baseline: naive per-pair loop + networkx (x{steps}/{baseline_steps})",
            steps,
            bw,
            bc,
            bw,
        )
    ]
    fw, fc = _measure(repeat, lambda: _core_run(seed, steps))
    rows.append(_row("core: 4 robots + L, 10 Hz, 600 s", steps, fw, fc, bw))
    cfg = ConnectivityConfig(seed=seed)
    for name in ("BP", "BP+", "FBA1"):
        w, c = _measure(repeat, lambda name=name: _experiment_run(name, cfg, steps))  # type: ignore[misc]
        rows.append(_row(f"experiment run with {name}", steps, w, c, bw))
    return rows


def bench_scaling(
    seed: int = 0, sizes: tuple[int, ...] = (4, 16, 64, 256, 1000)
) -> list[ScalingRow]:
    rows: list[ScalingRow] = []
    for n in sizes:
        # Constant density: ~100 m between robots on average, as in the experiment's chain.
        side = max(600.0, 100.0 * math.sqrt(n) + 200.0)
        terrain = generate_terrain(side, TerrainParams(seed=seed))
        rng = np.random.default_rng([seed, n])
        half = side / 2 - 50.0
        pos = rng.uniform(-half, half, (n, 2))
        specs = [RobotSpec(name=f"r{i}", speed_m_s=1.0 + (i % 2)) for i in range(n)]
        world = World(terrain, ConnectivityConfig().radio, specs, pos, dt=0.1)
        goals = rng.uniform(-half, half, (n, 2))
        for k in range(n):
            world.fleet.set_path(k, np.vstack([pos[k], goals[k]]))
        steps = 200 if n <= 64 else (30 if n <= 256 else 10)
        pairs = 0
        up = 0
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step()
            pairs += len(world.table.i)
            up += int(world.table.up.sum())
        el = time.perf_counter() - t0
        rows.append(
            ScalingRow(
                robots=n,
                pairs_checked=pairs / steps,
                links_up=up / steps,
                ms_per_step=el / steps * 1e3,
                realtime_factor_10hz=0.1 / (el / steps),
            )
        )
    return rows


def run_bench(seed: int = 0, max_robots: int = 1000) -> BenchReport:
    sizes = tuple(s for s in (4, 16, 64, 256, 1000) if s <= max_robots)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return BenchReport(
        seed=seed,
        load_average_1m=load,
        core=bench_core(seed),
        scaling=bench_scaling(seed, sizes),
    )
