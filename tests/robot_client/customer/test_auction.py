"""Bid notices on a real Zenoh session: kept only for watched jobs, deduplicated, bounded,
and never more than a confirmation of the bids on chain."""

from __future__ import annotations

import pytest
from algosdk import account

from mob.core.net import free_port
from mob.robot_client.customer.auction import BidNotices, BidSeen, confirm_notices
from mob.robot_client.mesh.transport import BidNotice, MeshConfig, MeshTransport, key_expr
from tests.waiting import wait_until

pytestmark = pytest.mark.integration  # real Zenoh sessions

APP = 1001


def test_confirm_notices_marks_matching_chain_bids_and_counts_the_rest() -> None:
    bids = [BidSeen(bidder="A", price_microalgo=10), BidSeen(bidder="B", price_microalgo=9)]
    heard = [
        BidSeen(bidder="A", price_microalgo=10, source="mesh"),  # confirms A's bid
        BidSeen(bidder="B", price_microalgo=8, source="mesh"),  # no such bid on chain
        BidSeen(bidder="Z", price_microalgo=1, source="mesh"),  # a stranger
    ]
    assert confirm_notices(bids, heard) == 2
    assert [b.notice for b in bids] == [True, False]
    assert [b.source for b in bids] == ["chain", "chain"]


def test_notices_are_bounded_per_job_and_only_kept_for_watched_jobs() -> None:
    port = free_port()
    sk, robot = account.generate_account()
    listen = MeshConfig(listen=[f"tcp/127.0.0.1:{port}"], sender_rate_per_s=None)
    with (
        MeshTransport(listen) as client,
        MeshTransport(MeshConfig(connect=[f"tcp/127.0.0.1:{port}"]), sk) as robot_mesh,
    ):
        notices = BidNotices(client, APP, max_jobs=2, per_job=5)
        notices.watch(7)

        def say(job_id: int, price: int) -> None:
            robot_mesh.publish(
                key_expr(APP, "bid", job_id, robot),
                "bid",
                BidNotice(market=APP, job_id=job_id, price_microalgo=price),
            )

        def heard() -> bool:
            say(7, 100)
            return bool(notices.of(7))

        wait_until(heard, 10, "the subscription to propagate")
        for _ in range(3):
            say(7, 100)  # the same (bidder, price): kept once
        for p in range(50):
            say(7, 1 + p)
        say(8, 5)  # not watched: ignored
        wait_until(lambda: client.drops.total >= 45, 10, "the overflow to be dropped")
        assert len(notices.of(7)) == 5 and notices.of(8) == []
        assert all(b.source == "mesh" and b.bidder == robot for b in notices.of(7))
        assert client.drops.stats() == {"hint": client.drops.total}
        wait_until(lambda: notices.ignored >= 1, 5, "the unwatched job's notice")
        # watching more jobs than max_jobs forgets the oldest; forget frees a job at once
        notices.watch(8)
        notices.watch(9)
        assert notices.of(7) == [] and notices.size() == 0
        notices.forget(9)
        say(9, 5)
        wait_until(lambda: notices.ignored >= 2, 5, "the forgotten job's notice")
        assert notices.of(9) == []
