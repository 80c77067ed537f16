"""Template contract on the embedded localnet: request, bid, refunds, cancel, expire, award."""

from __future__ import annotations

from algosdk import transaction

from mob.contracts.clients.client_base import Signer, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.template_client import collateral_for
from mob.contracts.constants import (
    JOB_BOX,
    MAX_PRICE,
    PIONEER_BOX,
    REP_BOX,
    Status,
    box_mbr,
    job_box_name,
    pioneer_box_name,
    rep_box_name,
)
from tests.contracts.conftest import BID_WINDOW, Job, Market
from tests.contracts.helpers import MIN_FEE, fails, rejected

# -- pass paths -------------------------------------------------------------------------------


def test_pass_request_job(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    (client,) = market.accounts(1)
    tc = market.tc
    d = deltas(client.address, tc.address)
    job = market.request(client, reserve=7_000_000)
    info = tc.job(job.job_id)
    job_mbr = box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len(info.spec_cid))
    rep_mbr = box_mbr(rep_box_name(client.address), REP_BOX.fixed_size)
    pio_mbr = box_mbr(pioneer_box_name(job.cell, 0), PIONEER_BOX.fixed_size)
    mbr = job_mbr + rep_mbr + pio_mbr
    assert d() == {client.address: -mbr - 2 * MIN_FEE, tc.address: mbr}
    assert info.client == client.address and info.reserve == 7_000_000
    assert info.status == Status.OPEN and info.bid_count == 0 and info.best_bidder is None
    assert (info.step_bps, info.step_floor, info.collateral_bps) == (100, 1_000, 2_000)
    rep = tc.reputation(client.address)
    assert rep is not None and rep.refundable == 0  # the payment matched the measured MBR
    assert tc.pioneer(job.cell, 0) is None  # box exists, no pioneer yet


def test_pass_request_event(market: Market) -> None:
    (client,) = market.accounts(1)
    from mob.contracts.clients.template_client import JobRequest

    now = market.now()
    req = JobRequest(
        kind=1,
        cell=market.request(client).cell,
        spec_hash=b"\x01" * 32,
        spec_cid="QmEvent",
        reserve=1_000_000,
        bid_deadline=now + 100,
        exec_deadline=now + 200,
        review_window=50,
    )
    job_id, res = market.tc.request_job(client, req)
    (ev,) = [e for e in res.events if e["event"] == "JobRequested"]
    assert ev == {
        "event": "JobRequested",
        "job_id": job_id,
        "client": client.address,
        "kind": 1,
        "cell": req.cell,
        "spec_hash": b"\x01" * 32,
        "reserve": 1_000_000,
        "bid_deadline": now + 100,
        "exec_deadline": now + 200,
    }


def test_pass_bid_outbid_and_withdraw(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    tc = market.tc
    job = market.open_job([])
    a, b = market.accounts(2)
    rep_mbr = box_mbr(rep_box_name(a.address), REP_BOX.fixed_size)
    d = deltas(a.address, b.address, tc.address)
    res = tc.bid(a, job.job_id, 6_000_000)
    ca = collateral_for(6_000_000, 2_000)
    assert ca == 1_200_000
    assert d() == {a.address: -ca - rep_mbr - 2 * MIN_FEE, b.address: 0, tc.address: ca + rep_mbr}
    (ev,) = res.events
    assert ev["event"] == "BidPlaced" and ev["price"] == 6_000_000 and ev["collateral"] == ca
    assert ev["round"] == res.round

    d = deltas(a.address, b.address, tc.address)
    res = tc.bid(b, job.job_id, 5_000_000)
    cb = collateral_for(5_000_000, 2_000)
    # a is credited, not paid (pull over push): its balance does not move
    assert d() == {a.address: 0, b.address: -cb - rep_mbr - 2 * MIN_FEE, tc.address: cb + rep_mbr}
    assert res.events[0] == {"event": "RefundCredited", "account": a.address, "amount": ca}
    info = tc.job(job.job_id)
    assert (info.best_bidder, info.best_price, info.best_collateral, info.bid_count) == (
        b.address,
        5_000_000,
        cb,
        2,
    )
    assert tc.reputation(a.address).refundable == ca  # type: ignore[union-attr]

    d = deltas(a.address, tc.address)
    res = tc.withdraw(a)
    assert res.return_value == ca
    assert d() == {a.address: ca - 2 * MIN_FEE, tc.address: -ca}
    (pay,) = res.inner_txns
    assert pay["type"] == "pay" and pay["amt"] == ca and pay.get("fee", 0) == 0
    assert tc.reputation(a.address).refundable == 0  # type: ignore[union-attr]


def test_pass_cancel(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.open_job([])
    info = market.tc.job(job.job_id)
    job_mbr = box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len(info.spec_cid))
    d = deltas(job.client.address, market.tc.address)
    res = market.tc.cancel(job.client, job.job_id)
    assert d() == {job.client.address: job_mbr - 2 * MIN_FEE, market.tc.address: -job_mbr}
    assert not market.tc.job_exists(job.job_id)
    assert [e["event"] for e in res.events] == ["JobCancelled"]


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


# -- auction rules ----------------------------------------------------------------------------


def test_fail_bid_before_deadline(market: Market) -> None:
    job = market.open_job([])
    (a,) = market.accounts(1)
    market.past_bid_deadline()
    with fails("bid_before_deadline"):
        market.tc.bid(a, job.job_id, 1_000_000)


def test_fail_bid_step(market: Market) -> None:
    job = market.open_job([5_000_000])
    (a,) = market.accounts(1)
    # step = max(1000, 1% of 5 Algo) = 50_000
    with fails("bid_step"):
        market.tc.bid(a, job.job_id, 5_000_000 - 49_999)
    with fails("bid_step"):  # a higher bid: no underflow, the rule is named
        market.tc.bid(a, job.job_id, 5_500_000)
    market.tc.bid(a, job.job_id, 5_000_000 - 50_000)  # exactly one step is accepted


def test_fail_bid_within_reserve(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    (a,) = market.accounts(1)
    with fails("bid_within_reserve"):
        market.tc.bid(a, job.job_id, 10_000_001)  # reserve is 10 Algo


def test_fail_bid_min_price(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    (a,) = market.accounts(1)
    floor = market.tc.job(job.job_id).min_price
    for price in (0, 1, floor - 1):  # a zero or dust bid is below the job's floor
        with fails("bid_min_price"):
            market.tc.bid(a, job.job_id, price)


def test_fail_bid_not_client(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    with fails("bid_not_client"):
        market.tc.bid(job.client, job.job_id, 1_000_000)
    assert market.tc.job(job.job_id).bid_count == 1  # refused bids changed nothing


def test_fail_job_exists(market: Market) -> None:
    (a,) = market.accounts(1)
    with fails("job_exists"):
        market.tc.call(
            a, "bid", [market.tc.payment(a, 1), 999_999, 1], boxes=[job_box_name(999_999)]
        )


def _bid_with(market: Market, job_id: int, bidder, pay) -> None:  # type: ignore[no-untyped-def]
    market.tc.call(
        bidder,
        "bid",
        [pay, job_id, 1_000_000],
        boxes=[job_box_name(job_id), rep_box_name(bidder.address)],
    )


def test_fail_collateral_amount(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    (a,) = market.accounts(1)
    need = collateral_for(1_000_000, 2_000) + box_mbr(rep_box_name(a.address), REP_BOX.fixed_size)
    with fails("collateral_amount"):
        _bid_with(market, job.job_id, a, market.tc.payment(a, need - 1))


def test_fail_collateral_sender(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    a, other = market.accounts(2)
    with fails("collateral_sender"):  # someone else's payment cannot count as a's collateral
        _bid_with(market, job.job_id, a, market.tc.payment(other, 2_000_000))


def test_fail_collateral_receiver(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    a, other = market.accounts(2)
    with fails("collateral_receiver"):
        _bid_with(market, job.job_id, a, market.tc.payment(a, 2_000_000, receiver=other.address))


def test_fail_collateral_rekey_to_zero(market: Market, shared_open_job: Job) -> None:
    """A collateral payment that also rekeys the bidder (to a colluding key that then signs
    the call) is refused by the contract, not only by the protocol."""
    job = shared_open_job
    a, attacker = market.accounts(2)
    pay = transaction.PaymentTxn(
        a.address, suggested(market.algod), market.tc.address, 2_000_000, rekey_to=attacker.address
    )
    as_attacker = Signer(a.address, attacker.private_key)  # a is rekeyed once the pay applies
    with fails("collateral_rekey_to_zero"):
        _bid_with(market, job.job_id, as_attacker, twsig(pay, a))


def test_fail_collateral_close_to_zero(market: Market, shared_open_job: Job) -> None:
    job = shared_open_job
    a, attacker = market.accounts(2)
    sp = suggested(market.algod, inner=1)  # the payment pays the (fee-less) call's fee too
    pay = transaction.PaymentTxn(
        a.address, sp, market.tc.address, 2_000_000, close_remainder_to=attacker.address
    )
    with fails("collateral_close_to_zero"):
        market.tc.call(
            a,
            "bid",
            [twsig(pay, a), job.job_id, 1_000_000],
            fee=0,
            boxes=[job_box_name(job.job_id), rep_box_name(a.address)],
        )


def test_fail_one_payment_counts_once(market: Market) -> None:
    """The same payment cannot be an ABI argument of two calls: each call consumes the txn just
    before it, so a second bid in the group has no payment of its own."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    job = market.open_job([])
    (a,) = market.accounts(1)
    atc = AtomicTransactionComposer()
    pay = market.tc.payment(a, 3_000_000)
    for price in (1_000_000, 900_000):
        atc.add_method_call(
            app_id=market.tc.app_id,
            method=market.tc.prog.method("bid"),
            sender=a.address,
            sp=suggested(market.algod),
            signer=a.signer,
            method_args=[pay, job.job_id, price],
            boxes=[
                (market.tc.app_id, job_box_name(job.job_id)),
                (market.tc.app_id, rep_box_name(a.address)),
            ],
        )
    from mob.contracts.clients.client_base import execute

    with rejected(""):  # algosdk refuses to reuse the txn, or the chain refuses the group
        execute(market.algod, atc)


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


def test_fail_cancel_before_first_bid(market: Market) -> None:
    job = market.open_job([5_000_000])
    with fails("cancel_before_first_bid"):
        market.tc.cancel(job.client, job.job_id)


def test_fail_cancel_by_client(market: Market) -> None:
    job = market.open_job([])
    (other,) = market.accounts(1)
    with fails("cancel_by_client"):
        market.tc.cancel(other, job.job_id)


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


def test_fail_refund_positive(market: Market) -> None:
    job = market.open_job([5_000_000, 4_000_000])
    first = job.providers[0]
    market.tc.withdraw(first)
    with fails("refund_positive"):  # no double withdrawal
        market.tc.withdraw(first)


def _raw_request(market: Market, c, *, pay: int = 1_000_000, reserve: int = 1_000_000) -> None:  # type: ignore[no-untyped-def]
    """request_job bypassing the client-side validation (the contract must refuse alone)."""
    now = market.now()
    tc = market.tc
    tc.call(
        c,
        "request_job",
        [
            tc.payment(c, pay),
            0,
            7,
            b"\x01" * 32,
            "QmX",
            b"ABCDEFGH",
            reserve,
            1,  # min_price
            now + BID_WINDOW,
            now + 2 * BID_WINDOW,
            BID_WINDOW,
        ],
        boxes=[job_box_name(tc.job_counter() + 1), rep_box_name(c.address), pioneer_box_name(7, 0)],
    )


def test_fail_request_rules(market: Market) -> None:
    (c,) = market.accounts(1)
    now = market.now()
    with fails("reserve_range"):
        _raw_request(market, c, reserve=MAX_PRICE + 1)
    with fails("bid_window"):
        market.request(c, bid_deadline=now + 1)
    with fails("exec_window"):
        market.request(c, exec_deadline=now + BID_WINDOW - 1)
    with fails("review_window"):
        market.request(c, review_window=1)


def test_fail_pay_covers_mbr(market: Market) -> None:
    (c,) = market.accounts(1)
    with fails("pay_covers_mbr"):
        _raw_request(market, c, pay=1_000)


def test_fail_report_by_job(market: Market) -> None:
    """Only the Job app recorded at award may report a settlement (no forged reputation)."""
    job = market.awarded_job()
    with fails("report_by_job"):
        market.tc.call(
            job.client,
            "report",
            [job.job_id, int(Status.SETTLED), 5, 0],
            boxes=[job_box_name(job.job_id)],
        )


def test_fail_admin_only(market: Market) -> None:
    (mallory,) = market.accounts(1)
    with fails("admin_only"):
        market.tc.set_params(mallory, market.tc.params())
    with fails("admin_only"):
        market.tc.call(mallory, "set_admin", [mallory.address])


def test_pass_set_params_keeps_live_auction(market: Market) -> None:
    job = market.open_job([])
    from tests.contracts.conftest import PARAMS

    market.tc.set_params(market.admin, PARAMS.model_copy(update={"collateral_bps": 5_000}))
    try:
        assert market.tc.job(job.job_id).collateral_bps == 2_000  # snapshotted at request
    finally:
        market.tc.set_params(market.admin, PARAMS)


def test_fail_param_bps(market: Market) -> None:
    from tests.contracts.conftest import PARAMS

    args = PARAMS.args()
    args[2] = 10_001
    with fails("param_bps"):
        market.tc.call(market.admin, "set_params", args)


def test_fail_no_update_no_delete(market: Market) -> None:
    tc = market.tc
    with fails("no_update"):
        _bare(market, transaction.OnComplete.UpdateApplicationOC)
    with fails("no_delete"):
        _bare(market, transaction.OnComplete.DeleteApplicationOC)
    assert tc.balance() > 0


def _bare(market: Market, oc: transaction.OnComplete) -> None:
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute

    prog = market.tc.prog
    if oc == transaction.OnComplete.UpdateApplicationOC:
        txn: transaction.Transaction = transaction.ApplicationUpdateTxn(
            market.admin.address,
            suggested(market.algod),
            market.tc.app_id,
            prog.approval,
            prog.clear,
        )
    else:
        txn = transaction.ApplicationDeleteTxn(
            market.admin.address, suggested(market.algod), market.tc.app_id
        )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, market.admin))
    execute(market.algod, atc)


def test_fail_fee_drain_inner(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """An inner payment never spends the app's Algos on fees: a caller paying only its own
    fee is refused by the protocol and the Template's balance does not move."""
    job = market.open_job([5_000_000, 4_000_000])
    first = job.providers[0]
    d = deltas(market.tc.address, first.address)
    with rejected("fee"):
        market.tc.call(first, "withdraw", [], fee=MIN_FEE, boxes=[rep_box_name(first.address)])
    assert d() == {market.tc.address: 0, first.address: 0}


def test_fail_fee_bound(market: Market) -> None:
    """A mis-built call cannot burn the caller's Algos on a huge fee."""
    (a,) = market.accounts(1)
    with fails("fee_bound"):
        market.tc.call(a, "withdraw", [], fee=17 * MIN_FEE, boxes=[rep_box_name(a.address)])


def test_fail_call_rekey_to_zero(market: Market) -> None:
    """The app call itself may not rekey its sender (e.g. a client tricked into signing)."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute

    job = market.open_job([5_000_000, 4_000_000])
    first, attacker = job.providers[0], market.accounts(1)[0]
    sp = suggested(market.algod, inner=1)
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=market.tc.app_id,
        method=market.tc.prog.method("withdraw"),
        sender=first.address,
        sp=sp,
        signer=first.signer,
        method_args=[],
        boxes=[(market.tc.app_id, rep_box_name(first.address))],
        rekey_to=attacker.address,
    )
    with fails("call_rekey_to_zero"):
        execute(market.algod, atc)


def test_fail_opt_in_and_close_out_have_no_route(market: Market) -> None:
    """No local state: OptIn / CloseOut calls find no route in the ABI router and are refused
    (`err`), for the Template and for a Job."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute

    (a,) = market.accounts(1)
    job = market.awarded_job()
    assert job.app is not None
    for app_id in (market.tc.app_id, job.app.app_id):
        for make in (transaction.ApplicationOptInTxn, transaction.ApplicationCloseOutTxn):
            atc = AtomicTransactionComposer()
            atc.add_transaction(twsig(make(a.address, suggested(market.algod), app_id), a))
            with rejected(""):
                execute(market.algod, atc)
    assert market.algod.account_info(a.address)["apps-local-state"] == []  # type: ignore[index, call-overload]
