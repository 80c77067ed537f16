"""The auction as the client sees it (Algorithm 2, steps 1-2): the job announced on Zenoh,
every bid followed on chain, and the robots' signed bid notices heard on the mesh.

The chain is the record (a `BidPlaced` event per bid, or the job box's best bid); the mesh
only carries hints - an announcement robots may miss, notices a client may not hear, and
notices any key can sign - so both mesh sides are best-effort and live here, apart from the
journalled run. A notice never becomes a bid: it only marks the chain bid with the same bidder
and price as `notice`, and the notices no chain bid matches are only counted.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from typing import Any

from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel

from mob.contracts.clients.template_client import JobInfo
from mob.robot_client.customer.order import OrderRequest

log = logging.getLogger(__name__)


class BidSeen(BaseModel):
    bidder: str
    price_microalgo: int
    round: int = 0
    # chain: a BidPlaced event or a change of the job box (an order's bids are only these);
    # mesh: a signed bid notice as `BidNotices.of` returns it (records before issue 20 may
    # still hold some)
    source: str = "chain"
    notice: bool = False  # the bidder's signed Zenoh notice of this bid was heard too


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

    @property
    def last_block_ts(self) -> int | None:
        """Timestamp of the last block read (None when following the box instead)."""
        return None if self.follower is None else self.follower.last_ts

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


MAX_WATCHED_JOBS = 64  # jobs whose notices are kept at once (one per open order)
MAX_NOTICES_PER_JOB = 256  # distinct (bidder, price) pairs kept per job


class BidNotices:
    """The signed bid notices robots publish on Zenoh for the jobs this client `watch`es, by
    job (thread-safe: one subscription serves every order of a client).

    Bounded: notices of jobs not watched are ignored, at most `max_jobs` jobs are watched (the
    oldest is forgotten first), and each keeps at most `per_job` distinct (bidder, price)
    pairs - a repeat is a no-op, one more is dropped as a `hint` by the transport."""

    def __init__(
        self,
        mesh: Any,
        app_id: int,
        *,
        max_jobs: int = MAX_WATCHED_JOBS,
        per_job: int = MAX_NOTICES_PER_JOB,
    ) -> None:
        from mob.robot_client.errors import MessageRejected
        from mob.robot_client.mesh.transport import BidNotice, key_expr

        self.app_id, self.max_jobs, self.per_job = app_id, max_jobs, per_job
        self._notices: OrderedDict[int, dict[tuple[str, int], None]] = OrderedDict()
        self._lock = threading.Lock()
        self.ignored = 0  # notices of jobs not watched (other clients' jobs, or made up)

        def on_bid(env: Any, body: BidNotice) -> None:
            key = (str(env.sender), body.price_microalgo)
            with self._lock:
                notes = self._notices.get(body.job_id) if body.market == app_id else None
                if notes is None:
                    self.ignored += 1
                    return
                if key in notes:
                    return
                full = len(notes) >= self.per_job
                if not full:
                    notes[key] = None
            if full:
                raise MessageRejected(
                    f"hint: job {body.job_id} already has {self.per_job} bid notices"
                )

        mesh.subscribe(key_expr(app_id, "bid", "**"), "bid", on_bid)

    def watch(self, job_id: int) -> None:
        """Keep the notices of `job_id` from now on (idempotent)."""
        with self._lock:
            if job_id in self._notices:
                return
            self._notices[job_id] = {}
            while len(self._notices) > self.max_jobs:
                self._notices.popitem(last=False)

    def forget(self, job_id: int) -> None:
        with self._lock:
            self._notices.pop(job_id, None)

    def of(self, job_id: int) -> list[BidSeen]:
        """The distinct notices heard for `job_id`, in the order heard (hints, not bids)."""
        with self._lock:
            notes = list(self._notices.get(job_id, {}))
        return [BidSeen(bidder=b, price_microalgo=p, source="mesh") for b, p in notes]

    def size(self) -> int:
        """The notices held in all (bounded by max_jobs * per_job)."""
        with self._lock:
            return sum(len(n) for n in self._notices.values())


def confirm_notices(bids: list[BidSeen], notices: list[BidSeen]) -> int:
    """Mark each chain bid whose (bidder, price) a notice repeats as `notice`; returns how
    many notices match no chain bid (made up, or a bid the chain refused)."""
    heard = {(n.bidder, n.price_microalgo) for n in notices}
    on_chain = {(b.bidder, b.price_microalgo) for b in bids}
    for b in bids:
        if (b.bidder, b.price_microalgo) in heard:
            b.notice = True
    return len(heard - on_chain)


def announce_job(mesh: Any, app_id: int, job: JobInfo, order: OrderRequest) -> None:
    """Publish the job on Zenoh (signed by the client's session); a hint only - robots find
    the job on chain anyway, so a failure is logged, not raised."""
    from mob.robot_client.mesh.transport import JobAnnouncement, key_expr

    try:
        mesh.publish(
            key_expr(app_id, "job", job.job_id),
            "job",
            JobAnnouncement(
                market=app_id,
                job_id=job.job_id,
                kind=order.kind.value,
                cell=order.cell,
                reserve_microalgo=order.reserve_microalgo,
                bid_deadline=job.bid_deadline,
                spec_cid=job.spec_cid,
            ),
        )
    except Exception as exc:  # robots find the job on chain anyway
        log.warning("job %d: announcement not sent: %s", job.job_id, exc)
