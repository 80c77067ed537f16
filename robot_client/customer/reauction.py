"""Re-auction of a failed job (REALMS, thesis chapter 3: when a rover failed, another took over
its task): the retry policy an order carries and the rules of one attempt following another.

When an attempt ends liquidated (no delivery before the execution deadline) or rejected (the
delivery failed verification), the order requests the same task again - the same spec, so the
same spec CID - refusing on chain the robots that failed it before (`request_job(excluded)`,
rule `bid_not_excluded`), with the reserve kept or raised by the collateral the client
received, until an attempt settles or the retries or the deadline run out. With `no_bids` (ours)
a job that drew no bid is requested again too. Pure rules here; the journalled transition is
`OrderRun._reauction`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from mob.contracts.constants import EXCLUDED_SLOTS, MAX_PRICE

MAX_RETRIES = 10
#: Outcomes of an attempt that start another one: the robot failed the task. `no_bids` (no
#: robot wanted it at that reserve) and `lapsed` (the client never funded) are the client's.
RETRY_OUTCOMES = frozenset({"liquidated", "rejected"})


class RetryPolicy(BaseModel):
    """How an order re-auctions a failed job (`mob order run --retries/--retry-reserve/
    --retry-deadline`); recorded with the order, so a resumed order keeps it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    retries: int = Field(default=0, ge=0, le=MAX_RETRIES, description="attempts after the first")
    reserve: Literal["same", "raise"] = Field(
        default="same",
        description="same: every attempt at the order's reserve; raise: each attempt's reserve "
        "plus the collateral the failed one paid the client",
    )
    deadline_s: float | None = Field(
        default=None,
        gt=0,
        le=30 * 86_400,
        description="no new attempt starts later than this many s after the order was placed",
    )
    no_bids: bool = Field(
        default=False,
        description="also request again a job that ended without a bid (ours, not the "
        "thesis's: a client whose auction closed empty - robots busy, a congested node - tries "
        "again with the same task and reserve)",
    )


class Attempt(BaseModel):
    """One finished attempt of an order (the order's result keeps the earlier ones)."""

    attempt: int  # 0 is the first request
    job_id: int
    outcome: str
    winner: str | None = None
    price_microalgo: int = 0
    reserve_microalgo: int = 0
    collateral_received_microalgo: int = 0
    job_app: int = 0
    escrow: str | None = None
    excluded: list[str] = Field(default_factory=list)  # refused in this attempt's auction
    reason: str = ""
    timeline_s: dict[str, float] = Field(default_factory=dict)


def retry_outcomes(policy: RetryPolicy) -> frozenset[str]:
    """The outcomes of an attempt that start another under `policy`."""
    return RETRY_OUTCOMES | {"no_bids"} if policy.no_bids else RETRY_OUTCOMES


def why_not_retry(
    policy: RetryPolicy, outcome: str, attempt: int, placed: float, now: float
) -> str | None:
    """None when attempt `attempt` (0-based) ending `outcome` starts another; else why not."""
    if outcome not in retry_outcomes(policy):
        return f"the job ended {outcome}"
    if attempt >= policy.retries:
        return f"no retries left ({policy.retries} allowed)"
    if policy.deadline_s is not None and now > placed + policy.deadline_s:
        return f"past the retry deadline ({policy.deadline_s:g} s after the order was placed)"
    return None


def next_reserve(policy: RetryPolicy, reserve: int, received: int) -> int:
    """The next attempt's reserve: the same, or raised by the collateral received (capped at
    the Template's MAX_PRICE) - the client spends the failed robot's money on a better offer."""
    if policy.reserve == "same":
        return reserve
    return min(MAX_PRICE, reserve + max(0, received))


def next_excluded(excluded: list[str], failed: str | None) -> list[str]:
    """Who the next attempt refuses: every robot that failed this task, newest last; beyond
    EXCLUDED_SLOTS the oldest is admitted again (the job box has that many slots)."""
    out = [a for a in excluded if a != failed]
    if failed:
        out.append(failed)
    return out[-EXCLUDED_SLOTS:]
