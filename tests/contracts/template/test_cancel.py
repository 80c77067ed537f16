"""Template.cancel: the client withdraws an OPEN job nobody bid on."""

from __future__ import annotations

from mob.contracts.constants import JOB_BOX, box_mbr, job_box_name
from tests.contracts.conftest import Market
from tests.contracts.helpers import MIN_FEE, fails


def test_pass_cancel(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.open_job([])
    info = market.tc.job(job.job_id)
    job_mbr = box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len(info.spec_cid))
    d = deltas(job.client.address, market.tc.address)
    res = market.tc.cancel(job.client, job.job_id)
    assert d() == {job.client.address: job_mbr - 2 * MIN_FEE, market.tc.address: -job_mbr}
    assert not market.tc.job_exists(job.job_id)
    assert [e["event"] for e in res.events] == ["JobCancelled"]


def test_fail_cancel_before_first_bid(market: Market) -> None:
    job = market.open_job([5_000_000])
    with fails("cancel_before_first_bid"):
        market.tc.cancel(job.client, job.job_id)


def test_fail_cancel_by_client(market: Market) -> None:
    job = market.open_job([])
    (other,) = market.accounts(1)
    with fails("cancel_by_client"):
        market.tc.cancel(other, job.job_id)
