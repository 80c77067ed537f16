"""Speed benchmarks of the simulation core (run by `mob bench sim`).

Every timing is the best of 3 repetitions (the machine is shared).

1. Real-time factor of a 600 s, 4-robot, 10 Hz run of the core (kinematics + link table +
   reachability + L-R_o capacity every step), against a naive baseline measured in the same
   run (per-pair Python loop, no LOS cache, networkx reachability and widest path): the
   plain-Python step and the compiled one (`world_kernel`).
2. One experiment run (600 s, Table 6.6's protocol) of every approach on the plain-Python
   path and compiled, in the same run: the compiled loop's speed-up on the real workload.
3. Time per step against fleet size, up to 1000 robots (k-d tree pruning above 48 nodes).
4. Where one experiment run's time goes (cProfile of one scenario, every approach).
5. A measured subset of Table 6.6 (both terrain levels, every approach) run serially and on the
   process pool in the same run: the executor speed-up, a check that both gave bit-identical
   results, and the full run's (94 x 10 x 5 x 2) time extrapolated from the pool's pace.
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
    make_scenario,
    run_once,
)
from mob.simulation.kinematics import RobotSpec
from mob.simulation.line_of_sight import line_of_sight
from mob.simulation.terrain import TerrainParams, generate_terrain
from mob.simulation.watch import Watch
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
    ratio_vs_python: float | None = None  # compiled rows: plain-Python wall / compiled wall


class ScalingRow(BaseModel):
    robots: int
    pairs_checked: float
    links_up: float
    ms_per_step: float
    realtime_factor_10hz: float


class SplitRow(BaseModel):
    part: str
    seconds_per_run: float  # cumulative (nested parts overlap; see `note`)
    share: float  # of the whole run
    note: str = ""


class ExperimentRow(BaseModel):
    executor: str
    runs: int
    seconds: float
    seconds_per_run: float
    cpu_seconds: float  # this process + its (joined) worker processes
    speedup_vs_serial: float
    identical_to_serial: bool


class FullRunEstimate(BaseModel):
    runs: int  # 94 scenarios x 10 runs x 5 approaches x 2 terrain levels
    measured_runs: int  # = runs when the full run itself was timed (`--full-run`)
    seconds: float  # at the pool's measured wall-clock pace (as loaded as the machine was)
    seconds_idle: float  # CPU-bound: the measured CPU per run spread over `cores` idle cores
    cores: int
    extrapolated: bool  # True: from the measured subset's pace, not a full run
    command: str


class BenchReport(BaseModel):
    seed: int
    load_average_1m: float  # other jobs on the machine slow every row down
    core: list[BenchRow]
    scaling: list[ScalingRow]
    split: list[SplitRow] = []
    experiment: list[ExperimentRow] = []
    full_run: FullRunEstimate | None = None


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


def _core_compiled(seed: int, steps: int) -> Callable[[], None]:
    world, _ = _tour_world(seed)
    kern = world.kernel(every=1, n_log=steps + 1)

    def run() -> None:
        # No controller: one call steps the whole run, logging the capacity every step.
        kern.advance(steps, Watch())
        kern.capacities_mbps()

    return run


def _baseline_run(seed: int, steps: int) -> Callable[[], None]:
    world, _ = _tour_world(seed)

    def run() -> None:
        for _ in range(steps):
            world.fleet.step(world.dt)
            world.t += world.dt
            naive_step(world)

    return run


def _experiment_run(name: str, cfg: ConnectivityConfig, compiled: bool) -> Callable[[], None]:
    sc = make_scenario(cfg, 0)

    def run() -> None:
        run_once(sc, name, cfg, 0, compiled=compiled)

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
    pw, pc = _measure(repeat, lambda: _core_run(seed, steps))
    rows.append(_row("core: 4 robots + L, 10 Hz, 600 s (plain Python)", steps, pw, pc, bw))
    cw, cc = _measure(repeat, lambda: _core_compiled(seed, steps))
    row = _row("core: the same, compiled (world_kernel)", steps, cw, cc, bw)
    rows.append(row.model_copy(update={"ratio_vs_python": pw / cw}))
    cfg = ConnectivityConfig(seed=seed)
    for name in cfg.approaches:
        w, c = _measure(repeat, lambda name=name: _experiment_run(name, cfg, False))  # type: ignore[misc]
        rows.append(_row(f"experiment run with {name} (plain Python)", steps, w, c, bw))
        w2, c2 = _measure(repeat, lambda name=name: _experiment_run(name, cfg, True))  # type: ignore[misc]
        row = _row(f"experiment run with {name}, compiled", steps, w2, c2, bw)
        rows.append(row.model_copy(update={"ratio_vs_python": w / w2}))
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


# (label, (file, function) pairs whose cumulative time counts, note)
_SPLIT_PARTS: tuple[tuple[str, tuple[tuple[str, str], ...], str], ...] = (
    ("terrain generation (once per scenario)",
     (("connectivity_experiment.py", "make_scenario"),), "5 runs share it"),
    ("compiled world steps (world_kernel)", (("world_kernel.py", "advance"),),
     "kinematics, link table, LOS cache, reach, 1 Hz log"),
    ("kinematics (Fleet.step, Python path)", (("kinematics.py", "step"),), ""),
    ("link table (two-ray + LOS cache)", (("mesh.py", "links"),), "includes its LOS"),
    ("components / reach", (("world.py", "_components"),), ""),
    ("widest-route capacity", (("mesh.py", "widest_capacity"),), ""),
    ("controller decisions (BP / FBA)",
     (("backpropagation.py", "on_step"), ("force_based.py", "on_step")),
     "includes its planning and LOS"),
    ("path planning (straight check + MCP)", (("planner.py", "plan"),), "inside decisions"),
    ("line of sight (every caller)", (("line_of_sight.py", "line_of_sight"),),
     "inside links and decisions"),
)  # fmt: skip


def bench_split(seed: int = 0) -> list[SplitRow]:
    """cProfile of one scenario (terrain included) and one run of every approach: where a
    run's time goes (profiling slows Python code ~2x; the shares are what matters)."""
    import cProfile
    import pstats

    cfg = ConnectivityConfig(seed=seed)
    make_scenario(cfg, 0)  # first-call warm-up (imports, caches) stays out of the profile
    prof = cProfile.Profile()
    prof.enable()
    sc = make_scenario(cfg, 1)
    for name in cfg.approaches:
        run_once(sc, name, cfg, 0)
    prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    n = len(cfg.approaches)

    def cum(pairs: tuple[tuple[str, str], ...]) -> float:
        return float(
            sum(
                v[3]
                for (file, _line, func), v in stats.items()
                if "simulation" in file and (os.path.basename(file), func) in pairs
            )
        )

    total = cum((("connectivity_experiment.py", "run_once"),)) + cum(_SPLIT_PARTS[0][1])
    return [
        SplitRow(part=label, seconds_per_run=cum(pairs) / n, share=cum(pairs) / total, note=note)
        for label, pairs, note in _SPLIT_PARTS
    ]


def bench_experiment(
    seed: int = 0,
    scenarios: int = 2,
    runs: int = 2,
    workers: int | None = None,
    duration_s: float = 600.0,
) -> tuple[list[ExperimentRow], FullRunEstimate]:
    """A subset of Table 6.6 serially and on the pool (same run), and the full-run estimate."""
    from mob.simulation.connectivity_experiment import run_experiments
    from mob.simulation.executor import ExecutorSpec
    from mob.simulation.shadow import TERRAIN_LEVELS

    cfgs = [
        ConnectivityConfig(scenarios=scenarios, runs=runs, seed=seed, terrain=TERRAIN_LEVELS[lv],
                           terrain_label=lv, duration_s=duration_s)
        for lv in ("low", "high")
    ]  # fmt: skip
    n = sum(c.scenarios * c.runs * len(c.approaches) for c in cfgs)

    def fingerprint(results: list[object]) -> list[object]:
        out: list[object] = []
        for res in results:
            for r in res.runs:  # type: ignore[attr-defined]
                out.append(r.model_dump(exclude={"decision_ms_mean", "decision_ms_max"}))
            for series in res.series.values():  # type: ignore[attr-defined]
                out += [(s.capacity_mbps.tolist(), s.reachable.tolist()) for s in series]
        return out

    rows: list[ExperimentRow] = []
    ref: list[object] = []
    base = 0.0
    pool = ExecutorSpec(kind="pool", workers=workers)
    for spec in (ExecutorSpec(kind="serial"), pool):
        c0 = _cpu_with_children()
        w0 = time.perf_counter()
        res = run_experiments(cfgs, executor=spec)
        wall = time.perf_counter() - w0
        cpu = _cpu_with_children() - c0
        fp = fingerprint(list(res))
        if spec.kind == "serial":
            ref, base = fp, wall
        rows.append(ExperimentRow(executor=spec.describe(), runs=n, seconds=wall,
                                  seconds_per_run=wall / n, cpu_seconds=cpu,
                                  speedup_vs_serial=base / wall,
                                  identical_to_serial=fp == ref))  # fmt: skip
    full = 94 * 10 * 5 * 2
    scale = 600.0 / duration_s  # a shorter test run extrapolates to 600 s runs
    cores = pool.n_workers
    est = FullRunEstimate(runs=full, measured_runs=n,
                          seconds=rows[-1].seconds_per_run * full * scale,
                          seconds_idle=rows[-1].cpu_seconds / n * full * scale / cores,
                          cores=cores, extrapolated=True,
                          command=f"nice -n 5 mob sim connectivity --full --seed {seed}")  # fmt: skip
    return rows, est


def _cpu_with_children() -> float:
    """CPU seconds of this process and of its children that have exited (pool workers are
    joined when the pool closes), so a loaded machine does not inflate the figure."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def bench_full_run(seed: int = 0, workers: int | None = None) -> FullRunEstimate:
    """`mob sim connectivity --full` itself (both levels, no cache), timed."""
    from mob.simulation.connectivity_experiment import run_experiments
    from mob.simulation.executor import ExecutorSpec
    from mob.simulation.shadow import TERRAIN_LEVELS

    cfgs = [
        ConnectivityConfig(scenarios=94, runs=10, seed=seed, terrain=TERRAIN_LEVELS[lv],
                           terrain_label=lv)
        for lv in ("low", "high")
    ]  # fmt: skip
    pool = ExecutorSpec(kind="pool", workers=workers)
    c0 = _cpu_with_children()
    w0 = time.perf_counter()
    run_experiments(cfgs, executor=pool)
    wall = time.perf_counter() - w0
    cpu = _cpu_with_children() - c0
    full = 94 * 10 * 5 * 2
    return FullRunEstimate(runs=full, measured_runs=full, seconds=wall,
                           seconds_idle=cpu / pool.n_workers, cores=pool.n_workers,
                           extrapolated=False,
                           command=f"mob sim connectivity --full --seed {seed} --no-cache")  # fmt: skip


def run_bench(
    seed: int = 0,
    max_robots: int = 1000,
    experiment: bool = True,
    workers: int | None = None,
    full_run: bool = False,
) -> BenchReport:
    """Every section; `full_run` times the whole of Table 6.6 instead of extrapolating."""
    sizes = tuple(s for s in (4, 16, 64, 256, 1000) if s <= max_robots)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    exp_rows, full = bench_experiment(seed, workers=workers) if experiment else ([], None)
    if full_run:
        full = bench_full_run(seed, workers)
    return BenchReport(
        seed=seed,
        load_average_1m=load,
        core=bench_core(seed),
        scaling=bench_scaling(seed, sizes),
        split=bench_split(seed) if experiment else [],
        experiment=exp_rows,
        full_run=full,
    )
