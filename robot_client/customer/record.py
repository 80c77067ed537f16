"""An order's journal and what it records: the order itself (`OrderRecord`), its result so
far (`OrderResult`), and how `mob order list|resume` read them back (`OrderStatus`).

Every order lives in its own state directory: a `TxnJournal` (sqlite WAL, synchronous FULL)
holding the signed groups of the run and the facts a restart needs, behind an exclusive lock
so that one process alone drives it. Apart from the run so that listing or showing orders
never needs the chain, and so that the names, files and crash points of the journal protocol
are defined in one place.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

from mob.core.errors import InUseError
from mob.core.process import hold_lock, lock_holder
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.customer.auction import BidSeen
from mob.robot_client.customer.order import OrderRequest
from mob.robot_client.customer.reauction import Attempt, RetryPolicy
from mob.robot_client.customer.review import Policy
from mob.robot_client.errors import JournalError, OrderError
from mob.robot_client.health.failure_policy import ServiceWait

log = logging.getLogger(__name__)

ORDER_FACT = "order"
STATE_FACT = "state"
JOURNAL_FILE = "journal.sqlite"
LOCK_FILE = "order.lock"
#: Test hook: a real SIGKILL of this process at a named point of the journal protocol, e.g.
#: `request:recorded` (the request group is in the journal, not sent), `award:confirmed`,
#: `escrow:stored` (the escrow key is a fact, its funding group not signed yet),
#: `fund:recorded`, `decision:stored`, `confirm:recorded`; `<purpose>:recorded|confirmed` for
#: every journalled group. Comma-separated for several.
CRASH_ENV = "MOB_ORDER_CRASH_AT"
WAITING_FACT = "waiting"  # the services the running order waits for (failure policy)
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


class OrderResult(BaseModel):
    job_id: int
    kind: str
    cell: str
    reserve_microalgo: int
    outcome: str = "open"  # settled | rejected | liquidated | no_bids | delivered | ...
    winner: str | None = None
    price_microalgo: int = 0
    collateral_microalgo: int = 0
    bids: list[BidSeen] = Field(default_factory=list)  # on chain only, in order
    job_app: int = 0
    escrow: str | None = None
    asset_id: int = 0
    verify_ok: bool | None = None
    failed_checks: list[str] = Field(default_factory=list)
    reason: str = ""
    collateral_received_microalgo: int = 0  # paid to us by a liquidation or a rejection
    timeline_s: dict[str, float] = Field(default_factory=dict)  # s since the order was placed
    name: str = ""  # the order's name (its state directory under $MOB_HOME/orders)
    state_dir: str | None = None  # where its journal lives
    resumes: int = 0  # how many times a restarted process continued it
    attempt: int = 0  # this attempt's number: 0 is the first request (re-auctions after)
    attempts: list[Attempt] = Field(default_factory=list)  # the earlier, failed attempts
    excluded: list[str] = Field(default_factory=list)  # bidders this attempt's job refuses

    @field_validator("bids")
    @classmethod
    def _chain_bids(cls, v: list[BidSeen]) -> list[BidSeen]:
        # results journalled before issue 20 listed mesh notices among the bids
        return [b for b in v if b.source == "chain"]


Progress = Callable[[str, OrderResult], None]


class OrderRecord(BaseModel):
    """What an order's journal says about it (fact `order`): enough to resume it anywhere."""

    model_config = ConfigDict(extra="forbid")

    name: str
    order: OrderRequest
    app_id: int = Field(gt=0)
    genesis_hash: str
    client: str
    policy: Policy | None = None  # None: ask through the decide callback
    tidy: bool = True
    created: float  # unix s
    retry: RetryPolicy = Field(default_factory=RetryPolicy)  # re-auction of a failed job


class OrderStatus(BaseModel):
    """One journalled order as `mob order list` shows it."""

    name: str
    state_dir: str
    job_id: int
    step: str
    outcome: str
    done: bool
    pending_intents: int
    updated: float
    record: OrderRecord
    result: OrderResult | None = None
    pid: int | None = None  # the live process driving it now (None: nobody)
    waiting: list[ServiceWait] = Field(default_factory=list)  # services it waits for now


def default_order_name(order: OrderRequest) -> str:
    return f"{order.kind.value}-{order.cell}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_order_name(name: str) -> str:
    if not _NAME.match(name):
        raise OrderError(
            f"name: {name!r} must be 1-64 letters, digits, '.', '_' or '-' (not starting with"
            " '.', '_' or '-')"
        )
    return name


@contextmanager
def open_order_journal(state_dir: Path | str, *, must_exist: bool = False) -> Iterator[TxnJournal]:
    """The order's journal, held by this process alone (an exclusive lock on the directory,
    released by the kernel if the process dies)."""
    d = Path(state_dir).expanduser()
    if must_exist and not (d / JOURNAL_FILE).is_file():
        raise OrderError(f"state_dir: {d} holds no order journal ({JOURNAL_FILE})")
    try:
        if not d.exists():
            d.mkdir(parents=True, mode=0o700)  # the journal holds the escrow's key
        fd = hold_lock(d / LOCK_FILE)
    except InUseError as exc:
        raise OrderError(f"state_dir: {exc}") from None
    except OSError as exc:
        raise OrderError(f"state_dir: {d}: {exc.strerror or exc}") from None
    try:
        journal = TxnJournal(d / JOURNAL_FILE)
        try:
            yield journal
        finally:
            journal.close()
    finally:
        os.close(fd)  # releases the lock


def record_of(journal: TxnJournal, where: Path | str | None) -> OrderRecord:
    raw = journal.fact(ORDER_FACT)
    if raw is None:
        raise OrderError(f"state_dir: {where} holds no order")
    return OrderRecord.model_validate(raw)


def read_order(state_dir: Path | str) -> OrderStatus | None:
    """The order journalled in `state_dir` (None when there is none); does not lock it."""
    d = Path(state_dir).expanduser()
    path = d / JOURNAL_FILE
    if not path.is_file():
        return None
    journal = TxnJournal(path)
    try:
        raw = journal.fact(ORDER_FACT)
        if raw is None:
            return None
        rec = OrderRecord.model_validate(raw)
        st = journal.fact(STATE_FACT) or {}
        res = st.get("result") or {}
        return OrderStatus(
            name=rec.name,
            state_dir=str(d),
            job_id=int(res.get("job_id") or journal.fact("job_id", 0) or 0),
            step=str(st.get("step", "new")),
            outcome=str(res.get("outcome", "open")),
            done=bool(journal.fact("done", False)),
            pending_intents=len(journal.intents("pending")),
            updated=float(st.get("updated", rec.created)),
            record=rec,
            result=OrderResult.model_validate(res) if res else None,
            pid=lock_holder(d / LOCK_FILE),
            waiting=[ServiceWait.model_validate(w) for w in journal.fact(WAITING_FACT) or []],
        )
    finally:
        journal.close()


def list_orders(root: Path | str) -> list[OrderStatus]:
    """Every order journalled in a subdirectory of `root`, oldest first."""
    base = Path(root).expanduser()
    if not base.is_dir():
        return []
    found = []
    dirs = [d for d in sorted(base.iterdir()) if d.is_dir()]
    # a region order (`region.json`) keeps one order per cell in its own directory
    dirs += [c for d in dirs if (d / "region.json").is_file() for c in sorted(d.iterdir())]
    for d in dirs:
        if d.is_dir():
            try:
                st = read_order(d)
            except (JournalError, ValueError) as exc:
                log.warning("%s: not readable: %s", d, exc)
                continue
            if st is not None:
                found.append(st)
    return sorted(found, key=lambda s: s.record.created)


def checkpoint(name: str) -> None:
    """SIGKILL this process if `CRASH_ENV` names the point `name` (the crash tests)."""
    points = os.environ.get(CRASH_ENV, "")
    if name in {p.strip() for p in points.split(",") if p.strip()}:
        log.error("%s=%s: killing this process (SIGKILL)", CRASH_ENV, name)
        logging.shutdown()
        os.kill(os.getpid(), signal.SIGKILL)
