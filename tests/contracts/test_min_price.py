"""Issue 12, finding 3 (medium) and 4b (low): a 1 µAlgo bid (1 µAlgo collateral) refused every
honest bid by `bid_step` and closed `cancel` and `expire`; a winner whose collateral was below
the 0.1 Algo minimum balance could close its account so the LAPSED payment failed.

Now a job has a floor `min_price` (request argument, `0 < min_price <= reserve`, default
reserve / 20 in the client), bids below it are refused (`bid_min_price`), collateral is
max(ceil(price x ratio), Global.min_balance) - a payment of it always succeeds, even to a closed
account - and the client may decline every bid after the bid deadline (`expire`)."""

from __future__ import annotations

import hashlib
from typing import Any

from algosdk import abi, transaction

from mob.contracts.clients.client_base import Signer, suggested
from mob.contracts.clients.nft import cell_unit_name
from mob.contracts.clients.template_client import ACCOUNT_MBR, JobRequest, collateral_for
from mob.contracts.constants import JOB_BOX, job_box_name, pioneer_box_name, rep_box_name
from tests.contracts.conftest import BID_WINDOW, EXEC_WINDOW, PARAMS, REVIEW, Market, fresh_cell
from tests.contracts.helpers import MIN_FEE, fails


def _raw_request(market: Market, who: Signer, **over: Any) -> None:
    """request_job built by hand (the client's JobRequest refuses these values itself)."""
    tc = market.tc
    now = market.now()
    cell = fresh_cell()
    u64 = abi.UintType(64)
    fields: dict[str, Any] = {
        "kind": 0,
        "cell": cell,
        "reserve": 10_000_000,
        "min_price": 500_000,
    }
    fields.update(over)
    args = [
        u64.encode(fields["kind"]),
        u64.encode(cell),
        hashlib.sha256(b"spec").digest(),
        abi.StringType().encode("QmSpec" + "x" * 40),
        cell_unit_name(cell).encode().ljust(8, b"\x00"),
        u64.encode(fields["reserve"]),
        u64.encode(fields["min_price"]),
        u64.encode(now + BID_WINDOW),
        u64.encode(now + BID_WINDOW + EXEC_WINDOW),
        u64.encode(REVIEW),
    ]
    sp = suggested(market.algod)
    first = tc.job_counter() + 1
    txns = [
        transaction.PaymentTxn(who.address, sp, tc.address, 1_000_000),
        transaction.ApplicationCallTxn(
            who.address,
            sp,
            tc.app_id,
            transaction.OnComplete.NoOpOC,
            app_args=[tc.prog.method("request_job").get_selector(), *args],
            boxes=[
                (0, job_box_name(first)),
                (0, rep_box_name(who.address)),
                (0, pioneer_box_name(cell, 0)),
            ],
        ),
    ]
    transaction.assign_group_id(txns)
    from algosdk.error import AlgodHTTPError

    from mob.contracts.clients.client_base import map_error

    try:
        txid = market.algod.send_transactions([t.sign(who.private_key) for t in txns])  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(market.algod, txid, 4)
    except AlgodHTTPError as exc:
        raise map_error(market.algod, exc, {"x": tc.app_id}) from exc


def test_fail_min_price_range(market: Market) -> None:
    """No floor (0: the dust bid again) or a floor above the reserve (no bid possible)."""
    (c,) = market.accounts(1)
    counter = market.tc.job_counter()
    for min_price in (0, 10_000_001):
        with fails("min_price_range"):
            _raw_request(market, c, min_price=min_price)
    assert market.tc.job_counter() == counter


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
