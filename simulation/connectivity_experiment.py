"""The BackPropagation vs force-based connectivity experiment (thesis protocol 6.4.4).

- The fleet (Table 6.4: R_o Husky 1 m/s, R_1..R_3 Jackal 2 m/s) starts connected around L.
- A scenario = one terrain chunk of the procedural site + 10 random waypoints for R_o, each
  < 100 m from the previous one and < 400 m from L, all reachable under R_o's slope limit.
- Each run lasts 600 s at dt = 0.1 s; runs of a scenario differ by a seeded jitter of the
  start positions; every approach sees exactly the same scenarios and runs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from mob.simulation.backpropagation import BackPropagation, BPConfig
from mob.simulation.errors import SimulationParameterError
from mob.simulation.executor import ExecutorSpec, counted, run_tasks
from mob.simulation.force_based import FBA_SETS, ForceBased
from mob.simulation.kinematics import RobotSpec
from mob.simulation.metrics import (
    ApproachSummary,
    RunMetrics,
    capacity_stats,
    count_disconnections,
    summarise,
)
from mob.simulation.shadow import shadow_fraction
from mob.simulation.task_cache import CachedTask, code_fingerprint, digest, load_npz, save_npz
from mob.simulation.terrain import DemChunk, ProceduralTerrain, Terrain, TerrainParams, load_dem
from mob.simulation.two_ray import RadioParams
from mob.simulation.world import World

log = logging.getLogger(__name__)

APPROACHES = ("BP", "BP+", "FBA1", "FBA2", "FBA3")

# Table 6.4 with E_d of the same platform in Table 4.7 (Husky a200 2.4 J/m, Jackal 1.2 J/m).
TABLE_6_4 = (
    RobotSpec(name="husky_ro", speed_m_s=1.0, energy_per_m=2.4),
    RobotSpec(name="jackal_r1", speed_m_s=2.0, energy_per_m=1.2),
    RobotSpec(name="jackal_r2", speed_m_s=2.0, energy_per_m=1.2),
    RobotSpec(name="jackal_r3", speed_m_s=2.0, energy_per_m=1.2),
)
# Where the fleet appears around L (fully connected): R_o south, relays around.
START_OFFSETS = np.array([[0.0, -10.0], [10.0, 0.0], [-10.0, 0.0], [0.0, 10.0]])


class ConnectivityConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    scenarios: int = Field(default=3, ge=1, le=10_000)
    runs: int = Field(default=2, ge=1, le=1000)
    seed: int = Field(default=0, ge=0)
    duration_s: float = Field(default=600.0, gt=0)
    dt: float = Field(default=0.1, gt=0, le=1.0)
    log_period_s: float = Field(default=1.0, gt=0)
    approaches: tuple[str, ...] = APPROACHES
    n_waypoints: int = Field(default=10, ge=1)
    waypoint_step_m: float = Field(default=100.0, gt=0)
    waypoint_radius_m: float = Field(default=400.0, gt=0)
    site_size_m: float = Field(default=1000.0, gt=0)
    start_jitter_m: float = Field(default=0.5, ge=0)
    terrain: TerrainParams = Field(default_factory=TerrainParams)
    terrain_label: str = Field(default="high", description="name of the terrain level")
    dem_path: Path | None = Field(default=None, description="real DEM instead of procedural")
    dem_resolution_m: float = Field(default=5.0, gt=0, description="DEM m/px (Table 6.1)")
    radio: RadioParams = Field(default_factory=RadioParams)
    bp: BPConfig = Field(default_factory=BPConfig)

    @field_validator("approaches")
    @classmethod
    def _known(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [a for a in v if a not in APPROACHES]
        if bad or not v:
            raise ValueError(f"unknown approaches {bad}; choose from {list(APPROACHES)}")
        return v


@dataclass(frozen=True)
class Scenario:
    index: int
    terrain: Terrain
    waypoints: NDArray[np.float64]


@dataclass
class RunSeries:
    """The 1 Hz log of one run."""

    t: NDArray[np.float64]
    reachable: NDArray[np.bool_]
    capacity_mbps: NDArray[np.float64]
    total_distance_m: NDArray[np.float64]
    tasks: NDArray[np.int64]


@dataclass
class ExperimentResult:
    config: ConnectivityConfig
    runs: list[RunMetrics]
    series: dict[str, list[RunSeries]]
    summaries: dict[str, ApproachSummary]
    shadow_fractions: dict[int, float] = field(default_factory=dict)  # per scenario

    @property
    def shadow_fraction(self) -> float:
        """Mean share of the 400 m disc out of L's sight over the scenarios (nan if none)."""
        v = list(self.shadow_fractions.values())
        return float(np.mean(v)) if v else math.nan


def derive_seed(*parts: int | str) -> int:
    """Stable 63-bit seed from parts (independent of PYTHONHASHSEED)."""
    h = hashlib.sha256("/".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(h[:8], "big") >> 1


def make_scenario(
    cfg: ConnectivityConfig, index: int, fleet: tuple[RobotSpec, ...] = TABLE_6_4
) -> Scenario:
    """Terrain chunk `index` of the seeded site (or the DEM) and R_o's 10 waypoints on it."""
    slope_lim = fleet[0].max_slope_deg
    starts = START_OFFSETS[: len(fleet)]
    if cfg.dem_path is not None:
        # A real DEM is one site (the thesis used one LOLA chunk): scenarios differ by waypoints.
        terrain = _dem_terrain(cfg.dem_path, cfg.dem_resolution_m, cfg.site_size_m)
        pad = np.vstack([[0.0, 0.0], starts])
        if not np.all(terrain.reachable(starts[0], pad, slope_lim)):
            raise SimulationParameterError(
                f"{cfg.dem_path}: the fleet's start positions around the DEM centre are not "
                "mutually reachable (pick a flatter landing site)"
            )
        return _with_waypoints(cfg, index, terrain, starts, slope_lim)
    site = ProceduralTerrain(cfg.terrain.model_copy(update={"seed": cfg.seed}))
    spacing = cfg.site_size_m + 500.0
    for attempt in range(50):
        # Chunks march along x; a chunk whose landing pad is rough is skipped (as one picks a
        # landing site), deterministically.
        cx = (index * 50 + attempt) * spacing
        chunk = site.site(cfg.site_size_m, cfg.site_size_m, center=(cx, 0.0))
        terrain = Terrain(chunk.heights, chunk.resolution_m, chunk.x0 - cx, chunk.y0)
        pad = np.vstack([[0.0, 0.0], starts])
        if np.all(terrain.slope_at(pad) < 10.0) and np.all(
            terrain.reachable(starts[0], pad, slope_lim)
        ):
            break
    else:
        raise SimulationParameterError(f"no flat landing site found for scenario {index}")
    return _with_waypoints(cfg, index, terrain, starts, slope_lim)


@lru_cache(maxsize=4)
def _dem_terrain(path: Path, resolution_m: float, size_m: float) -> Terrain:
    return load_dem(path, DemChunk(dem_resolution=resolution_m, chunk_size_x=size_m,
                                   chunk_size_y=size_m))  # fmt: skip


def _with_waypoints(
    cfg: ConnectivityConfig,
    index: int,
    terrain: Terrain,
    starts: NDArray[np.float64],
    slope_lim: float,
) -> Scenario:
    rng = np.random.default_rng(derive_seed(cfg.seed, "waypoints", index))
    wps: list[NDArray[np.float64]] = []
    prev = starts[0]
    for _ in range(cfg.n_waypoints):
        for _try in range(2000):
            r = cfg.waypoint_step_m * math.sqrt(rng.random())
            a = 2 * math.pi * rng.random()
            p = prev + r * np.array([math.cos(a), math.sin(a)])
            if float(np.hypot(*p)) >= cfg.waypoint_radius_m or r < 1.0:
                continue
            if bool(terrain.reachable(starts[0], p[None, :], slope_lim)[0]):
                break
        else:
            raise SimulationParameterError(f"scenario {index}: cannot place a reachable waypoint")
        wps.append(p)
        prev = p
    return Scenario(index, terrain, np.asarray(wps))


def _controller(
    name: str, world: World, waypoints: NDArray[np.float64], cfg: ConnectivityConfig
) -> BackPropagation | ForceBased:
    if name == "BP":
        return BackPropagation(world, waypoints, cfg.bp.model_copy(update={"improved": False}))
    if name == "BP+":
        bp = cfg.bp.model_copy(update={"improved": True, "failsafe_delay_s": 3.0})
        return BackPropagation(world, waypoints, bp)
    return ForceBased(world, waypoints, FBA_SETS[name])


def run_once(
    scenario: Scenario,
    approach: str,
    cfg: ConnectivityConfig,
    run: int,
    fleet: tuple[RobotSpec, ...] = TABLE_6_4,
    compiled: bool = True,
) -> tuple[RunMetrics, RunSeries]:
    """One 600 s run of one approach on one scenario (`compiled`: see `run_controller`)."""
    seed = derive_seed(cfg.seed, "run", scenario.index, run)
    rng = np.random.default_rng(seed)
    starts = START_OFFSETS[: len(fleet)] + rng.normal(0.0, cfg.start_jitter_m, (len(fleet), 2))
    world = World(scenario.terrain, cfg.radio, list(fleet), starts, dt=cfg.dt)
    ctrl = _controller(approach, world, scenario.waypoints, cfg)
    return run_controller(
        world,
        ctrl,
        cfg.duration_s,
        cfg.log_period_s,
        approach=approach,
        scenario=scenario.index,
        run=run,
        seed=cfg.seed,
        compiled=compiled,
    )


class Controller(Protocol):
    """What the run loop needs from a connectivity approach."""

    @property
    def tasks(self) -> int: ...

    @property
    def decision_times_s(self) -> list[float]: ...

    def on_step(self) -> None: ...


def run_controller(
    world: World,
    ctrl: Controller,
    duration_s: float,
    log_period_s: float = 1.0,
    *,
    approach: str = "custom",
    scenario: int = 0,
    run: int = 0,
    seed: int = 0,
    compiled: bool = True,
) -> tuple[RunMetrics, RunSeries]:
    """Step `world` under `ctrl` for `duration_s`, logging every `log_period_s`.

    `compiled` (default) steps small worlds with `world_kernel`, which skips the steps where
    the controller's `watch()` says it would not act; the plain-Python loop gives the same
    floats (tests/simulation/test_world_kernel.py) and is the benchmark's baseline."""
    steps = round(duration_s / world.dt)
    every = max(round(log_period_s / world.dt), 1)
    n_log = steps // every + 1
    t = np.zeros(n_log)
    reach = np.zeros(n_log, dtype=bool)
    cap = np.zeros(n_log)
    dist = np.zeros(n_log)
    tasks = np.zeros(n_log, dtype=np.int64)

    def log_sample(k: int) -> None:
        t[k] = world.t
        reach[k] = bool(world.reach[1])
        cap[k] = world.capacity_to(1) / 1e6
        dist[k] = float(world.fleet.odometer.sum())
        tasks[k] = ctrl.tasks

    log_sample(0)
    if not compiled and hasattr(ctrl, "compiled"):
        ctrl.compiled = False  # the plain-Python baseline end to end (FBA's control too)
    if compiled and world.kernel_eligible:
        idle = _run_compiled(world, ctrl, steps, every, n_log, (t, reach, cap, dist, tasks))
    else:
        k = 1
        idle = 0
        for s in range(1, steps + 1):
            ctrl.on_step()
            idle += not world.fleet.moving[0] or world.fleet.speed_cap[0] <= 0.0
            world.step()
            if s % every == 0 and k < n_log:
                log_sample(k)
                k += 1
    mean_cap, min_cap = capacity_stats(cap, reach)
    dts = np.asarray(ctrl.decision_times_s) * 1e3
    metrics = RunMetrics(
        approach=approach,
        scenario=scenario,
        run=run,
        seed=seed,
        disconnections=count_disconnections(reach),
        total_distance_m=float(world.fleet.odometer.sum()),
        science_distance_m=float(world.fleet.odometer[0]),
        tasks=int(ctrl.tasks),
        reachability=float(reach.mean()),
        mean_capacity_mbps=mean_cap,
        min_capacity_mbps=min_cap,
        energy_j=float(world.fleet.energy.sum()),
        decisions=len(dts),
        decision_ms_mean=float(dts.mean()) if len(dts) else 0.0,
        decision_ms_max=float(dts.max()) if len(dts) else 0.0,
        science_idle_s=idle * world.dt,
        failsafes=int(getattr(ctrl, "failsafes", 0)),
    )
    return metrics, RunSeries(t, reach, cap, dist, tasks)


def _run_compiled(
    world: World,
    ctrl: Controller,
    steps: int,
    every: int,
    n_log: int,
    logs: tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64],
                NDArray[np.float64], NDArray[np.int64]],
) -> int:  # fmt: skip
    """`run_controller`'s loop on the world kernel; fills the log rows, returns idle steps."""
    kern = world.kernel(every, n_log)
    watch = getattr(ctrl, "watch", None)
    s = 1
    while s <= steps:
        ctrl.on_step()
        w = watch() if watch is not None else None
        s += kern.advance(steps - s + 1, w, int(ctrl.tasks))
        if w is not None and w.on_skipped is not None:
            w.on_skipped()
    t, reach, cap, dist, tasks = logs
    k = kern.logged
    lg = kern.log
    t[1:k] = lg.t[1:k]
    reach[1:k] = lg.reach[1:k]
    cap[1:k] = kern.capacities_mbps()[1:k]
    dist[1:k] = [float(row.sum()) for row in lg.odo[1:k]]
    tasks[1:k] = lg.tasks[1:k]
    return kern.idle_steps


@dataclass(frozen=True)
class RunTask:
    """One independent unit of the experiment: one approach on one (scenario, run).

    Everything that seeds it is in the task (master seed in `cfg`, scenario, run), so its
    result does not depend on which worker runs it or when (see simulation.executor).
    """

    cfg: ConnectivityConfig
    scenario: int
    run: int
    approach: str
    fleet: tuple[RobotSpec, ...] = TABLE_6_4


@dataclass
class RunTaskResult:
    task: RunTask
    metrics: RunMetrics
    series: RunSeries
    shadow_fraction: float | None  # of the scenario's terrain, measured by its first task only


@lru_cache(maxsize=4)
def cached_scenario(
    cfg: ConnectivityConfig, index: int, fleet: tuple[RobotSpec, ...] = TABLE_6_4
) -> Scenario:
    """`make_scenario`, kept per worker process: the runs of a scenario share its terrain
    (and the terrain's slope, traversability labels, planner rasters and single-pair LOS
    answers) instead of generating it again. The scenario is a pure function of its arguments."""
    return make_scenario(cfg, index, fleet)


def run_task(task: RunTask) -> RunTaskResult:
    """One approach on one scenario and run (the executor's unit of work)."""
    scenario = cached_scenario(task.cfg, task.scenario, task.fleet)
    m, s = run_once(scenario, task.approach, task.cfg, task.run, task.fleet)
    first = task.run == 0 and task.approach == task.cfg.approaches[0]
    return RunTaskResult(task, m, s, shadow_fraction(scenario.terrain) if first else None)


_SERIES = ("t", "reachable", "capacity_mbps", "total_distance_m", "tasks")


def task_key(task: RunTask) -> str:
    """The cache key of a run: the task and the simulation's code (`task_cache`)."""
    return digest(
        {
            "code": code_fingerprint(),
            "cfg": json.loads(task.cfg.model_dump_json()),
            "scenario": task.scenario,
            "run": task.run,
            "approach": task.approach,
            "fleet": [f.model_dump(mode="json") for f in task.fleet],
        }
    )


def save_result(path: Path, res: RunTaskResult) -> None:
    meta = {"metrics": res.metrics.model_dump(mode="json"), "shadow": res.shadow_fraction}
    save_npz(path, meta, {a: getattr(res.series, a) for a in _SERIES})


def load_result(path: Path, task: RunTask) -> RunTaskResult | None:
    """A cached run of `task`, validated (None: missing, unreadable, or another task's)."""
    got = load_npz(path, _SERIES)
    if got is None:
        return None
    meta, arrays = got
    try:
        m = RunMetrics.model_validate(meta["metrics"])
        shadow = None if meta["shadow"] is None else float(meta["shadow"])
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("%s: not a cached run (%s); running it again", path, exc)
        return None
    if (m.scenario, m.run, m.approach) != (task.scenario, task.run, task.approach):
        return None
    return RunTaskResult(task, m, RunSeries(**arrays), shadow)


def experiment_tasks(
    cfg: ConnectivityConfig, fleet: tuple[RobotSpec, ...] = TABLE_6_4
) -> list[RunTask]:
    """Every (scenario, run, approach) in the order the results are reported."""
    return [
        RunTask(cfg, si, run, approach, fleet)
        for si in range(cfg.scenarios)
        for run in range(cfg.runs)
        for approach in cfg.approaches
    ]


def collect(cfg: ConnectivityConfig, done: list[RunTaskResult]) -> ExperimentResult:
    """The experiment's result from its task results, in (scenario, run, approach) order."""
    order = {a: i for i, a in enumerate(cfg.approaches)}
    runs: list[RunMetrics] = []
    series: dict[str, list[RunSeries]] = {a: [] for a in cfg.approaches}
    shadows: dict[int, float] = {}
    for r in sorted(done, key=lambda r: (r.task.scenario, r.task.run, order[r.task.approach])):
        runs.append(r.metrics)
        series[r.task.approach].append(r.series)
        if r.shadow_fraction is not None:
            shadows[r.task.scenario] = r.shadow_fraction
    return ExperimentResult(cfg, runs, series, summarise(runs), shadows)


def run_experiments(
    cfgs: list[ConnectivityConfig],
    fleet: tuple[RobotSpec, ...] = TABLE_6_4,
    progress: Callable[[int, int], None] | None = None,
    executor: ExecutorSpec | None = None,
    cache_dir: Path | None = None,
) -> list[ExperimentResult]:
    """Several experiments (e.g. the terrain levels) as one batch of tasks on one executor,
    so a pool stays busy across them; `progress(done, total)` counts runs. With `cache_dir`
    every finished run is kept there and reused (`simulation.task_cache`): an interrupted
    experiment continues where it stopped, with the same results."""
    tasks = [t for cfg in cfgs for t in experiment_tasks(cfg, fleet)]
    fn: Callable[[RunTask], RunTaskResult] = run_task
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        cached = CachedTask(run_task, str(cache_dir), task_key, save_result, load_result)
        log.info("%d of %d runs already in %s", cached.cached(tasks), len(tasks), cache_dir)
        fn = cached
    results = run_tasks(fn, tasks, executor, counted(progress, len(tasks)))
    out, start = [], 0
    for cfg in cfgs:
        # Results come back in task order (pickled copies: match by position, not identity).
        n = cfg.scenarios * cfg.runs * len(cfg.approaches)
        out.append(collect(cfg, results[start : start + n]))
        start += n
    return out


def run_experiment(
    cfg: ConnectivityConfig,
    fleet: tuple[RobotSpec, ...] = TABLE_6_4,
    progress: Callable[[int, int], None] | None = None,
    executor: ExecutorSpec | None = None,
) -> ExperimentResult:
    """Every approach on every scenario and run (serial unless `executor` says otherwise);
    `progress(done, total)` counts runs."""
    return run_experiments([cfg], fleet, progress, executor)[0]


def write_csv(result: ExperimentResult, out_dir: str | Path) -> list[Path]:
    """runs.csv (one row per run), summary.csv (per approach) and series_mean.csv (1 Hz means)."""
    import csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "runs.csv", out / "summary.csv", out / "series_mean.csv"]
    with paths[0].open("w", newline="") as f:
        fields = list(RunMetrics.model_fields)
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in result.runs:
            w.writerow(r.model_dump())
    with paths[1].open("w", newline="") as f:
        fields = list(ApproachSummary.model_fields)
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for s in result.summaries.values():
            w.writerow(s.model_dump())
    with paths[2].open("w", newline="") as f:
        w2 = csv.writer(f)
        w2.writerow(
            ["approach", "t_s", "reachability", "capacity_mbps", "total_distance_m", "tasks"]
        )
        for name, series in result.series.items():
            if not series:
                continue
            n = min(len(s.t) for s in series)
            stack = {
                a: np.vstack([np.asarray(getattr(s, a)[:n], dtype=float) for s in series])
                for a in ("reachable", "capacity_mbps", "total_distance_m", "tasks")
            }
            for k in range(n):
                w2.writerow(
                    [name, f"{series[0].t[k]:.1f}"]
                    + [
                        f"{stack[a][:, k].mean():.4f}"
                        for a in ("reachable", "capacity_mbps", "total_distance_m", "tasks")
                    ]
                )
    return paths
