"""What a robot knows about one job, typed: the `JobRecord` and the enums of its three steps.

A job's record goes through three independent answers, each an enum so a misspelt state is a
type error instead of a silently dead branch:

    decision  UNPRICED -> BID | DECLINED (+ a `DeclineReason`) ; BID -> AT_FLOOR | WON | LOST
    mode      how the bid was priced: MAKE it, BUY a listed registered map, or HYBRID (make
              it, buy a part as a sub-job from the robot that quoted it)
    outcome   OPEN until the job ends: SETTLED | REJECTED | LIQUIDATED | LAPSED (the Job app's
              final status), LOST (a rival won) or CLOSED (gone before the robot looked)

The record is both journalled (the daemon's `jobs` fact) and shown (`status.json`, read by `mob
robot status` and the demo), so its serialised form keeps the fields and values the robot has
always written: the empty string for "not yet", and a declined decision as the single string
`declined:<reason>` (split into `decision` + `declined` when read back).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from pydantic import BaseModel, Field, field_serializer, model_validator

from mob.contracts.constants import Status
from mob.engine.make_or_buy import DeclineReason


class Decision(StrEnum):
    """What the robot did in the job's auction."""

    UNPRICED = ""  # seen, not priced yet
    BID = "bid"  # priced and bidding (or leading)
    DECLINED = "declined"  # will not bid: `JobRecord.declined` says why
    AT_FLOOR = "at_floor"  # a rival is below what the robot can go to: stopped re-bidding
    WON = "won"  # awarded: the robot follows the Job app
    LOST = "lost"  # it bid and a rival won


class Mode(StrEnum):
    """How the robot's bid covers the job (the main component of its make-or-buy bid)."""

    UNPRICED = ""
    MAKE = "make"  # drive there, cover the cell, mint the map
    BUY = "buy"  # buy the listed registered map `JobRecord.buy_asset` and deliver it
    HYBRID = "hybrid"  # make the task, buy its parts (`JobRecord.parts`) as sub-jobs


class Outcome(StrEnum):
    """How the job ended for this robot."""

    OPEN = ""
    SETTLED = "settled"
    REJECTED = "rejected"
    LIQUIDATED = "liquidated"
    LAPSED = "lapsed"
    LOST = "lost"
    CLOSED = "closed"  # closed before the robot saw how (and its NFT is nowhere it can tell)
    DECLINED = "declined"  # declined before any bid of ours, then no longer followed

    @classmethod
    def of_status(cls, status: int) -> Outcome:
        """The outcome a final Job app status means."""
        return cls(Status(status).name.lower())


class SubJobState(BaseModel):
    """One part of a won job bought from another robot (Algorithm 1 hybrid mode): the signed
    quote it was priced on, and the sub-job order placed on chain when the job was funded."""

    kind: str
    provider: str  # the quoting robot: the sub-job's only admissible bidder
    price_microalgo: int
    dt_s: float = 0.0
    valid_until: int = 0
    quote: str = ""  # the signed Zenoh envelope of the quote (evidence, re-verifiable)
    order: str = ""  # the sub-job order's name (its journal under state_dir/orders)
    step: str = ""  # its last step: requested, awarded, funded, delivered, settled ...
    sub_job_id: int = 0
    job_app: int = 0
    asset_id: int = 0  # the part's NFT, once the order settled (held by this robot)
    outcome: str = ""  # the order's end ('' while it runs)
    error: str = ""


class JobRecord(BaseModel):
    """One job as this robot saw it."""

    job_id: int
    kind: str = ""
    cell: str = ""
    decision: Decision = Decision.UNPRICED
    declined: DeclineReason | None = Field(default=None, exclude=True)  # in `decision` on disk
    mode: Mode = Mode.UNPRICED
    buy_asset: int = 0  # the listed map a buy bid will purchase
    buy_price: int = 0  # its listing price when the bid was priced: never pay more
    cost_usd: float | None = None
    floor_microalgo: int | None = None
    my_best_microalgo: int | None = None  # first (highest) price it would bid
    last_bid_microalgo: int | None = None
    bids: int = 0
    outcome: Outcome = Outcome.OPEN
    job_app: int = 0
    client: str = ""
    asset_id: int = 0
    distance_m: float = 0.0
    price_microalgo: int = 0
    parts: list[SubJobState] = Field(default_factory=list)  # HYBRID: the parts bought

    @property
    def done_bidding(self) -> bool:
        """Declined or at its floor: this robot bids no more in the auction."""
        return self.decision in (Decision.DECLINED, Decision.AT_FLOOR)

    @property
    def working(self) -> bool:
        """Won and not over yet: the job holds one of the robot's capacity slots."""
        return self.decision is Decision.WON and self.outcome is Outcome.OPEN

    @property
    def decision_text(self) -> str:
        """The decision as shown and written: `declined:<reason>` for a declined job."""
        if self.decision is Decision.DECLINED and self.declined is not None:
            return f"{self.decision.value}:{self.declined.value}"
        return self.decision.value

    def decline(self, reason: DeclineReason) -> None:
        self.decision, self.declined = Decision.DECLINED, reason

    @model_validator(mode="before")
    @classmethod
    def _split_declined(cls, data: Any) -> Any:
        if isinstance(data, dict):
            decision = data.get("decision")
            if isinstance(decision, str) and decision.startswith(f"{Decision.DECLINED}:"):
                reason = decision.split(":", 1)[1]
                data = {**data, "decision": Decision.DECLINED, "declined": reason}
        return data

    @field_serializer("decision")
    def _join_declined(self, decision: Decision) -> str:
        return self.decision_text


class RelayHireState(BaseModel):
    """What the robot decided for one won job, and how its RELAY order goes (status.json)."""

    job_id: int
    needed: bool
    reason: str = ""
    goal: tuple[float, float] = (0.0, 0.0)
    start: tuple[float, float] | None = None  # where it was, in reach, before the drive
    returned: bool = False  # drove back into reach once the job was over
    point: tuple[float, float] | None = None  # BackPropagation's relay point, ENU m
    cell: str = ""  # the RELAY job's cell
    decided_after_s: float = 0.0  # simulated time Algorithm 3 took
    peers: int = 0  # robots heard and counted on as candidate relays
    order: str = ""  # the order's name (its journal under state_dir/orders)
    step: str = ""  # the order's last step: requested, bid, awarded, delivered, settled ...
    relay_job_id: int = 0
    winner: str = ""
    price_microalgo: int = 0
    outcome: str = ""  # the order's end ('' while it runs)
    verify_ok: bool | None = None  # the robot's check of the relay's delivery
    error: str = ""
