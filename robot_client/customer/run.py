"""Client-side procurement on chain (thesis Algorithm 2, RUNPROCUREMENT), journalled.

1. broadcast: pin the job spec on IPFS, post `request_job` on the Template (its box is what
   robots follow), announce it on Zenoh (a hint only);
2. until the bid deadline: watch the descending auction (the job box keeps the best bid; every
   change is recorded; the robots' signed Zenoh bid notices only mark the chain bids they
   repeat, since any key can sign one);
3. award the best bid (the contract only accepts bids <= reserve), fund a fresh escrow and
   rekey it to the Job app in one group;
4. wait for the delivery (or liquidate after the execution deadline: the collateral is ours);
5. verify the NFT trustlessly (`review`) and confirm (pay, NFT to us) or reject with a reason;
6. close the finished job and withdraw the credited minimum balances.

`OrderRun` is the only implementation: `drive()` runs every step, and the steps are public for
callers that stop part-way (a client that never reviews). Crash safety (`Buyer.run`,
`Buyer.resume`; `mob order run|resume`): every chain action of an order is a signed group
recorded in the order's `TxnJournal` (its exact bytes and txids) before it is sent - the
request, the award, the fund + rekey, liquidate, confirm / reject, collect, close, withdraw -
and so are the facts a restart needs: the order itself, the job id, the bids seen, the escrow's
key (stored *before* the group that funds it is signed), the accept / reject decision. A
restarted order first settles what is pending (identical bytes; "already in ledger" counts as
success), then continues from what the chain says (job box status, Job app status). As in the
robot daemons (`mob.robot_client.chain.market.Market.send`) a step is never re-signed with new
parameters while a recorded group may still commit: only a group the chain refused or one past
its last valid round is replaced, so a restart never posts a second job, funds twice or pays
twice. The groups themselves are composed by the typed clients' `add_<method>` builders.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from algosdk import account, mnemonic
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import (
    SignedGroup,
    Signer,
    asset_holding,
    signed_group,
)
from mob.contracts.clients.job_client import JobClient, JobState
from mob.contracts.clients.template_client import (
    REQUEST_ATTEMPTS,
    REQUEST_ID_WINDOW,
    JobInfo,
    job_id_taken,
)
from mob.contracts.constants import FINAL_STATUSES, Status
from mob.contracts.errors import ContractsError, NotFoundError, RuleViolation
from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.chain.market import Market, chain_now
from mob.robot_client.customer.auction import BidWatch, announce_job, confirm_notices
from mob.robot_client.customer.intents import POLL_S, Intents
from mob.robot_client.customer.order import OrderRequest
from mob.robot_client.customer.reauction import (
    Attempt,
    RetryPolicy,
    next_excluded,
    next_reserve,
    retry_outcomes,
    why_not_retry,
)
from mob.robot_client.customer.record import (
    ORDER_FACT,
    STATE_FACT,
    WAITING_FACT,
    OrderRecord,
    OrderResult,
    Progress,
    checkpoint,
    record_of,
)
from mob.robot_client.customer.review import Policy, policy_verdict, verify_delivery
from mob.robot_client.errors import OrderError
from mob.robot_client.health.failure_policy import Outages, Service, Unhealable, classify

if TYPE_CHECKING:
    from mob.robot_client.customer.buyer import Buyer

log = logging.getLogger(__name__)

CLAIM_WAIT_S = 60.0  # after our review window: how long to wait for the provider's claim
REQUEST_ROUND_TRIPS = 12  # algod round trips from reading the clock to the request landing
SLOW_LINK_RTT_S = 0.5  # below this a round trip is a LAN (or a loaded localhost): no lead
FINAL_BLOCK_WAIT_S = 5.0  # past a bid deadline: longest wait for a block stamped after it

Decide = Callable[[OrderResult, Any], tuple[bool, str]]  # (accept?, reason) from the report


def paid_to(address: str, inner: list[dict[str, Any]], job_account: str) -> int:
    """The collateral among a settlement's inner payments: what the Job account (not the
    escrow, which only hands our own price back) paid `address`."""
    return sum(
        int(t.get("amt", 0))
        for t in inner
        if t.get("type") == "pay" and t.get("rcv") == address and t.get("snd") == job_account
    )


class OrderRun:
    """One order driven through its journal; every chain action is a recorded intent."""

    def __init__(
        self,
        buyer: Buyer,
        journal: TxnJournal,
        rec: OrderRecord,
        state_dir: Path | str,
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
        self.intents = Intents(self.algod, journal, self.market)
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
                state_dir=str(Path(state_dir).expanduser()),
            )
        self.follow_round: int | None = st.get("follow_round")
        self.step: str = st.get("step", "new")

    # -- placing and reopening -----------------------------------------------------------------
    @classmethod
    def place(
        cls,
        buyer: Buyer,
        journal: TxnJournal,
        state_dir: Path | str,
        order: OrderRequest,
        *,
        name: str,
        policy: Policy | None = Policy.VERIFY,
        decide: Decide | None = None,
        progress: Progress | None = None,
        tidy: bool = True,
        retry: RetryPolicy | None = None,
    ) -> OrderRun:
        """A new order in an empty journal: its record is the first fact written."""
        if policy is None and decide is None:
            raise OrderError("policy: give --auto (a policy) or a decide callback")
        held = journal.fact(ORDER_FACT)
        if held is not None:
            raise OrderError(
                f"state_dir: {state_dir} already holds order {held['name']!r}; continue it"
                " with `mob order resume` or choose another --name / --state-dir"
            )
        rec = OrderRecord(
            name=name,
            order=order,
            app_id=buyer.tc.app_id,
            genesis_hash=str(buyer.algod.suggested_params().gh),
            client=buyer.client.address,
            policy=policy,
            tidy=tidy,
            created=time.time(),
            retry=retry or RetryPolicy(),
        )
        journal.set_fact(ORDER_FACT, rec.model_dump(mode="json"))
        return cls(buyer, journal, rec, state_dir, decide=decide, progress=progress)

    @classmethod
    def reopen(
        cls,
        buyer: Buyer,
        journal: TxnJournal,
        state_dir: Path | str,
        *,
        policy: Policy | None = None,
        decide: Decide | None = None,
        progress: Progress | None = None,
    ) -> OrderRun:
        """The order journalled in `state_dir`, to continue (after a crash or kill -9): on
        the same Template, network and key. `policy` overrides the recorded one (None: keep
        it). Counts a resume unless the order is finished."""
        rec = record_of(journal, state_dir)
        if rec.app_id != buyer.tc.app_id:
            raise OrderError(
                f"app_id: order {rec.name!r} is on Template {rec.app_id}, not {buyer.tc.app_id}"
            )
        if rec.client != buyer.client.address:
            raise OrderError(
                f"key: order {rec.name!r} was placed by {rec.client}; this key is "
                f"{buyer.client.address}"
            )
        gh = str(buyer.algod.suggested_params().gh)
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
        run = cls(buyer, journal, rec, state_dir, decide=decide, progress=progress)
        if not run.done:
            run.res.resumes += 1
            run.save()
        return run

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

    def _fact(self, name: str) -> str:
        """The journal fact `name` of this attempt: the first keeps the plain names (as in
        journals from before re-auction), attempt k uses `name@k`."""
        return name if self.res.attempt == 0 else f"{name}@{self.res.attempt}"

    def _finish(self, outcome: str, step: str | None = None) -> OrderResult:
        self.res.outcome = outcome
        if (step or outcome) not in self.res.timeline_s:
            self.mark(step or outcome)
        if self.rec.tidy and self.res.job_id:
            self.tidy(self.res.job_id)
        self.journal.set_fact("done", True)
        self.step = "done"
        self.save()
        return self.res

    def _attempt(
        self, prefix: str, purpose: str, build: Callable[[], SignedGroup], **kw: Any
    ) -> Intent | None:
        """One step of this order's job through the journal (`Intents.attempt`)."""
        return self.intents.attempt(prefix, purpose, build, job_id=self.res.job_id, **kw)

    def _inner_paid_to_me(self, intent: Intent, job_account: str) -> int:
        """What `job_account` paid us in the inner transactions of a confirmed intent."""
        return paid_to(self.me.address, self.market.inner_txns(intent), job_account)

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

    # -- Algorithm 2 ---------------------------------------------------------------------------
    def drive(self) -> OrderResult:
        """Every step, from wherever the journal and the chain say the order is - under the
        failure policy: an algod or IPFS outage is waited out with bounded backoff (shown in
        `mob order list`) and the steps carried on from the journal when it is back; a fault
        that cannot heal (disk full, corrupt journal) raises `Unhealable`."""
        outages = Outages(who=f"order {self.rec.name}")
        while True:
            try:
                res = self._steps()
            except Exception as exc:
                fault = classify(exc)
                if fault is None:
                    raise
                if not fault.transient:
                    raise Unhealable(f"order {self.rec.name}: {fault.reason}") from exc
                outages.failed(fault)
                self._show_waiting(outages)
                time.sleep(outages.delay(fault.service or Service.ALGOD))
                continue
            if outages.waiting():
                outages.ok()
                self._show_waiting(outages)
            return res

    def _show_waiting(self, outages: Outages) -> None:
        self.journal.set_fact(WAITING_FACT, [w.model_dump(mode="json") for w in outages.waiting()])

    def _steps(self) -> OrderResult:
        while not self.done:
            outcome = self._attempt_steps()
            if not self._reauction(outcome):
                return self._finish(outcome, "expired" if outcome == "no_bids" else None)
        return self.res

    def _attempt_steps(self) -> str:
        """One attempt, request to final state; returns its outcome (recorded, not tidied)."""
        job = self.watch(self.post())
        if job is None:
            return self._ended(self._gone())
        if job.status == Status.OPEN and job.bid_count == 0:
            expired = self.expire(job)
            if expired is not None:
                return self._ended(expired)
            landed = self._job(job.job_id)  # a bid landed after our read: award it
            if landed is None:
                return self._ended(self._gone())
            job = landed
        jc = self.award(job)
        st = self.fund(jc)
        if st is None:
            return self._ended(self._gone())
        st = self.wait_delivery(jc)
        if st.status == Status.DELIVERED:
            st = self.settle(jc, st)
        if st.nft and not self.res.asset_id:
            self.res.asset_id = st.nft
            self.save()
        if st.status == Status.SETTLED:
            self.collect(jc, st)
        return self._ended(st.status.name.lower())

    def _ended(self, outcome: str) -> str:
        """Record the attempt's outcome first: a restart after it (the job may be closed by
        then) reads it back in `_gone`."""
        if self.res.outcome != outcome:
            self.res.outcome = outcome
            self.save()
        return outcome

    def _reauction(self, outcome: str) -> bool:
        """Start the next attempt if the retry policy says so (True); the switch is one fact
        write, so a restart is either still in the failed attempt (and decides again, the same
        way) or already in the new one. The failed job is tidied first (closed, MBRs and
        credits withdrawn): the next request must not wait on its boxes."""
        why = why_not_retry(
            self.rec.retry, outcome, self.res.attempt, self.rec.created, time.time()
        )
        if why is not None:
            if outcome in retry_outcomes(self.rec.retry) and self.rec.retry.retries:
                log.info("order %s: not re-auctioned: %s", self.rec.name, why)
            return False
        old = self.res
        if self.rec.tidy and old.job_id:
            self.tidy(old.job_id)
        reserve = next_reserve(
            self.rec.retry, old.reserve_microalgo, old.collateral_received_microalgo
        )
        # the attempt's summary: the result's fields of the same names
        summary = Attempt.model_validate(
            {**old.model_dump(include=set(Attempt.model_fields)), "outcome": outcome}
        )
        self.res = OrderResult(
            **old.model_dump(include={"kind", "cell", "name", "state_dir", "resumes"}),
            job_id=0,
            reserve_microalgo=reserve,
            attempt=old.attempt + 1,
            attempts=[*old.attempts, summary],
            excluded=next_excluded(old.excluded, old.winner),
        )
        self.follow_round = None
        log.info(
            "order %s: job %d %s; re-auctioning (attempt %d of %d, reserve %d µAlgo, excluding %s)",
            self.rec.name,
            old.job_id,
            outcome,
            self.res.attempt + 1,
            self.rec.retry.retries + 1,
            reserve,
            ", ".join(self.res.excluded) or "nobody",
        )
        self.mark("reauctioned")  # the one write that switches attempts
        checkpoint("reauction:switched")
        return True

    def post(self) -> int:
        """Step 1: settle what the journal holds as pending (identical bytes), post the
        request (once, whatever happens) and announce the open job; returns its id."""
        settled = self.journal.settle(self.algod)
        for i in settled:
            if i.state == "expired":
                self.journal.forget_expired(i.key)
        if settled:
            log.info("order %s: settled %d pending intents", self.rec.name, len(settled))
        job_id = self._request()
        job = self._job(job_id)
        if job is not None and job.status == Status.OPEN:
            self._announce(job)
        return job_id

    def _request(self) -> int:
        """The job id of this order's request: posted once, whatever happens."""
        known = self.journal.fact(self._fact("job_id"))
        if known:
            return int(known)
        tries = 0
        prefix = "request" if self.res.attempt == 0 else f"request@{self.res.attempt}"
        while True:
            mine = [
                i for i in self.journal.intents(purpose="request") if i.key.startswith(prefix + ":")
            ]
            intent = next((i for i in mine if i.state == "confirmed"), None)
            if intent is not None:
                break
            pending = next((i for i in mine if i.state == "pending"), None)
            key = pending.key if pending is not None else f"{prefix}:{len(mine)}"
            with self.buyer.requests_in_flight:
                intent = self.intents.act(key, "request", self._build_request)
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
                    f"({self.intents.rule(intent) or intent.error}); fix it and run `mob order resume`"
                )
            why = (
                "job ids taken by other clients"
                if job_id_taken(intent.error or "")
                else (self.intents.rule(intent) or intent.error)
            )
            log.info("order %s: request refused (%s), requesting again", self.rec.name, why)
        job_id = self._requested_job_id(intent)
        self.journal.set_fact(self._fact("job_id"), job_id)
        self.res.job_id = job_id
        self.mark("requested")
        return job_id

    def _build_request(self) -> SignedGroup:
        """The request group (`add_request_job`) with the spec pinned (once) and the block
        to follow bids from noted."""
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
        t0 = time.monotonic()
        now = chain_now(self.algod)
        rtt = time.monotonic() - t0
        # building the group reads the Template (counter, parameters, boxes, fees) and the
        # group then travels to algod: ~REQUEST_ROUND_TRIPS round trips. Across the Earth
        # link (5 s each) that is a minute, so the windows start when the request can land,
        # not when this process read the clock (on loopback the lead is 0).
        lead = REQUEST_ROUND_TRIPS * rtt if rtt > SLOW_LINK_RTT_S else 0.0
        # and a loaded node makes a group wait for its block: the bid window starts when the
        # request is expected to land (this process's recent confirmation times, `latency`)
        lead = max(lead, self.market.lead_time_s(0.0))
        order = self.order.model_copy(update={"reserve_microalgo": self.res.reserve_microalgo})
        req = order.job_request(spec_cid, int(now + lead) + 1, tuple(self.res.excluded))
        window = self.buyer.request_window
        if window <= REQUEST_ID_WINDOW:
            return signed_group(self.tc.add_request_job, self.me, req)
        return signed_group(
            self.tc.add_request_job, self.me, req, carrier=self.buyer.carrier(), window=window
        )

    def _requested_job_id(self, intent: Intent) -> int:
        """From the JobRequested event of the confirmed request (algod's pending-transaction
        info, or the block it was confirmed in once algod has forgotten it)."""
        events = self.market.events(intent)
        if not events and intent.confirmed_round:
            from mob.robot_client.chain.follower import EventFollower

            follower = EventFollower(self.algod, self.tc.app_id, intent.confirmed_round)
            spec_hash = self.order.spec_hash()
            events = [e for e in follower.poll(max_blocks=1) if e.get("spec_hash") == spec_hash]
        for ev in events:
            if ev["event"] == "JobRequested" and ev["client"] == self.me.address:
                return int(ev["job_id"])
        raise OrderError(f"request: no JobRequested event in round {intent.confirmed_round}")

    def _announce(self, job: JobInfo) -> None:
        if self.buyer.notices is not None:  # before robots can hear of it
            self.buyer.notices.watch(job.job_id)
        if self.journal.fact(self._fact("announced")) or self.buyer.mesh is None:
            return
        announce_job(self.buyer.mesh, self.tc.app_id, job, self.order)
        self.journal.set_fact(self._fact("announced"), True)

    def watch(self, job_id: int) -> JobInfo | None:
        """Step 2: follow an open auction to its deadline, every bid journalled with the next
        block to read, so a restarted order lists each bid once; then the signed Zenoh notices
        heard confirm the bids they repeat (the rest are only logged: a flood changes nothing
        the order reports).
        Returns the job box after the auction (None once it is deleted)."""
        job = self._job(job_id)
        if job is None or job.status != Status.OPEN:
            return job
        if self.buyer.notices is not None:
            self.buyer.notices.watch(job_id)
        watch = BidWatch(self.algod, self.tc.app_id, job_id, self.follow_round)
        cur: JobInfo | None = job
        over_at: float | None = None  # when our clock passed the deadline
        while cur is not None:
            seen = watch.poll(cur)
            self.res.bids.extend(seen)
            if seen or watch.next_round != self.follow_round:
                self.follow_round = watch.next_round
                self.save()
            for _ in seen:
                if self.progress:
                    self.progress("bid", self.res)
            if cur.status != Status.OPEN:
                break
            if chain_now(self.algod) >= cur.bid_deadline + 0.5:
                over_at = time.monotonic() if over_at is None else over_at
                # A block's programs see the previous block's time: a bid can still land in
                # the first block stamped after the deadline. The auction is over once a block
                # stamped at or after it exists (or, on a node that makes no blocks without
                # traffic, after FINAL_BLOCK_WAIT_S): our read after it is final, so an expiry
                # built from it is not refused over a late bid (issue 19).
                ts = watch.last_block_ts
                if ts is None or ts >= cur.bid_deadline:
                    break
                if time.monotonic() - over_at >= FINAL_BLOCK_WAIT_S:
                    break
            time.sleep(POLL_S)
            cur = self._job(job_id)
        if self.buyer.notices is not None:
            notices = self.buyer.notices.of(job_id)
            self.buyer.notices.forget(job_id)
            unconfirmed = confirm_notices(self.res.bids, notices)
            if unconfirmed:
                log.info(
                    "job %d: %d bid notices match no bid on chain (ignored)", job_id, unconfirmed
                )
        self.save()
        return cur if cur is None else self._job(job_id)

    def expire(self, job: JobInfo) -> str | None:
        """Nobody bid: expire the job (its request MBR comes back); the outcome `no_bids`.

        None: the expiry was refused because a bid had landed after our read (a block's
        programs see the previous block's time, so a bid can still land once our clock has
        passed the deadline, and our expiry then names no leader's rep box): award it instead."""

        def gone() -> bool:
            j = self._job(job.job_id)
            return j is None or j.status != Status.OPEN

        try:
            self._attempt(
                f"expire:{job.job_id}",
                "expire",
                lambda: signed_group(self.tc.add_expire, self.me, job),
                done=gone,
                retry_rule="expire_after_deadline",
            )
        except OrderError as exc:
            now = self._job(job.job_id)
            if now is not None and now.status == Status.OPEN and now.bid_count > 0:
                log.info(
                    "job %d: a bid landed before our expiry (%s): awarding it", job.job_id, exc
                )
                return None
            log.info("job %d: expire refused: %s", job.job_id, exc)
        return "no_bids"

    def award(self, job: JobInfo) -> JobClient:
        """Step 3a: award the best bid once (or find the Job the winner awarded itself)."""
        self.res.winner, self.res.price_microalgo = job.best_bidder, job.best_price
        self.res.collateral_microalgo = job.best_collateral
        if not job.job_app:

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
            job = self.tc.job(job.job_id)
        if not self.res.job_app:
            self.res.job_app = job.job_app
            self.mark("awarded")
        return JobClient(self.algod, job.job_app)

    def _escrow(self, job_id: int) -> Signer:
        """The escrow of this job: made once and stored *before* anything pays it."""
        key = f"escrow:{job_id}"
        esc = self.journal.fact(key)
        if esc is None:
            sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
            esc = {"address": str(addr), "mnemonic": mnemonic.from_private_key(sk)}  # type: ignore[no-untyped-call]
            self.journal.set_fact(key, esc)
            checkpoint("escrow:stored")
        return Signer(str(esc["address"]), str(mnemonic.to_private_key(esc["mnemonic"])))  # type: ignore[no-untyped-call]

    def fund(self, jc: JobClient) -> JobState | None:
        """Step 3b: fund a fresh escrow and rekey it to the Job app, one group, once (None:
        the Job app is gone)."""
        st = self._job_state(jc)
        if st is None:
            return None
        if st.status == Status.AWARDED:
            escrow = self._escrow(st.job_id)

            def funded() -> bool:
                s = self._job_state(jc)
                return s is None or s.status != Status.AWARDED

            self._attempt(
                f"fund:{st.job_id}",
                "fund",
                lambda: signed_group(jc.add_fund, self.me, escrow, jc.state()),
                done=funded,
            )
            st = jc.state()
        if st.escrow and not self.res.escrow:
            self.res.escrow = st.escrow
            self.mark("funded")
        return st

    def wait_delivery(self, jc: JobClient) -> JobState:
        """Step 4: until DELIVERED or final; liquidates once the execution deadline has
        passed (the collateral is ours)."""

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

    def settle(self, jc: JobClient, st: JobState) -> JobState:
        """Step 5: verify, decide once (the decision is journalled before its group is
        signed), then confirm or reject."""
        if not self.res.asset_id:
            self.res.asset_id = st.nft
            self.mark("delivered")
        key = f"decision:{st.job_id}"
        dec = self.journal.fact(key)
        if dec is None:
            report = verify_delivery(self.algod, self.tc, self.buyer.ipfs, st, self.order)
            self.res.verify_ok, self.res.failed_checks = bool(report.ok), list(report.failed)
            self.mark("verified")
            accept, reason = self._decision(report)
            dec = {"accept": accept, "reason": reason}
            self.journal.set_fact(key, dec)
            checkpoint("decision:stored")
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

    def _build_settlement(
        self, jc: JobClient, accept: bool, reason: str, rating: int = 5
    ) -> SignedGroup:
        """confirm (opting us in to the NFT in the same group) or reject."""
        if accept:
            return signed_group(jc.add_confirm, self.me, jc.state(), rating)
        return signed_group(jc.add_reject, self.me, jc.state(), reason[:250] or "rejected")

    def _decision(self, report: Any) -> tuple[bool, str]:
        verdict = policy_verdict(self.rec.policy, report)
        if verdict is not None:
            return verdict
        if self.decide is None:
            raise OrderError("policy: give --auto (a policy) or a decide callback")
        return self.decide(self.res, report)

    def collect(self, jc: JobClient, st: JobState) -> None:
        """Settled by the provider's claim: the NFT waits in the Job until we pull it."""
        if not st.nft or asset_holding(self.algod, self.me.address, st.nft) == 1:
            return
        if asset_holding(self.algod, jc.address, st.nft) != 1:
            return
        self._attempt(
            f"collect:{st.job_id}",
            "collect",
            lambda: signed_group(jc.add_collect, self.me, jc.state()),
            done=lambda: asset_holding(self.algod, self.me.address, st.nft) == 1,
        )

    def _gone(self) -> str:
        """The outcome of a job whose box is deleted (closed, expired or cancelled) before we
        saw the end."""
        final = {s.name.lower() for s in FINAL_STATUSES} | {"no_bids"}
        outcome = self.res.outcome if self.res.outcome in final else "closed"
        mine = self.res.asset_id and asset_holding(self.algod, self.me.address, self.res.asset_id)
        if outcome == "closed" and mine == 1:
            outcome = "settled"  # confirmed, then closed by someone before we looked
        expired = any(
            i.state == "confirmed" and i.key.startswith(f"expire:{self.res.job_id}:")
            for i in self.journal.intents(purpose="expire")
        )
        if outcome == "closed" and expired:
            outcome = "no_bids"  # our expiry landed, then a read failed before we noted it
        return outcome

    def tidy(self, job_id: int) -> None:
        """Step 6: close the finished job (MBRs credited to us) and withdraw what we are
        owed."""
        try:
            # only a job with a Job app is closed here (an expired one is gone already; one
            # still OPEN has nothing to close)
            job = self._job(job_id)
            if job is not None and job.job_app:
                self._attempt(
                    f"close:{job_id}",
                    "close",
                    lambda: signed_group(self.tc.add_close_job, self.me, self.tc.job(job_id)),
                    done=lambda: not self.tc.job_exists(job_id),
                )
        except (OrderError, ContractsError) as exc:
            log.info("job %d: close refused: %s", job_id, exc)
        except AlgodHTTPError as exc:
            if exc.code != 404:
                raise
            log.info("job %d: closed by someone else meanwhile (%s)", job_id, exc)

        def refundable() -> int:
            rep = self.tc.reputation(self.me.address)
            return 0 if rep is None else rep.refundable

        def withdraw(turn: int) -> None:
            if refundable() > 0:
                try:
                    self._attempt(
                        # each turn its own intent (a turn > 0 is another order's credit)
                        f"withdraw:{job_id}" + (f"+{turn}" if turn else ""),
                        "withdraw",
                        self.market.build_withdraw,
                        done=lambda: refundable() == 0,  # another process withdrew it
                    )
                except OrderError as exc:
                    log.info("withdraw refused: %s", exc)

        # our credit is in (the close above); this account's orders withdraw one at a time
        self.buyer.withdrawals.run(withdraw)
