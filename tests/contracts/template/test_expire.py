"""Template.expire: an OPEN job past its bid deadline nobody awarded (or the client declines
every bid)."""

from __future__ import annotations

from mob.contracts.clients.template_client import ACCOUNT_MBR
from mob.contracts.constants import JOB_BOX, box_mbr, job_box_name
from tests.contracts.conftest import Market
from tests.contracts.helpers import MIN_FEE, fails


def test_pass_expire_without_bids(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.open_job([])
    (anyone,) = market.accounts(1)
    info = market.tc.job(job.job_id)
    job_mbr = box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len(info.spec_cid))
    market.past_bid_deadline()
    d = deltas(job.client.address, market.tc.address, anyone.address)
    res = market.tc.expire(anyone, job.job_id)
    # MBR credited to the client (pull); nobody's balance moves but the caller's fee
    assert d() == {job.client.address: 0, market.tc.address: 0, anyone.address: -MIN_FEE}
    assert market.tc.reputation(job.client.address).refundable == job_mbr  # type: ignore[union-attr]
    assert [e["event"] for e in res.events] == ["RefundCredited", "JobExpired"]
    d = deltas(job.client.address)
    market.tc.withdraw(job.client)
    assert d() == {job.client.address: job_mbr - 2 * MIN_FEE}


def test_fail_expire_rules(market: Market) -> None:
    job = market.open_job([])
    with fails("expire_after_deadline"):
        market.tc.expire(job.client, job.job_id)
    job2 = market.open_job([5_000_000])
    market.past_bid_deadline()
    (stranger,) = market.accounts(1)
    assert job2.provider is not None
    for who in (stranger, job2.provider):  # a bid, before the execution deadline
        with fails("expire_unawarded"):
            market.tc.expire(who, job2.job_id)


def test_pass_client_declines_a_floor_bid(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The client's exit from an auction it does not want to award (e.g. an attacker's bid at
    the floor that nobody can undercut): `expire` after the bid deadline. The bidder's
    collateral is credited to it, the box MBR to the client; both withdraw it exactly."""
    job = market.open_job([400_000], reserve=4_000_000, min_price=400_000)
    assert job.provider is not None
    tc = market.tc
    market.past_bid_deadline()
    box_mbr_ = 2500 + 400 * (len(job_box_name(1)) + JOB_BOX.fixed_size + len("QmSpec" + "x" * 40))
    d = deltas(job.client.address, job.provider.address, tc.address)
    tc.expire(job.client, job.job_id)
    assert not tc.job_exists(job.job_id)
    tc.withdraw(job.client)
    tc.withdraw(job.provider)
    assert d() == {
        job.client.address: box_mbr_ - 3 * MIN_FEE,
        job.provider.address: ACCOUNT_MBR - 2 * MIN_FEE,
        tc.address: -box_mbr_ - ACCOUNT_MBR,
    }
