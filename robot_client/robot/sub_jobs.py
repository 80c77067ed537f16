"""Sub-jobs between daemons: Algorithm 1's hybrid mode (thesis 4.5, QUOTES(subJobs); issue 17).

A client may let a job be split: a PROCESS job whose spec lists an `image` part can be won by a
robot that processes but carries no camera. Three moves, all between daemons:

1. **Ask.** Pricing such a job, the bidder publishes a `QuoteAsk` over Zenoh and waits
   `quote_window_s` before it prices. Every robot that can make the part, with a capacity slot
   free, checks the parent job on chain (OPEN, the same cell, the part in its spec, the asker
   not its client) and answers with a `SubJobQuote` signed by its Algorand key, addressed to
   the asker. It keeps the quote as a journal fact, so it still honours it after a restart.
2. **Bid.** Algorithm 1 takes the cheapest of making the part and buying it at a heard quote;
   a part bought makes the bid HYBRID, and the record keeps the signed quote as evidence.
3. **Sub-job.** Once the parent job is FUNDED the winner becomes a client: it requests the
   part on the Template as its own job with `invited` = the quoting robot (the contract takes
   no other bidder, `bid_by_invited`), the quoted price as the reserve and the signed quote in
   the job spec on IPFS. The sub-contractor bids its quoted price, delivers the part's NFT to
   the sub-job's Job app, and is paid when the winner has verified it - or loses its
   collateral to the winner. Only then does the winner make its own part, citing the
   sub-job's NFT in its product, and deliver to the parent's client. The parent's settlement
   never depends on trusting the sub-contractor off chain: the money of the part moves only
   through its own Job app.

The sub-job order is an ordinary client order journalled under `state_dir/orders/sub-<job>-
<kind>`, so a kill -9 resumes it instead of placing a second one. When the order fails (no
bid, the part liquidated or rejected) the winner makes the part itself if it can; otherwise it
gives the parent job up and its client liquidates it (the winner keeps the sub-contractor's
collateral, if it was liquidated).
"""

from __future__ import annotations

import base64
import logging
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import h3

from mob.contracts.clients.template_client import JobInfo
from mob.contracts.constants import Status
from mob.contracts.constants import TaskKind as ChainKind
from mob.engine.make_or_buy import Quote
from mob.engine.task import SPLITTABLE, Task, TaskKind
from mob.robot_client.chain.market import KINDS, chain_now
from mob.robot_client.errors import MessageRejected
from mob.robot_client.robot.own_orders import OwnOrders
from mob.robot_client.robot.record import JobRecord, SubJobState

log = logging.getLogger(__name__)

MAX_ASKS = 32  # quote asks waiting for the next tick (more are dropped, counted)
#: outcomes of a sub-job order after which the part is held
PART_HELD = ("settled",)
#: wall s kept beside the parent's own work when the sub-job's windows are cut to fit
SUB_JOB_MARGIN_S = 20


def part_task(job_id: int, kind: TaskKind, cell: str) -> Task:
    """The part of job `job_id` as Algorithm 1 sees it (SUBDIVIDE)."""
    return Task(task_id=f"{job_id}/{kind.value}", kind=kind, cell=cell)


def parts_of(task: Task) -> tuple[Task, ...]:
    """The parts the job's spec lets a robot buy, among those its kind may be split into."""
    if task.cell is None or task.kind not in SPLITTABLE:
        return ()
    allowed = SPLITTABLE[task.kind]
    kinds = [k for k in dict.fromkeys(task.spec.parts) if k in allowed]
    return tuple(part_task(int(task.task_id), k, task.cell) for k in kinds)


class SubJobs:
    """Quote asks and answers over Zenoh, and the sub-job orders of won hybrid jobs."""

    def __init__(self, ctx: Any, books: Any) -> None:
        self.ctx = ctx
        self.books = books
        self._lock = threading.Lock()
        self._asked: dict[int, float] = {}  # job -> monotonic time of our ask
        # (job, kind) -> provider -> (quote body, signed envelope)
        self._heard: dict[tuple[int, str], dict[str, tuple[Any, str]]] = {}
        self._priced: dict[tuple[int, str], dict[str, tuple[Any, str]]] = {}  # at pricing
        self._asks: deque[tuple[str, Any]] = deque(maxlen=MAX_ASKS)
        self.orders = OwnOrders(ctx)  # the sub-job orders, journalled in state_dir/orders
        self.asks_dropped = 0

    @property
    def policy(self) -> Any:
        return self.ctx.cfg.sub_jobs

    # -- the asking bidder -------------------------------------------------------------------
    def ready_to_price(self, job: JobInfo, parts: Sequence[Task]) -> bool:
        """Ask for quotes of `parts` once, then False until the quote window has passed
        (True at once when there is nothing to ask, or no mesh to ask on)."""
        mesh = self.ctx.mesh
        if not parts or mesh is None:
            return True
        asked = self._asked.get(job.job_id)
        if asked is None:
            from mob.robot_client.mesh.transport import QuoteAsk, key_expr

            app = self.ctx.tc.app_id
            for p in parts:
                assert p.cell is not None
                try:
                    mesh.publish(
                        key_expr(app, "quote_ask", job.job_id),
                        "quote_ask",
                        QuoteAsk(market=app, job_id=job.job_id, kind=p.kind.value, cell=p.cell),
                    )
                except Exception as exc:  # the mesh is away: price without quotes
                    log.info("job %d: quote ask not sent (%s)", job.job_id, exc)
                    return True
            self._asked[job.job_id] = time.monotonic()
            log.info(
                "job %d: asked the mesh to quote %s",
                job.job_id,
                ", ".join(p.kind.value for p in parts),
            )
            return False
        return time.monotonic() - asked >= self.policy.quote_window_s

    def heard_quote(self, env: Any, body: Any) -> None:
        """A `SubJobQuote` on the mesh (Zenoh thread): kept if it is for us and still valid."""
        me, app = self.ctx.me.address, self.ctx.tc.app_id
        if body.market != app:
            raise MessageRejected(f"hint: quote for market {body.market}, not {app}")
        if body.to != me:
            return  # someone else's quote
        if env.sender == me:
            raise MessageRejected("hint: a quote from ourselves")
        if body.valid_until <= time.time():
            raise MessageRejected(f"hint: quote from {env.sender} expired")
        if body.job_id not in self._asked:  # kept only for asks of ours: bounded memory
            raise MessageRejected(f"hint: quote from {env.sender} for a job we did not ask about")
        with self._lock:
            self._heard.setdefault((body.job_id, body.kind), {})[env.sender] = (
                body,
                env.model_dump_json(),
            )
        log.info(
            "job %d: quote from %s for its %s part: %d µAlgo",
            body.job_id,
            env.sender,
            body.kind,
            body.price_microalgo,
        )

    def quotes(self, task: Task, deadline_s: float | None) -> Sequence[Quote]:
        """`QuoteSource` of the bidder: the quotes heard for a part (a whole job is priced by
        the Template's own auction, never resold to another robot)."""
        if "/" not in task.task_id:
            return ()
        job_id = int(task.task_id.split("/", 1)[0])
        with self._lock:
            heard = dict(self._heard.get((job_id, task.kind.value), {}))
            # what this pricing saw: `bought_parts` keeps these very quotes, even if a robot
            # sends a newer one meanwhile
            self._priced[(job_id, task.kind.value)] = heard
        now = time.time()
        return [
            Quote(
                task_id=task.task_id,
                provider=who,
                price_microalgo=b.price_microalgo,
                dt_s=b.dt_s,
                risk=b.risk,
            )
            for who, (b, _) in sorted(heard.items())
            if b.valid_until > now
        ]

    def bought_parts(self, job_id: int, components: Sequence[Any]) -> list[SubJobState]:
        """The parts a bid buys, with the signed quote each was priced on."""
        out = []
        for c in components:
            if c.mode != "buy" or c.quote is None or "/" not in c.task_id:
                continue
            with self._lock:
                body, evidence = self._priced[(job_id, c.kind.value)][c.quote.provider]
            out.append(
                SubJobState(
                    kind=c.kind.value,
                    provider=c.quote.provider,
                    price_microalgo=body.price_microalgo,
                    dt_s=body.dt_s,
                    valid_until=body.valid_until,
                    quote=evidence,
                    order=f"sub-{job_id}-{c.kind.value}",
                )
            )
        return out

    # -- the quoting robot -------------------------------------------------------------------
    def heard_ask(self, env: Any, body: Any) -> None:
        """A `QuoteAsk` (Zenoh thread): checked against the chain in the next tick."""
        app = self.ctx.tc.app_id
        if body.market != app:
            raise MessageRejected(f"hint: quote ask for market {body.market}, not {app}")
        if env.sender == self.ctx.me.address:
            return
        if len(self._asks) == self._asks.maxlen:
            self.asks_dropped += 1
        self._asks.append((env.sender, body))

    def answer_asks(self, auction: Any) -> None:
        """Quote the parts we were asked for and can make (one tick's worth)."""
        mesh = self.ctx.mesh
        while self._asks and mesh is not None:
            asker, ask = self._asks.popleft()
            try:
                why = self._why_not_quote(asker, ask, auction)
            except Exception as exc:  # algod away: the asker hears nothing from us
                why = f"cannot check the job on chain ({type(exc).__name__})"
            if isinstance(why, str):
                log.info("job %d: no quote for %s (%s)", ask.job_id, asker, why)
                continue
            job, quote = why
            self._send_quote(asker, ask, job, quote)

    def _why_not_quote(self, asker: str, ask: Any, auction: Any) -> str | tuple[JobInfo, Quote]:
        me = self.ctx.me.address
        job = self.ctx.tc.job(ask.job_id)
        kind = TaskKind(ask.kind)
        if job.status != Status.OPEN or job.bid_deadline <= chain_now(self.ctx.algod):
            return "the job is not open"
        if h3.int_to_str(job.cell) != ask.cell:
            return "the cell is not the job's"
        if asker == job.client or me == job.client:
            return "the asker or we are the job's client"
        parent_kind = KINDS[ChainKind(job.kind)]
        spec = auction.spec_of(job)
        if kind not in SPLITTABLE.get(parent_kind, ()) or kind not in spec.parts:
            return f"the job's spec has no {kind.value} part"
        if self.books.committed() >= self.ctx.cfg.capacity:
            return "no capacity slot free"
        q = auction.bidder.quote(part_task(job.job_id, kind, ask.cell))
        if q is None:
            return f"{self.ctx.ds.name} cannot make the {kind.value} part"
        return job, q

    def _send_quote(self, asker: str, ask: Any, job: JobInfo, q: Quote) -> None:
        from mob.robot_client.mesh.transport import SubJobQuote, key_expr

        app, me = self.ctx.tc.app_id, self.ctx.me.address
        body = SubJobQuote(
            market=app,
            job_id=job.job_id,
            kind=ask.kind,
            cell=ask.cell,
            to=asker,
            price_microalgo=q.price_microalgo,
            dt_s=round(q.dt_s, 3),
            risk=round(q.risk, 6),
            valid_until=int(job.exec_deadline),
        )
        # journalled first: a quote we sent is one we honour, also after a restart
        self.ctx.facts.set_quote(asker, ask.cell, ask.kind, body.model_dump(mode="json"))
        try:
            self.ctx.mesh.publish(key_expr(app, "quote", job.job_id, me), "quote", body)
        except Exception as exc:
            log.info("job %d: quote not sent (%s)", job.job_id, exc)
            return
        log.info(
            "job %d: quoted %s part for %s at %d µAlgo (valid until %d)",
            job.job_id,
            ask.kind,
            asker,
            q.price_microalgo,
            body.valid_until,
        )

    def honoured_price(self, job: JobInfo) -> int | None:
        """The price we quoted for this sub-job (a job that invites us), if we quoted it and
        the quote still holds: the sub-job's request must come before `valid_until` and its
        reserve must reach the quote."""
        cell = h3.int_to_str(job.cell)
        kind = KINDS[ChainKind(job.kind)].value
        q = self.ctx.facts.quote(job.client, cell, kind)
        if q is None:
            return None
        price = int(q["price_microalgo"])
        if price > job.reserve or int(q["valid_until"]) < job.bid_deadline:
            return None
        return price

    # -- the winner's sub-job orders ---------------------------------------------------------
    def parts_ready(self, job_id: int, rec: JobRecord, exec_deadline: int) -> bool | None:
        """True once every bought part is held; False while a sub-job order runs; None when a
        part cannot be had (the order failed and the robot cannot make the part)."""
        ready = True
        for i, part in enumerate(rec.parts):
            if part.asset_id and part.outcome in PART_HELD:
                continue
            st = self.ctx.facts.sub_job(job_id, part.kind) or part
            rec.parts[i] = st
            if st.outcome in PART_HELD and st.asset_id:
                log.info("job %d: %s part held as asset %d", job_id, st.kind, st.asset_id)
                continue
            if st.outcome:
                return None
            self._start(job_id, rec, st, exec_deadline)
            ready = False
        return ready

    def resume_all(self) -> None:
        """After a restart: carry on every sub-job order that had not ended."""
        for rec in list(self.books.status.jobs.values()):
            if not rec.working:
                continue
            for part in rec.parts:
                st = self.ctx.facts.sub_job(rec.job_id, part.kind)
                if st is not None and st.sub_job_id and not st.outcome:
                    self._start(rec.job_id, rec, st, 0)

    def _start(self, job_id: int, rec: JobRecord, st: SubJobState, exec_deadline: int) -> None:
        self.orders.start(st.order, self._order, job_id, rec.cell, st, exec_deadline)

    def windows(self, exec_deadline: int, dt_s: float) -> tuple[int, int] | None:
        """(bid window, execution window) of a sub-job that leaves the parent's own part and
        delivery time before its deadline; None when they do not fit."""
        pol, ctx = self.policy, self.ctx
        now = chain_now(ctx.algod)
        own_s = self._own_wall_s()
        room = int(exec_deadline - now - own_s - SUB_JOB_MARGIN_S - pol.bid_window_s)
        need = int(dt_s / ctx.cfg.time_scale) + SUB_JOB_MARGIN_S
        if room < max(need, 10):
            return None
        return pol.bid_window_s, min(room, pol.exec_window_s)

    def _own_wall_s(self) -> float:
        ds = self.ctx.ds
        return (ds.processing_time_s + ds.picture_time_s) / self.ctx.cfg.time_scale + 5.0

    def _order(self, job_id: int, cell: str, st: SubJobState, exec_deadline: int) -> None:
        from mob.robot_client.customer import OrderRequest, OrderResult

        facts = self.ctx.facts

        def save(**upd: Any) -> None:
            cur = facts.sub_job(job_id, st.kind) or st
            facts.set_sub_job(job_id, cur.model_copy(update=upd))

        def progress(step: str, r: OrderResult) -> None:
            save(step=step, sub_job_id=r.job_id, job_app=r.job_app)

        def request() -> OrderRequest | None:
            if not exec_deadline:
                return None  # a restart's resume of an order never placed: the tick places it
            if st.valid_until and time.time() > st.valid_until:
                save(outcome="quote_expired", error="the quote expired before the order")
                return None
            win = self.windows(exec_deadline, st.dt_s)
            if win is None:
                save(outcome="no_time", error="the parent's deadline leaves no room")
                return None
            save(step="requesting")
            return OrderRequest(
                kind=TaskKind(st.kind),
                cell=cell,
                reserve_microalgo=st.price_microalgo,
                bid_window_s=win[0],
                exec_window_s=win[1],
                review_window_s=self.policy.review_window_s,
                invited=st.provider,
                parent_job=job_id,
                quote=base64.b64encode(st.quote.encode()).decode(),
            )

        res = self.orders.drive(st.order, request, progress, lambda text: save(error=text))
        if res is None:  # stopped, or nothing placed (`request` said why)
            return
        asset = res.asset_id if res.outcome in PART_HELD else 0
        save(outcome=res.outcome, sub_job_id=res.job_id, job_app=res.job_app, asset_id=asset,
             error="")  # fmt: skip
        log.info("sub-job order %s ended: %s (asset %d)", st.order, res.outcome, asset)
