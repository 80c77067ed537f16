"""Thesis 4.5.3: heterogeneous robots and task kinds, MB vs Random vs OR-Tools (Table 4.8).

One run = one task file (scenario) executed for `duration_s` (600 s) by one approach on
simulated time: the Table 4.7 robots spawn at their datasheet times, three clients order five
tasks with uniform 20-60 s gaps, the approach allocates, and every robot drives its jobs on
the DEM with the simulation core's `Fleet` (stepped at `dt_s`), then stays for the stationary
time of imaging / processing. Each scenario runs `runs` times per approach; the runs differ by
execution noise drawn per run and shared by all approaches (paired comparison): each robot's
real speed (wheel slip, a factor in `speed_factor`), its stationary times (`stationary_factor`)
and the jitter of coverage waypoints.

Operational cost (the thesis's derived metric) is the v2 cost function applied to what each
job really took: surface distance driven, real driving and stationary time, P_u = 1 (the run
realised its uncertainty; budgeting for it again would double count).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mob.engine.cost_model import CostModel, CostParams, stationary_profile
from mob.engine.task import Task, TaskKind, TaskSpec
from mob.simulation.allocation.approaches import (
    APPROACHES,
    Allocator,
    Assignment,
    Decision,
    Job,
    OrtMode,
    PathLengths,
    RobotView,
    jobs_of,
    make_allocator,
)
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.scenarios import (
    FleetMember,
    Hexagon,
    KindWeights,
    Site,
    TaskFile,
    make_task_file,
    site_terrain,
    table_4_7_fleet,
)
from mob.simulation.executor import ExecutorSpec, counted, run_tasks
from mob.simulation.kinematics import Fleet, RobotSpec
from mob.simulation.terrain import Terrain

log = logging.getLogger(__name__)


Protocol = Literal["thesis", "extended"]
CtUnit = Literal["s", "h"]


def protocol_settings(protocol: Protocol) -> dict[str, object]:
    """Fleet size and order mix of a named protocol.

    thesis: 4.5.3 as printed: 6 robots, "two of those MRS are already present at the start ...
    the remaining four appear every twenty seconds" (thesis ~1762; the first six rows of Table
    4.7 spawn at 0, 0, 20, 40, 60, 80 s), orders "selected from two categories: Exploration and
    Imaging" (~1764). extended: the project's earlier mix, all 9 robots of Table 4.7 and
    standalone processing orders (0.4 / 0.4 / 0.2).
    """
    if protocol == "thesis":
        return {"n_robots": 6, "kind_weights": KindWeights(exploration=0.5, imaging=0.5,
                                                           processing=0.0)}  # fmt: skip
    if protocol == "extended":
        return {"n_robots": 9, "kind_weights": KindWeights()}
    raise AllocationConfigError(f"protocol must be thesis or extended (got {protocol!r})")


class HeterogeneousConfig(BaseModel):
    """Parameters of the 4.5.3 protocol (defaults: a quick CI-sized instance).

    Build it with `HeterogeneousConfig.for_protocol(...)` to get a named protocol's fleet and
    order mix; the plain defaults are the thesis protocol.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    protocol: Protocol = "thesis"
    ct_unit: CtUnit = Field(
        default="s",
        description="unit of Table 4.7's C_T column: $/s (as the datasheets store it) or $/h",
    )
    ort_mode: OrtMode = Field(default="replan", description="ORT: re-plan or a fixed plan")

    scenarios: int = Field(default=3, ge=1, description="task files (thesis: 120)")
    runs: int = Field(default=2, ge=1, description="runs per scenario and approach (thesis: 10)")
    seed: int = Field(default=0, ge=0)
    duration_s: float = Field(default=600.0, gt=0, description="length of a run (10 min)")
    dt_s: float = Field(default=0.5, gt=0, le=5, description="kinematics time step")
    n_tasks: int = Field(default=5, ge=1, description="orders per task file")
    gap_s: tuple[float, float] = (20.0, 60.0)
    clients: int = Field(default=3, ge=1)
    n_robots: int = Field(default=6, ge=1, le=9, description="first n robots of Table 4.7")
    task_rings: int = Field(default=3, ge=0, description="hexagon rings holding tasks")
    kind_weights: KindWeights = KindWeights(exploration=0.5, imaging=0.5, processing=0.0)
    approaches: tuple[str, ...] = APPROACHES
    t_max_s: float = Field(default=5.0, gt=0, description="MB auction window (T_max)")
    retry_s: float = Field(default=10.0, gt=0, description="re-broadcast period of unassigned")
    ort_time_limit_ms: int = Field(default=200, ge=1)
    mb_queue_bids: bool = Field(
        default=False, description="variant: busy MB robots bid from their queue end"
    )
    speed_factor: tuple[float, float] = (0.85, 1.0)
    stationary_factor: tuple[float, float] = (1.0, 1.2)
    waypoint_jitter_m: float = Field(default=0.2, ge=0)
    lifetime_form: Literal["plus-one", "fraction"] = "plus-one"
    terrain: bool = Field(default=True, description="drive on the procedural DEM (else flat)")

    @model_validator(mode="after")
    def _check(self) -> HeterogeneousConfig:
        for name in ("gap_s", "speed_factor", "stationary_factor"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must be 0 <= low <= high (got {(lo, hi)})")
        if self.speed_factor[0] <= 0:
            raise ValueError("speed_factor low must be > 0")
        for a in self.approaches:
            if a not in APPROACHES:
                raise ValueError(f"approaches: unknown {a!r}; known {', '.join(APPROACHES)}")
        return self

    @classmethod
    def for_protocol(cls, protocol: Protocol = "thesis", **kw: object) -> HeterogeneousConfig:
        return cls.model_validate({**protocol_settings(protocol), "protocol": protocol, **kw})

    def cost_params(self) -> CostParams:
        return CostParams(model="v2", lifetime_form=self.lifetime_form)


class JobRecord(BaseModel):
    """One job as it was allocated and executed."""

    model_config = ConfigDict(frozen=True)

    approach: str
    scenario: int
    run: int
    robot: str
    job_id: str
    order_id: str
    kind: str
    order_kind: str
    client: str
    mode: str
    order_winner: str | None
    allocated_s: float
    started_s: float | None
    finished_s: float | None
    planned_d_task_m: float
    euclid_d_task_m: float
    computed_cost_usd: float
    price_usd: float | None
    distance_m: float
    drive_s: float
    work_s: float
    operational_cost_usd: float
    is_part: bool  # the processing part of an imaging order
    processing_reallocated: bool


class RobotRecord(BaseModel):
    """One robot in one run (per-robot plots, Figs 4.12-4.14)."""

    model_config = ConfigDict(frozen=True)

    approach: str
    scenario: int
    run: int
    robot: str
    spawn_s: float
    uptime_s: float
    tasks_assigned: int
    tasks_completed: int
    distance_m: float
    execution_time_s: float
    operational_cost_usd: float
    computed_cost_usd: float
    normalized_allocation: float  # tasks assigned per minute of uptime


class RunRecord(BaseModel):
    """Run-level metrics of section 4.5.3 (the rows of Table 4.8)."""

    model_config = ConfigDict(frozen=True)

    approach: str
    scenario: int
    run: int
    seed: int
    operational_cost: float
    cumulative_distance: float
    distance_to_task: float
    normalized_allocation: float
    tasks_distance_ratio: float
    tasks_assigned: int
    execution_time: float
    processing_reallocation: float
    computed_cost: float
    tasks_completed: int
    orders_unassigned: int
    decision_ms: float
    fairness_jain: float  # Jain's index of tasks per uptime over robots (1 = even, 1/n = one)


class HeterogeneousResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    config: HeterogeneousConfig
    runs: list[RunRecord]
    robots: list[RobotRecord]
    jobs: list[JobRecord]


@dataclass
class _Active:
    a: Assignment
    phase: Literal["drive", "work"]
    started_s: float
    odo0: float
    surf0: float
    drive_end_s: float | None = None
    work_end_s: float | None = None
    work_s: float = 0.0


@dataclass
class _Robot:
    member: FleetMember
    index: int
    speed_factor: float
    stationary_factor: float
    queue: list[Assignment] = field(default_factory=list)
    current: _Active | None = None
    done: list[JobRecord] = field(default_factory=list)


class _Run:
    """One approach on one task file with one draw of execution noise."""

    def __init__(
        self,
        cfg: HeterogeneousConfig,
        approach: Allocator,
        task_file: TaskFile,
        fleet: list[FleetMember],
        terrain: Terrain,
        noise: np.random.Generator,
        factors: list[tuple[float, float]],
        ids: tuple[int, int],
    ) -> None:
        self.cfg, self.approach, self.task_file = cfg, approach, task_file
        self.noise = noise
        self.scenario, self.run = ids
        self.robots = [
            _Robot(m, i, f[0], f[1]) for i, (m, f) in enumerate(zip(fleet, factors, strict=True))
        ]
        specs = [
            RobotSpec(name=m.name, speed_m_s=m.datasheet.speed_m_s * f[0],
                      energy_per_m=m.datasheet.energy_per_m)
            for m, f in zip(fleet, factors, strict=True)
        ]  # fmt: skip
        self.fleet = Fleet(terrain, specs, np.array([m.start for m in fleet]))
        self.actual = CostModel(cfg.cost_params().model_copy(update={"p_u": 1.0}))
        self.finished: set[str] = set()
        self.executor: dict[str, str] = {}  # job -> robot that started it
        self.decision_ms = 0.0

    # --- views and decisions --------------------------------------------------------------
    def _pos(self, r: _Robot) -> tuple[float, float]:
        p = self.fleet.pos[r.index]
        return float(p[0]), float(p[1])

    def views(self, t: float) -> list[RobotView]:
        out = []
        for r in self.robots:
            pos = self._pos(r)
            start = pos
            if r.current is not None and r.current.a.job.xy is not None:
                start = r.current.a.job.xy
            out.append(
                RobotView(
                    name=r.member.name, datasheet=r.member.datasheet,
                    spawned=t >= r.member.spawn_s, pos=pos, plan_start=start,
                    has_current=r.current is not None, queue=list(r.queue),
                    current_job=None if r.current is None else r.current.a.job.job_id,
                )
            )  # fmt: skip
        return out

    def apply(self, dec: Decision) -> None:
        by_name = {r.member.name: r for r in self.robots}
        if dec.replace_queues:
            for r in self.robots:
                r.queue = []
        for a in dec.assignments:
            by_name[a.robot].queue.append(a)
        self.decision_ms += dec.decision_ms

    # --- execution ------------------------------------------------------------------------
    def _ready(self, a: Assignment, t: float) -> bool:
        return t >= a.not_before_s and (
            a.job.depends_on is None or a.job.depends_on in self.finished
        )

    def _start(self, r: _Robot, a: Assignment, t: float) -> None:
        i = r.index
        odo, surf = float(self.fleet.odometer[i]), float(self.fleet.surface_odometer[i])
        r.current = _Active(a=a, phase="drive", started_s=t, odo0=odo, surf0=surf)
        self.executor[a.job.job_id] = r.member.name
        job = a.job
        if job.hexagon is None:
            self._begin_work(r, t)
            return
        pos = self._pos(r)
        goals = job.hexagon.coverage_from(pos) if job.kind is TaskKind.MAP else [job.hexagon.centre]
        jit = self.cfg.waypoint_jitter_m
        pts = [np.asarray(g) + (self.noise.normal(0, jit, 2) if jit else 0.0) for g in goals]
        planner = self.fleet.planner(i)
        path = [np.asarray(pos)]
        for g in pts:
            leg = planner.plan(path[-1], g)
            path.extend(leg[1:])
        self.fleet.set_path(i, np.asarray(path))
        if not self.fleet.moving[i]:
            self._begin_work(r, t)

    def _begin_work(self, r: _Robot, t: float) -> None:
        cur = r.current
        assert cur is not None
        cur.drive_end_s = t
        cur.phase = "work"
        task = cur.a.job.task()
        _, t_task = stationary_profile(r.member.datasheet, task)
        cur.work_s = t_task * r.stationary_factor
        cur.work_end_s = t + cur.work_s
        if cur.work_s <= 0:
            self._finish(r, t)

    def _finish(self, r: _Robot, t: float, complete: bool = True) -> None:
        cur = r.current
        assert cur is not None
        i = r.index
        dist = float(self.fleet.odometer[i]) - cur.odo0
        surf = float(self.fleet.surface_odometer[i]) - cur.surf0
        drive_end = cur.drive_end_s if cur.drive_end_s is not None else t
        drive_s = max(0.0, drive_end - cur.started_s)
        work_s = cur.work_s if complete else max(0.0, t - drive_end) if cur.phase == "work" else 0.0
        a = cur.a
        r.done.append(self._record(r, a, cur.started_s, t if complete else None, dist, surf,
                                   drive_s, work_s))  # fmt: skip
        if complete:
            self.finished.add(a.job.job_id)
        r.current = None

    def _record(
        self,
        r: _Robot,
        a: Assignment,
        started: float | None,
        finished: float | None,
        dist: float,
        surf: float,
        drive_s: float,
        work_s: float,
    ) -> JobRecord:
        ds = r.member.datasheet
        op = 0.0
        if started is not None:
            # The cost function on what the job really took (P_u = 1, see module doc).
            if surf > 0 and drive_s > 0:
                ds = ds.model_copy(update={"speed_m_s": surf / drive_s})
            task = Task(task_id=a.job.job_id, kind=a.job.kind,
                        spec=TaskSpec(stationary_time_s=work_s))  # fmt: skip
            op = self.actual.estimate(ds, task, surf, 0.0).cost_usd
        job = a.job
        realloc = False
        if job.depends_on is not None:
            img_exec = self.executor.get(job.depends_on)
            realloc = img_exec is not None and img_exec != r.member.name
        return JobRecord(
            approach=self.approach.name, scenario=self.scenario, run=self.run,
            robot=r.member.name, job_id=job.job_id, order_id=job.order.order_id,
            kind=job.kind.value, order_kind=job.order.kind, client=job.order.client, mode=a.mode,
            order_winner=a.order_winner, allocated_s=a.allocated_s, started_s=started,
            finished_s=finished, planned_d_task_m=a.planned_d_task_m,
            euclid_d_task_m=a.euclid_d_task_m, computed_cost_usd=a.computed_cost_usd,
            price_usd=a.price_usd, distance_m=dist, drive_s=drive_s, work_s=work_s,
            operational_cost_usd=op, is_part=job.depends_on is not None,
            processing_reallocated=realloc,
        )  # fmt: skip

    def simulate(self) -> list[JobRecord]:
        cfg = self.cfg
        orders = sorted(self.task_file.orders, key=lambda o: o.arrival_s)
        k = 0
        pending: list[Job] = []
        next_retry = math.inf
        n_steps = round(cfg.duration_s / cfg.dt_s)
        for step in range(n_steps + 1):
            t = step * cfg.dt_s
            arrived = False
            while k < len(orders) and orders[k].arrival_s <= t:
                pending.extend(jobs_of(orders[k]))
                k += 1
                arrived = True
            if pending and (arrived or t >= next_retry):
                dec = self.approach.decide(t, pending, self.views(t))
                self.apply(dec)
                pending = list(dec.unassigned)
                next_retry = t + cfg.retry_s if pending else math.inf
            if step == n_steps:
                break
            for r in self.robots:
                if r.current is None and r.queue and t >= r.member.spawn_s:
                    a = next((x for x in r.queue if self._ready(x, t)), None)
                    if a is not None:
                        r.queue.remove(a)
                        self._start(r, a, t)
            self.fleet.step(cfg.dt_s)
            t_next = t + cfg.dt_s
            for r in self.robots:
                cur = r.current
                if cur is None:
                    continue
                if cur.phase == "drive" and not self.fleet.moving[r.index]:
                    self._begin_work(r, t_next)
                elif (
                    cur.phase == "work"
                    and cur.work_end_s is not None
                    and t_next >= cur.work_end_s - 1e-9
                ):
                    self._finish(r, t_next)
        t_end = n_steps * cfg.dt_s
        out: list[JobRecord] = []
        for r in self.robots:
            if r.current is not None:
                self._finish(r, t_end, complete=False)
            out.extend(r.done)
            for a in r.queue:  # assigned, never started
                out.append(self._record(r, a, None, None, 0.0, 0.0, 0.0, 0.0))
        self.unassigned_orders = len({j.order.order_id for j in pending})
        return out


def _jain(x: list[float]) -> float:
    sq = sum(v * v for v in x)
    return (sum(x) ** 2) / (len(x) * sq) if sq > 0 else 0.0


def summarise(
    cfg: HeterogeneousConfig,
    approach: str,
    ids: tuple[int, int],
    seed: int,
    fleet: list[FleetMember],
    jobs: list[JobRecord],
    decision_ms: float,
    unassigned: int,
) -> tuple[RunRecord, list[RobotRecord]]:
    """Table 4.8 metrics of one run, and the per-robot records."""
    robots = []
    for m in fleet:
        mine = [j for j in jobs if j.robot == m.name]
        uptime = max(cfg.duration_s - m.spawn_s, 0.0)
        robots.append(
            RobotRecord(
                approach=approach, scenario=ids[0], run=ids[1], robot=m.name, spawn_s=m.spawn_s,
                uptime_s=uptime, tasks_assigned=len(mine),
                tasks_completed=sum(j.finished_s is not None for j in mine),
                distance_m=sum(j.distance_m for j in mine),
                execution_time_s=sum(j.drive_s + j.work_s for j in mine),
                operational_cost_usd=sum(j.operational_cost_usd for j in mine),
                computed_cost_usd=sum(j.computed_cost_usd for j in mine),
                normalized_allocation=len(mine) / (uptime / 60.0) if uptime > 0 else 0.0,
            )
        )  # fmt: skip
    rates = [r.normalized_allocation for r in robots if r.uptime_s > 0]
    located = [j.euclid_d_task_m for j in jobs if j.kind != TaskKind.PROCESS.value]
    d_task = float(np.mean(located)) if located else 0.0
    n = len(jobs)
    others = sum(not j.is_part for j in jobs)
    realloc = sum(j.processing_reallocated for j in jobs)
    run = RunRecord(
        approach=approach, scenario=ids[0], run=ids[1], seed=seed,
        operational_cost=sum(r.operational_cost_usd for r in robots),
        cumulative_distance=sum(r.distance_m for r in robots),
        distance_to_task=d_task,
        normalized_allocation=float(np.mean([r.normalized_allocation for r in robots])),
        tasks_distance_ratio=(n / d_task) if d_task > 0 else 0.0,
        tasks_assigned=n,
        execution_time=sum(r.execution_time_s for r in robots),
        processing_reallocation=realloc / others if others else 0.0,
        computed_cost=sum(r.computed_cost_usd for r in robots),
        tasks_completed=sum(r.tasks_completed for r in robots),
        orders_unassigned=unassigned, decision_ms=decision_ms, fairness_jain=_jain(rates),
    )  # fmt: skip
    return run, robots


def fleet_for(cfg: HeterogeneousConfig) -> list[FleetMember]:
    """The Table 4.7 fleet of `cfg`, with C_T read in the configured unit.

    The datasheets store C_T as $/s (0.7 x speed). Read as $/h the time term shrinks 3600-fold
    and energy (E_d x F_E) decides the cost again; both bids and operational cost use it.
    """
    fleet = table_4_7_fleet(cfg.n_robots)
    if cfg.ct_unit == "s":
        return fleet
    return [
        m.model_copy(update={"datasheet": m.datasheet.model_copy(
            update={"c_t": m.datasheet.c_t / 3600.0})})
        for m in fleet
    ]  # fmt: skip


def concentration(robots: list[RobotRecord], approach: str) -> tuple[str, float]:
    """The robot holding the largest share of `approach`'s assigned tasks, and that share."""
    tally: dict[str, int] = {}
    for r in robots:
        if r.approach == approach:
            tally[r.robot] = tally.get(r.robot, 0) + r.tasks_assigned
    total = sum(tally.values())
    if total == 0:
        return "-", 0.0
    name = max(sorted(tally), key=lambda k: tally[k])
    return name, tally[name] / total


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


AllocatorFactory = Callable[[str, CostModel, PathLengths, np.random.Generator], Allocator]


@dataclass(frozen=True)
class HeterogeneousTask:
    """One independent unit: every approach on one (scenario, run), seeded by them alone."""

    cfg: HeterogeneousConfig
    scenario: int
    run: int


@dataclass
class HeterogeneousTaskResult:
    runs: list[RunRecord]
    robots: list[RobotRecord]
    jobs: list[JobRecord]


@dataclass(frozen=True)
class _Shared:
    """What every run of a config shares (built once per worker process)."""

    hexagons: list[Hexagon]
    fleet: list[FleetMember]
    terrain: Terrain
    paths: PathLengths
    cost: CostModel


@lru_cache(maxsize=4)
def _shared(cfg: HeterogeneousConfig) -> _Shared:
    site = Site()
    terrain = site_terrain(cfg.seed) if cfg.terrain else Terrain.flat(160.0, 1.0)
    return _Shared(site.hexagons(cfg.task_rings), fleet_for(cfg), terrain, PathLengths(terrain),
                   CostModel(cfg.cost_params()))  # fmt: skip


def run_heterogeneous_task(
    task: HeterogeneousTask, factory: AllocatorFactory | None = None
) -> HeterogeneousTaskResult:
    """Every approach of `task.cfg` on one task file and run (the executor's unit of work)."""
    cfg, s, k = task.cfg, task.scenario, task.run
    sh = _shared(cfg)
    fleet, paths, cost = sh.fleet, sh.paths, sh.cost
    out = HeterogeneousTaskResult([], [], [])
    tf = make_task_file(
        s, np.random.default_rng(_seed(cfg.seed, 1, s)), sh.hexagons, cfg.n_tasks, cfg.gap_s,
        cfg.clients, cfg.kind_weights,
    )  # fmt: skip
    run_seed = _seed(cfg.seed, 2, s, k)
    frng = np.random.default_rng(run_seed)
    factors = [
        (float(frng.uniform(*cfg.speed_factor)), float(frng.uniform(*cfg.stationary_factor)))
        for _ in fleet
    ]
    for ai, name in enumerate(cfg.approaches):
        arng = np.random.default_rng(_seed(run_seed, 3, ai))
        if factory is not None:
            alloc = factory(name, cost, paths, arng)
        else:
            alloc = make_allocator(name, cost, paths, arng, t_max_s=cfg.t_max_s,
                                   ort_time_limit_ms=cfg.ort_time_limit_ms,
                                   mb_queue_bids=cfg.mb_queue_bids,
                                   ort_mode=cfg.ort_mode)  # fmt: skip
        sim = _Run(cfg, alloc, tf, fleet, sh.terrain, np.random.default_rng(_seed(run_seed, 4)),
                   factors, (s, k))  # fmt: skip
        recs = sim.simulate()
        rr, rob = summarise(cfg, name, (s, k), run_seed, fleet, recs, sim.decision_ms,
                            sim.unassigned_orders)  # fmt: skip
        out.runs.append(rr)
        out.robots.extend(rob)
        out.jobs.extend(recs)
    return out


def run_heterogeneous(
    cfg: HeterogeneousConfig,
    progress: Callable[[int, int], None] | None = None,
    factory: AllocatorFactory | None = None,
    executor: ExecutorSpec | None = None,
) -> HeterogeneousResult:
    """Every scenario x run x approach of the protocol (seeded, reproducible, the same on
    every executor). A custom `factory` (a closure) runs in this process only."""
    if cfg.scenarios < 1:
        raise AllocationConfigError("scenarios must be >= 1")
    tasks = [HeterogeneousTask(cfg, s, k) for s in range(cfg.scenarios) for k in range(cfg.runs)]
    advance = counted(progress, len(tasks), len(cfg.approaches))

    if factory is not None:
        results = [run_heterogeneous_task(t, factory) for t in tasks]
        for i in range(len(tasks)):
            advance(i)
    else:
        results = run_tasks(run_heterogeneous_task, tasks, executor, advance)
    runs = [r for res in results for r in res.runs]
    robots = [r for res in results for r in res.robots]
    jobs = [j for res in results for j in res.jobs]
    return HeterogeneousResult(config=cfg, runs=runs, robots=robots, jobs=jobs)
