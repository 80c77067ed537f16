"""The robot's side of one job's descending auction, while the job is OPEN on the Template.

Price the job once with the make-or-buy bidder (Algorithm 1, on the client's spec read from
IPFS); bid when the robot has spare capacity; re-bid one contract step below the best rival,
down to its floor (or the job's minimum price); tell the mesh of each bid; and, past the
deadline, award itself when the client leaves the winner waiting. Everything it decides is in
the job's `JobRecord` (`decision`, `mode`, prices); every bid is a journalled group, keyed by the
auction state it answers, so a restarted robot never bids twice on the same state.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import h3

from mob.contracts.clients.template_client import JobInfo, min_step
from mob.contracts.constants import TaskKind as ChainKind
from mob.engine.cost_model import CostModel, CostParams, PricingPolicy
from mob.engine.make_or_buy import Bid, DeclineReason, MakeOrBuyBidder, NoBid, RebidPolicy
from mob.engine.task import Task, TaskKind, TaskSpec
from mob.robot_client.chain.journal import Intent
from mob.robot_client.chain.market import KINDS, chain_now
from mob.robot_client.robot.bid_intents import BidIntents
from mob.robot_client.robot.bookkeeping import Books
from mob.robot_client.robot.context import RobotContext
from mob.robot_client.robot.executor import Frame
from mob.robot_client.robot.facts import IntentKeys, Purpose
from mob.robot_client.robot.failpoints import Failpoint
from mob.robot_client.robot.map_registry import BUY_FEES_MICROALGO, ChainMapRegistry
from mob.robot_client.robot.record import Decision, JobRecord, Mode, Outcome
from mob.robot_client.robot.sub_jobs import SubJobs, parts_of

log = logging.getLogger(__name__)

BID_MARGIN_S = 1.5  # do not start a bid this close to the deadline (it may land after it);
# a loaded node's confirmation times raise it (`Market.lead_time_s`)
TIE_BREAK_MICROALGO = 10_000  # `bidding="once"`: equal prices part by less than 0.01 Algo


def tie_break_microalgo(address: str, job_id: int) -> int:
    """What a single (`once`) bid takes off its price so that two robots with the same price
    (every robot buying the same listed map prices it alike) do not tie: a hash of the robot's
    address and the job, below `TIE_BREAK_MICROALGO`. The lower price then wins whichever bid
    reaches the chain first, as Algorithm 2's ranking would have it."""
    digest = hashlib.sha256(f"{address}:{job_id}".encode()).digest()
    return int.from_bytes(digest[:4], "big") % TIE_BREAK_MICROALGO


class SharedSpecs:
    """Job specs read from IPFS, shared by every agent of a process (`mob robot fleet`): a CID
    names its bytes, and each robot still checks them against the job's on-chain hash, so
    sharing changes no answer - only that a hundred agents pricing one job read it once.
    Concurrent misses for one CID make one read; failures are not kept."""

    def __init__(self, max_items: int = 1024) -> None:
        self.max_items = max_items
        self._lock = threading.Lock()
        self._data: OrderedDict[str, bytes] = OrderedDict()
        self._reading: dict[str, threading.Lock] = {}

    def get(self, cid: str, read: Callable[[], bytes]) -> bytes:
        with self._lock:
            if cid in self._data:
                return self._data[cid]
            one = self._reading.setdefault(cid, threading.Lock())
        with one:  # the first reader reads; the others find its bytes
            with self._lock:
                if cid in self._data:
                    return self._data[cid]
            try:
                raw = read()
            finally:
                with self._lock:
                    self._reading.pop(cid, None)
            with self._lock:
                self._data[cid] = raw
                while len(self._data) > self.max_items:
                    self._data.popitem(last=False)
            return raw


SPECS = SharedSpecs()


class _ZeroClock:
    def now(self) -> float:
        return 0.0


class _FramePlanner:
    """D_task: straight line from the robot to the cell centre; D_exec: the coverage path."""

    def __init__(self, frame: Frame, pos: list[float]) -> None:
        self.frame = frame
        self.pos = pos

    def task_distance_m(self, task: Task) -> float:
        if task.cell is None:
            return 0.0
        cx, cy = self.frame.task_waypoints(task.cell, TaskKind.IMAGE)[0]
        return float(((cx - self.pos[0]) ** 2 + (cy - self.pos[1]) ** 2) ** 0.5)

    def exec_distance_m(self, task: Task) -> float:
        if task.kind is not TaskKind.MAP or task.cell is None:
            return 0.0
        from mob.goldberg.coverage import exec_distance_m

        return exec_distance_m(task.cell, grid=self.frame.grid)


class Auction:
    def __init__(self, ctx: RobotContext, books: Books) -> None:
        self.ctx = ctx
        self.books = books
        cfg = ctx.cfg
        self.sub_jobs = SubJobs(ctx, books)  # quotes of parts over the mesh, sub-job orders
        self.intents: BidIntents | None = None  # `contention="listen"` on the mesh
        # bids journalled and on their way to the chain, by job: the tick goes on to the other
        # jobs instead of waiting for each bid's block (on a loaded node, many seconds)
        self._sender = ThreadPoolExecutor(
            max_workers=max(1, cfg.capacity), thread_name_prefix=f"{ctx.ds.name}-bids"
        )
        self._in_flight: dict[int, tuple[int, Future[Intent]]] = {}  # job -> (price, send)
        self._said: set[tuple[int, str]] = set()  # (job, reason) of `_waits` logged already
        pricing = PricingPolicy(margin=cfg.margin, usd_per_algo=cfg.usd_per_algo)
        self.bidder = MakeOrBuyBidder(
            ctx.me.address,
            ctx.ds,
            _FramePlanner(ctx.frame, books.pos),
            _ZeroClock(),
            cost_fn=CostModel(CostParams(pricing=pricing)),
            rebid_policy=RebidPolicy(floor_margin=max(0.0, cfg.floor_margin)),
            respect_reserve=True,
            registry=ChainMapRegistry(ctx.tc, ctx.me.address, ctx.ipfs, books.reserved_maps),
            quotes=self.sub_jobs,
        )

    def close(self) -> None:
        """Stop sending: a bid still on its way stays pending in the journal, and the next
        start settles it with the same bytes."""
        self._sender.shutdown(wait=False, cancel_futures=True)

    def reap(self) -> None:
        """Record the chain's answers to the bids that are back (each tick, before the jobs:
        a job may have left OPEN meanwhile)."""
        for job_id, (price, fut) in list(self._in_flight.items()):
            if not fut.done():
                continue
            del self._in_flight[job_id]
            try:
                intent = fut.result()
            except Exception as exc:  # the journal still holds it pending: resent next start
                log.info("job %d: bid %d not sent (%s)", job_id, price, exc)
                continue
            rec = self.books.record(job_id)
            self._answered(job_id, rec, price, intent)
            self.books.save_record(rec)

    def step(self, job: JobInfo, rec: JobRecord, now: float) -> None:
        """One look at an OPEN job: award, price, bid or re-bid, or nothing."""
        me, market = self.ctx.me.address, self.ctx.market
        if job.job_id in self._in_flight:
            return  # our bid is on its way: its answer first (`reap`)
        if now >= job.bid_deadline:
            # Algorithm 2 has the client award; a winner left waiting awards itself.
            if job.best_bidder == me and now >= job.bid_deadline + self.ctx.cfg.award_grace_s:
                market.send(
                    IntentKeys.retried(Purpose.AWARD, job.job_id, now),
                    Purpose.AWARD,
                    lambda: market.build_award(job.job_id),
                )
            return
        if rec.done_bidding or job.best_bidder == me:
            return
        if job.client == me:  # its own RELAY order: it would pay itself a collateral round trip
            if rec.decision is Decision.UNPRICED:
                rec.decline(DeclineReason.OWN_JOB)
            return
        if me in job.excluded:  # a re-auction after it failed: the contract refuses its bids
            if rec.decision is Decision.UNPRICED:
                rec.decline(DeclineReason.EXCLUDED)
                log.info("job %d: excluded by the client (failed this task before)", job.job_id)
            return
        if job.invited is not None and job.invited != me:  # a sub-job quoted by another robot
            if rec.decision is Decision.UNPRICED:
                rec.decline(DeclineReason.NOT_INVITED)
            return
        if rec.decision is Decision.UNPRICED and self._price(job, rec) is not Decision.BID:
            return
        lead = self.ctx.market.lead_time_s(BID_MARGIN_S)
        busy = self.books.committed() + len(self._in_flight)  # a bid on its way may win too
        if busy >= self.ctx.cfg.capacity:
            self._waits(job.job_id, "capacity", f"at capacity ({busy} of {self.ctx.cfg.capacity})")
            return
        if now > job.bid_deadline - lead:
            self._waits(
                job.job_id, "lead", f"{job.bid_deadline - now:.1f} s left, lead {lead:.1f} s"
            )
            return
        price = next_price(job, rec, once=self.ctx.cfg.bidding == "once")
        if price is None:
            return
        if chain_now(self.ctx.algod) > job.bid_deadline - lead:
            return  # the tick's clock is old (a long tick on a busy node): the chain would refuse it
        if self.intents is not None and self.ctx.mesh is not None:
            why = self.intents.hold(
                job.job_id,
                job.bid_count,
                price,
                lambda p: min_step(p, job.step_bps, job.step_floor),
                # a rival's announced bid takes the node's lead time to land: wait that long
                hold_s=max(self.ctx.cfg.intent_hold_s, lead - BID_MARGIN_S),
            )
            if why is not None:
                self._waits(job.job_id, "held", f"bid {price} held: {why}")
                return
            # the cheaper the bid, the sooner it goes: a dearer rival is still listening when
            # it is announced, and holds (a descending clock over the listen window)
            listen_s = self.ctx.cfg.intent_listen_s * min(1.0, price / max(job.reserve, 1))
            heard = self.intents.listened(job.job_id, job.bid_count, price, listen_s)
            if heard is None:
                self.intents.announce(self.ctx.mesh, job.job_id, job.bid_count, price)
                if listen_s > 0:
                    return  # sent on a later tick, unless a lower rival is heard meanwhile
            elif not heard:
                return
        self._bid(job, rec, price)

    def _waits(self, job_id: int, reason: str, why: str) -> None:
        """Log once per job and reason why a job we priced gets no bid from us now (at 100
        robots, what leaves a job without bids: issue 19)."""
        key = (job_id, reason)
        if key not in self._said:
            if len(self._said) >= 4096:  # a long-running daemon: forget the old jobs
                self._said.clear()
            self._said.add(key)
            log.info("job %d: priced, not bidding now: %s", job_id, why)

    def _price(self, job: JobInfo, rec: JobRecord) -> Decision:
        """Price the job once (Algorithm 1): the record's decision, mode, first bid and floor.
        A job whose spec lets a part be bought waits one quote window first (`sub_jobs`); a
        sub-job we quoted is bid at the quoted price."""
        if job.invited == self.ctx.me.address:
            price = self.sub_jobs.honoured_price(job)
            if price is not None:
                rec.decision, rec.mode = Decision.BID, Mode.MAKE
                rec.my_best_microalgo = rec.floor_microalgo = price
                log.info("job %d: the sub-job we quoted: bidding the quote, %d µAlgo", job.job_id,
                         price)  # fmt: skip
                return rec.decision
        if self._out_of_range(job):
            rec.decline(DeclineReason.OUT_OF_RANGE)
            return rec.decision
        remaining = max(0.0, job.exec_deadline - chain_now(self.ctx.algod))
        task = Task(
            task_id=str(job.job_id),
            kind=KINDS[ChainKind(job.kind)],
            cell=h3.int_to_str(job.cell),
            spec=self.spec_of(job),
            deadline_s=remaining * self.ctx.cfg.time_scale,
            reserve_microalgo=job.reserve,
            client=job.client,
        )
        parts = parts_of(task)
        if parts:
            if not self.sub_jobs.ready_to_price(job, parts):
                return Decision.UNPRICED  # the quotes are on their way: price next tick
            task = task.model_copy(update={"parts": parts})
        decision = self.bidder.make_or_buy_bid(task)
        if isinstance(decision, NoBid):
            rec.decline(decision.reason)
            log.info("job %d: no bid (%s %s)", job.job_id, decision.reason.value, decision.detail)
            return rec.decision
        assert isinstance(decision, Bid)
        rec.decision, rec.cost_usd = Decision.BID, decision.cost_usd
        main = decision.components[0]
        rec.mode = Mode(main.mode)
        if main.mode == "make":
            rec.parts = self.sub_jobs.bought_parts(job.job_id, decision.components[1:])
            if rec.parts:
                rec.mode = Mode.HYBRID
        if main.mode == "buy" and main.quote is not None and main.quote.asset_id:
            rec.buy_asset = main.quote.asset_id
            # 0: a map we hold (reused, nothing to pay); else the listing price
            owned = main.quote.source == "owned"
            rec.buy_price = 0 if owned else main.quote.price_microalgo - BUY_FEES_MICROALGO
        rec.my_best_microalgo, rec.floor_microalgo = (
            decision.price_microalgo,
            decision.floor_microalgo,
        )
        if self.ctx.cfg.bidding == "once":
            tie = tie_break_microalgo(self.ctx.me.address, job.job_id)
            rec.my_best_microalgo = max(rec.floor_microalgo, rec.my_best_microalgo - tie)
        if self.ctx.faults.hit(Failpoint.NEVER_DELIVER):
            # adversary: underbids its own cost and will never execute
            cfg = self.ctx.cfg
            cost = self.bidder.pricing.price_microalgo(decision.cost_usd) / (1 + cfg.margin)
            low = max(1, int(cost * (1 + cfg.floor_margin)))
            rec.my_best_microalgo, rec.floor_microalgo = min(low, job.reserve), low
        log.info(
            "job %d (%s %s): %s, cost $%.3f, first bid %d µAlgo, floor %d",
            job.job_id,
            rec.kind,
            rec.cell,
            _plan(rec),
            decision.cost_usd,
            rec.my_best_microalgo,
            rec.floor_microalgo,
        )
        return rec.decision

    def _out_of_range(self, job: JobInfo) -> bool:
        """The job's cell lies beyond `service_radius_m` (a PROCESS job has no place to go).
        Checked before the spec is read or anything priced: at a hundred robots, every robot
        pricing every job is what fills the fleet's core (issue 19)."""
        return self._beyond(job.job_id, job.kind, h3.int_to_str(job.cell))

    def _beyond(self, job_id: int, kind: int, cell: str) -> bool:
        radius = self.ctx.cfg.service_radius_m
        if radius is None or ChainKind(kind) is ChainKind.PROCESS:
            return False
        cx, cy = self.ctx.frame.centre_xy(cell)
        away = math.dist((cx, cy), (self.books.pos[0], self.books.pos[1]))
        if away <= radius:
            return False
        # debug: with an operating area most jobs are someone else's (83 % of the pairs at
        # 100 robots), and a line each was a quarter of a fleet's time; the record says it
        log.debug("job %d: no bid (out of range: %.0f m > %.0f m)", job_id, away, radius)
        return True

    def declines_unseen(self, ev: dict[str, Any]) -> bool:
        """A `JobRequested` event of a job we decline unpriced, out of range, whatever its
        box holds: recorded as declined (status only: nothing is committed) and never
        tracked, so its box is not read nor its record journalled by every robot of a fleet.
        A job of our own, or one that may invite us (we quoted its part), goes the full way."""
        job_id, kind = int(ev["job_id"]), int(ev["kind"])
        if ev["client"] == self.ctx.me.address:
            return False
        try:
            named = KINDS[ChainKind(kind)].value
        except ValueError:
            return False  # not a kind we know: the box read refuses it the usual way
        cell = h3.int_to_str(int(ev["cell"]))
        if self.ctx.facts.quote(ev["client"], cell, named) is not None:
            return False
        if not self._beyond(job_id, kind, cell):
            return False
        rec = self.books.record(job_id)
        rec.client, rec.kind, rec.cell = ev["client"], named, cell
        rec.decline(DeclineReason.OUT_OF_RANGE)
        rec.outcome = Outcome.DECLINED
        return True

    def spec_of(self, job: JobInfo) -> TaskSpec:
        """The client's job spec from IPFS, checked against the on-chain hash (or defaults)."""
        facts = self.ctx.facts
        cached = facts.spec(job.job_id)
        if cached is not None:
            return cached
        spec = TaskSpec()
        ipfs = self.ctx.ipfs()
        if ipfs is not None:
            try:
                raw = SPECS.get(
                    job.spec_cid, lambda: ipfs.cat(job.spec_cid, timeout=2.0, max_bytes=16_384)
                )
                if hashlib.sha256(raw).digest() == job.spec_hash:
                    d = json.loads(raw)
                    spec = TaskSpec(
                        resolution_m=d.get("metres_per_pixel"),
                        sensors=tuple(d.get("sensors", ())),
                        stationary_time_s=d.get("hold_s"),
                        parts=tuple(d.get("parts", ())),
                    )
                else:
                    log.warning("job %d: spec %s does not match its hash", job.job_id, job.spec_cid)
            except Exception as exc:  # spec unreachable: price the defaults
                log.info("job %d: spec not readable (%s), using defaults", job.job_id, exc)
        facts.set_spec(job.job_id, spec)
        return spec

    def _bid(self, job: JobInfo, rec: JobRecord, price: int) -> None:
        self.books.state("bidding", job.job_id)
        market = self.ctx.market
        key = IntentKeys.bid(job.job_id, price, job.bid_count)
        tried = self.ctx.journal.get(key)
        if tried is not None and tried.state != "pending":
            return
        rivals = self.intents.rivals(job.job_id) if self.intents is not None else []
        market.record(
            key,
            Purpose.BID,
            lambda: market.build_bid(job, price, rivals),
            {"job_id": job.job_id, "price": price},
        )
        self._in_flight[job.job_id] = (price, self._sender.submit(market.drive, key))

    def _answered(self, job_id: int, rec: JobRecord, price: int, intent: Intent) -> None:
        """The chain's answer to our bid of `price`."""
        if intent.state != "confirmed":
            log.info("job %d: bid %d not taken (%s)", job_id, price, intent.error)
            return
        self.books.count_bid(rec, price)
        placed = [e for e in self.ctx.market.events(intent) if e["event"] == "BidPlaced"]
        if placed:  # what the contract recorded: collateral taken, round of the bid
            ev = placed[-1]
            log.info(
                "job %d: bid %d µAlgo, collateral %d, round %d (txn %s)",
                job_id,
                ev["price"],
                ev["collateral"],
                ev["round"],
                intent.txids[-1],
            )
        else:
            log.info("job %d: bid %d µAlgo (txn %s)", job_id, price, intent.txids[-1])
        self._notice(job_id, price, intent.txids[-1])

    def _notice(self, job_id: int, price: int, txid: str) -> None:
        """Tell the mesh of a bid (informational: the chain is the auction)."""
        mesh = self.ctx.mesh
        if mesh is None:
            return
        from mob.robot_client.mesh.transport import BidNotice, key_expr

        app_id = self.ctx.tc.app_id
        try:
            mesh.publish(
                key_expr(app_id, "bid", job_id, self.ctx.me.address),
                "bid",
                BidNotice(market=app_id, job_id=job_id, price_microalgo=price, txid=txid),
            )
        except Exception as exc:  # informational only
            log.debug("bid notice not sent: %s", exc)


def _plan(rec: JobRecord) -> str:
    if rec.mode is Mode.BUY:
        return f"buy listed asset {rec.buy_asset}"
    if rec.mode is Mode.HYBRID:
        bought = ", ".join(f"{p.kind} from {p.provider} at {p.price_microalgo}" for p in rec.parts)
        return f"hybrid: make it, buy the {bought}"
    return "make"


def next_price(job: JobInfo, rec: JobRecord, *, once: bool = False) -> int | None:
    """The price of our next bid in `job`'s auction: the first bid at our best price (capped
    by the reserve), then one contract step below the best rival, never under the job's
    minimum price - or None, the decision becoming AT_FLOOR, when the rival cannot be undercut
    at or above our floor and the job's minimum price.

    `once` (Algorithm 1's single bid): our best price and nothing else - None once we have bid,
    or when a rival already sits at or below one contract step over it."""
    assert rec.floor_microalgo is not None and rec.my_best_microalgo is not None
    if once and rec.bids:
        rec.decision = Decision.AT_FLOOR
        log.info("job %d: single bid placed, no re-bid", job.job_id)
        return None
    undercut = None
    if job.bid_count == 0:
        price = min(rec.my_best_microalgo, job.reserve)
    else:
        undercut = job.best_price - min_step(job.best_price, job.step_bps, job.step_floor)
        if once and rec.my_best_microalgo > undercut:
            rec.decision = Decision.AT_FLOOR
            log.info(
                "job %d: rival at %d, my single price %d: no bid",
                job.job_id,
                job.best_price,
                rec.my_best_microalgo,
            )
            return None
        price = min(rec.my_best_microalgo, undercut)
    if price < job.min_price:
        # the job's floor: the Template refuses any lower bid (`bid_min_price`)
        price = job.min_price
        if undercut is not None and undercut < price:
            rec.decision = Decision.AT_FLOOR
            log.info("job %d: best %d is at the job's floor", job.job_id, job.best_price)
            return None
    if price < rec.floor_microalgo or price <= 0:
        rec.decision = Decision.AT_FLOOR
        log.info(
            "job %d: rival at %d, my floor %d: stop",
            job.job_id,
            job.best_price,
            rec.floor_microalgo,
        )
        return None
    return price
