"""Template.bid: descending bids with collateral, the previous best bidder credited (pull).

Issue 12, finding 3 (medium) and 4b (low): a 1 µAlgo bid (1 µAlgo collateral) refused every
honest bid by `bid_step` and closed `cancel` and `expire`; a winner whose collateral was below
the 0.1 Algo minimum balance could close its account so the LAPSED payment failed.

Now a job has a floor `min_price` (request argument, `0 < min_price <= reserve`, default
reserve / 20 in the client), bids below it are refused (`bid_min_price`), collateral is
max(ceil(price x ratio), Global.min_balance) - a payment of it always succeeds, even to a closed
account - and the client may decline every bid after the bid deadline (`expire`)."""

from __future__ import annotations

from algosdk import transaction

from mob.contracts.clients.client_base import Signer, suggested, twsig
from mob.contracts.clients.template_client import ACCOUNT_MBR, JobRequest, collateral_for
from mob.contracts.constants import REP_BOX, box_mbr, job_box_name, rep_box_name
from tests.contracts.conftest import PARAMS, Job, Market, fresh_cell
from tests.contracts.helpers import MIN_FEE, fails, rejected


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


def test_pass_min_price_default_and_exact_floor(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The client's default floor is reserve / 20; a bid exactly at it is accepted with the
    collateral max(ceil(price x ratio), min balance) = the 0.1 Algo minimum balance here."""
    req = JobRequest(
        kind=0,
        cell=fresh_cell(),
        spec_hash=bytes(32).replace(b"\x00", b"\x01"),
        spec_cid="QmX",
        reserve=4_000_000,
        bid_deadline=1,
        exec_deadline=2,
        review_window=1,
    )
    assert req.min_price == 200_000
    job = market.open_job([], reserve=4_000_000, min_price=400_000)
    assert market.tc.job(job.job_id).min_price == 400_000
    (robot,) = market.accounts(1)
    with fails("bid_min_price"):  # the dust bid of the audit
        market.tc.bid(robot, job.job_id, 1)
    with fails("bid_min_price"):
        market.tc.bid(robot, job.job_id, 399_999)
    need = collateral_for(400_000, PARAMS.collateral_bps)
    assert need == ACCOUNT_MBR  # 20 % of 0.4 Algo = 0.08 Algo < 0.1 Algo
    rep_mbr = market.tc.rep_mbr_if_missing(robot.address)
    d = deltas(robot.address, market.tc.address)
    market.tc.bid(robot, job.job_id, 400_000)
    assert d() == {
        robot.address: -(need + rep_mbr) - 2 * MIN_FEE,
        market.tc.address: need + rep_mbr,
    }
    info = market.tc.job(job.job_id)
    assert (info.best_bidder, info.best_price, info.best_collateral) == (
        robot.address,
        400_000,
        ACCOUNT_MBR,
    )


def test_fail_collateral_amount_below_min_balance(market: Market) -> None:
    """ceil(price x ratio) alone (0.08 Algo) is not enough any more: the collateral is at
    least the protocol minimum balance, read on chain (Global.min_balance)."""
    job = market.open_job([], reserve=4_000_000, min_price=400_000)
    (robot,) = market.accounts(1)
    market.tc.bid(robot, job.job_id, 3_000_000)  # rep box exists now
    tc = market.tc
    with fails("collateral_amount"):
        tc.call(
            robot,
            "bid",
            [tc.payment(robot, 80_000), job.job_id, 400_000],
            boxes=[job_box_name(job.job_id), rep_box_name(robot.address)],
        )


def test_fail_bid_not_excluded(market: Market) -> None:
    """A re-auction refuses the robots that failed the task before (`request_job(excluded)`):
    each of the four slots is checked, and the refused bidder pays nothing."""
    tc = market.tc
    bad = market.accounts(4)
    job = market.request(market.accounts(1)[0], excluded=tuple(b.address for b in bad))
    assert tc.job(job.job_id).excluded == tuple(b.address for b in bad)
    for who in bad:
        with fails("bid_not_excluded"):
            tc.bid(who, job.job_id, 5_000_000)
    assert tc.job(job.job_id).bid_count == 0


def test_pass_bid_beside_an_exclusion(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """An excluded robot changes nothing for the others: same collateral, same balances."""
    tc = market.tc
    bad, good = market.accounts(2)
    job = market.request(market.accounts(1)[0], excluded=(bad.address,))
    info = tc.job(job.job_id)
    assert info.excluded == (bad.address,)
    rep_mbr = box_mbr(rep_box_name(good.address), REP_BOX.fixed_size)
    d = deltas(good.address, tc.address)
    tc.bid(good, job.job_id, 6_000_000)
    c = collateral_for(6_000_000, 2_000)
    assert d() == {good.address: -c - rep_mbr - 2 * MIN_FEE, tc.address: c + rep_mbr}
    info = tc.job(job.job_id)
    assert (info.best_bidder, info.best_price, info.bid_count) == (good.address, 6_000_000, 1)


def test_fail_bid_by_invited(market: Market) -> None:
    """A sub-job names the robot whose quote it was priced on (`request_job(invited)`): any
    other bidder is refused and pays nothing, the invited one bids as usual."""
    tc = market.tc
    client, invited, other = market.accounts(3)
    job = market.request(client, invited=invited.address)
    assert tc.job(job.job_id).invited == invited.address
    with fails("bid_by_invited"):
        tc.bid(other, job.job_id, 5_000_000)
    assert tc.job(job.job_id).bid_count == 0
    tc.bid(invited, job.job_id, 5_000_000)
    info = tc.job(job.job_id)
    assert (info.best_bidder, info.bid_count) == (invited.address, 1)


def test_pass_bid_on_an_invitation(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The invited robot's bid takes the same collateral and MBR as an open auction's, and an
    open job (no invitation) reads back `invited=None`."""
    tc = market.tc
    client, invited = market.accounts(2)
    assert tc.job(market.request(client).job_id).invited is None
    job = market.request(client, invited=invited.address)
    rep_mbr = box_mbr(rep_box_name(invited.address), REP_BOX.fixed_size)
    d = deltas(invited.address, tc.address)
    tc.bid(invited, job.job_id, 6_000_000)
    c = collateral_for(6_000_000, 2_000)
    assert d() == {invited.address: -c - rep_mbr - 2 * MIN_FEE, tc.address: c + rep_mbr}
