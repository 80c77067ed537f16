"""The incoming-payment rules (`pay_*`) of every Template method that takes a payment
(request_job, award, prepare_listing, buy), parametrized by method."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner

from mob.contracts.clients.client_base import Signer, execute, suggested
from mob.contracts.constants import (
    Status,
    job_box_name,
    listing_box_name,
    pioneer_box_name,
    rep_box_name,
)
from tests.contracts.conftest import LIST_PRICE, Job, Market
from tests.contracts.helpers import (
    MIN_FEE,
    _add_list_nft,
    _add_prepare_listing,
    _as,
    _axfer,
    _lmbr,
    _pay,
    _request,
    fails,
)

PAY_METHODS = ["request_job", "award", "prepare_listing", "buy"]


@dataclass
class PayAttack:
    """A bad payment: `caller` signs the app call(s) after it; `zero_fees` when the payment
    pays the whole group's fee (its sender closes)."""

    pay: TransactionWithSigner
    caller: Signer
    zero_fees: bool = False


def _bad_pay(
    market: Market, variant: str, who: Signer, app: str, amount: int, group_fee: int, m: Signer
) -> PayAttack:
    if variant == "receiver":  # paid to someone else: counted, never received
        return PayAttack(_pay(market, who, m.address, amount), who)
    if variant == "sender":  # someone else's payment counted as the caller's
        return PayAttack(_pay(market, m, app, amount), who)
    if variant == "rekey":  # the payment also hands the caller's account to mallory
        return PayAttack(_pay(market, who, app, amount, rekey_to=m.address), _as(who, m))
    assert variant == "close"  # the payment also sends the caller's remainder to mallory
    pay = _pay(market, who, app, amount, close_remainder_to=m.address, fee=group_fee)
    return PayAttack(pay, who, zero_fees=True)


def _pay_attack(market: Market, request: pytest.FixtureRequest, method: str, variant: str) -> None:
    """Send `method`'s honest group with the payment replaced by the `variant` attack, and
    check that nothing changed."""
    tc, m = market.tc, request.getfixturevalue("mallory")
    if method == "request_job":
        (who,) = market.accounts(1)
        a = _bad_pay(market, variant, who, tc.address, 1_000_000, 2 * MIN_FEE, m)
        _request(market, a.caller, a.pay, fee=0 if a.zero_fees else None)
    elif method == "award":
        job: Job = request.getfixturevalue("award_ready")
        who = job.client
        a = _bad_pay(market, variant, who, tc.address, tc.award_mbr(), 4 * MIN_FEE, m)
        try:
            tc.call(
                a.caller,
                "award",
                [a.pay, job.job_id],
                inner=2,
                boxes=[job_box_name(job.job_id), rep_box_name(who.address)],
                fee=0 if a.zero_fees else None,
            )
        finally:
            assert tc.job(job.job_id).status == Status.OPEN
    elif method == "prepare_listing":
        job = request.getfixturevalue("settled_b")
        # an account holding an asset cannot close (protocol): the closing payment comes
        # from one without the NFT, and the payment rule refuses it before the owner rule
        who = market.accounts(1)[0] if variant == "close" else job.client
        a = _bad_pay(market, variant, who, tc.address, _lmbr(), 5 * MIN_FEE, m)
        atc = AtomicTransactionComposer()
        _add_prepare_listing(market, atc, a.caller, job, a.pay, fee=0 if a.zero_fees else None)
        xfer = _axfer(market, a.caller, tc.address, 1, job.nft)
        _add_list_nft(market, atc, a.caller, xfer, fee=0 if a.zero_fees else None)
        before = tc.listing(job.nft)
        try:
            execute(market.algod, atc)
        finally:
            assert tc.listing(job.nft) == before
    else:
        assert method == "buy"
        job = request.getfixturevalue("listed_b")
        (who,) = market.accounts(1)
        a = _bad_pay(market, variant, who, tc.address, LIST_PRICE, 4 * MIN_FEE, m)
        atc = AtomicTransactionComposer()
        if not a.zero_fees:  # an opted-in account cannot close: the attack skips the opt-in
            atc.add_transaction(_axfer(market, who, who.address, 0, job.nft))
        sp = suggested(market.algod, 0 if a.zero_fees else 2)
        if a.zero_fees:
            sp.fee = 0  # type: ignore[assignment]
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("buy"),
            sender=who.address,
            sp=sp,
            signer=a.caller.signer,
            method_args=[a.pay, job.nft, job.client.address],
            boxes=[
                (tc.app_id, listing_box_name(job.nft)),
                (tc.app_id, pioneer_box_name(job.cell, 0)),
                (tc.app_id, rep_box_name(job.provider.address)),  # type: ignore[union-attr]
            ],
        )
        try:
            execute(market.algod, atc)
        finally:
            listing = tc.listing(job.nft)
            assert listing is not None and listing.active and listing.seller == job.client.address
            assert market.asset_amount(tc.address, job.nft) == 1


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_receiver(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("pay_receiver"):
        _pay_attack(market, request, method, "receiver")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_sender(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("pay_sender"):
        _pay_attack(market, request, method, "sender")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_rekey_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("pay_rekey_to_zero"):
        _pay_attack(market, request, method, "rekey")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_close_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("pay_close_to_zero"):
        _pay_attack(market, request, method, "close")
