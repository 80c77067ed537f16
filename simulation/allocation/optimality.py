"""Beyond the thesis: how far is MB from the optimum allocation? (small static instances)

A static instance: R idle robots of Table 4.7 at random positions, N located tasks (mapping
and imaging on random hexagons). An allocation is one ordered queue per robot; its cost is the
market cost function summed over every job, each priced from where the robot's previous job
left it (the quantity ORT_mb minimises). Compared:

- exact optimum: dynamic programming (open-path TSP over subsets per robot, then the best
  partition of the tasks over robots), O(R 3^N + R 2^N N^2), fine up to N ~ 9;
- MB: sequential auctions with the robots' engine, each robot bidding from its queue end;
- ORT_mb with GREEDY_DESCENT (the in-simulation planner) and with GUIDED_LOCAL_SEARCH.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mob.engine.cost_model import CostModel, CostParams
from mob.engine.datasheet import Datasheet, table_4_7
from mob.engine.local_market import LocalBus, LocalSettlement, SimClock
from mob.engine.make_or_buy import MakeOrBuyBidder
from mob.engine.pricing_matrix import TaskArrays, price_matrix
from mob.engine.procurement import Outcome, Procurement
from mob.engine.task import Task, TaskKind
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.routing import Search, solve_routes
from mob.simulation.allocation.scenarios import Hexagon, Point, Site

log = logging.getLogger(__name__)

COST_SCALE = 1_000_000


class StaticInstance:
    """Robots, start points and tasks, with the market cost tensor cost[r, from, to]."""

    def __init__(
        self,
        sheets: list[Datasheet],
        starts: list[Point],
        hexes: list[Hexagon],
        kinds: list[TaskKind],
        cost: CostModel,
    ) -> None:
        self.sheets, self.starts, self.hexes, self.kinds, self.cost = (
            sheets,
            starts,
            hexes,
            kinds,
            cost,
        )
        self.tasks = [
            Task(task_id=f"t{i}", kind=k, cell=h.cell)
            for i, (h, k) in enumerate(zip(hexes, kinds, strict=True))
        ]
        r, n = len(sheets), len(hexes)
        pts = np.array(list(starts) + [h.centre for h in hexes], dtype=float)
        self.dist = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        d_exec = [
            h.exec_distance_m if k is TaskKind.MAP else 0.0
            for h, k in zip(hexes, kinds, strict=True)
        ]
        ta = TaskArrays.from_tasks(self.tasks, d_exec)
        # cost[v, a, b]: robot v doing task b after node a (a < r: robot starts; only a == v used).
        self.c = np.full((r, r + n, n), np.inf)
        for v, ds in enumerate(sheets):
            pm = price_matrix([ds] * (r + n), ta, self.dist[:, r:], cost.params)
            assert pm.cost_usd is not None
            self.c[v] = pm.cost_usd

    @property
    def n_robots(self) -> int:
        return len(self.sheets)

    @property
    def n_tasks(self) -> int:
        return len(self.hexes)

    def queue_cost(self, v: int, queue: list[int]) -> float:
        prev = v
        total = 0.0
        for b in queue:
            total += float(self.c[v, prev, b])
            prev = self.n_robots + b
        return total

    def allocation_cost(self, queues: list[list[int]]) -> float:
        return sum(self.queue_cost(v, q) for v, q in enumerate(queues))


def random_instance(
    n_robots: int, n_tasks: int, rng: np.random.Generator, rings: int = 4
) -> StaticInstance:
    sheets_all = table_4_7()
    idx = rng.choice(len(sheets_all), size=n_robots, replace=n_robots > len(sheets_all))
    sheets = [sheets_all[int(i)].model_copy(update={"name": f"r{k}_{sheets_all[int(i)].name}"})
              for k, i in enumerate(idx)]  # fmt: skip
    # At least one camera robot, so every imaging task has a bidder.
    if not any(s.can_image for s in sheets):
        sheets[0] = sheets_all[0].model_copy(update={"name": "r0_a200_0001"})
    site = Site()
    cells = site.hexagons(rings)
    ext = max(math.hypot(*h.centre) for h in cells)
    starts = [(float(x), float(y)) for x, y in rng.uniform(-ext, ext, (n_robots, 2))]
    hexes = [
        cells[int(i)] for i in rng.choice(len(cells), size=n_tasks, replace=n_tasks > len(cells))
    ]
    kinds = [TaskKind.MAP if rng.random() < 0.5 else TaskKind.IMAGE for _ in range(n_tasks)]
    return StaticInstance(sheets, starts, hexes, kinds, CostModel(CostParams()))


def exact_optimum(inst: StaticInstance) -> tuple[float, list[list[int]]]:
    """Minimum total market cost and its queues (exhaustive DP; N <= 10)."""
    r, n = inst.n_robots, inst.n_tasks
    if n > 10:
        raise AllocationConfigError(f"exact optimum: n_tasks must be <= 10 (got {n})")
    full = (1 << n) - 1
    best_route: list[list[float]] = []
    best_route_q: list[list[list[int]]] = []
    for v in range(r):
        c = inst.c[v]
        # g[S][j]: cheapest open path from v's start over S ending at j.
        g = np.full((1 << n, n), np.inf)
        parent = np.full((1 << n, n), -1, dtype=np.int64)
        for j in range(n):
            g[1 << j, j] = c[v, j]
        for s in range(1, 1 << n):
            for j in range(n):
                if not (s >> j) & 1 or not np.isfinite(g[s, j]):
                    continue
                for k in range(n):
                    if (s >> k) & 1:
                        continue
                    val = g[s, j] + c[r + j, k]
                    t = s | (1 << k)
                    if val < g[t, k]:
                        g[t, k] = val
                        parent[t, k] = j
        route = [0.0] * (1 << n)
        route_q: list[list[int]] = [[] for _ in range(1 << n)]
        for s in range(1, 1 << n):
            j = int(np.argmin(g[s]))
            route[s] = float(g[s, j])
            q, cur, ss = [], j, s
            while cur >= 0 and ss:
                q.append(cur)
                prev = int(parent[ss, cur])
                ss &= ~(1 << cur)
                cur = prev
            route_q[s] = q[::-1]
        best_route.append(route)
        best_route_q.append(route_q)
    # Partition DP over robots.
    f = [math.inf] * (1 << n)
    f[0] = 0.0
    choice: list[list[int]] = []
    for v in range(r):
        nf = list(f)
        ch = list(range(1 << n))  # subset given to robot v (0 = none)
        ch = [0] * (1 << n)
        for s in range(1, 1 << n):
            sub = s
            while sub:
                val = f[s & ~sub] + best_route[v][sub]
                if val < nf[s]:
                    nf[s] = val
                    ch[s] = sub
                sub = (sub - 1) & s
        f = nf
        choice.append(ch)
    queues: list[list[int]] = [[] for _ in range(r)]
    s = full
    for v in range(r - 1, -1, -1):
        sub = choice[v][s]
        queues[v] = best_route_q[v][sub] if sub else []
        s &= ~sub
    return f[full], queues


def mb_allocation(inst: StaticInstance, order: list[int], rebid: bool = True,
                  t_max_s: float = 5.0) -> list[list[int]]:  # fmt: skip
    """Sequential auctions (tasks in `order`) with the make-or-buy engine."""
    r = inst.n_robots
    queues: list[list[int]] = [[] for _ in range(r)]
    ends = list(range(r))  # node index each robot prices from

    class _P:
        def __init__(self, v: int) -> None:
            self.v = v

        def task_distance_m(self, task: Task) -> float:
            return float(inst.dist[ends[self.v], r + int(task.task_id[1:])])

        def exec_distance_m(self, task: Task) -> float:
            b = int(task.task_id[1:])
            return inst.hexes[b].exec_distance_m if inst.kinds[b] is TaskKind.MAP else 0.0

    names = [s.name for s in inst.sheets]
    for b in order:
        clock = SimClock()
        bidders = [MakeOrBuyBidder(names[v], inst.sheets[v], _P(v), clock, cost_fn=inst.cost)
                   for v in range(r)]  # fmt: skip
        res = Procurement(LocalBus(bidders, clock, rebid=rebid), clock, LocalSettlement(),
                          t_max_s=t_max_s).run(inst.tasks[b])  # fmt: skip
        if res.outcome is not Outcome.PAID or res.winner is None:
            raise AllocationConfigError(f"task t{b}: no robot bid")
        v = names.index(res.winner.robot)
        queues[v].append(b)
        ends[v] = r + b
    return queues


def ort_allocation(inst: StaticInstance, search: Search = "greedy",
                   time_limit_ms: int = 1000) -> tuple[list[list[int]], float]:  # fmt: skip
    r, n = inst.n_robots, inst.n_tasks
    size = r + n + 1
    mats = []
    for v in range(r):
        m = np.zeros((size, size), dtype=np.int64)
        c = np.where(np.isfinite(inst.c[v]), inst.c[v], 0.0)
        m[: r + n, r : r + n] = np.rint(c * COST_SCALE)
        np.fill_diagonal(m, 0)
        mats.append(m)
    allowed = [[v for v in range(r) if np.isfinite(inst.c[v, 0, b])] for b in range(n)]
    sol = solve_routes(mats, list(range(r)), allowed, search=search, time_limit_ms=time_limit_ms)
    return [list(q) for q in sol.routes], sol.solve_ms


class GapRow(BaseModel):
    model_config = ConfigDict(frozen=True)

    instance: int
    n_robots: int
    n_tasks: int
    optimum: float
    mb: float
    ort_greedy: float
    ort_guided: float
    mb_gap_pct: float
    ort_greedy_gap_pct: float
    ort_guided_gap_pct: float
    exact_ms: float


class OptimalityConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    instances: int = Field(default=6, ge=1)
    n_robots: int = Field(default=3, ge=1, le=9)
    n_tasks: int = Field(default=6, ge=1, le=10)
    seed: int = Field(default=0, ge=0)
    guided_ms: int = Field(default=300, ge=10)


def run_optimality(cfg: OptimalityConfig,
                   progress: Callable[[int, int], None] | None = None) -> list[GapRow]:  # fmt: skip
    rows = []
    for i in range(cfg.instances):
        rng = np.random.default_rng([cfg.seed, 7, i])
        inst = random_instance(cfg.n_robots, cfg.n_tasks, rng)
        t0 = time.perf_counter()
        opt, _ = exact_optimum(inst)
        exact_ms = (time.perf_counter() - t0) * 1000
        mb = inst.allocation_cost(
            mb_allocation(inst, [int(x) for x in rng.permutation(cfg.n_tasks)])
        )
        og = inst.allocation_cost(ort_allocation(inst, "greedy")[0])
        ol = inst.allocation_cost(ort_allocation(inst, "guided", cfg.guided_ms)[0])

        def gap(x: float, opt: float = opt) -> float:
            return 100.0 * (x / opt - 1.0) if opt > 0 else 0.0

        rows.append(GapRow(instance=i, n_robots=cfg.n_robots, n_tasks=cfg.n_tasks, optimum=opt,
                           mb=mb, ort_greedy=og, ort_guided=ol, mb_gap_pct=gap(mb),
                           ort_greedy_gap_pct=gap(og), ort_guided_gap_pct=gap(ol),
                           exact_ms=exact_ms))  # fmt: skip
        if progress is not None:
            progress(i + 1, cfg.instances)
    return rows


def brute_force(inst: StaticInstance) -> float:
    """Reference optimum by enumeration (tiny instances only; used to test the DP)."""
    r, n = inst.n_robots, inst.n_tasks
    best = math.inf
    for assign in itertools.product(range(r), repeat=n):
        per = [[b for b in range(n) if assign[b] == v] for v in range(r)]
        total = 0.0
        for v, tasks in enumerate(per):
            total += min((inst.queue_cost(v, list(p)) for p in itertools.permutations(tasks)),
                         default=0.0)  # fmt: skip
        best = min(best, total)
    return best
