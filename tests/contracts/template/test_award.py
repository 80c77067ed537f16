"""Template.award: the client or the winner creates the Job app from the installed code."""

from __future__ import annotations

from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.template_client import CODE_CHUNK, collateral_for
from mob.contracts.constants import JOB_CODE_BOX, Status, box_mbr, job_box_name, rep_box_name
from tests.contracts.conftest import Market
from tests.contracts.helpers import (
    FRESH_TEMPLATE,
    JOB,
    MIN_FEE,
    _bare_template,
    _install_raw,
    fails,
)


def test_pass_award(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.open_job([6_000_000, 5_000_000])
    market.past_bid_deadline()
    tc = market.tc
    need = tc.award_mbr()
    d = deltas(job.client.address, tc.address)
    app_id, res = tc.award(job.client, job.job_id)
    jc = JobClient(market.algod, app_id)
    coll = collateral_for(5_000_000, 2_000)
    # the client pays the Job's creation MBR (kept by the Template) + its account min balance;
    # the winner's collateral moves from the Template to the Job
    # fees: payment 1000 + app call 3000 (itself + 2 inner txns, pooled)
    assert d() == {job.client.address: -need - 4 * MIN_FEE, tc.address: need - 100_000 - coll}
    assert jc.balance() == coll + 100_000
    st = jc.state()
    assert (st.template, st.job_id, st.client, st.provider, st.sponsor) == (
        tc.app_id,
        job.job_id,
        job.client.address,
        job.provider.address,  # type: ignore[union-attr]
        job.client.address,
    )
    assert (st.price, st.collateral, st.status, st.escrow) == (
        5_000_000,
        coll,
        Status.AWARDED,
        None,
    )
    info = tc.job(job.job_id)
    assert info.status == Status.AWARDED and info.job_app == app_id
    assert [t["type"] for t in res.inner_txns] == ["appl", "pay"]
    assert res.inner_txns[1]["amt"] == coll + 100_000
    assert all(t.get("fee", 0) == 0 for t in res.inner_txns)
    assert tc.reputation(job.client.address).refundable == 0  # type: ignore[union-attr]


def test_fail_award_after_deadline(market: Market) -> None:
    job = market.open_job([5_000_000])
    with fails("award_after_deadline"):
        market.tc.award(job.client, job.job_id)


def test_fail_award_has_bid(market: Market) -> None:
    job = market.open_job([])
    market.past_bid_deadline()
    with fails("award_has_bid"):
        market.tc.award(job.client, job.job_id)


def test_fail_award_by_party(market: Market) -> None:
    job = market.open_job([5_000_000])
    (outsider,) = market.accounts(1)
    market.past_bid_deadline()
    with fails("award_by_party"):
        market.tc.award(outsider, job.job_id)


def test_fail_double_award(market: Market) -> None:
    job = market.awarded_job()
    with fails("job_open"):
        market.tc.award(job.client, job.job_id)


def test_fail_pay_covers_job_mbr(market: Market) -> None:
    job = market.open_job([5_000_000])
    market.past_bid_deadline()
    tc = market.tc
    with fails("pay_covers_job_mbr"):
        tc.call(
            job.client,
            "award",
            [tc.payment(job.client, tc.award_mbr() - 1), job.job_id],
            inner=2,
            boxes=[job_box_name(job.job_id), rep_box_name(job.client.address)],
        )


@FRESH_TEMPLATE
def test_fail_job_code_hash(market: Market) -> None:
    """A Template whose code box is missing or incomplete (or anything but the committed Job)
    creates no Job: award refuses it, the winner's collateral stays in the Template."""
    admin, client, robot = market.accounts(3)
    tc = _bare_template(market, admin)
    # half the program only: anything but the committed code is refused
    _install_raw(market, tc, admin, 0, JOB[:CODE_CHUNK], box_mbr(JOB_CODE_BOX, len(JOB)))
    saved = market.tc
    market.tc = tc
    try:
        job = market.request(client)
        tc.bid(robot, job.job_id, 5_000_000)
        market.past_bid_deadline()
        with fails("job_code_hash"):
            tc.award(client, job.job_id)
        assert tc.job(job.job_id).status == 0 and tc.job(job.job_id).job_app == 0
    finally:
        market.tc = saved
