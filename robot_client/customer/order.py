"""Client-side procurement on chain (thesis Algorithm 2, RUNPROCUREMENT).

1. broadcast: pin the job spec on IPFS, post `request_job` on the Template (its box is what
   robots follow), announce it on Zenoh (a hint only);
2. until the bid deadline: watch the descending auction (the job box keeps the best bid; every
   change is recorded, plus the robots' signed Zenoh bid notices);
3. award the best bid (the contract only accepts bids <= reserve), fund a fresh escrow and
   rekey it to the Job app in one group;
4. wait for the delivery (or liquidate after the execution deadline: the collateral is ours);
5. verify the NFT trustlessly (`mob.robot_client.maps.verify`: CIDs rebuilt locally, metadata hash,
   ARC-3 schema, spec) and confirm (pay, NFT to us) or reject with a reason;
6. close the finished job and withdraw the credited minimum balances.

`Policy` decides step 5 for scripted runs (`mob order run --auto`); without it a callback asks.

Crash safety (`Buyer.run(..., state_dir=DIR)`, `Buyer.resume(DIR)`; `mob order run|resume`):
every chain action of an order is a signed group recorded in a `TxnJournal` in DIR (its exact
bytes and txids, sqlite WAL, synchronous FULL) before it is sent - the request, the award, the
fund + rekey, liquidate, confirm / reject, collect, close, withdraw - and so are the facts a
restart needs: the order itself, the job id, the bids seen, the escrow's key (stored *before*
the group that funds it is signed), the accept / reject decision. A restarted order first
settles what is pending (identical bytes; "already in ledger" counts as success), then
continues from what the chain says (job box status, Job app status). As in the robot daemons
(`mob.robot_client.robot.chain.Market.send`) a step is never re-signed with new parameters while a
recorded group may still commit: only a group the chain refused or one past its last valid
round is replaced, so a restart never posts a second job, funds twice or pays twice.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Any, TypeVar, cast

import h3
import msgpack
from algosdk import account, mnemonic, transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.encoding import encode_address
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, ConfigDict, Field

from mob.contracts.clients.client_base import (
    Signer,
    asset_holding,
    global_state,
    map_error,
)
from mob.contracts.clients.job_client import JobClient, JobState
from mob.contracts.clients.template_client import (
    REQUEST_ATTEMPTS,
    JobInfo,
    JobRequest,
    TemplateClient,
    job_id_taken,
)
from mob.contracts.constants import FINAL_STATUSES, Status, job_box_name, rep_box_name
from mob.contracts.errors import ContractsError, NotFoundError, RuleViolation
from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.engine.task import H3Cell, Kind, TaskKind
from mob.robot_client.errors import JournalError, OrderError
from mob.robot_client.robot.chain import CHAIN_KIND, Market, chain_now

log = logging.getLogger(__name__)

POLL_S = 0.25
CLAIM_WAIT_S = 60.0  # after our review window: how long to wait for the provider's claim


class Policy(StrEnum):
    """Acceptance policy of `--auto`."""

    VERIFY = "verify"  # confirm when every verifier check passes, else reject naming them
    ACCEPT = "accept"  # confirm whatever arrives (trusting client)
    REJECT = "reject"  # reject everything (the adversarial client of the fault tests)


class OrderRequest(BaseModel):
    """One task a client orders (thesis 4.4.3 job request)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Kind = TaskKind.MAP
    cell: H3Cell = Field(description="H3 cell id on the Moon (res 12 ~ 3 m edge)")
    reserve_microalgo: int = Field(gt=0, le=10**15)
    min_price_microalgo: int = Field(
        default=0,
        ge=0,
        le=10**15,
        description="lowest bid the Template accepts (0: the client default, reserve / 20)",
    )
    bid_window_s: int = Field(default=20, ge=1, le=30 * 86_400)
    exec_window_s: int = Field(default=300, ge=1, le=30 * 86_400)
    review_window_s: int = Field(default=60, ge=1, le=30 * 86_400)
    metres_per_pixel: float | None = Field(default=None, gt=0)
    sensors: tuple[str, ...] = ()

    def spec_bytes(self) -> bytes:
        """The canonical job spec robots read from IPFS and the verifier checks against."""
        spec: dict[str, Any] = {"cell": self.cell, "kind": self.kind.value}
        if self.metres_per_pixel is not None:
            spec["metres_per_pixel"] = self.metres_per_pixel
        if self.sensors:
            spec["sensors"] = list(self.sensors)
        return json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()

    def job_request(self, spec_cid: str, now: int) -> JobRequest:
        """The Template's `request_job` arguments, windows counted from chain time `now`."""
        return JobRequest(
            kind=CHAIN_KIND[self.kind],
            cell=h3.str_to_int(self.cell),
            spec_hash=hashlib.sha256(self.spec_bytes()).digest(),
            spec_cid=spec_cid,
            reserve=self.reserve_microalgo,
            min_price=self.min_price_microalgo,
            bid_deadline=now + self.bid_window_s,
            exec_deadline=now + self.bid_window_s + self.exec_window_s,
            review_window=self.review_window_s,
        )


def cell_at(lat: float, lon: float, res: int = 12) -> str:
    from mob.goldberg import MoonGrid

    return MoonGrid().cell(lat, lon, res)


class BidSeen(BaseModel):
    bidder: str
    price_microalgo: int
    round: int = 0
    source: str = "chain"  # chain: a change of the job box; mesh: a signed bid notice


class OrderResult(BaseModel):
    job_id: int
    kind: str
    cell: str
    reserve_microalgo: int
    outcome: str = "open"  # settled | rejected | liquidated | no_bids | delivered | ...
    winner: str | None = None
    price_microalgo: int = 0
    collateral_microalgo: int = 0
    bids: list[BidSeen] = Field(default_factory=list)
    job_app: int = 0
    escrow: str | None = None
    asset_id: int = 0
    verify_ok: bool | None = None
    failed_checks: list[str] = Field(default_factory=list)
    reason: str = ""
    collateral_received_microalgo: int = 0  # paid to us by a liquidation or a rejection
    timeline_s: dict[str, float] = Field(default_factory=dict)  # s since the order was placed
    name: str = ""  # the order's name (its state directory under $MOB_HOME/orders)
    state_dir: str | None = None  # where its journal lives (None: not journalled on disk)
    resumes: int = 0  # how many times a restarted process continued it


Decide = Callable[[OrderResult, Any], tuple[bool, str]]  # (accept?, reason) from the report
Progress = Callable[[str, OrderResult], None]


T = TypeVar("T")


def _when_chain_time_allows(call: Callable[[], T], rule: str, timeout_s: float = 20.0) -> T:
    """Retry `call` while the contract refuses it only because the chain's clock (the previous
    block's timestamp) has not reached the deadline our wall clock has already passed."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return call()
        except RuleViolation as exc:
            if exc.rule != rule or time.monotonic() > deadline:
                raise
            time.sleep(0.5)


class BidWatch:
    """Every bid of one auction, in order: the decoded `BidPlaced` events of each block read
    from `from_round` on, or (if blocks cannot be read) the best-bid changes of the job box."""

    def __init__(
        self, algod: AlgodClient, app_id: int, job_id: int, from_round: int | None = None
    ) -> None:
        from mob.robot_client.chain.follower import EventFollower

        self.job_id = job_id
        self.follower: EventFollower | None = EventFollower(algod, app_id, from_round)
        self._last: tuple[str | None, int] = (None, 0)

    @property
    def next_round(self) -> int | None:
        """The first block not read yet (None once following the box instead)."""
        return None if self.follower is None else self.follower.next_round

    def poll(self, job: JobInfo) -> list[BidSeen]:
        """The bids since the last call (`job`: the job box just read)."""
        seen: list[BidSeen] = []
        if self.follower is not None:
            try:
                for ev in self.follower.poll():
                    if ev["event"] == "BidPlaced" and ev["job_id"] == self.job_id:
                        seen.append(
                            BidSeen(
                                bidder=ev["bidder"], price_microalgo=ev["price"], round=ev["round"]
                            )
                        )
            except Exception as exc:  # no block access: fall back to the box
                log.warning("job %d: cannot follow blocks (%s); polling the box", self.job_id, exc)
                self.follower = None
        changed = job.best_bidder is not None and (job.best_bidder, job.best_price) != self._last
        if self.follower is None and changed:
            seen.append(
                BidSeen(
                    bidder=str(job.best_bidder),
                    price_microalgo=job.best_price,
                    round=job.best_round,
                )
            )
        if seen:
            self._last = (seen[-1].bidder, seen[-1].price_microalgo)
        return seen


class Buyer:
    """A client of one Template: runs Algorithm 2 for its orders (thread-safe per order)."""

    def __init__(
        self,
        algod: AlgodClient,
        app_id: int,
        client: Signer,
        *,
        ipfs: Any = None,
        mesh: Any = None,
    ) -> None:
        self.algod = algod
        self.tc = TemplateClient(algod, app_id)
        self.client = client
        self.ipfs = ipfs
        self.mesh = mesh
        self._notices: dict[int, list[BidSeen]] = {}
        self._lock = threading.Lock()
        if mesh is not None:
            from mob.robot_client.mesh.transport import BidNotice, key_expr

            def on_bid(env: Any, body: BidNotice) -> None:
                with self._lock:
                    self._notices.setdefault(body.job_id, []).append(
                        BidSeen(
                            bidder=env.sender, price_microalgo=body.price_microalgo, source="mesh"
                        )
                    )

            mesh.subscribe(key_expr(app_id, "bid", "**"), "bid", on_bid)

    # -- single steps, sent directly (not journalled): for scripts and tests that drive the
    # protocol one step at a time; `run` / `resume` below journal every step --------------------
    def post(self, order: OrderRequest) -> int:
        """Pin the spec, post the request on chain, announce it; returns the job id."""
        from mob.robot_client.ipfs.unixfs import compute_cid

        spec = order.spec_bytes()
        if self.ipfs is not None:
            spec_cid = self.ipfs.add(spec, name="job-spec.json").cid
        else:
            spec_cid = compute_cid(spec)  # robots fall back to the on-chain fields
        req = order.job_request(spec_cid, int(chain_now(self.algod)) + 1)
        # concurrent requests race for the next job id: `request_job` references a window
        # of ids and rebuilds a request whose ids were all taken
        job_id, _ = self.tc.request_job(self.client, req)
        self._announce(job_id, order, req.bid_deadline, req.spec_cid)
        return job_id

    def _announce(self, job_id: int, order: OrderRequest, bid_deadline: int, spec_cid: str) -> None:
        if self.mesh is None:
            return
        from mob.robot_client.mesh.transport import JobAnnouncement, key_expr

        try:
            self.mesh.publish(
                key_expr(self.tc.app_id, "job", job_id),
                "job",
                JobAnnouncement(
                    market=self.tc.app_id,
                    job_id=job_id,
                    kind=order.kind.value,
                    cell=order.cell,
                    reserve_microalgo=order.reserve_microalgo,
                    bid_deadline=bid_deadline,
                    spec_cid=spec_cid,
                ),
            )
        except Exception as exc:  # robots find the job on chain anyway
            log.warning("job %d: announcement not sent: %s", job_id, exc)

    def watch(
        self,
        job_id: int,
        res: OrderResult,
        progress: Progress | None = None,
        from_round: int | None = None,
    ) -> JobInfo:
        """Follow the auction until its deadline. Every bid lands in `res.bids`: from the
        decoded `BidPlaced` events of each block, or (if blocks cannot be read) from the
        best-bid changes of the job box."""
        watch = BidWatch(self.algod, self.tc.app_id, job_id, from_round)
        while True:
            job = self.tc.job(job_id)
            for b in watch.poll(job):
                res.bids.append(b)
                if progress:
                    progress("bid", res)
            if chain_now(self.algod) >= job.bid_deadline + 0.5 or job.status != Status.OPEN:
                return job
            time.sleep(POLL_S)

    def mesh_bids(self, job_id: int) -> list[BidSeen]:
        with self._lock:
            return list(self._notices.get(job_id, []))

    def award(self, job: JobInfo) -> JobClient:
        try:
            app_id, _ = _when_chain_time_allows(
                lambda: self.tc.award(self.client, job.job_id), "award_after_deadline"
            )
        except RuleViolation as exc:
            if exc.rule != "job_open":
                raise
            app_id = self.tc.job(job.job_id).job_app  # the winner awarded itself first
        return JobClient(self.algod, app_id)

    def fund(self, jc: JobClient) -> str:
        sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
        jc.fund(self.client, Signer(str(addr), str(sk)))
        return str(addr)

    def wait_delivery(self, jc: JobClient, res: OrderResult | None = None) -> JobState:
        """Until DELIVERED or final; liquidates once the execution deadline has passed."""
        while True:
            st = jc.state()
            if st.status == Status.DELIVERED or st.status in FINAL_STATUSES:
                return st
            if chain_now(self.algod) > st.exec_deadline + 1:
                try:
                    out = jc.liquidate(self.client)
                    if res is not None:
                        res.collateral_received_microalgo = self._paid_to_me(
                            out.inner_txns, jc.address
                        )
                except RuleViolation as exc:
                    # delivered in the same instant, or the chain's clock (the previous
                    # block's timestamp) is not past the deadline yet: look again
                    log.info("liquidate refused: %s", exc)
                else:
                    return jc.state()
            time.sleep(POLL_S)

    def _paid_to_me(self, inner: list[dict[str, Any]], job_account: str) -> int:
        """The collateral among a settlement's inner payments: what the Job account (not the
        escrow, which only hands our own price back) paid us."""
        return sum(
            int(t.get("amt", 0))
            for t in inner
            if t.get("type") == "pay"
            and t.get("rcv") == self.client.address
            and t.get("snd") == job_account
        )

    def verify(self, st: JobState, order: OrderRequest) -> Any:
        """Verify the delivered NFT against the order: made for this job by the provider, or
        the cell's registered map the provider bought (then the registry must name it)."""
        from mob.robot_client.maps.verify import MapJobSpec, verify_delivered

        if self.ipfs is None:
            raise OrderError("ipfs_api: verifying a delivered map needs an IPFS node")
        spec = MapJobSpec(
            cell=order.cell,
            kind=order.kind.value,
            metres_per_pixel=order.metres_per_pixel,
            sensors=list(order.sensors),
        )

        def registered() -> int | None:
            p = self.tc.pioneer(st.cell, st.kind)
            return None if p is None else p.asset

        return verify_delivered(
            st.nft,
            algod=self.algod,
            ipfs=self.ipfs,
            spec=spec,
            provider=st.provider,
            job_app_id=st.app_id,
            registered_asset=registered,
        )

    def settle(
        self,
        jc: JobClient,
        accept: bool,
        reason: str,
        rating: int = 5,
        res: OrderResult | None = None,
    ) -> str:
        if accept:
            jc.confirm(self.client, rating=rating)
        else:
            out = jc.reject(self.client, reason[:250] or "rejected")
            if res is not None:
                res.collateral_received_microalgo = self._paid_to_me(out.inner_txns, jc.address)
        return jc.state().status.name.lower()

    def tidy(self, job_id: int) -> None:
        """Close the finished job (MBRs credited to us) and withdraw what we are owed."""
        try:
            if self.tc.job_exists(job_id):
                self.tc.close_job(self.client, job_id)
        except ContractsError as exc:
            log.info("job %d: close refused: %s", job_id, exc)
        rep = self.tc.reputation(self.client.address)
        if rep is not None and rep.refundable > 0:
            try:
                self.tc.withdraw(self.client)
            except ContractsError as exc:  # another order's tidy withdrew it first
                log.info("withdraw refused: %s", exc)

    # -- Algorithm 2, journalled ----------------------------------------------------------------
    def run(
        self,
        order: OrderRequest,
        *,
        policy: Policy | None = Policy.VERIFY,
        decide: Decide | None = None,
        progress: Progress | None = None,
        tidy: bool = True,
        state_dir: Path | str | None = None,
        name: str | None = None,
    ) -> OrderResult:
        """Run Algorithm 2 for `order`, every step journalled. With `state_dir` the journal is
        on disk and a killed run continues with `resume(state_dir)`; without it, in memory."""
        if policy is None and decide is None:
            raise OrderError("policy: give --auto (a policy) or a decide callback")
        name = check_order_name(name or default_order_name(order))
        with open_order_journal(state_dir) as journal:
            held = journal.fact(ORDER_FACT)
            if held is not None:
                raise OrderError(
                    f"state_dir: {state_dir} already holds order {held['name']!r}; continue it"
                    " with `mob order resume` or choose another --name / --state-dir"
                )
            rec = OrderRecord(
                name=name,
                order=order,
                app_id=self.tc.app_id,
                genesis_hash=str(self.algod.suggested_params().gh),
                client=self.client.address,
                policy=policy,
                tidy=tidy,
                created=time.time(),
            )
            journal.set_fact(ORDER_FACT, rec.model_dump(mode="json"))
            run = OrderRun(self, journal, rec, state_dir, decide=decide, progress=progress)
            return run.drive()

    def resume(
        self,
        state_dir: Path | str,
        *,
        policy: Policy | None = None,
        decide: Decide | None = None,
        progress: Progress | None = None,
    ) -> OrderResult:
        """Continue the order journalled in `state_dir` (after a crash or kill -9): settle its
        pending groups, then carry on from the chain's state. `policy` overrides the recorded
        one (None: keep it)."""
        with open_order_journal(state_dir, must_exist=True) as journal:
            rec = _record_of(journal, state_dir)
            if rec.app_id != self.tc.app_id:
                raise OrderError(
                    f"app_id: order {rec.name!r} is on Template {rec.app_id}, not {self.tc.app_id}"
                )
            if rec.client != self.client.address:
                raise OrderError(
                    f"key: order {rec.name!r} was placed by {rec.client}; this key is "
                    f"{self.client.address}"
                )
            gh = str(self.algod.suggested_params().gh)
            if rec.genesis_hash != gh:
                raise OrderError(
                    f"state_dir: order {rec.name!r} is on the network with genesis hash "
                    f"{rec.genesis_hash}, this algod is on {gh}"
                )
            if policy is not None and policy != rec.policy:
                rec = rec.model_copy(update={"policy": policy})
                journal.set_fact(ORDER_FACT, rec.model_dump(mode="json"))
            if rec.policy is None and decide is None:
                raise OrderError("policy: give --auto (a policy) or a decide callback")
            run = OrderRun(self, journal, rec, state_dir, decide=decide, progress=progress)
            if not run.done:
                run.res.resumes += 1
                run.save()
            return run.drive()


# -- journalled orders ----------------------------------------------------------------------------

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
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
RETRY_S = 0.5  # between tries of a group the chain's clock refused (deadline not reached yet)
TIME_RULE_WAIT_S = 30.0  # how long the chain's clock may lag our wall clock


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
def open_order_journal(
    state_dir: Path | str | None, *, must_exist: bool = False
) -> Iterator[TxnJournal]:
    """The order's journal, held by this process alone (an exclusive lock on the directory,
    released by the kernel if the process dies). `None`: a journal in memory."""
    if state_dir is None:
        journal = TxnJournal(":memory:")
        try:
            yield journal
        finally:
            journal.close()
        return
    d = Path(state_dir).expanduser()
    if must_exist and not (d / JOURNAL_FILE).is_file():
        raise OrderError(f"state_dir: {d} holds no order journal ({JOURNAL_FILE})")
    try:
        if not d.exists():
            d.mkdir(parents=True, mode=0o700)  # the journal holds the escrow's key
        fd = os.open(d / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as exc:
        raise OrderError(f"state_dir: {d}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise OrderError(f"state_dir: {d} is in use by another process (pid {other})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        journal = TxnJournal(d / JOURNAL_FILE)
        try:
            yield journal
        finally:
            journal.close()
    finally:
        os.close(fd)  # releases the lock


def _record_of(journal: TxnJournal, where: Path | str | None) -> OrderRecord:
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
            job_id=int(journal.fact("job_id", 0) or 0),
            step=str(st.get("step", "new")),
            outcome=str(res.get("outcome", "open")),
            done=bool(journal.fact("done", False)),
            pending_intents=len(journal.intents("pending")),
            updated=float(st.get("updated", rec.created)),
            record=rec,
            result=OrderResult.model_validate(res) if res else None,
        )
    finally:
        journal.close()


def list_orders(root: Path | str) -> list[OrderStatus]:
    """Every order journalled in a subdirectory of `root`, oldest first."""
    base = Path(root).expanduser()
    if not base.is_dir():
        return []
    found = []
    for d in sorted(base.iterdir()):
        if d.is_dir():
            try:
                st = read_order(d)
            except (JournalError, ValueError) as exc:
                log.warning("%s: not readable: %s", d, exc)
                continue
            if st is not None:
                found.append(st)
    return sorted(found, key=lambda s: s.record.created)


def _checkpoint(name: str) -> None:
    points = os.environ.get(CRASH_ENV, "")
    if name in {p.strip() for p in points.split(",") if p.strip()}:
        log.error("%s=%s: killing this process (SIGKILL)", CRASH_ENV, name)
        logging.shutdown()
        os.kill(os.getpid(), signal.SIGKILL)


def _never() -> list[transaction.SignedTransaction]:
    raise JournalError("a recorded group must not be signed again")


def _signed(atc: AtomicTransactionComposer) -> list[transaction.SignedTransaction]:
    return cast(list[transaction.SignedTransaction], list(atc.gather_signatures()))


class OrderRun:
    """One order driven through its journal; every chain action is a recorded intent."""

    def __init__(
        self,
        buyer: Buyer,
        journal: TxnJournal,
        rec: OrderRecord,
        state_dir: Path | str | None,
        *,
        decide: Decide | None = None,
        progress: Progress | None = None,
    ) -> None:
        self.buyer = buyer
        self.algod = buyer.algod
        self.tc = buyer.tc
        self.me = buyer.client
        self.journal = journal
        self.rec = rec
        self.order = rec.order
        self.market = Market(self.algod, self.tc.app_id, self.me, journal)
        self.decide = decide
        self.progress = progress
        st = journal.fact(STATE_FACT) or {}
        if st.get("result"):
            self.res = OrderResult.model_validate(st["result"])
        else:
            self.res = OrderResult(
                job_id=0,
                kind=self.order.kind.value,
                cell=self.order.cell,
                reserve_microalgo=self.order.reserve_microalgo,
                name=rec.name,
                state_dir=None if state_dir is None else str(Path(state_dir).expanduser()),
            )
        self.follow_round: int | None = st.get("follow_round")
        self.step: str = st.get("step", "new")

    @property
    def done(self) -> bool:
        return bool(self.journal.fact("done", False))

    # -- bookkeeping ---------------------------------------------------------------------------
    def save(self) -> None:
        """The result so far, the step and the next block to read: one fact, one write."""
        self.journal.set_fact(
            STATE_FACT,
            {
                "result": self.res.model_dump(mode="json"),
                "follow_round": self.follow_round,
                "step": self.step,
                "updated": time.time(),
            },
        )

    def mark(self, step: str) -> None:
        self.res.timeline_s[step] = round(time.time() - self.rec.created, 3)
        self.step = step
        self.save()
        log.info("order %s: job %d %s", self.rec.name, self.res.job_id, step)
        if self.progress:
            self.progress(step, self.res)

    def _finish(self, outcome: str, step: str | None = None) -> OrderResult:
        self.res.outcome = outcome
        if (step or outcome) not in self.res.timeline_s:
            self.mark(step or outcome)
        if self.rec.tidy and self.res.job_id:
            self._tidy(self.res.job_id)
        self.journal.set_fact("done", True)
        self.step = "done"
        self.save()
        return self.res

    # -- acting through the journal ------------------------------------------------------------
    def _act(
        self,
        key: str,
        purpose: str,
        build: Callable[[], list[transaction.SignedTransaction]],
        meta: dict[str, Any] | None = None,
    ) -> Intent:
        """Record `build()` under `key` unless it is recorded already, then send the recorded
        bytes (`Market.send`) until the chain has decided: confirmed, failed (refused, so it
        can never commit) or expired (past its last valid round; then forgotten)."""
        if self.journal.get(key) is None:
            self.journal.record(key, purpose, build(), meta)
            _checkpoint(f"{purpose}:recorded")
        while True:
            intent = self.market.send(key, purpose, _never)
            if intent.state != "pending":
                break
            time.sleep(POLL_S)  # not confirmed within the wait: resend the same bytes
        if intent.state == "confirmed":
            _checkpoint(f"{purpose}:confirmed")
        return intent

    def _attempt(
        self,
        prefix: str,
        purpose: str,
        build: Callable[[], list[transaction.SignedTransaction]],
        *,
        done: Callable[[], bool] | None = None,
        retry_rule: str | None = None,
        give_up: frozenset[str] = frozenset(),
    ) -> Intent | None:
        """One step as intents `<prefix>:<n>`: the confirmed one if any; else the pending one
        is resent as recorded; else a new group is signed. A new group is signed only while
        `done()` (the chain already shows the step's effect) is false and after a refusal
        by `retry_rule` (the chain's clock is behind a deadline). Returns the confirmed
        intent, None when `done()`, the failed intent for a rule in `give_up`; any other
        refusal raises `OrderError` naming the rule."""
        stop_at = time.monotonic() + TIME_RULE_WAIT_S
        while True:
            mine = [
                i for i in self.journal.intents(purpose=purpose) if i.key.startswith(prefix + ":")
            ]
            ok = next((i for i in mine if i.state == "confirmed"), None)
            if ok is not None:
                return ok
            pending = next((i for i in mine if i.state == "pending"), None)
            if pending is None and done is not None and done():
                return None
            key = pending.key if pending is not None else f"{prefix}:{len(mine)}"
            intent = self._act(key, purpose, build, {"job_id": self.res.job_id})
            if intent.state == "confirmed":
                return intent
            if intent.state == "expired":
                continue  # forgotten: it can never commit, sign again
            rule = self._rule(intent)
            if done is not None and done():
                return None
            if rule in give_up:
                return intent
            if rule is None or rule != retry_rule or time.monotonic() > stop_at:
                raise OrderError(
                    f"{purpose}: the chain refused job {self.res.job_id}'s group "
                    f"({rule or intent.error}); fix it and run `mob order resume`"
                )
            log.info("%s of job %d: %s, trying again", purpose, self.res.job_id, rule)
            time.sleep(RETRY_S)

    def _rule(self, intent: Intent) -> str | None:
        """The contract rule that refused a failed intent (None: not a named rule)."""
        called: dict[str, int] = {}
        unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
        unpacker.feed(intent.stxns)
        for txid, stx in zip(intent.txids, unpacker, strict=False):
            txn = stx.get("txn", {})
            if txn.get("type") == "appl":
                called[txid] = int(txn.get("apid", 0))
        err = map_error(self.algod, Exception(intent.error or ""), called)
        return err.rule if isinstance(err, RuleViolation) else None

    def _inner_paid_to_me(self, intent: Intent, job_account: str) -> int:
        """What `job_account` paid us in the inner transactions of a confirmed intent."""
        return self.buyer._paid_to_me(self.market.inner_txns(intent), job_account)

    # -- group builders (the groups the typed clients send, stopped at the signatures) --------
    def _build_request(self) -> list[transaction.SignedTransaction]:
        spec = self.order.spec_bytes()
        spec_cid = self.journal.fact("spec_cid")
        if spec_cid is None:
            from mob.robot_client.ipfs.unixfs import compute_cid

            if self.buyer.ipfs is not None:
                spec_cid = self.buyer.ipfs.add(spec, name="job-spec.json").cid
            else:
                spec_cid = compute_cid(spec)  # robots fall back to the on-chain fields
            self.journal.set_fact("spec_cid", spec_cid)
        if self.follow_round is None:  # bids can only come after the request: read from here
            self.follow_round = int(cast(dict[str, Any], self.algod.status())["last-round"]) + 1
            self.save()
        req = self.order.job_request(spec_cid, int(chain_now(self.algod)) + 1)
        return _signed(self.tc.request_job_group(self.me, req))

    def _build_expire(self, job: JobInfo) -> list[transaction.SignedTransaction]:
        boxes = [job_box_name(job.job_id), rep_box_name(job.client)]
        if job.best_bidder is not None and job.best_bidder != job.client:
            boxes.append(rep_box_name(job.best_bidder))  # its collateral is credited back
        return self.market.template_call("expire", [job.job_id], boxes=boxes)

    def _build_close(self, job_id: int) -> list[transaction.SignedTransaction]:
        job = self.tc.job(job_id)
        sponsor = encode_address(cast(bytes, global_state(self.algod, job.job_app)["sponsor"]))
        boxes = [job_box_name(job_id), rep_box_name(sponsor)]
        if job.client != sponsor:
            boxes.append(rep_box_name(job.client))
        return self.market.template_call(
            "close_job", [job_id, job.job_app, sponsor], inner=2, boxes=boxes
        )

    def _escrow(self, job_id: int) -> Signer:
        """The escrow of this job: made once and stored *before* anything pays it."""
        key = f"escrow:{job_id}"
        esc = self.journal.fact(key)
        if esc is None:
            sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
            esc = {"address": str(addr), "mnemonic": mnemonic.from_private_key(sk)}  # type: ignore[no-untyped-call]
            self.journal.set_fact(key, esc)
            _checkpoint("escrow:stored")
        return Signer(str(esc["address"]), str(mnemonic.to_private_key(esc["mnemonic"])))  # type: ignore[no-untyped-call]

    def _build_fund(self, jc: JobClient, escrow: Signer) -> list[transaction.SignedTransaction]:
        atc = AtomicTransactionComposer()
        jc.add_fund(atc, self.me, escrow, jc.state())
        return _signed(atc)

    def _build_settlement(
        self, jc: JobClient, accept: bool, reason: str, rating: int = 5
    ) -> list[transaction.SignedTransaction]:
        """confirm (opting us in to the NFT in the same group) or reject."""
        atc = AtomicTransactionComposer()
        if accept:
            jc.add_confirm(atc, self.me, jc.state(), rating)
        else:
            jc.add_reject(atc, self.me, jc.state(), reason[:250] or "rejected")
        return _signed(atc)

    def _build_collect(self, jc: JobClient) -> list[transaction.SignedTransaction]:
        atc = AtomicTransactionComposer()
        jc.add_collect(atc, self.me, jc.state())
        return _signed(atc)

    # -- reads ---------------------------------------------------------------------------------
    def _job(self, job_id: int) -> JobInfo | None:
        try:
            return self.tc.job(job_id)
        except NotFoundError:  # expired, cancelled or closed: the box is gone
            return None

    def _job_state(self, jc: JobClient) -> JobState | None:
        try:
            return jc.state()
        except AlgodHTTPError:  # deleted by close_job
            return None

    # -- the steps -----------------------------------------------------------------------------
    def drive(self) -> OrderResult:
        if self.done:
            return self.res
        settled = self.journal.settle(self.algod)  # identical bytes of what was pending
        for i in settled:
            if i.state == "expired":
                self.journal.forget_expired(i.key)
        if settled:
            log.info("order %s: settled %d pending intents", self.rec.name, len(settled))
        job_id = self._request()
        job = self._job(job_id)
        if job is None:
            return self._gone()
        if job.status == Status.OPEN:
            self._announce(job)
            job = self._watch(job)
            if job is None:
                return self._gone()
        if job.status == Status.OPEN and job.bid_count == 0:
            return self._expire(job)
        self.res.winner, self.res.price_microalgo = job.best_bidder, job.best_price
        self.res.collateral_microalgo = job.best_collateral
        if not job.job_app:
            self._award(job)
            job = self.tc.job(job_id)
        if not self.res.job_app:
            self.res.job_app = job.job_app
            self.mark("awarded")
        jc = JobClient(self.algod, job.job_app)
        st = self._job_state(jc)
        if st is None:
            return self._gone()
        if st.status == Status.AWARDED:
            st = self._fund(jc, st)
        if st.escrow and not self.res.escrow:
            self.res.escrow = st.escrow
            self.mark("funded")
        st = self._wait_delivery(jc)
        if st.status == Status.DELIVERED:
            st = self._settle(jc, st)
        if st.nft and not self.res.asset_id:
            self.res.asset_id = st.nft
            self.save()
        if st.status == Status.SETTLED:
            self._collect(jc, st)
        return self._finish(st.status.name.lower())

    def _request(self) -> int:
        """The job id of this order's request: posted once, whatever happens."""
        known = self.journal.fact("job_id")
        if known:
            return int(known)
        tries = 0
        while True:
            mine = self.journal.intents(purpose="request")
            intent = next((i for i in mine if i.state == "confirmed"), None)
            if intent is not None:
                break
            pending = next((i for i in mine if i.state == "pending"), None)
            key = pending.key if pending is not None else f"request:{len(mine)}"
            intent = self._act(key, "request", self._build_request)
            if intent.state == "confirmed":
                break
            if intent.state == "expired":
                continue  # never committed and now never can: sign it again
            # refused, so it can never commit: a new request (fresh counter, fresh deadlines)
            # is safe; bounded, since a refusal other than a taken job id may well repeat
            tries += 1
            if tries >= REQUEST_ATTEMPTS:
                raise OrderError(
                    f"request: the chain refused the job request "
                    f"({self._rule(intent) or intent.error}); fix it and run `mob order resume`"
                )
            why = (
                "job ids taken by other clients"
                if job_id_taken(intent.error or "")
                else (self._rule(intent) or intent.error)
            )
            log.info("order %s: request refused (%s), requesting again", self.rec.name, why)
        job_id = self._requested_job_id(intent)
        self.journal.set_fact("job_id", job_id)
        self.res.job_id = job_id
        self.mark("requested")
        return job_id

    def _requested_job_id(self, intent: Intent) -> int:
        """From the JobRequested event of the confirmed request (algod's pending-transaction
        info, or the block it was confirmed in once algod has forgotten it)."""
        events = self.market.events(intent)
        if not events and intent.confirmed_round:
            from mob.robot_client.chain.follower import EventFollower

            follower = EventFollower(self.algod, self.tc.app_id, intent.confirmed_round)
            spec_hash = hashlib.sha256(self.order.spec_bytes()).digest()
            events = [e for e in follower.poll(max_blocks=1) if e.get("spec_hash") == spec_hash]
        for ev in events:
            if ev["event"] == "JobRequested" and ev["client"] == self.me.address:
                return int(ev["job_id"])
        raise OrderError(f"request: no JobRequested event in round {intent.confirmed_round}")

    def _announce(self, job: JobInfo) -> None:
        if self.journal.fact("announced") or self.buyer.mesh is None:
            return
        self.buyer._announce(job.job_id, self.order, job.bid_deadline, job.spec_cid)
        self.journal.set_fact("announced", True)

    def _watch(self, job: JobInfo) -> JobInfo | None:
        """Follow the auction to its deadline, every bid journalled with the next block to
        read, so a restarted order lists each bid once."""
        watch = BidWatch(self.algod, self.tc.app_id, job.job_id, self.follow_round)
        cur: JobInfo | None = job
        while cur is not None:
            seen = watch.poll(cur)
            self.res.bids.extend(seen)
            if seen or watch.next_round != self.follow_round:
                self.follow_round = watch.next_round
                self.save()
            for _ in seen:
                if self.progress:
                    self.progress("bid", self.res)
            if chain_now(self.algod) >= cur.bid_deadline + 0.5 or cur.status != Status.OPEN:
                break
            time.sleep(POLL_S)
            cur = self._job(job.job_id)
        known = {(b.bidder, b.price_microalgo) for b in self.res.bids if b.source == "mesh"}
        for b in self.buyer.mesh_bids(job.job_id):
            if (b.bidder, b.price_microalgo) not in known:
                self.res.bids.append(b)
        self.save()
        return cur if cur is None else self._job(job.job_id)

    def _expire(self, job: JobInfo) -> OrderResult:
        def gone() -> bool:
            j = self._job(job.job_id)
            return j is None or j.status != Status.OPEN

        try:
            self._attempt(
                f"expire:{job.job_id}",
                "expire",
                lambda: self._build_expire(job),
                done=gone,
                retry_rule="expire_after_deadline",
            )
        except OrderError as exc:
            log.info("job %d: expire refused: %s", job.job_id, exc)
        return self._finish("no_bids", "expired")

    def _award(self, job: JobInfo) -> None:
        def awarded() -> bool:
            j = self._job(job.job_id)
            return j is None or j.status != Status.OPEN

        self._attempt(
            f"award:{job.job_id}",
            "award",
            lambda: self.market.build_award(job.job_id),
            done=awarded,  # e.g. the winner awarded itself first
            retry_rule="award_after_deadline",
        )

    def _fund(self, jc: JobClient, st: JobState) -> JobState:
        escrow = self._escrow(st.job_id)

        def funded() -> bool:
            s = self._job_state(jc)
            return s is None or s.status != Status.AWARDED

        self._attempt(
            f"fund:{st.job_id}", "fund", lambda: self._build_fund(jc, escrow), done=funded
        )
        return jc.state()

    def _wait_delivery(self, jc: JobClient) -> JobState:
        """Until DELIVERED or final; liquidates once the execution deadline has passed."""

        def moved(status: Status) -> Callable[[], bool]:
            return lambda: jc.state().status != status

        while True:
            st = jc.state()
            if st.status == Status.DELIVERED or st.status in FINAL_STATUSES:
                return st
            if chain_now(self.algod) > st.exec_deadline + 1:
                intent = self._attempt(
                    f"liquidate:{st.job_id}",
                    "liquidate",
                    lambda: self.market.build_liquidate(jc, jc.state()),
                    done=moved(st.status),  # delivered in the same instant
                    retry_rule="liquidate_after_deadline",
                )
                if intent is not None:
                    self.res.collateral_received_microalgo = self._inner_paid_to_me(
                        intent, jc.address
                    )
                    self.save()
                continue
            time.sleep(POLL_S)

    def _settle(self, jc: JobClient, st: JobState) -> JobState:
        """Verify, decide once (the decision is journalled before its group is signed), then
        confirm or reject."""
        if not self.res.asset_id:
            self.res.asset_id = st.nft
            self.mark("delivered")
        key = f"decision:{st.job_id}"
        dec = self.journal.fact(key)
        if dec is None:
            report = self.buyer.verify(st, self.order)
            self.res.verify_ok, self.res.failed_checks = bool(report.ok), list(report.failed)
            self.mark("verified")
            accept, reason = self._decision(report)
            dec = {"accept": accept, "reason": reason}
            self.journal.set_fact(key, dec)
            _checkpoint("decision:stored")
        accept, reason = bool(dec["accept"]), str(dec["reason"])
        self.res.reason = reason
        purpose = "confirm" if accept else "reject"
        intent = self._attempt(
            f"{purpose}:{st.job_id}",
            purpose,
            lambda: self._build_settlement(jc, accept, reason),
            done=lambda: jc.state().status != Status.DELIVERED,
            give_up=frozenset({"confirm_in_window", "reject_in_window"}),
        )
        if intent is not None and intent.state == "failed":
            # our review window is over: the provider claims (and we collect the NFT)
            log.warning("job %d: review window over; waiting for the claim", st.job_id)
            until = time.monotonic() + CLAIM_WAIT_S
            while jc.state().status == Status.DELIVERED:
                if time.monotonic() > until:
                    # anyone may settle after the window (a silent provider cannot keep our
                    # escrow locked): pays the provider, the escrow remainder comes back
                    try:
                        jc.claim(self.me)
                        continue
                    except RuleViolation as exc:
                        log.warning("job %d: claim refused (%s)", st.job_id, exc.rule)
                    raise OrderError(
                        f"review: the window of job {st.job_id} is over and the provider has "
                        f"not claimed yet; `mob order resume {self.rec.name}` collects the NFT "
                        "once it has"
                    )
                time.sleep(POLL_S)
        elif intent is not None and not accept:
            self.res.collateral_received_microalgo = self._inner_paid_to_me(intent, jc.address)
        return jc.state()

    def _decision(self, report: Any) -> tuple[bool, str]:
        policy = self.rec.policy
        if policy is Policy.ACCEPT:
            return True, ""
        if policy is Policy.REJECT:
            return False, "client policy: reject every delivery"
        if policy is Policy.VERIFY:
            ok = bool(report.ok)
            return ok, "" if ok else "verification failed: " + ", ".join(report.failed)
        if self.decide is None:
            raise OrderError("policy: give --auto (a policy) or a decide callback")
        return self.decide(self.res, report)

    def _collect(self, jc: JobClient, st: JobState) -> None:
        """Settled by the provider's claim: the NFT waits in the Job until we pull it."""
        if not st.nft or asset_holding(self.algod, self.me.address, st.nft) == 1:
            return
        if asset_holding(self.algod, jc.address, st.nft) != 1:
            return
        self._attempt(
            f"collect:{st.job_id}",
            "collect",
            lambda: self._build_collect(jc),
            done=lambda: asset_holding(self.algod, self.me.address, st.nft) == 1,
        )

    def _gone(self) -> OrderResult:
        """The job box is deleted (closed, expired or cancelled) before we saw the end."""
        final = {s.name.lower() for s in FINAL_STATUSES} | {"no_bids"}
        outcome = self.res.outcome if self.res.outcome in final else "closed"
        mine = self.res.asset_id and asset_holding(self.algod, self.me.address, self.res.asset_id)
        if outcome == "closed" and mine == 1:
            outcome = "settled"  # confirmed, then closed by someone before we looked
        return self._finish(outcome)

    def _tidy(self, job_id: int) -> None:
        """Close the finished job (MBRs credited to us) and withdraw what we are owed."""
        try:
            if self.tc.job_exists(job_id):
                self._attempt(
                    f"close:{job_id}",
                    "close",
                    lambda: self._build_close(job_id),
                    done=lambda: not self.tc.job_exists(job_id),
                )
        except (OrderError, ContractsError) as exc:
            log.info("job %d: close refused: %s", job_id, exc)

        def refundable() -> int:
            rep = self.tc.reputation(self.me.address)
            return 0 if rep is None else rep.refundable

        if refundable() > 0:
            try:
                self._attempt(
                    f"withdraw:{job_id}",
                    "withdraw",
                    self.market.build_withdraw,
                    done=lambda: refundable() == 0,  # another order withdrew it first
                )
            except OrderError as exc:
                log.info("withdraw refused: %s", exc)
