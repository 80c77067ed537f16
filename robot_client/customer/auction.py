"""The auction as the client sees it (Algorithm 2, steps 1-2): the job announced on Zenoh,
every bid followed on chain, and the robots' signed bid notices heard on the mesh.

The chain is the record (a `BidPlaced` event per bid, or the job box's best bid); the mesh
only carries hints - an announcement robots may miss, notices a client may not hear - so both
mesh sides are best-effort and live here, apart from the journalled run.
"""

from __future__ import annotations

import logging
import threading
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
    source: str = "chain"  # chain: a change of the job box; mesh: a signed bid notice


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


class BidNotices:
    """The signed bid notices robots publish on Zenoh for the jobs of one Template, by job
    (thread-safe: one subscription serves every order of a client)."""

    def __init__(self, mesh: Any, app_id: int) -> None:
        from mob.robot_client.mesh.transport import BidNotice, key_expr

        self._notices: dict[int, list[BidSeen]] = {}
        self._lock = threading.Lock()

        def on_bid(env: Any, body: BidNotice) -> None:
            with self._lock:
                self._notices.setdefault(body.job_id, []).append(
                    BidSeen(bidder=env.sender, price_microalgo=body.price_microalgo, source="mesh")
                )

        mesh.subscribe(key_expr(app_id, "bid", "**"), "bid", on_bid)

    def of(self, job_id: int) -> list[BidSeen]:
        with self._lock:
            return list(self._notices.get(job_id, []))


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
