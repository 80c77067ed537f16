"""Job.fund: the client funds a fresh escrow and rekeys it to the Job in the same group.

Job.fund after the re-audit of issue 12: the escrow is checked *before* it is rekeyed (own key,
so never an application account) and the execution window starts when the job is funded.

Group: [pay client->escrow, appl fund(), pay escrow->escrow 0 rekey_to=Job].
Should fail if: no rekey payment follows the call (`rekey_in_group`); the escrow is already
rekeyed or is an app account (`escrow_own_key`)."""

from __future__ import annotations

from typing import Any

import pytest
from algosdk import encoding, transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import Status
from mob.contracts.tools.build import assemble
from tests.contracts.conftest import EXEC_WINDOW, LONG, Job, Market
from tests.contracts.helpers import MBR, MIN_FEE, _atc, _parts, _pay, fails, rejected


@pytest.fixture(scope="module")
def awarded(market: Market) -> Job:
    """AWARDED, 10-day execution window: refused fund groups."""
    return market.awarded_job(exec_window=LONG)


def _fund_with_rekey(market: Market, job: Job, rekey_of: Any) -> None:
    """[pay client->escrow, appl fund(), rekey txn built by `rekey_of(escrow)`]."""
    jc = job.app
    assert jc is not None
    st = jc.state()
    escrow = market.empty_account()
    fund = _pay(market, job.client, escrow.address, st.price + 3 * ASSET_OPTIN_MBR)
    rekey = twsig(rekey_of(escrow), escrow)
    atc = _atc(fund)
    jc.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    atc.add_transaction(rekey)
    try:
        execute(market.algod, atc)
    finally:
        assert jc.state().status == st.status and jc.state().escrow == st.escrow


def test_fail_fund_status_awarded(market: Market, shared_funded_job: Job) -> None:
    """A second fund cannot swap the escrow the Job holds the key of."""
    jc = shared_funded_job.app
    assert jc is not None
    with fails("fund_status_awarded"):
        jc.fund(shared_funded_job.client, market.empty_account())
    assert jc.state().escrow == shared_funded_job.escrow.address  # type: ignore[union-attr]


def test_fail_rekey_self_payment(market: Market, awarded: Job, mallory: Signer) -> None:
    """The rekey transaction may not pay out of the escrow (here 1 Algo to mallory)."""
    sp = suggested(market.algod)
    jc = awarded.app
    assert jc is not None
    with fails("rekey_self_payment"):
        _fund_with_rekey(
            market,
            awarded,
            lambda e: transaction.PaymentTxn(
                e.address, sp, mallory.address, 1_000_000, rekey_to=jc.address
            ),
        )


def test_fail_rekey_amount_zero(market: Market, awarded: Job) -> None:
    sp = suggested(market.algod)
    jc = awarded.app
    assert jc is not None
    with fails("rekey_amount_zero"):
        _fund_with_rekey(
            market,
            awarded,
            lambda e: transaction.PaymentTxn(e.address, sp, e.address, 1, rekey_to=jc.address),
        )


def test_pass_fund(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.empty_account()
    d = deltas(job.client.address)
    res = job.app.fund(job.client, escrow)
    st = job.app.state()
    amount = st.price + MBR + MIN_FEE
    assert d() == {job.client.address: -amount - 2 * MIN_FEE}
    assert market.balance(escrow.address) == st.price + MBR  # the rekey txn paid its fee
    info = market.algod.account_info(escrow.address)
    assert info["auth-addr"] == job.app.address  # type: ignore[index, call-overload]
    assert st.status == Status.FUNDED and st.escrow == escrow.address
    assert res.events == [
        {
            "event": "Funded",
            "job_id": job.job_id,
            "escrow": escrow.address,
            "amount": st.price + MBR,
        }
    ]


def test_fail_fund_by_client(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None and job.provider is not None
    with fails("fund_by_client"):
        job.app.fund(job.provider, market.empty_account())


def _fund_raw(market: Market, job: Job, escrow: Signer, rekey: transaction.Transaction) -> None:
    assert job.app is not None
    sp = suggested(market.algod)
    st = job.app.state()
    atc = AtomicTransactionComposer()
    atc.add_transaction(
        twsig(
            transaction.PaymentTxn(job.client.address, sp, escrow.address, st.price + 2 * MBR),
            job.client,
        )
    )
    job.app.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    atc.add_transaction(twsig(rekey, escrow))  # the rekey follows the call (checked before it)
    execute(market.algod, atc)


def test_fail_rekey_to_app(market: Market) -> None:
    """The escrow must be rekeyed to the Job, not to an attacker (or anyone else)."""
    job = market.awarded_job()
    escrow = market.empty_account()
    (attacker,) = market.accounts(1)
    rekey = transaction.PaymentTxn(
        escrow.address, suggested(market.algod), escrow.address, 0, rekey_to=attacker.address
    )
    with fails("rekey_to_app"):
        _fund_raw(market, job, escrow, rekey)


def test_fail_rekey_close_to_zero(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.empty_account()
    (attacker,) = market.accounts(1)
    rekey = transaction.PaymentTxn(
        escrow.address,
        suggested(market.algod),
        escrow.address,
        0,
        close_remainder_to=attacker.address,
        rekey_to=job.app.address,
    )
    with fails("rekey_close_to_zero"):
        _fund_raw(market, job, escrow, rekey)


def test_fail_escrow_balance(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    with fails("escrow_balance"):
        job.app.fund(job.client, market.empty_account(), amount=job.app.state().price)


def test_fail_escrow_fresh(market: Market) -> None:
    """The client's own account cannot be the escrow (its other holdings are not escrow)."""
    job = market.awarded_job()
    assert job.app is not None
    rekey = transaction.PaymentTxn(
        job.client.address, suggested(market.algod), job.client.address, 0, rekey_to=job.app.address
    )
    atc = AtomicTransactionComposer()
    job.app.add_call(atc, job.client, "fund", [], accounts=[job.client.address])
    atc.add_transaction(twsig(rekey, job.client))
    with fails("escrow_fresh"):
        execute(market.algod, atc)
    assert job.app.state().status == Status.AWARDED


def test_fail_escrow_cannot_be_moved_by_old_key(market: Market) -> None:
    """After funding, the client's key no longer controls the escrow: no attacker (nor the
    client) can drain, rekey or close it."""
    job = market.funded_job()
    escrow = _parts(job)[3]
    (attacker,) = market.accounts(1)
    sp = suggested(market.algod)
    for txn in (
        transaction.PaymentTxn(escrow.address, sp, attacker.address, 1_000),
        transaction.PaymentTxn(escrow.address, sp, escrow.address, 0, rekey_to=attacker.address),
        transaction.PaymentTxn(
            escrow.address, sp, attacker.address, 0, close_remainder_to=attacker.address
        ),
    ):
        atc = AtomicTransactionComposer()
        atc.add_transaction(twsig(txn, escrow))
        with rejected("authorized"):
            execute(market.algod, atc)
    assert market.balance(escrow.address) == job.app.state().price + MBR  # type: ignore[union-attr]


def test_fail_app_account_cannot_be_signed(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    (attacker,) = market.accounts(1)
    sp = suggested(market.algod)
    txn = transaction.PaymentTxn(
        job.app.address, sp, attacker.address, 0, close_remainder_to=attacker.address
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, attacker))
    with rejected(""):
        execute(market.algod, atc)
    assert job.app.balance() > 0


def test_fail_escrow_plain(market: Market) -> None:
    """An escrow holding an asset opt-in could not be closed at settlement: refused."""
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.accounts(1)[0]
    asset = market.mint(job.client, job.cell)
    optin = transaction.AssetTransferTxn(
        escrow.address, suggested(market.algod), escrow.address, 0, asset
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(optin, escrow))
    execute(market.algod, atc)
    with fails("escrow_plain"):
        job.app.fund(job.client, escrow)
    assert job.app.state().status == Status.AWARDED


def test_fail_fund_before_deadline(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    market.ln.advance_time(EXEC_WINDOW + 5)
    with fails("fund_before_deadline"):
        job.app.fund(job.client, market.empty_account())


# An app whose account can be handed to a key: `rekey <addr>` rekeys the app's own account to
# <addr> by an inner payment, `box <name> <size>` creates a box (its MBR is charged to the app
# account - an escrow that is an app account could raise its own min balance after delivery).
ATTACKER_TEAL = """#pragma version 8
txn ApplicationID
bz ok
txn OnCompletion
int DeleteApplication
==
bnz ok
txna ApplicationArgs 0
byte "rekey"
==
bnz rekey
txna ApplicationArgs 0
byte "box"
==
bnz box
err
rekey:
itxn_begin
int pay
itxn_field TypeEnum
global CurrentApplicationAddress
itxn_field Receiver
int 0
itxn_field Amount
txna ApplicationArgs 1
itxn_field RekeyTo
int 0
itxn_field Fee
itxn_submit
b ok
box:
txna ApplicationArgs 1
txna ApplicationArgs 2
btoi
box_create
pop
ok:
int 1
return
"""


CLEAR_TEAL = "#pragma version 8\nint 1\nreturn\n"


def _send(market: Market, txn: transaction.Transaction, who: Signer) -> dict[str, Any]:
    txid = market.algod.send_transaction(txn.sign(who.private_key))  # type: ignore[no-untyped-call]
    return dict(transaction.wait_for_confirmation(market.algod, txid, 10))


def _attacker_app(market: Market, owner: Signer) -> tuple[int, str]:
    sp = suggested(market.algod)
    create = transaction.ApplicationCreateTxn(
        owner.address,
        sp,
        transaction.OnComplete.NoOpOC,
        assemble(ATTACKER_TEAL).program,
        assemble(CLEAR_TEAL).program,
        transaction.StateSchema(0, 0),
        transaction.StateSchema(0, 0),
    )
    app_id = int(_send(market, create, owner)["application-index"])
    return app_id, str(encoding.encode_address(encoding.checksum(b"appID" + app_id.to_bytes(8))))


def _unchanged(job: Job, before: Any) -> None:
    assert job.app is not None
    st = job.app.state()
    assert st.status == Status.AWARDED == before.status and st.escrow == before.escrow


def test_fail_rekey_in_group_missing(market: Market) -> None:
    """fund alone (no rekey after it) would take an escrow the Job can never move."""
    job = market.awarded_job()
    jc = job.app
    assert jc is not None
    st = jc.state()
    escrow = market.empty_account()
    sp = suggested(market.algod)
    atc = AtomicTransactionComposer()
    atc.add_transaction(
        twsig(
            transaction.PaymentTxn(job.client.address, sp, escrow.address, st.price + MBR),
            job.client,
        )
    )
    jc.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    with fails("rekey_in_group"):
        execute(market.algod, atc)
    _unchanged(job, st)


def test_fail_rekey_in_group_not_a_payment(market: Market) -> None:
    """The transaction after fund must be the escrow's rekey payment, not e.g. an app call."""
    job = market.awarded_job()
    jc = job.app
    assert jc is not None
    st = jc.state()
    escrow = market.empty_account()
    sp = suggested(market.algod)
    atc = AtomicTransactionComposer()
    atc.add_transaction(
        twsig(
            transaction.PaymentTxn(job.client.address, sp, escrow.address, st.price + 2 * MBR),
            job.client,
        )
    )
    jc.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    noop = transaction.ApplicationNoOpTxn(escrow.address, sp, market.tc.app_id, note=b"x")
    atc.add_transaction(twsig(noop, escrow))
    with fails("rekey_in_group"):
        execute(market.algod, atc)
    _unchanged(job, st)


def test_fail_escrow_own_key_app_account(market: Market) -> None:
    """Re-audit F1: the client's own app account, rekeyed to the client's key, as the escrow.
    It could create a box after delivery (no escrow signature needed), raising its min balance
    so that the escrow's final close - and with it every settlement - fails for good."""
    job = market.awarded_job()
    jc = job.app
    assert jc is not None
    st = jc.state()
    client = job.client
    app_id, app_address = _attacker_app(market, client)
    sp = suggested(market.algod)
    _send(
        market,
        transaction.PaymentTxn(client.address, sp, app_address, st.price + MBR + MIN_FEE),
        client,
    )
    sp.fee, sp.flat_fee = 2 * MIN_FEE, True
    rekey_app = transaction.ApplicationNoOpTxn(
        client.address,
        sp,
        app_id,
        app_args=[b"rekey", encoding.decode_address(client.address)],
    )
    _send(market, rekey_app, client)
    info = market.algod.account_info(app_address)
    assert info["auth-addr"] == client.address  # type: ignore[index, call-overload]
    atc = AtomicTransactionComposer()
    jc.add_fund(atc, client, Signer(app_address, client.private_key), st, amount=0)
    with fails("escrow_own_key"):
        execute(market.algod, atc)
    _unchanged(job, st)


def test_fail_escrow_own_key_rekeyed_account(market: Market) -> None:
    """An ordinary account already rekeyed (here to the client) is refused too: only an
    account that signs with its own key is checked plain before the Job takes it over."""
    job = market.awarded_job()
    jc = job.app
    assert jc is not None
    st = jc.state()
    (escrow,) = market.accounts(1, st.price + 3 * MBR)
    sp = suggested(market.algod)
    _send(
        market,
        transaction.PaymentTxn(escrow.address, sp, escrow.address, 0, rekey_to=job.client.address),
        escrow,
    )
    atc = AtomicTransactionComposer()
    jc.add_fund(atc, job.client, Signer(escrow.address, job.client.private_key), st, amount=0)
    with fails("escrow_own_key"):
        execute(market.algod, atc)
    _unchanged(job, st)


def test_pass_fund_late_restarts_execution_window(market: Market) -> None:
    """Re-audit F2: a client that funds seconds before the requested execution deadline does
    not leave the provider without time: the window it bid for starts at funding. The
    funding deadline stays the requested one (after it an unfunded job lapses)."""
    job = market.awarded_job()
    jc = job.app
    assert jc is not None and job.provider is not None
    st = jc.state()
    box = market.tc.job(job.job_id)
    window = box.exec_deadline - box.bid_deadline
    assert st.exec_deadline == box.exec_deadline and window == EXEC_WINDOW
    market.ln.advance_time(st.exec_deadline - market.now() - 3)
    res = jc.fund(job.client, market.empty_account())
    funded = jc.state()
    # the contract's clock is the previous block's timestamp (`global LatestTimestamp`)
    prev = market.algod.block_info(res.round - 1)["block"]["ts"]  # type: ignore[index, call-overload]
    assert funded.status == Status.FUNDED
    assert funded.exec_deadline == prev + window > box.exec_deadline
    market.ln.advance_time(5)  # past the requested deadline, inside the restarted window
    nft = market.mint(job.provider, job.cell)
    jc.deliver(job.provider, nft)
    assert jc.state().status == Status.DELIVERED
