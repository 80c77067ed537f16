"""In-process implementations of the market interfaces (simulated clock, local bus, registry).

They let tests and the allocation simulation run Algorithms 1 and 2 without a chain or a
network: the bus delivers every bidder's answer after a fixed latency on a simulated clock,
and runs descending-auction re-bid rounds between polls.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

from mob.engine.make_or_buy import Bid, MakeOrBuyBidder, NoBid, Quote
from mob.engine.procurement import Artefact
from mob.engine.task import Task, TaskKind
from mob.goldberg.coverage import exec_distance_m
from mob.goldberg.moon_grid import MoonGrid

log = logging.getLogger(__name__)


class SimClock:
    """Simulated time: `advance` / `advance_to` move it; it never goes back."""

    def __init__(self, t0: float = 0.0) -> None:
        self._t = t0

    def now(self) -> float:
        return self._t

    def advance_to(self, t: float) -> None:
        self._t = max(self._t, t)

    def advance(self, dt: float) -> None:
        self._t += max(0.0, dt)


class GreatCirclePlanner:
    """D_task = great-circle distance from the robot to the cell centre; D_exec = coverage."""

    def __init__(self, lat: float, lon: float, grid: MoonGrid | None = None) -> None:
        self.lat, self.lon = lat, lon
        self.grid = grid or MoonGrid()

    def task_distance_m(self, task: Task) -> float:
        if task.cell is None:
            return 0.0
        return self.grid.distance_m((self.lat, self.lon), self.grid.centre(task.cell))

    def exec_distance_m(self, task: Task) -> float:
        if task.kind is not TaskKind.MAP or task.cell is None:
            return 0.0
        return exec_distance_m(task.cell, grid=self.grid)


@dataclass
class FixedPlanner:
    """Distances given up front (tests, flat-plane simulations)."""

    d_task_m: float
    d_exec_m: float = 0.0

    def task_distance_m(self, task: Task) -> float:
        return self.d_task_m

    def exec_distance_m(self, task: Task) -> float:
        return self.d_exec_m


@dataclass
class ListRegistry:
    """Offers of existing artefacts, keyed by (cell, kind)."""

    listings: dict[tuple[str, TaskKind], list[Quote]] = field(default_factory=dict)

    def add(self, cell: str, kind: TaskKind, quote: Quote) -> None:
        self.listings.setdefault((cell, kind), []).append(quote)

    def offers(self, task: Task) -> Sequence[Quote]:
        if task.cell is None:
            return ()
        return [
            q.model_copy(update={"task_id": task.task_id})
            for q in self.listings.get((task.cell, task.kind), [])
        ]


class PeerQuotes:
    """QuoteSource asking every other bidder on the bus (make-only quotes)."""

    def __init__(self, bus: LocalBus, me: str) -> None:
        self.bus, self.me = bus, me

    def quotes(self, task: Task, deadline_s: float | None) -> Sequence[Quote]:
        out = []
        for b in self.bus.bidders:
            if b.robot != self.me:
                q = b.quote(task)
                if q is not None:
                    out.append(q)
        return out


class LocalBus:
    """ProcurementTransport over in-process bidders, with latency and re-bid rounds."""

    def __init__(
        self,
        bidders: Sequence[MakeOrBuyBidder],
        clock: SimClock,
        latency_s: float = 0.5,
        rebid: bool = True,
    ) -> None:
        self.bidders = list(bidders)
        self.clock = clock
        self.latency_s = latency_s
        self.rebid = rebid
        self._pending: list[tuple[float, int, Bid]] = []
        self._seq = itertools.count()
        self.declines: list[NoBid] = []
        self.current: dict[str, Bid] = {}

    def broadcast(self, task: Task) -> None:
        t = self.clock.now() + self.latency_s
        for b in self.bidders:
            d = b.make_or_buy_bid(task)
            if isinstance(d, Bid):
                self.current[b.robot] = d
                self._pending.append((t, next(self._seq), d))
            else:
                self.declines.append(d)

    def collect(self, task: Task, until_s: float) -> Sequence[Bid]:
        self.clock.advance_to(until_s)
        ready = [p for p in self._pending if p[0] <= until_s]
        self._pending = [p for p in self._pending if p[0] > until_s]
        if self.rebid and ready:
            self._rebid_round(until_s)
        return [p[2] for p in sorted(ready, key=lambda p: (p[0], p[1]))]

    def _rebid_round(self, now: float) -> None:
        # Each robot sees the best rival price and may undercut it (descending auction).
        by_robot = {b.robot: b for b in self.bidders}
        for robot, bid in sorted(self.current.items()):
            rivals = [b.price_microalgo for r, b in self.current.items() if r != robot]
            out = by_robot[robot].rebid(bid, min(rivals) if rivals else None)
            if isinstance(out, Bid):
                self.current[robot] = out
                self._pending.append((now + self.latency_s, next(self._seq), out))

    def expected_bidders(self) -> int | None:
        return None  # re-bids keep coming until T_max


@dataclass
class LocalSettlement:
    """Settlement that records calls; `deliver` decides what the winner hands over."""

    fail_robots: set[str] = field(default_factory=set)
    log: list[tuple[str, str]] = field(default_factory=list)
    _n: itertools.count[int] = field(default_factory=itertools.count)

    def sign(self, task: Task, bid: Bid) -> str:
        c = f"contract-{next(self._n)}"
        self.log.append(("sign", c))
        return c

    def execute(self, contract: str, task: Task, bid: Bid) -> tuple[bool, Artefact | None]:
        self.log.append(("execute", contract))
        if bid.robot in self.fail_robots:
            return False, None
        return True, Artefact(
            task_id=task.task_id,
            kind=task.kind,
            cell=task.cell,
            resolution_m=task.spec.resolution_m,
            sensors=task.spec.sensors,
        )

    def pay(self, contract: str) -> None:
        self.log.append(("pay", contract))

    def transfer(self, contract: str, artefact: Artefact) -> None:
        self.log.append(("transfer", contract))

    def liquidate(self, contract: str) -> None:
        self.log.append(("liquidate", contract))
