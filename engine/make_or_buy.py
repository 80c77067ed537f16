"""Algorithm 1 (robot side, MAKEORBUYBID) and the re-bid policy of the descending auction.

The bidder never talks to a chain or a network itself: its clock, planner, quote source (other
robots, over whatever transport), registry (pioneer registry and resale listings of existing
maps) and bid sink are injected `Protocol`s, so the Zenoh + Algorand daemons and the in-process
simulation run this same code.

Decision per component of a job (the task itself plus its `parts`, SUBDIVIDE): make it when
the robot is capable, buy it when someone quotes it (a robot for a sub-job, or an existing map
in the registry), take the cheaper; the bid is Make (all made), Buy (all bought) or Hybrid.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from enum import StrEnum
from typing import Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field

from mob.engine.cost_model import CostEstimate, CostFunction, CostModel, PricingPolicy
from mob.engine.datasheet import Datasheet
from mob.engine.task import Task, TaskKind

log = logging.getLogger(__name__)


class DeclineReason(StrEnum):
    """Why a robot did not bid (typed, so clients and logs can count them)."""

    BUSY = "busy"
    NO_CAMERA = "no_hyperspectral_camera"
    CANNOT_PROCESS = "cannot_process"
    MISSING_SENSOR = "missing_sensor"
    RESOLUTION = "resolution_too_coarse"
    NO_QUOTES = "sub_job_not_quoted"
    DEADLINE = "cannot_meet_deadline"
    ABOVE_RESERVE = "price_above_reserve"
    AT_FLOOR = "price_at_floor"
    NOT_ACTIVE = "not_active"
    OWN_JOB = "own_job"  # the robot is the job's client (a relay it hired itself)
    EXCLUDED = "excluded"  # the client refused it (it failed an earlier attempt of the task)
    NOT_INVITED = "not_invited"  # a sub-job given to the robot that quoted it, not to us
    OUT_OF_RANGE = "out_of_range"  # the cell lies beyond the robot's service radius


class Mode(StrEnum):
    MAKE = "make"
    BUY = "buy"
    HYBRID = "hybrid"


class Quote(BaseModel):
    """An offer to do (robot) or hand over (registry) one component of a job."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    task_id: str
    provider: str
    price_microalgo: int = Field(ge=0)
    dt_s: float = Field(default=0.0, ge=0, description="time until the artefact is ready")
    risk: float = Field(default=0.0, ge=0)
    # owned: a map the robot already holds and may deliver (nothing to buy)
    source: Literal["robot", "pioneer", "resale", "owned"] = "robot"
    asset_id: int | None = None


class Component(BaseModel):
    """How one component of the job is covered."""

    model_config = ConfigDict(frozen=True)

    task_id: str
    kind: TaskKind
    mode: Literal["make", "buy"]
    cost_usd: float
    dt_s: float
    quote: Quote | None = None


class Bid(BaseModel):
    """A bid (Algorithm 1 SUBMITBID) with the data the client ranks and the re-bid needs."""

    model_config = ConfigDict(frozen=True)

    task_id: str
    robot: str
    price_microalgo: int = Field(ge=0)
    floor_microalgo: int = Field(ge=0, description="lowest price the robot will go to")
    mode: Mode
    cost_usd: float
    dt_s: float
    risk: float
    submitted_s: float
    deadline_s: float | None
    components: tuple[Component, ...]


class NoBid(BaseModel):
    """Typed refusal: which component and why."""

    model_config = ConfigDict(frozen=True)

    task_id: str
    robot: str
    reason: DeclineReason
    detail: str = ""


BidDecision = Bid | NoBid


# --- injected interfaces ------------------------------------------------------------------
class Clock(Protocol):
    def now(self) -> float: ...


class Planner(Protocol):
    """D_task (and D_exec) of a task from the robot's current pose."""

    def task_distance_m(self, task: Task) -> float: ...

    def exec_distance_m(self, task: Task) -> float: ...


class QuoteSource(Protocol):
    """Quotes of other robots for a sub-job (the transport asks them)."""

    def quotes(self, task: Task, deadline_s: float | None) -> Sequence[Quote]: ...


class MapRegistry(Protocol):
    """Existing artefacts for sale: the on-chain pioneer registry and resale listings."""

    def offers(self, task: Task) -> Sequence[Quote]: ...


class BidSink(Protocol):
    def submit_bid(self, bid: Bid) -> None: ...


class NoQuotes:
    """QuoteSource / MapRegistry with nothing to offer."""

    def quotes(self, task: Task, deadline_s: float | None) -> Sequence[Quote]:
        return ()

    def offers(self, task: Task) -> Sequence[Quote]:
        return ()


def check_capability(
    ds: Datasheet, task: Task, busy: bool = False, active: bool = True
) -> DeclineReason | None:
    """Algorithm 1 step 2 for one task: None when the robot can do it itself."""
    if not active:
        return DeclineReason.NOT_ACTIVE
    if busy:
        return DeclineReason.BUSY
    if task.kind is TaskKind.IMAGE and not ds.can_image:
        return DeclineReason.NO_CAMERA
    if task.kind is TaskKind.PROCESS and not ds.can_process:
        return DeclineReason.CANNOT_PROCESS
    missing = set(task.spec.sensors) - set(ds.sensors)
    if missing:
        return DeclineReason.MISSING_SENSOR
    if task.spec.resolution_m is not None and ds.map_resolution_m > task.spec.resolution_m:
        return DeclineReason.RESOLUTION
    return None


class RebidPolicy(BaseModel):
    """Descending auction: undercut the best rival by `min_step` while above the floor."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_step_microalgo: int = Field(default=1000, ge=1)
    floor_margin: float = Field(
        default=0.0, ge=0, description="floor = cost x (1 + floor_margin), never below cost"
    )

    def floor(self, cost_usd: float, pricing: PricingPolicy) -> int:
        return math.ceil(cost_usd * (1.0 + self.floor_margin) * pricing.microalgo_per_usd)

    def rebid(self, bid: Bid, best_rival_microalgo: int | None, now_s: float) -> BidDecision | None:
        """New bid, None to keep the current one (already leading), or NoBid (floor reached)."""
        if best_rival_microalgo is None or bid.price_microalgo < best_rival_microalgo:
            return None
        target = best_rival_microalgo - self.min_step_microalgo
        if target < bid.floor_microalgo:
            return NoBid(
                task_id=bid.task_id,
                robot=bid.robot,
                reason=DeclineReason.AT_FLOOR,
                detail=f"rival {best_rival_microalgo} - step would go below floor "
                f"{bid.floor_microalgo}",
            )
        return bid.model_copy(update={"price_microalgo": target, "submitted_s": now_s})


def default_subdivide(task: Task) -> tuple[bool, tuple[Task, ...]]:
    """SUBDIVIDE: a job splits into the parts it lists (composite workflows)."""
    return task.can_split, task.parts


class MakeOrBuyBidder:
    """One robot's Algorithm 1."""

    def __init__(
        self,
        robot: str,
        datasheet: Datasheet,
        planner: Planner,
        clock: Clock,
        *,
        cost_fn: CostFunction | None = None,
        pricing: PricingPolicy | None = None,
        quotes: QuoteSource | None = None,
        registry: MapRegistry | None = None,
        bid_sink: BidSink | None = None,
        rebid_policy: RebidPolicy | None = None,
        subdivide: Callable[[Task], tuple[bool, tuple[Task, ...]]] = default_subdivide,
        respect_reserve: bool = False,
    ) -> None:
        self.robot = robot
        self.datasheet = datasheet
        self.planner = planner
        self.clock = clock
        self.cost_fn: CostFunction = cost_fn or CostModel()
        # Price with the cost model's own policy unless told otherwise.
        if pricing is not None:
            self.pricing = pricing
        elif isinstance(self.cost_fn, CostModel):
            self.pricing = self.cost_fn.params.pricing
        else:
            self.pricing = PricingPolicy()
        self.quotes = quotes or NoQuotes()
        self.registry = registry or NoQuotes()
        self.bid_sink = bid_sink
        self.rebid_policy = rebid_policy or RebidPolicy()
        self.subdivide = subdivide
        self.respect_reserve = respect_reserve
        self.busy = False
        self.active = True

    # --- cost of one component --------------------------------------------------------------
    def make_cost(self, task: Task) -> CostEstimate:
        d_task = self.planner.task_distance_m(task)
        d_exec = self.planner.exec_distance_m(task)
        return self.cost_fn.estimate(self.datasheet, task, d_task, d_exec)

    def _best_quote(self, task: Task, deadline_s: float | None) -> Quote | None:
        offers = list(self.registry.offers(task)) + list(self.quotes.quotes(task, deadline_s))
        # not a quote of our own (we would buy from ourselves), unless it is a map we hold
        offers = [q for q in offers if q.provider != self.robot or q.source == "owned"]
        if not offers:
            return None
        return min(offers, key=lambda q: (q.price_microalgo, q.risk, q.provider))

    def _component(
        self, task: Task, deadline_s: float | None, allow_buy: bool
    ) -> Component | NoBid:
        reason = check_capability(self.datasheet, task)
        make: Component | None = None
        if reason is None:
            est = self.make_cost(task)
            make = Component(
                task_id=task.task_id, kind=task.kind, mode="make", cost_usd=est.cost_usd,
                dt_s=est.dt_s,
            )  # fmt: skip
        quote = self._best_quote(task, deadline_s) if allow_buy else None
        buy: Component | None = None
        if quote is not None:
            buy = Component(
                task_id=task.task_id,
                kind=task.kind,
                mode="buy",
                cost_usd=self.pricing.microalgo_to_usd(quote.price_microalgo),
                dt_s=quote.dt_s,
                quote=quote,
            )
        options = [c for c in (make, buy) if c is not None]
        if not options:
            return NoBid(
                task_id=task.task_id,
                robot=self.robot,
                reason=reason if reason is not None else DeclineReason.NO_QUOTES,
                detail=f"component {task.task_id} ({task.kind.value}): cannot make, no quote",
            )
        return min(options, key=lambda c: (c.cost_usd, c.mode != "make"))

    # --- Algorithm 1 ---------------------------------------------------------------------------
    def make_or_buy_bid(self, task: Task) -> BidDecision:
        """Price `task` and decide Make / Buy / Hybrid, or decline with a typed reason."""
        now = self.clock.now()
        if not self.active or self.busy:
            reason = DeclineReason.NOT_ACTIVE if not self.active else DeclineReason.BUSY
            return NoBid(task_id=task.task_id, robot=self.robot, reason=reason)
        # The main task may be bought as an existing map; parts as sub-job quotes too.
        comps: list[Component] = []
        main = self._component(task, task.deadline_s, allow_buy=True)
        if isinstance(main, NoBid):
            return main
        comps.append(main)
        can_split, sub_jobs = self.subdivide(task)
        if can_split:
            for sub in sub_jobs:
                c = self._component(sub, task.deadline_s, allow_buy=True)
                if isinstance(c, NoBid):  # C_buy = infinity -> no bid
                    return c
                comps.append(c)
        cost = sum(c.cost_usd for c in comps)
        # Made components run one after another; bought ones in parallel with them.
        dt = max(
            sum(c.dt_s for c in comps if c.mode == "make"),
            max((c.dt_s for c in comps if c.mode == "buy"), default=0.0),
        )
        if task.deadline_s is not None and now + dt > task.deadline_s:
            return NoBid(
                task_id=task.task_id,
                robot=self.robot,
                reason=DeclineReason.DEADLINE,
                detail=f"needs {dt:.1f} s, {task.deadline_s - now:.1f} s left",
            )
        modes = {c.mode for c in comps}
        mode = Mode.HYBRID if len(modes) == 2 else (Mode.MAKE if modes == {"make"} else Mode.BUY)
        price = self.pricing.price_microalgo(cost)
        floor = min(price, self.rebid_policy.floor(cost, self.pricing))
        if self.respect_reserve and task.reserve_microalgo is not None:
            if floor > task.reserve_microalgo:
                return NoBid(
                    task_id=task.task_id,
                    robot=self.robot,
                    reason=DeclineReason.ABOVE_RESERVE,
                    detail=f"floor {floor} > reserve {task.reserve_microalgo}",
                )
            price = min(price, task.reserve_microalgo)
        risk = max(
            [self.datasheet.p_u - 1.0 if c.mode == "make" else (c.quote.risk if c.quote else 0.0)
             for c in comps]
        )  # fmt: skip
        bid = Bid(
            task_id=task.task_id,
            robot=self.robot,
            price_microalgo=price,
            floor_microalgo=floor,
            mode=mode,
            cost_usd=cost,
            dt_s=dt,
            risk=risk,
            submitted_s=now,
            deadline_s=task.deadline_s,
            components=tuple(comps),
        )
        log.debug("%s bids %d µAlgo (%s) on %s", self.robot, price, mode.value, task.task_id)
        if self.bid_sink is not None:
            self.bid_sink.submit_bid(bid)
        return bid

    def quote(self, task: Task) -> Quote | None:
        """Answer another robot's sub-job request: make-only (no reselling chains)."""
        if self.busy or check_capability(self.datasheet, task) is not None:
            return None
        est = self.make_cost(task)
        return Quote(
            task_id=task.task_id,
            provider=self.robot,
            price_microalgo=self.pricing.price_microalgo(est.cost_usd),
            dt_s=est.dt_s,
            risk=self.datasheet.p_u - 1.0,
        )

    def rebid(self, bid: Bid, best_rival_microalgo: int | None) -> BidDecision | None:
        """Descending auction step; a new bid is also sent to the bid sink."""
        out = self.rebid_policy.rebid(bid, best_rival_microalgo, self.clock.now())
        if isinstance(out, Bid) and self.bid_sink is not None:
            self.bid_sink.submit_bid(out)
        return out
