"""Client-side procurement on chain (thesis Algorithm 2, RUNPROCUREMENT).

1. broadcast: pin the job spec on IPFS, post `request_job` on the Template (its box is what
   robots follow), announce it on Zenoh (a hint only);
2. until the bid deadline: watch the descending auction (the job box keeps the best bid; every
   change is recorded, plus the robots' signed Zenoh bid notices);
3. award the best bid (the contract only accepts bids <= reserve), fund a fresh escrow and
   rekey it to the Job app in one group;
4. wait for the delivery (or liquidate after the execution deadline: the collateral is ours);
5. verify the NFT trustlessly (`robot_client.nft_verify`: CIDs rebuilt locally, metadata hash,
   ARC-3 schema, spec) and confirm (pay, NFT to us) or reject with a reason;
6. close the finished job and withdraw the credited minimum balances.

`Policy` decides step 5 for scripted runs (`mob order run --auto`); without it a callback asks.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from collections.abc import Callable
from enum import StrEnum
from typing import Any, TypeVar, cast

import h3
from algosdk import account
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, ConfigDict, Field, field_validator

from contracts.client_base import Signer
from contracts.constants import FINAL_STATUSES, Status
from contracts.constants import TaskKind as ChainKind
from contracts.errors import ContractsError, RuleViolation
from contracts.job_client import JobClient, JobState
from contracts.template_client import JobInfo, JobRequest, TemplateClient
from robot_client.daemon.chain import chain_now
from robot_client.errors import OrderError
from robot_client.task import TaskKind

log = logging.getLogger(__name__)

CHAIN_KIND = {
    TaskKind.MAP: ChainKind.MAP,
    TaskKind.IMAGE: ChainKind.IMAGE,
    TaskKind.PROCESS: ChainKind.PROCESS,
    TaskKind.RELAY: ChainKind.RELAY,
}
POLL_S = 0.25


class Policy(StrEnum):
    """Acceptance policy of `--auto`."""

    VERIFY = "verify"  # confirm when every verifier check passes, else reject naming them
    ACCEPT = "accept"  # confirm whatever arrives (trusting client)
    REJECT = "reject"  # reject everything (the adversarial client of the fault tests)


class OrderRequest(BaseModel):
    """One task a client orders (thesis 4.4.3 job request)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: TaskKind = TaskKind.MAP
    cell: str = Field(description="H3 cell id on the Moon (res 12 ~ 3 m edge)")
    reserve_microalgo: int = Field(gt=0, le=10**15)
    bid_window_s: int = Field(default=20, ge=1, le=30 * 86_400)
    exec_window_s: int = Field(default=300, ge=1, le=30 * 86_400)
    review_window_s: int = Field(default=60, ge=1, le=30 * 86_400)
    metres_per_pixel: float | None = Field(default=None, gt=0)
    sensors: tuple[str, ...] = ()

    @field_validator("kind", mode="before")
    @classmethod
    def _kind(cls, v: object) -> object:
        return TaskKind.parse(v) if isinstance(v, str) else v

    @field_validator("cell")
    @classmethod
    def _cell(cls, v: str) -> str:
        v = v.lower()
        if not h3.is_valid_cell(v):
            raise ValueError(f"{v!r} is not a valid H3 cell id")
        return v

    def spec_bytes(self) -> bytes:
        """The canonical job spec robots read from IPFS and the verifier checks against."""
        spec: dict[str, Any] = {"cell": self.cell, "kind": self.kind.value}
        if self.metres_per_pixel is not None:
            spec["metres_per_pixel"] = self.metres_per_pixel
        if self.sensors:
            spec["sensors"] = list(self.sensors)
        return json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()


def cell_at(lat: float, lon: float, res: int = 12) -> str:
    from goldberg import MoonGrid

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
    timeline_s: dict[str, float] = Field(default_factory=dict)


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
        self._post_lock = threading.Lock()
        if mesh is not None:
            from robot_client.transport import BidNotice, key_expr

            def on_bid(env: Any, body: BidNotice) -> None:
                with self._lock:
                    self._notices.setdefault(body.job_id, []).append(
                        BidSeen(
                            bidder=env.sender, price_microalgo=body.price_microalgo, source="mesh"
                        )
                    )

            mesh.subscribe(key_expr(app_id, "bid", "**"), "bid", on_bid)

    # -- steps ---------------------------------------------------------------------------------
    def post(self, order: OrderRequest) -> int:
        """Pin the spec, post the request on chain, announce it; returns the job id."""
        from robot_client.ipfs.unixfs import compute_cid

        spec = order.spec_bytes()
        if self.ipfs is not None:
            spec_cid = self.ipfs.add(spec, name="job-spec.json").cid
        else:
            spec_cid = compute_cid(spec)  # robots fall back to the on-chain fields
        now = int(chain_now(self.algod)) + 1
        req = JobRequest(
            kind=CHAIN_KIND[order.kind],
            cell=h3.str_to_int(order.cell),
            spec_hash=hashlib.sha256(spec).digest(),
            spec_cid=spec_cid,
            reserve=order.reserve_microalgo,
            bid_deadline=now + order.bid_window_s,
            exec_deadline=now + order.bid_window_s + order.exec_window_s,
            review_window=order.review_window_s,
        )
        with self._post_lock:  # the job id is the counter + 1: one request at a time
            job_id, _ = self.tc.request_job(self.client, req)
        self._announce(job_id, order, req)
        return job_id

    def _announce(self, job_id: int, order: OrderRequest, req: JobRequest) -> None:
        if self.mesh is None:
            return
        from robot_client.transport import JobAnnouncement, key_expr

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
                    bid_deadline=req.bid_deadline,
                    spec_cid=req.spec_cid,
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
        from robot_client.daemon.follower import EventFollower

        follower: EventFollower | None = EventFollower(self.algod, self.tc.app_id, from_round)
        last: tuple[str | None, int] = (None, 0)
        while True:
            job = self.tc.job(job_id)
            seen: list[BidSeen] = []
            if follower is not None:
                try:
                    for ev in follower.poll():
                        if ev["event"] == "BidPlaced" and ev["job_id"] == job_id:
                            seen.append(
                                BidSeen(
                                    bidder=ev["bidder"],
                                    price_microalgo=ev["price"],
                                    round=ev["round"],
                                )
                            )
                except Exception as exc:  # no block access: fall back to the box
                    log.warning("job %d: cannot follow blocks (%s); polling the box", job_id, exc)
                    follower = None
            changed = job.best_bidder is not None and (job.best_bidder, job.best_price) != last
            if follower is None and changed:
                seen.append(
                    BidSeen(
                        bidder=str(job.best_bidder),
                        price_microalgo=job.best_price,
                        round=job.best_round,
                    )
                )
            if seen:
                last = (seen[-1].bidder, seen[-1].price_microalgo)
            for b in seen:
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
        from robot_client.nft_verify import MapJobSpec, verify_asset

        if self.ipfs is None:
            raise OrderError("ipfs_api: verifying a delivered map needs an IPFS node")
        spec = MapJobSpec(
            cell=order.cell,
            kind=order.kind.value,
            metres_per_pixel=order.metres_per_pixel,
            sensors=list(order.sensors),
            provider=st.provider,
            job_app_id=st.app_id,
        )
        return verify_asset(st.nft, algod=self.algod, ipfs=self.ipfs, spec=spec)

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

    # -- Algorithm 2 ---------------------------------------------------------------------------
    def run(
        self,
        order: OrderRequest,
        *,
        policy: Policy | None = Policy.VERIFY,
        decide: Decide | None = None,
        progress: Progress | None = None,
        tidy: bool = True,
    ) -> OrderResult:
        t0 = time.monotonic()

        def mark(step: str) -> None:
            res.timeline_s[step] = round(time.monotonic() - t0, 3)
            if progress:
                progress(step, res)

        start_round = int(cast(dict[str, Any], self.algod.status())["last-round"]) + 1
        job_id = self.post(order)
        res = OrderResult(
            job_id=job_id,
            kind=order.kind.value,
            cell=order.cell,
            reserve_microalgo=order.reserve_microalgo,
        )
        mark("requested")
        job = self.watch(job_id, res, progress, from_round=start_round)
        res.bids.extend(self.mesh_bids(job_id))
        if job.bid_count == 0:
            try:
                _when_chain_time_allows(
                    lambda: self.tc.expire(self.client, job_id), "expire_after_deadline"
                )
            except ContractsError as exc:
                log.info("job %d: expire refused: %s", job_id, exc)
            res.outcome = "no_bids"
            mark("expired")
            return res
        res.winner, res.price_microalgo = job.best_bidder, job.best_price
        res.collateral_microalgo = job.best_collateral
        jc = self.award(job)
        res.job_app = jc.app_id
        mark("awarded")
        res.escrow = self.fund(jc)
        mark("funded")
        st = self.wait_delivery(jc, res)
        if st.status != Status.DELIVERED:
            res.outcome = st.status.name.lower()
            mark(res.outcome)
            if tidy:
                self.tidy(job_id)
            return res
        res.asset_id = st.nft
        mark("delivered")
        report = self.verify(st, order)
        res.verify_ok, res.failed_checks = bool(report.ok), list(report.failed)
        mark("verified")
        if policy is Policy.ACCEPT:
            accept, reason = True, ""
        elif policy is Policy.REJECT:
            accept, reason = False, "client policy: reject every delivery"
        elif policy is Policy.VERIFY:
            accept = bool(report.ok)
            reason = "" if accept else "verification failed: " + ", ".join(report.failed)
        elif decide is not None:
            accept, reason = decide(res, report)
        else:
            raise OrderError("policy: give --auto (a policy) or a decide callback")
        res.reason = reason
        res.outcome = self.settle(jc, accept, reason, res=res)
        mark(res.outcome)
        if tidy:
            self.tidy(job_id)
        return res
