"""Speed benchmarks of the allocation approaches (run by `mob bench allocation`).

1. Decision time per allocation call at the 4.5.3 size (9 robots, 5 orders, 10 min), per
   approach, against Random (no coordination) measured in the same run; and each approach's
   whole-run real-time factor (simulated s / wall s, kinematics included).
2. Decision time per task as the market grows: MB's sequential auctions with the engine
   (Algorithm 1 objects, `Procurement`, `LocalBus`) and ORT_mb's batch solve, against a
   baseline measured in the same run: a greedy allocator that prices every capable robot with
   the cost model and takes the cheapest (what any market must compute, without the auction
   machinery: bids, bus, rounds, procurement).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
from pydantic import BaseModel

from mob.engine.cost_model import CostModel
from mob.engine.make_or_buy import check_capability
from mob.engine.task import TaskKind
from mob.simulation.allocation.approaches import Allocator, Decision, Job, PathLengths, RobotView
from mob.simulation.allocation.experiment_heterogeneous import (
    HeterogeneousConfig,
    run_heterogeneous,
)
from mob.simulation.allocation.optimality import (
    StaticInstance,
    mb_allocation,
    ort_allocation,
    random_instance,
)
from mob.simulation.allocation.scenarios import site_terrain

log = logging.getLogger(__name__)


class DecisionRow(BaseModel):
    approach: str
    calls: int
    ms_p50: float
    ms_p95: float
    ms_mean: float
    x_random: float
    realtime_factor: float


class ScaleRow(BaseModel):
    n_robots: int
    n_tasks: int
    greedy_ms_per_task: float
    mb_ms_per_task: float
    ort_ms_per_task: float
    mb_x_greedy: float
    ort_x_greedy: float
    mb_cost_over_ort: float


class AllocationBenchReport(BaseModel):
    seed: int
    command: str
    decision: list[DecisionRow]
    scaling: list[ScaleRow]


class _Timed:
    """Wraps an allocator and records the wall time of every `decide`."""

    def __init__(self, inner: Allocator, sink: list[float]) -> None:
        self.inner, self.sink = inner, sink
        self.name = inner.name

    def decide(self, t: float, jobs: list[Job], robots: list[RobotView]) -> Decision:
        t0 = time.perf_counter()
        out = self.inner.decide(t, jobs, robots)
        self.sink.append((time.perf_counter() - t0) * 1000)
        return out


def greedy_allocation(inst: StaticInstance, order: list[int]) -> list[list[int]]:
    """Baseline: price every capable robot with the cost model, give the task to the cheapest.

    The same pricing Algorithm 1 does, without bids, the bus, rounds or procurement objects.
    """
    r = inst.n_robots
    queues: list[list[int]] = [[] for _ in range(r)]
    ends = list(range(r))
    for b in order:
        task = inst.tasks[b]
        d_exec = inst.hexes[b].exec_distance_m if task.kind is TaskKind.MAP else 0.0
        best, best_v = math.inf, -1
        for v, ds in enumerate(inst.sheets):
            if check_capability(ds, task) is not None:
                continue
            c = inst.cost.estimate(ds, task, float(inst.dist[ends[v], r + b]), d_exec).cost_usd
            if c < best:
                best, best_v = c, v
        queues[best_v].append(b)
        ends[best_v] = r + b
    return queues


def _pct(x: list[float], q: float) -> float:
    return float(np.percentile(x, q)) if x else math.nan


QUICK_SIZES: tuple[tuple[int, int], ...] = ((9, 20), (25, 50), (50, 100))
FULL_SIZES: tuple[tuple[int, int], ...] = (*QUICK_SIZES, (100, 200), (200, 400))


def run_bench(
    seed: int = 0, scenarios: int = 3, sizes: tuple[tuple[int, int], ...] = QUICK_SIZES
) -> AllocationBenchReport:
    from mob.simulation.allocation.approaches import make_allocator

    site_terrain(seed)  # build (and cache) the DEM outside the timed runs
    times: dict[str, list[float]] = {}
    wall: dict[str, float] = {}
    for name in ("Random", "MB", "ORT_euc", "ORT_mb"):
        sink = times.setdefault(name, [])
        cfg = HeterogeneousConfig(scenarios=scenarios, runs=1, seed=seed, approaches=(name,))

        def factory(
            n: str,
            cost: CostModel,
            paths: PathLengths,
            rng: np.random.Generator,
            sink: list[float] = sink,
        ) -> Allocator:
            return _Timed(make_allocator(n, cost, paths, rng), sink)

        t0 = time.perf_counter()
        run_heterogeneous(cfg, factory=factory)
        wall[name] = time.perf_counter() - t0
    base = float(np.median(times["Random"]))
    decision = [
        DecisionRow(
            approach=n,
            calls=len(v),
            ms_p50=_pct(v, 50),
            ms_p95=_pct(v, 95),
            ms_mean=float(np.mean(v)),
            x_random=float(np.median(v)) / base if base > 0 else math.nan,
            realtime_factor=scenarios * 600.0 / wall[n],
        )
        for n, v in times.items()
    ]
    scaling = []
    for k, (n_r, n_t) in enumerate(sizes):
        rng = np.random.default_rng([seed, 13, k])
        inst = random_instance(n_r, n_t, rng, rings=max(3, math.ceil(math.sqrt(n_t))))
        order = [int(x) for x in rng.permutation(n_t)]
        t0 = time.perf_counter()
        greedy_allocation(inst, order)
        g = (time.perf_counter() - t0) * 1000 / n_t
        t0 = time.perf_counter()
        q_mb = mb_allocation(inst, order, rebid=False)
        mb = (time.perf_counter() - t0) * 1000 / n_t
        t0 = time.perf_counter()
        q_ort, _ = ort_allocation(inst, "greedy", 5000)
        ort = (time.perf_counter() - t0) * 1000 / n_t
        scaling.append(
            ScaleRow(
                n_robots=n_r,
                n_tasks=n_t,
                greedy_ms_per_task=g,
                mb_ms_per_task=mb,
                ort_ms_per_task=ort,
                mb_x_greedy=mb / g,
                ort_x_greedy=ort / g,
                mb_cost_over_ort=inst.allocation_cost(q_mb) / inst.allocation_cost(q_ort),
            )
        )
    return AllocationBenchReport(
        seed=seed,
        command=f"mob bench allocation --seed {seed} --scenarios {scenarios}",
        decision=decision,
        scaling=scaling,
    )
