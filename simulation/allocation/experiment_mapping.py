"""Thesis 4.5.2: make-or-buy for mapping, two robots of two owners vs random allocation.

A fixed set T of 7 hexagons of 4 m edge (a hexagon and its ring: the most compact set, which
favours the random baseline); each scenario picks a random subset tau of T in a random order
(the user's clicks). MB auctions the hexagons one by one with the robots' own engine (cost v1,
eq. 4.1-4.4; each robot prices from where its queue of won hexagons ends, so winning nearby
cells is cheap); Random gives each hexagon to a robot at random, at the price that robot would
have asked. Then both robots drive their queues on the DEM (`drive_waypoints`, coverage of
the six triangle centroids), with per-run execution noise (speed, waypoint jitter).

Metrics: total distance (both robots), makespan, contracted cost (sum of winning prices) and
actual operational cost (cost v1 on the surface distance really driven, P_u = 1, no margin).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mob.engine.cost_model import CostModel, CostParams
from mob.engine.local_market import LocalBus, LocalSettlement, SimClock
from mob.engine.make_or_buy import Bid, MakeOrBuyBidder, RebidPolicy
from mob.engine.procurement import Outcome, Procurement
from mob.engine.task import Task, TaskKind
from mob.simulation.allocation.approaches import PathLengths
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.scenarios import (
    MAPPING_STARTS,
    MAPPING_T_CENTRE,
    Hexagon,
    Point,
    Site,
    mapping_robots,
    mapping_subsets,
    site_terrain,
)
from mob.simulation.executor import ExecutorSpec, counted, run_tasks
from mob.simulation.kinematics import RobotSpec, drive_waypoints
from mob.simulation.terrain import Terrain

log = logging.getLogger(__name__)

THESIS_DISTANCE_REDUCTION_PCT = 17.5
THESIS_CONTRACTED_OVER_ACTUAL = 2.18


class MappingConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    scenarios: int = Field(default=12, ge=1, description="random subsets tau of T")
    runs: int = Field(default=2, ge=1, description="runs per subset and approach")
    seed: int = Field(default=0, ge=0)
    exhaustive: bool = Field(default=False, description="every one of the 127 subsets")
    datasheet: str = "j100_0002"
    t_max_s: float = Field(default=5.0, gt=0)
    dt_s: float = Field(default=0.2, gt=0, le=2)
    speed_factor: tuple[float, float] = (0.85, 1.0)
    waypoint_jitter_m: float = Field(default=0.2, ge=0)
    terrain: bool = True


class MappingRun(BaseModel):
    model_config = ConfigDict(frozen=True)

    approach: str
    scenario: int
    run: int
    seed: int
    n_tasks: int
    subset: tuple[int, ...]
    winners: tuple[str, ...]
    total_distance_m: float
    makespan_s: float
    contracted_cost_usd: float
    actual_cost_usd: float
    planned_distance_m: float


class MappingSummary(BaseModel):
    model_config = ConfigDict(frozen=True)

    distance_reduction_pct: float  # 1 - MB / Random (ratio of means)
    makespan_reduction_pct: float
    contracted_over_actual_mb: float
    contracted_over_actual_random: float
    by_size: dict[int, dict[str, float]]  # n_tasks -> mean distance / time per approach


class MappingResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    config: MappingConfig
    runs: list[MappingRun]
    summary: MappingSummary


class _QueuePlanner:
    """Prices a hexagon from where the robot's queue of won hexagons ends."""

    def __init__(self, origin: Point, paths: PathLengths, hexes: dict[str, Hexagon]) -> None:
        self.origin, self.paths, self.hexes = origin, paths, hexes

    def task_distance_m(self, task: Task) -> float:
        return self.paths(self.origin, self.hexes[task.task_id].centre)

    def exec_distance_m(self, task: Task) -> float:
        return self.hexes[task.task_id].exec_distance_m


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def allocate_mb(
    hexes: list[Hexagon], starts: list[Point], cost: CostModel, paths: PathLengths,
    names: list[str], sheets: list, t_max_s: float = 5.0,
) -> tuple[list[list[Hexagon]], float, float]:  # fmt: skip
    """Sequential auctions: queues per robot, contracted cost ($), planned distance (m)."""
    queues: list[list[Hexagon]] = [[] for _ in starts]
    ends = list(starts)
    by_id = {f"hex{h.index}": h for h in hexes}
    contracted = planned = 0.0
    for h in hexes:
        tid = f"hex{h.index}"
        clock = SimClock(0.0)
        bidders = [
            MakeOrBuyBidder(n, ds, _QueuePlanner(ends[i], paths, by_id), clock, cost_fn=cost,
                            rebid_policy=RebidPolicy(min_step_microalgo=1000))
            for i, (n, ds) in enumerate(zip(names, sheets, strict=True))
        ]  # fmt: skip
        bus = LocalBus(bidders, clock, latency_s=0.5)
        res = Procurement(bus, clock, LocalSettlement(), t_max_s=t_max_s).run(
            Task(task_id=tid, kind=TaskKind.MAP, cell=h.cell)
        )
        if res.outcome is not Outcome.PAID or res.winner is None:
            raise AllocationConfigError(f"mapping: nobody bid on {tid}")
        w = names.index(res.winner.robot)
        contracted += cost.params.pricing.microalgo_to_usd(res.winner.price_microalgo)
        planned += paths(ends[w], h.centre) + h.exec_distance_m
        queues[w].append(h)
        ends[w] = h.centre
    return queues, contracted, planned


def allocate_random(
    hexes: list[Hexagon], starts: list[Point], cost: CostModel, paths: PathLengths,
    names: list[str], sheets: list, rng: np.random.Generator,
) -> tuple[list[list[Hexagon]], float, float]:  # fmt: skip
    """Each hexagon to a random robot, at the price it would have bid from its queue end."""
    queues: list[list[Hexagon]] = [[] for _ in starts]
    ends = list(starts)
    by_id = {f"hex{h.index}": h for h in hexes}
    contracted = planned = 0.0
    for h in hexes:
        w = int(rng.integers(len(starts)))
        bidder = MakeOrBuyBidder(names[w], sheets[w], _QueuePlanner(ends[w], paths, by_id),
                                 SimClock(), cost_fn=cost)  # fmt: skip
        bid = bidder.make_or_buy_bid(Task(task_id=f"hex{h.index}", kind=TaskKind.MAP, cell=h.cell))
        assert isinstance(bid, Bid)
        contracted += cost.params.pricing.microalgo_to_usd(bid.price_microalgo)
        planned += paths(ends[w], h.centre) + h.exec_distance_m
        queues[w].append(h)
        ends[w] = h.centre
    return queues, contracted, planned


def execute_queues(
    terrain: Terrain, specs: list[RobotSpec], starts: list[Point], queues: list[list[Hexagon]],
    actual: CostModel, sheets: list, rng: np.random.Generator, jitter: float, dt: float,
) -> tuple[float, float, float]:  # fmt: skip
    """Drive every queue: (total distance m, makespan s, actual operational cost $)."""
    total = makespan = cost = 0.0
    for spec, start, queue, ds in zip(specs, starts, queues, sheets, strict=True):
        pos = start
        t_robot = 0.0
        for h in queue:
            wps = np.asarray(h.coverage_from(pos)) + (
                rng.normal(0, jitter, (6, 2)) if jitter else 0
            )
            rep = drive_waypoints(terrain, spec, pos, wps, dt=dt)
            total += rep.distance_m
            t_robot += rep.time_s
            eff = ds.model_copy(
                update={"speed_m_s": rep.surface_distance_m / max(rep.time_s, 1e-9)}
            )
            cost += actual.estimate(eff, Task(task_id="x", kind=TaskKind.MAP),
                                    rep.surface_distance_m).cost_usd  # fmt: skip
            pos = rep.final_position
        makespan = max(makespan, t_robot)
    return total, makespan, cost


@dataclass(frozen=True)
class MappingTask:
    """One independent unit: MB and Random on one hexagon subset and run."""

    cfg: MappingConfig
    scenario: int
    subset: tuple[int, ...]
    run: int


@lru_cache(maxsize=4)
def _mapping_shared(cfg: MappingConfig) -> tuple[list[Hexagon], Terrain, PathLengths]:
    """Per worker process: the hexagon set, the DEM and its path-length cache."""
    t_set = Site().hexagons(1, centre=MAPPING_T_CENTRE)
    terrain = site_terrain(cfg.seed) if cfg.terrain else Terrain.flat(160.0, 1.0)
    return t_set, terrain, PathLengths(terrain)


def run_mapping_task(task: MappingTask) -> list[MappingRun]:
    cfg, s, k = task.cfg, task.scenario, task.run
    t_set, terrain, paths = _mapping_shared(cfg)
    cost = CostModel(CostParams(model="v1"))
    actual = CostModel(CostParams(model="v1", p_u=1.0))
    sheets = mapping_robots(cfg.datasheet)
    names = [d.name for d in sheets]
    starts = list(MAPPING_STARTS)
    run_seed = _seed(cfg.seed, 2, s, k)
    rng = np.random.default_rng(run_seed)
    order = [int(i) for i in rng.permutation(list(task.subset))]  # the user's click order
    hexes = [t_set[i] for i in order]
    specs = [
        RobotSpec(name=d.name, speed_m_s=d.speed_m_s * float(rng.uniform(*cfg.speed_factor)),
                  energy_per_m=d.energy_per_m)
        for d in sheets
    ]  # fmt: skip
    runs: list[MappingRun] = []
    for approach in ("MB", "Random"):
        if approach == "MB":
            queues, contracted, planned = allocate_mb(hexes, starts, cost, paths, names,
                                                      sheets, cfg.t_max_s)  # fmt: skip
        else:
            queues, contracted, planned = allocate_random(
                hexes, starts, cost, paths, names, sheets,
                np.random.default_rng(_seed(run_seed, 3)),
            )  # fmt: skip
        dist, span, act = execute_queues(
            terrain, specs, starts, queues, actual, sheets,
            np.random.default_rng(_seed(run_seed, 4)), cfg.waypoint_jitter_m, cfg.dt_s,
        )  # fmt: skip
        winners = tuple(names[i] for h in hexes for i, q in enumerate(queues) if h in q)
        runs.append(MappingRun(
            approach=approach, scenario=s, run=k, seed=run_seed, n_tasks=len(hexes),
            subset=tuple(order), winners=winners, total_distance_m=dist,
            makespan_s=span, contracted_cost_usd=contracted, actual_cost_usd=act,
            planned_distance_m=planned,
        ))  # fmt: skip
    return runs


def run_mapping(
    cfg: MappingConfig,
    progress: Callable[[int, int], None] | None = None,
    executor: ExecutorSpec | None = None,
) -> MappingResult:
    """Every subset x run of 4.5.2 (seeded per subset and run: the same on every executor)."""
    subsets = mapping_subsets(cfg.scenarios, np.random.default_rng(_seed(cfg.seed, 1)),
                              cfg.exhaustive)  # fmt: skip
    tasks = [MappingTask(cfg, s, tuple(sub), k) for s, sub in enumerate(subsets)
             for k in range(cfg.runs)]  # fmt: skip
    # two approaches (MB, Random) per task
    results = run_tasks(run_mapping_task, tasks, executor, counted(progress, len(tasks), 2))
    runs = [r for res in results for r in res]
    return MappingResult(config=cfg, runs=runs, summary=summarise_mapping(runs))


def summarise_mapping(runs: list[MappingRun]) -> MappingSummary:
    def mean(approach: str, attr: str, n: int | None = None) -> float:
        v = [
            getattr(r, attr)
            for r in runs
            if r.approach == approach and (n is None or r.n_tasks == n)
        ]
        return float(np.mean(v)) if v else float("nan")

    def ratio(approach: str) -> float:
        return mean(approach, "contracted_cost_usd") / mean(approach, "actual_cost_usd")

    sizes = sorted({r.n_tasks for r in runs})
    by_size = {
        n: {
            "MB_distance_m": mean("MB", "total_distance_m", n),
            "Random_distance_m": mean("Random", "total_distance_m", n),
            "MB_time_s": mean("MB", "makespan_s", n),
            "Random_time_s": mean("Random", "makespan_s", n),
        }
        for n in sizes
    }
    return MappingSummary(
        distance_reduction_pct=100
        * (1 - mean("MB", "total_distance_m") / mean("Random", "total_distance_m")),
        makespan_reduction_pct=100 * (1 - mean("MB", "makespan_s") / mean("Random", "makespan_s")),
        contracted_over_actual_mb=ratio("MB"),
        contracted_over_actual_random=ratio("Random"),
        by_size=by_size,
    )
