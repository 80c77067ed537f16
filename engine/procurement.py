"""Algorithm 2 (client side, RUNPROCUREMENT) as an engine with injected transport, clock, chain.

broadcast -> collect bids until T_max or every expected bidder answered (accumulating, never
overwriting) -> supply-chain screen -> improve -> rank by (price, risk) -> award when the best
price <= reserve or the acceptance rule says so -> sign -> execute -> verify against the spec
-> pay and transfer, or liquidate (the collateral goes to the client).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from enum import StrEnum
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field

from mob.engine.errors import ProcurementError
from mob.engine.make_or_buy import Bid
from mob.engine.task import Task, TaskKind

log = logging.getLogger(__name__)


class Artefact(BaseModel):
    """What a winner delivers (a map, an image, processed data, a relay log)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    task_id: str
    kind: TaskKind
    cell: str | None = None
    resolution_m: float | None = None
    sensors: tuple[str, ...] = ()
    cid: str | None = None
    asset_id: int | None = None


class Verification(BaseModel):
    model_config = ConfigDict(frozen=True)

    passed: bool
    reasons: tuple[str, ...] = ()


class Outcome(StrEnum):
    PAID = "paid"
    LIQUIDATED = "liquidated"
    NO_BIDS = "no_bids"
    NO_AWARD = "no_award"


class ProcurementResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    task_id: str
    outcome: Outcome
    bids: tuple[Bid, ...] = ()  # ranked, best first
    winner: Bid | None = None
    contract: str | None = None
    artefact: Artefact | None = None
    verification: Verification | None = None
    started_s: float
    closed_s: float
    rounds: int = Field(ge=0)


# --- injected interfaces ------------------------------------------------------------------
class ProcurementClock(Protocol):
    def now(self) -> float: ...


class ProcurementTransport(Protocol):
    def broadcast(self, task: Task) -> None: ...

    def collect(self, task: Task, until_s: float) -> Sequence[Bid]:
        """Bids that arrived up to `until_s` (may wait, or advance a simulated clock)."""
        ...

    def expected_bidders(self) -> int | None:
        """How many robots can answer (None: unknown, wait for T_max)."""
        ...


class Settlement(Protocol):
    """Chain side: contract signing, execution tracking, payment or liquidation."""

    def sign(self, task: Task, bid: Bid) -> str: ...

    def execute(self, contract: str, task: Task, bid: Bid) -> tuple[bool, Artefact | None]: ...

    def pay(self, contract: str) -> None: ...

    def transfer(self, contract: str, artefact: Artefact) -> None: ...

    def liquidate(self, contract: str) -> None: ...


BidFilter = Callable[[list[Bid], Task], list[Bid]]
AcceptanceRule = Callable[[list[Bid], Task], bool]


def verify_artefact(art: Artefact | None, task: Task) -> Verification:
    """Table 4.5 step 8: does the artefact meet the spec (kind, cell, resolution, sensors)?"""
    if art is None:
        return Verification(passed=False, reasons=("nothing delivered",))
    reasons = []
    if art.task_id != task.task_id:
        reasons.append(f"task_id {art.task_id} != {task.task_id}")
    if art.kind is not task.kind:
        reasons.append(f"kind {art.kind.value} != {task.kind.value}")
    if task.cell is not None and art.cell != task.cell:
        reasons.append(f"cell {art.cell} != {task.cell}")
    want = task.spec.resolution_m
    if want is not None and (art.resolution_m is None or art.resolution_m > want):
        reasons.append(f"resolution {art.resolution_m} m coarser than {want} m")
    missing = set(task.spec.sensors) - set(art.sensors)
    if missing:
        reasons.append(f"sensors missing: {', '.join(sorted(missing))}")
    return Verification(passed=not reasons, reasons=tuple(reasons))


def screen_valid(bids: list[Bid], task: Task) -> list[Bid]:
    """Default supply-chain screen: right task, finishes before the deadline."""
    out = []
    for b in bids:
        if b.task_id != task.task_id:
            continue
        if task.deadline_s is not None and b.submitted_s + b.dt_s > task.deadline_s:
            continue
        out.append(b)
    return out


def keep_lowest_per_robot(bids: list[Bid], task: Task) -> list[Bid]:
    """Default improvement: a robot's lower bid replaces its higher ones."""
    best: dict[str, Bid] = {}
    for b in bids:
        cur = best.get(b.robot)
        if cur is None or (b.price_microalgo, -b.submitted_s) < (
            cur.price_microalgo,
            -cur.submitted_s,
        ):
            best[b.robot] = b
    return list(best.values())


def rank(bids: Sequence[Bid]) -> list[Bid]:
    """Ascending by price, then risk, then earliest, then robot name (deterministic)."""
    return sorted(bids, key=lambda b: (b.price_microalgo, b.risk, b.submitted_s, b.robot))


def never_accept(bids: list[Bid], task: Task) -> bool:
    return False


class Procurement:
    """One client's Algorithm 2."""

    def __init__(
        self,
        transport: ProcurementTransport,
        clock: ProcurementClock,
        settlement: Settlement,
        *,
        t_max_s: float = 30.0,
        poll_s: float = 1.0,
        screening_policy: BidFilter = screen_valid,
        improvement_policy: BidFilter = keep_lowest_per_robot,
        acceptance_rule: AcceptanceRule = never_accept,
        verifier: Callable[[Artefact | None, Task], Verification] = verify_artefact,
    ) -> None:
        if t_max_s <= 0 or poll_s <= 0:
            raise ProcurementError(f"t_max_s and poll_s must be > 0 (got {t_max_s}, {poll_s})")
        self.transport = transport
        self.clock = clock
        self.settlement = settlement
        self.t_max_s = t_max_s
        self.poll_s = poll_s
        self.screen = screening_policy
        self.improve = improvement_policy
        self.accepts = acceptance_rule
        self.verifier = verifier

    def collect_bids(self, task: Task) -> tuple[list[Bid], float, float, int]:
        """Broadcast and gather: (bids, t0, closing time, polling rounds)."""
        t0 = self.clock.now()
        self.transport.broadcast(task)
        received: list[Bid] = []  # accumulate, do not overwrite
        bids: list[Bid] = []
        rounds = 0
        expected = self.transport.expected_bidders()
        while self.clock.now() <= t0 + self.t_max_s:
            until = min(self.clock.now() + self.poll_s, t0 + self.t_max_s)
            received.extend(self.transport.collect(task, until))
            rounds += 1
            bids = self.improve(self.screen(list(received), task), task)
            answered = {b.robot for b in received}
            if expected is not None and len(answered) >= expected:
                break
            if until >= t0 + self.t_max_s:
                break
        return bids, t0, self.clock.now(), rounds

    def run(self, task: Task) -> ProcurementResult:
        bids, t0, t1, rounds = self.collect_bids(task)
        ranked = rank(bids)

        def result(outcome: Outcome, **kw: object) -> ProcurementResult:
            data: dict[str, object] = {"task_id": task.task_id, "bids": tuple(ranked)}
            data.update(started_s=t0, rounds=rounds, outcome=outcome, closed_s=t1, **kw)
            return ProcurementResult.model_validate(data)

        if not ranked:
            return result(Outcome.NO_BIDS)
        best = ranked[0]
        reserve_ok = (
            task.reserve_microalgo is None or best.price_microalgo <= task.reserve_microalgo
        )
        if not (reserve_ok or self.accepts(ranked, task)):
            log.info("%s: best %d > reserve, not accepted", task.task_id, best.price_microalgo)
            return result(Outcome.NO_AWARD)
        contract = self.settlement.sign(task, best)
        ok, art = self.settlement.execute(contract, task, best)
        ver = self.verifier(art, task)
        if ok and ver.passed and art is not None:
            self.settlement.pay(contract)
            self.settlement.transfer(contract, art)
            outcome = Outcome.PAID
        else:
            self.settlement.liquidate(contract)
            outcome = Outcome.LIQUIDATED
        log.info("%s: %s to %s at %d µAlgo", task.task_id, outcome.value, best.robot,
                 best.price_microalgo)  # fmt: skip
        t1 = self.clock.now()
        return result(outcome, winner=best, contract=contract, artefact=art, verification=ver)
