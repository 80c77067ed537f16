"""The ABI router: transaction arguments of the wrong type and OnComplete actions without a route
are refused before any method body runs."""

from __future__ import annotations

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import execute, map_error, suggested, twsig
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import job_box_name, rep_box_name
from mob.contracts.errors import RuleViolation, TransactionRejected
from tests.contracts.conftest import Job, Market, fresh_cell
from tests.contracts.helpers import _axfer, _pay, _request_args, rejected


def test_fail_opt_in_and_close_out_have_no_route(market: Market) -> None:
    """No local state: OptIn / CloseOut calls find no route in the ABI router and are refused
    (`err`), for the Template and for a Job."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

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


def _send_swapped(
    market: Market, atc: AtomicTransactionComposer, index: int, tws: TransactionWithSigner
) -> None:
    """Send `atc`'s group with transaction `index` replaced (algosdk refuses a transaction
    argument of the wrong type, the chain is asked anyway)."""
    group = atc.build_group()
    txns = [t.txn for t in group]
    signers = [t.signer for t in group]
    txns[index], signers[index] = tws.txn, tws.signer
    for t in txns:
        t.group = None
    transaction.assign_group_id(txns)
    signed = [s.sign_transactions([t], [0])[0] for t, s in zip(txns, signers, strict=True)]
    try:
        txid = market.algod.send_transactions(signed)
        transaction.wait_for_confirmation(market.algod, txid, 10)
    except AlgodHTTPError as exc:
        raise map_error(market.algod, exc, {}) from exc


@pytest.mark.parametrize("method", ["request_job", "bid", "prepare_delivery"])
def test_router_checks_txn_argument_type(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    """An asset transfer in place of the payment argument is refused by the router's own
    (unnamed) type assert before the method body runs, so `pay_type`, `collateral_type` and
    `mbr_type` can never fire (exempt in test_rule_coverage)."""
    tc = market.tc
    who = market.accounts(1)[0]
    if method == "request_job":
        atc = AtomicTransactionComposer()
        tc_args = _request_args(market, tc.payment(who, 1_000_000))
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("request_job"),
            sender=who.address,
            sp=suggested(market.algod),
            signer=who.signer,
            method_args=tc_args,
            boxes=[(tc.app_id, job_box_name(tc.job_counter() + 1))],
        )
    elif method == "bid":
        job: Job = request.getfixturevalue("award_ready")
        atc = AtomicTransactionComposer()
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("bid"),
            sender=who.address,
            sp=suggested(market.algod),
            signer=who.signer,
            method_args=[tc.payment(who, 2_000_000), job.job_id, 1_000_000],
            boxes=[(tc.app_id, job_box_name(job.job_id)), (tc.app_id, rep_box_name(who.address))],
        )
    else:
        job = request.getfixturevalue("shared_funded_job")
        jc = job.app
        assert jc is not None and job.provider is not None
        who = job.provider
        atc = AtomicTransactionComposer()
        nft = market.mint(who, job.cell)
        pay = _pay(market, who, jc.address, ASSET_OPTIN_MBR)
        jc.add_call(atc, who, "prepare_delivery", [pay, nft], inner=1)
    # the same position, an asset transfer (the caller's opt-in to some asset) instead
    asset = market.mint(who, fresh_cell())
    with pytest.raises(TransactionRejected) as info:
        _send_swapped(market, atc, 0, _axfer(market, who, who.address, 0, asset))
    assert not isinstance(info.value, RuleViolation), info.value
    assert "assert failed" in info.value.message
