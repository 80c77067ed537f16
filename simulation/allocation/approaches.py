"""The four coordination approaches of thesis 4.5.3 (and the two of 4.5.2).

- **MB** (ours): every order is auctioned with the robots' own engine: one
  `MakeOrBuyBidder` (Algorithm 1) per spawned robot, the client's `Procurement`
  (Algorithm 2) over the in-process `LocalBus` on simulated time, peer quotes so an imaging
  job's processing part may be bought from another robot (Hybrid). Busy robots decline, as the
  engine does; an order nobody bids on is re-broadcast at the next retry tick.
- **Random**: each job (an imaging order's processing part is a job of its own) goes to a
  robot drawn uniformly among the spawned ones; a robot that cannot do it refuses and the job
  waits for the next tick (no coordination, no capability awareness, queues allowed).
- **ORT_euc / ORT_mb**: a centralised planner re-plans every job not yet started whenever
  orders arrive: a multi-vehicle routing problem (`routing.solve_routes`, OR-Tools) with arc
  cost = Euclidean distance + coverage path (euc) or the market cost function of each robot
  (mb). Processing needs no travel, so its cost is separable and the planner gives each
  processing job to the robot that does it cheapest (mb) or, distance being zero for all, to
  the robot holding the data (euc: the imager; standalone: the least loaded robot).

Every approach reports, per assigned job, the planned distance, the Euclidean distance to the
task at allocation time and the computed cost (the cost function on the planned distances).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from mob.engine.cost_model import CostModel
from mob.engine.datasheet import Datasheet
from mob.engine.local_market import LocalBus, LocalSettlement, PeerQuotes, SimClock
from mob.engine.make_or_buy import MakeOrBuyBidder, RebidPolicy, check_capability
from mob.engine.pricing_matrix import TaskArrays, price_matrix
from mob.engine.procurement import Outcome, Procurement, ProcurementResult
from mob.engine.task import Task, TaskKind
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.routing import solve_routes
from mob.simulation.allocation.scenarios import Hexagon, Order, Point
from mob.simulation.planner import Planner as TerrainPlanner
from mob.simulation.planner import path_length
from mob.simulation.terrain import Terrain

log = logging.getLogger(__name__)

ApproachName = Literal["MB", "Random", "ORT_euc", "ORT_mb", "MB+"]
# The thesis's four; "MB+" (ours, issue 15) is MB whose busy robots bid with their committed
# schedule (Algorithm 1 priced from where the queue ends) instead of declining. Appended last
# so the per-approach seeds of the thesis's four do not depend on whether it runs.
THESIS_APPROACHES: tuple[ApproachName, ...] = ("MB", "ORT_euc", "ORT_mb", "Random")
APPROACHES: tuple[ApproachName, ...] = (*THESIS_APPROACHES, "MB+")
OrtMode = Literal["replan", "static"]
COST_SCALE = 1_000_000  # $ -> integer micro-dollars for the routing solver


class PathLengths:
    """Planned path length between two points on the DEM (straight when clear), cached."""

    def __init__(self, terrain: Terrain | None, max_slope_deg: float = 20.0) -> None:
        self.planner = None if terrain is None else TerrainPlanner(terrain, max_slope_deg)
        self._cache: dict[tuple[float, float, float, float], float] = {}

    def __call__(self, a: Point, b: Point) -> float:
        # Exact coordinates: a rounded key would return whichever nearby point was asked
        # first, making results depend on the order runs execute in (see simulation.executor).
        key = (float(a[0]), float(a[1]), float(b[0]), float(b[1]))
        d = self._cache.get(key)
        if d is None:
            if self.planner is None:
                d = math.dist(a, b)
            else:
                d = path_length(self.planner.plan(np.asarray(a), np.asarray(b)))
            self._cache[key] = d
        return d


@dataclass(frozen=True)
class Job:
    """One unit of work: an order's main task or the processing part of an imaging order."""

    job_id: str
    order: Order
    kind: TaskKind
    hexagon: Hexagon | None
    depends_on: str | None = None  # processing waits for the image it processes

    @property
    def xy(self) -> Point | None:
        return None if self.hexagon is None else self.hexagon.centre

    @property
    def d_exec_m(self) -> float:
        return self.hexagon.exec_distance_m if (self.kind is TaskKind.MAP and self.hexagon) else 0.0

    def task(self) -> Task:
        cell = None if self.hexagon is None else self.hexagon.cell
        return Task(task_id=self.job_id, kind=self.kind, cell=cell, client=self.order.client)


def jobs_of(order: Order) -> list[Job]:
    """Decompose an order into jobs (imaging -> image + processing part)."""
    if order.kind == "exploration":
        return [Job(order.order_id, order, TaskKind.MAP, order.hexagon)]
    if order.kind == "processing":
        return [Job(order.order_id, order, TaskKind.PROCESS, None)]
    return [
        Job(order.order_id, order, TaskKind.IMAGE, order.hexagon),
        Job(f"{order.order_id}/proc", order, TaskKind.PROCESS, None, depends_on=order.order_id),
    ]


@dataclass
class RobotView:
    """What an allocator may know about one robot at decision time."""

    name: str
    datasheet: Datasheet
    spawned: bool
    pos: Point  # where it is now
    plan_start: Point  # where it will be once its current job ends
    has_current: bool
    queue: list[Assignment] = field(default_factory=list)  # assigned, not started
    current_job: str | None = None

    @property
    def busy(self) -> bool:
        return self.has_current or bool(self.queue)

    def queue_end(self) -> Point:
        for a in reversed(self.queue):
            if a.job.xy is not None:
                return a.job.xy
        return self.plan_start


@dataclass(frozen=True)
class Assignment:
    """A job given to a robot, with what the allocator planned and priced."""

    job: Job
    robot: str
    allocated_s: float
    not_before_s: float
    planned_d_task_m: float
    euclid_d_task_m: float
    computed_cost_usd: float
    price_usd: float | None = None
    mode: str = "make"
    order_winner: str | None = None  # who won the order (MB: may have bought this job)


@dataclass
class Decision:
    assignments: list[Assignment] = field(default_factory=list)
    unassigned: list[Job] = field(default_factory=list)
    replace_queues: bool = False  # ORT: the assignments are the whole new unstarted queues
    decision_ms: float = 0.0


class Allocator(Protocol):
    name: str

    def decide(self, t: float, jobs: list[Job], robots: list[RobotView]) -> Decision: ...


class _LocalPlanner:
    """make_or_buy.Planner from a robot's planning position on the DEM."""

    def __init__(self, origin: Point, paths: PathLengths, jobs: dict[str, Job]) -> None:
        self.origin, self.paths, self.jobs = origin, paths, jobs

    def _job(self, task: Task) -> Job | None:
        return self.jobs.get(task.task_id)

    def task_distance_m(self, task: Task) -> float:
        j = self._job(task)
        return 0.0 if j is None or j.xy is None else self.paths(self.origin, j.xy)

    def exec_distance_m(self, task: Task) -> float:
        j = self._job(task)
        return 0.0 if j is None else j.d_exec_m


def _euclid(a: Point, b: Point | None) -> float:
    return 0.0 if b is None else math.dist(a, b)


class MarketAllocator:
    """MB: Algorithms 1 and 2 on the in-process market (see module doc)."""

    name = "MB"

    def __init__(
        self,
        cost: CostModel,
        paths: PathLengths,
        *,
        t_max_s: float = 5.0,
        latency_s: float = 0.5,
        poll_s: float = 1.0,
        rebid: bool = True,
        min_step_microalgo: int = 50_000,
        rebid_policy: RebidPolicy | None = None,
        queue_bids: bool = False,
        name: str = "MB",
    ) -> None:
        self.cost, self.paths = cost, paths
        self.name = name
        self.queue_bids = queue_bids
        self.t_max_s, self.latency_s, self.poll_s = t_max_s, latency_s, poll_s
        self.rebid = rebid
        self.rebid_policy = rebid_policy or RebidPolicy(min_step_microalgo=min_step_microalgo)
        self.auctions = 0
        self.log: list[tuple[str, str | None, int | None]] = []  # (order, winner, price)

    def _origin(self, r: RobotView) -> Point:
        if self.queue_bids and r.busy:
            return r.queue_end()
        return r.plan_start if r.has_current else r.pos

    def bidders(
        self, clock: SimClock, robots: list[RobotView], jobs: dict[str, Job], bus: LocalBus
    ) -> list[MakeOrBuyBidder]:
        out = []
        for r in robots:
            if not r.spawned:
                continue
            b = MakeOrBuyBidder(
                r.name,
                r.datasheet,
                _LocalPlanner(self._origin(r), self.paths, jobs),
                clock,
                cost_fn=self.cost,
                quotes=PeerQuotes(bus, r.name),
                rebid_policy=self.rebid_policy,
            )
            # Default: the engine's rule, a busy robot declines. queue_bids: it prices the job
            # from where its queue ends and takes it on after the queue (variant, not thesis).
            b.busy = r.busy and not self.queue_bids
            out.append(b)
        return out

    def run_auction(
        self, task: Task, order: Order, bus: LocalBus, clock: SimClock
    ) -> ProcurementResult:
        """Algorithm 2 over the in-process bus (the `--chain` check overrides this)."""
        proc = Procurement(bus, clock, LocalSettlement(), t_max_s=self.t_max_s, poll_s=self.poll_s)
        return proc.run(task)

    def decide(self, t: float, jobs: list[Job], robots: list[RobotView]) -> Decision:
        t0 = time.perf_counter()
        dec = Decision()
        by_order: dict[str, list[Job]] = {}
        for j in jobs:
            by_order.setdefault(j.order.order_id, []).append(j)
        views = {r.name: r for r in robots}
        for oid, group in by_order.items():
            main = next((j for j in group if j.depends_on is None), None)
            if main is None:  # only a part left (cannot happen with MB; be safe)
                dec.unassigned.extend(group)
                continue
            job_map = {j.job_id: j for j in group}
            clock = SimClock(t)
            bus = LocalBus([], clock, latency_s=self.latency_s, rebid=self.rebid)
            bus.bidders = self.bidders(clock, robots, job_map, bus)
            task = main.order.task() if len(group) > 1 else main.task()
            self.auctions += 1
            res = self.run_auction(task, main.order, bus, clock)
            if res.outcome is not Outcome.PAID or res.winner is None:
                self.log.append((oid, None, None))
                dec.unassigned.extend(group)
                continue
            win = res.winner
            self.log.append((oid, win.robot, win.price_microalgo))
            price_usd = self.cost.params.pricing.microalgo_to_usd(win.price_microalgo)
            for comp in win.components:
                job = job_map[comp.task_id]
                executor = win.robot if comp.mode == "make" else (
                    comp.quote.provider if comp.quote else win.robot
                )  # fmt: skip
                view = views[executor]
                origin = self._origin(view)
                dec.assignments.append(
                    Assignment(
                        job=job,
                        robot=executor,
                        allocated_s=t,
                        not_before_s=res.closed_s,
                        planned_d_task_m=0.0 if job.xy is None else self.paths(origin, job.xy),
                        euclid_d_task_m=_euclid(view.pos, job.xy),
                        computed_cost_usd=comp.cost_usd,
                        price_usd=price_usd if job is main else None,
                        mode=comp.mode,
                        order_winner=win.robot,
                    )
                )
                view.queue.append(dec.assignments[-1])  # busy for the next auction
        dec.decision_ms = (time.perf_counter() - t0) * 1000
        return dec


def _capable(ds: Datasheet, job: Job) -> bool:
    return check_capability(ds, job.task()) is None


class RandomAllocator:
    """Random: a uniformly drawn spawned robot per job; it refuses what it cannot do."""

    name = "Random"

    def __init__(self, cost: CostModel, paths: PathLengths, rng: np.random.Generator) -> None:
        self.cost, self.paths, self.rng = cost, paths, rng

    def decide(self, t: float, jobs: list[Job], robots: list[RobotView]) -> Decision:
        t0 = time.perf_counter()
        dec = Decision()
        live = [r for r in robots if r.spawned]
        for job in jobs:
            if not live:
                dec.unassigned.append(job)
                continue
            r = live[int(self.rng.integers(len(live)))]
            if not _capable(r.datasheet, job):
                dec.unassigned.append(job)
                continue
            origin = r.queue_end() if r.busy else r.pos
            d = 0.0 if job.xy is None else self.paths(origin, job.xy)
            est = self.cost.estimate(r.datasheet, job.task(), d, job.d_exec_m)
            a = Assignment(
                job=job, robot=r.name, allocated_s=t, not_before_s=t, planned_d_task_m=d,
                euclid_d_task_m=_euclid(r.pos, job.xy), computed_cost_usd=est.cost_usd,
                order_winner=r.name,
            )  # fmt: skip
            dec.assignments.append(a)
            r.queue.append(a)
        dec.decision_ms = (time.perf_counter() - t0) * 1000
        return dec


class RoutingAllocator:
    """ORT_euc / ORT_mb: centralised planning of jobs with OR-Tools.

    mode "replan" (default): every arrival re-plans every unstarted job. mode "static": the
    plan is fixed once made (thesis ~1844, "static centralised optimisation, which leverages
    predefined allocations"): each arrival routes only the new jobs, each robot starting from
    where its committed queue ends, and no queued job ever moves.
    """

    def __init__(
        self,
        cost_kind: Literal["euclidean", "market"],
        cost: CostModel,
        paths: PathLengths,
        *,
        time_limit_ms: int = 200,
        mode: OrtMode = "replan",
    ) -> None:
        if mode not in ("replan", "static"):
            raise AllocationConfigError(f"ORT mode must be replan or static (got {mode!r})")
        self.mode = mode
        if cost_kind not in ("euclidean", "market"):
            raise AllocationConfigError(f"cost_kind must be euclidean or market (got {cost_kind})")
        self.cost_kind = cost_kind
        self.name = "ORT_euc" if cost_kind == "euclidean" else "ORT_mb"
        self.cost, self.paths = cost, paths
        self.time_limit_ms = time_limit_ms
        self.solves = 0

    def _market_cost(self, ds: Datasheet, job: Job, d_task: float) -> float:
        return self.cost.estimate(ds, job.task(), d_task, job.d_exec_m).cost_usd

    def decide(self, t: float, jobs: list[Job], robots: list[RobotView]) -> Decision:
        t0 = time.perf_counter()
        static = self.mode == "static"
        dec = Decision(replace_queues=not static)
        live = [r for r in robots if r.spawned]
        # Re-plan everything not yet started, plus the new jobs (static: the new jobs only).
        pool = list(jobs) if static else [a.job for r in robots for a in r.queue] + list(jobs)
        owner_before = {a.job.job_id: a.robot for r in robots for a in r.queue}
        owner_before.update({r.current_job: r.name for r in robots if r.current_job})
        if not live:
            dec.unassigned = list(jobs)
            dec.replace_queues = False
            return dec
        moving = [j for j in pool if j.xy is not None]
        process = [j for j in pool if j.xy is None]
        allowed = [[v for v, r in enumerate(live) if _capable(r.datasheet, j)] for j in moving]
        unroutable = [j for j, a in zip(moving, allowed, strict=True) if not a]
        routable = [(j, a) for j, a in zip(moving, allowed, strict=True) if a]
        dec.unassigned.extend(unroutable)
        queues: dict[str, list[Assignment]] = {r.name: [] for r in live}
        if routable:
            self._route(t, live, routable, queues)
        for job in process:
            self._place_processing(t, job, live, queues, owner_before)
        for r in live:
            dec.assignments.extend(queues[r.name])
        # Robots not spawned keep nothing (they never had anything).
        self.solves += 1
        dec.decision_ms = (time.perf_counter() - t0) * 1000
        return dec

    def _route(
        self,
        t: float,
        live: list[RobotView],
        routable: list[tuple[Job, list[int]]],
        queues: dict[str, list[Assignment]],
    ) -> None:
        n_v, n_t = len(live), len(routable)
        size = n_v + n_t + 1
        if self.mode == "static":
            pts: list[Point] = [r.queue_end() for r in live]
        else:
            pts = [r.plan_start if r.has_current else r.pos for r in live]
        pts += [j.xy for j, _ in routable if j.xy is not None]
        # Planned distances between every start/task point and every task point.
        dist = np.zeros((size, size))
        for a in range(n_v + n_t):
            for b in range(n_v, n_v + n_t):
                if a != b:
                    dist[a, b] = self.paths(pts[a], pts[b])
        tasks = TaskArrays.from_tasks(
            [j.task() for j, _ in routable], [j.d_exec_m for j, _ in routable]
        )
        classes: dict[str, int] = {}
        vehicle_class = []
        mats: list[np.ndarray] = []
        for r in live:
            key = "all" if self.cost_kind == "euclidean" else r.datasheet.model_dump_json()
            if key not in classes:
                classes[key] = len(mats)
                m = np.zeros((size, size), dtype=np.int64)
                cols = slice(n_v, n_v + n_t)
                if self.cost_kind == "euclidean":
                    d_exec = np.array([j.d_exec_m for j, _ in routable])
                    m[:, cols] = np.rint((dist[:, cols] + d_exec) * 1000)  # millimetres
                else:
                    # The market cost of this datasheet from every node to every task, with the
                    # vectorised pricing (bit-identical to CostModel.breakdown).
                    pm = price_matrix([r.datasheet] * size, tasks, dist[:, cols], self.cost.params)
                    assert pm.cost_usd is not None
                    c = np.where(np.isfinite(pm.cost_usd), pm.cost_usd, 0.0)
                    m[:, cols] = np.rint(c * COST_SCALE)
                np.fill_diagonal(m, 0)
                mats.append(m)
            vehicle_class.append(classes[key])
        sol = solve_routes(mats, vehicle_class, [a for _, a in routable],
                           time_limit_ms=self.time_limit_ms)  # fmt: skip
        for v, route in enumerate(sol.routes):
            r = live[v]
            prev_node = v
            for b in route:
                job = routable[b][0]
                d = float(dist[prev_node, n_v + b])
                queues[r.name].append(
                    Assignment(
                        job=job,
                        robot=r.name,
                        allocated_s=t,
                        not_before_s=t,
                        planned_d_task_m=d,
                        euclid_d_task_m=_euclid(r.pos, job.xy),
                        computed_cost_usd=self._market_cost(r.datasheet, job, d),
                        order_winner=r.name,
                    )
                )
                prev_node = n_v + b

    def _place_processing(
        self,
        t: float,
        job: Job,
        live: list[RobotView],
        queues: dict[str, list[Assignment]],
        owner_before: dict[str, str],
    ) -> None:
        able = [r for r in live if _capable(r.datasheet, job)]
        if not able:
            return
        if self.cost_kind == "market":
            chosen = min(able, key=lambda r: (self._market_cost(r.datasheet, job, 0.0), r.name))
        else:
            holder = None
            if job.depends_on is not None:
                holder = next(
                    (n for n, q in queues.items() for a in q if a.job.job_id == job.depends_on),
                    owner_before.get(job.depends_on),
                )
            by_name = {r.name: r for r in able}
            if holder in by_name:
                chosen = by_name[holder]
            else:
                # Least loaded robot; a static plan keeps each robot's committed queue, so it counts.
                load = {
                    r.name: len(queues[r.name])
                    + r.has_current
                    + len(r.queue) * (self.mode == "static")
                    for r in able
                }
                chosen = min(able, key=lambda r: (load[r.name], r.name))
        queues[chosen.name].append(
            Assignment(
                job=job, robot=chosen.name, allocated_s=t, not_before_s=t, planned_d_task_m=0.0,
                euclid_d_task_m=0.0, computed_cost_usd=self._market_cost(chosen.datasheet, job, 0.0),
                order_winner=chosen.name,
            )
        )  # fmt: skip


def make_allocator(
    name: str,
    cost: CostModel,
    paths: PathLengths,
    rng: np.random.Generator,
    *,
    t_max_s: float = 5.0,
    ort_time_limit_ms: int = 200,
    mb_queue_bids: bool = False,
    ort_mode: OrtMode = "replan",
) -> Allocator:
    """Build one approach by its Table 4.8 name (or "MB+", ours)."""
    if name == "MB":
        return MarketAllocator(cost, paths, t_max_s=t_max_s, queue_bids=mb_queue_bids)
    if name == "MB+":
        return MarketAllocator(cost, paths, t_max_s=t_max_s, queue_bids=True, name="MB+")
    if name == "Random":
        return RandomAllocator(cost, paths, rng)
    if name == "ORT_euc":
        return RoutingAllocator("euclidean", cost, paths, time_limit_ms=ort_time_limit_ms,
                                mode=ort_mode)  # fmt: skip
    if name == "ORT_mb":
        return RoutingAllocator("market", cost, paths, time_limit_ms=ort_time_limit_ms,
                                mode=ort_mode)  # fmt: skip
    raise AllocationConfigError(
        f"approaches: unknown approach {name!r}; known: {', '.join(APPROACHES)}"
    )


def approach_names(spec: str | Sequence[str]) -> tuple[str, ...]:
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    for n in names:
        if n not in APPROACHES:
            raise AllocationConfigError(
                f"approaches: unknown approach {n!r}; known: {', '.join(APPROACHES)}"
            )
    if not names:
        raise AllocationConfigError("approaches: give at least one approach")
    return tuple(names)
