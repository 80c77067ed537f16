"""Assertion helpers of the contract tests, and the group builders and job walkers the
per-method test modules share."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import Signer, execute, program, suggested, twsig
from mob.contracts.clients.job_client import INNER, JobClient
from mob.contracts.clients.nft import cell_unit_name
from mob.contracts.clients.template_client import ACCOUNT_MBR, ASSET_OPTIN_MBR, TemplateClient
from mob.contracts.constants import (
    EXCLUDED_SLOTS,
    LISTING_BOX,
    Status,
    box_mbr,
    job_box_name,
    listing_box_name,
    pioneer_box_name,
    rep_box_name,
)
from mob.contracts.errors import RuleViolation, TransactionRejected
from tests.contracts.conftest import LIST_PRICE, LONG, PARAMS, Job, Market, fresh_cell

MIN_FEE = 1_000


@contextmanager
def fails(rule: str) -> Iterator[None]:
    """The block must be refused by the contract rule `rule` (named from the TEAL source map)."""
    with pytest.raises(RuleViolation) as info:
        yield
    assert info.value.rule == rule, f"expected rule {rule!r}, got {info.value.rule!r}: {info.value}"


@contextmanager
def rejected(fragment: str) -> Iterator[None]:
    """The block must be refused (by the protocol or the router, not necessarily by a named
    rule) with a message containing `fragment`."""
    with pytest.raises(TransactionRejected) as info:
        yield
    assert fragment in info.value.message, info.value.message


# -- group builders and job walkers shared by the per-method test modules ----------------------


def _pay(
    market: Market, sender: Signer, receiver: str, amount: int, **kw: Any
) -> TransactionWithSigner:
    sp = suggested(market.algod)
    if "fee" in kw:
        sp.fee = kw.pop("fee")
    return twsig(transaction.PaymentTxn(sender.address, sp, receiver, amount, **kw), sender)


def _axfer(
    market: Market, sender: Signer, receiver: str, amount: int, asset: int, **kw: Any
) -> TransactionWithSigner:
    sp = suggested(market.algod)
    txn = transaction.AssetTransferTxn(sender.address, sp, receiver, amount, asset, **kw)
    return twsig(txn, sender)


def _lmbr() -> int:

    return ASSET_OPTIN_MBR + box_mbr(listing_box_name(1), LISTING_BOX.fixed_size)


def _add_prepare_listing(
    market: Market,
    atc: AtomicTransactionComposer,
    seller: Signer,
    job: Job,
    pay: TransactionWithSigner,
    fee: int | None = None,
    params_version: int | None = None,
) -> None:
    tc = market.tc
    if params_version is None:
        params_version = tc.params_version()
    sp = suggested(market.algod, 1)
    if fee is not None:
        sp.fee = fee  # type: ignore[assignment]
    atc.add_method_call(
        app_id=tc.app_id,
        method=tc.prog.method("prepare_listing"),
        sender=seller.address,
        sp=sp,
        signer=seller.signer,
        method_args=[pay, job.nft, job.cell, 0, params_version],
        boxes=[
            (tc.app_id, listing_box_name(job.nft)),
            (tc.app_id, pioneer_box_name(job.cell, 0)),
            (tc.app_id, rep_box_name(seller.address)),
        ],
    )


def _add_list_nft(
    market: Market,
    atc: AtomicTransactionComposer,
    seller: Signer,
    xfer: TransactionWithSigner,
    price: int = LIST_PRICE,
    fee: int | None = None,
) -> None:
    tc = market.tc
    sp = suggested(market.algod)
    if fee is not None:
        sp.fee = fee  # type: ignore[assignment]
    asset = int(xfer.txn.index)  # type: ignore[attr-defined]
    atc.add_method_call(
        app_id=tc.app_id,
        method=tc.prog.method("list_nft"),
        sender=seller.address,
        sp=sp,
        signer=seller.signer,
        method_args=[xfer, price],
        boxes=[(tc.app_id, listing_box_name(asset))],
    )


def _list(
    market: Market,
    seller: Signer,
    xfer: TransactionWithSigner,
    *,
    before: tuple[TransactionWithSigner, ...] = (),
    price: int = LIST_PRICE,
    prepare: Job | None = None,
) -> None:
    """[before..., (pay, prepare_listing by `prepare.client`,) axfer (the ABI argument),
    appl list_nft(axfer, price)]; without `prepare` on an existing listing box."""
    atc = AtomicTransactionComposer()
    for t in before:
        atc.add_transaction(t)
    if prepare is not None:
        holder = prepare.client
        pay = _pay(market, holder, market.tc.address, _lmbr())
        _add_prepare_listing(market, atc, holder, prepare, pay)
    _add_list_nft(market, atc, seller, xfer, price)
    execute(market.algod, atc)


def _delivery(
    market: Market,
    job: Job,
    *,
    pay: TransactionWithSigner | None = None,
    xfer: TransactionWithSigner | None = None,
    mid: tuple[TransactionWithSigner, ...] = (),
    caller: Signer | None = None,
    deliver_caller: Signer | None = None,
    nft: int | None = None,
    bought: bool = False,
    deliver: bool = True,
    zero_fees: bool = False,
) -> None:
    """The honest delivery group [pay opt-in MBR, appl prepare_delivery, axfer NFT, appl
    deliver] with any part replaced; `mid` goes before it all (deliver must be two places
    after prepare_delivery, `deliver_in_group`), `caller` signs the app calls (a rekeyed
    provider), `deliver_caller` the last one."""
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    caller = caller or provider
    nft = nft or job.nft
    assert nft, "no NFT to deliver"
    st = jc.state()
    atc = AtomicTransactionComposer()
    if deliver:
        for t in mid:
            atc.add_transaction(t)
    pay = pay or _pay(market, provider, jc.address, ASSET_OPTIN_MBR)
    jc.add_call(
        atc,
        caller,
        "prepare_delivery",
        [pay, nft],
        inner=INNER["prepare"] + (1 if bought else 0),
        st=st,
        template_boxes=[pioneer_box_name(st.cell, st.kind)] if bought else None,
        fee=0 if zero_fees else None,
    )
    if deliver:
        xfer = xfer or _axfer(market, caller, jc.address, 1, nft)
        jc.add_call(atc, deliver_caller or caller, "deliver", [xfer], st=st, assets=[nft])
    execute(market.algod, atc)


def _assert_funded_untouched(job: Job) -> None:
    assert job.app is not None
    st = job.app.state()
    assert st.status == Status.FUNDED and st.nft == 0 and st.held_mbr == 0


def _atc(*txns: TransactionWithSigner) -> AtomicTransactionComposer:
    atc = AtomicTransactionComposer()
    for t in txns:
        atc.add_transaction(t)
    return atc


def _as(owner: Signer, key_holder: Signer) -> Signer:
    """`owner`'s address signed with `key_holder`'s key (valid once owner is rekeyed to it)."""
    return Signer(owner.address, key_holder.private_key)


def _request_args(market: Market, pay: TransactionWithSigner, **over: Any) -> list[Any]:
    now = market.now()
    cell = fresh_cell()
    fields: dict[str, Any] = {
        "kind": 0,
        "cell": cell,
        "spec_hash": hashlib.sha256(b"spec").digest(),
        "spec_cid": "QmSpec" + "x" * 40,
        "unit_name": cell_unit_name(cell).encode().ljust(8, b"\x00"),
        "reserve": 10_000_000,
        "min_price": 500_000,
        "bid_deadline": now + 60,
        "exec_deadline": now + 660,
        "review_window": 60,
        "params_version": market.tc.params_version(),
        "excluded": bytes(32 * EXCLUDED_SLOTS),
        "invited": bytes(32),
    }
    fields.update(over)
    return [pay, *fields.values()]


def _request(
    market: Market, caller: Signer, pay: TransactionWithSigner, fee: int | None = None, **over: Any
) -> None:
    """request_job bypassing the client's validation: the contract must refuse on its own."""
    tc = market.tc
    args = _request_args(market, pay, **over)
    counter = tc.job_counter()
    boxes = [job_box_name(counter + 1), rep_box_name(caller.address), pioneer_box_name(args[2], 0)]
    try:
        tc.call(caller, "request_job", args, boxes=boxes, fee=fee)
    finally:
        assert tc.job_counter() == counter  # refused: no job id taken


def _assert_delivered(job: Job) -> None:
    assert job.app is not None
    assert job.app.state().status == Status.DELIVERED
    assert job.app.balance() > job.app.state().collateral


def _job_create_args(market: Market, client: Signer, provider: Signer) -> list[Any]:
    now = market.now()
    cell = fresh_cell()
    return [
        1,
        client.address,
        provider.address,
        client.address,
        5_000_000,
        1_000_000,
        hashlib.sha256(b"spec").digest(),
        cell,
        0,
        now + LONG,  # funding deadline
        60,  # execution window (from funding)
        60,  # review window
        cell_unit_name(cell).encode(),
    ]


MBR = 100_000  # account / asset opt-in minimum balance on this chain (read back below)


def _parts(job: Job) -> tuple[JobClient, Signer, Signer, Signer]:
    assert job.app is not None and job.provider is not None and job.escrow is not None
    return job.app, job.client, job.provider, job.escrow


def _prepare(atc: AtomicTransactionComposer, market: Market, job: Job, nft: int) -> None:
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    jc.add_call(
        atc,
        provider,
        "prepare_delivery",
        [_pay(market, provider, jc.address, ASSET_OPTIN_MBR), nft],
        inner=INNER["prepare"],
        st=jc.state(),
    )


def _opt_out(market: Market, who: Signer, nft: int, to: str) -> None:
    from algosdk import transaction
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, suggested, twsig

    atc = AtomicTransactionComposer()
    out = transaction.AssetTransferTxn(
        who.address, suggested(market.algod), to, 0, nft, close_assets_to=to
    )
    atc.add_transaction(twsig(out, who))
    execute(market.algod, atc)


def _bought_and_funded(market: Market, settled: Job) -> tuple[Job, Signer]:
    """A funded job on the settled job's cell whose winner bought the registered map."""
    market.tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    job = market.funded_job(cell=settled.cell)
    assert job.provider is not None
    market.tc.buy(job.provider, settled.nft)
    return job, job.provider


JOB = program("MobJob").approval


# a just-created Template has a 0 balance until its creator funds it in the next group (an
# app address is known only after the create): the solvency watcher reports that window
FRESH_TEMPLATE = pytest.mark.solvency_known("mbr_explained", "template_solvent")


def _bare_template(market: Market, admin: Signer) -> TemplateClient:
    """Create + fund a Template, without installing the Job code."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, twsig

    atc = AtomicTransactionComposer()
    TemplateClient.add_create(atc, market.algod, admin, PARAMS)
    app_id = int(execute(market.algod, atc).tx_info["application-index"])
    tc = TemplateClient(market.algod, app_id)
    pay = transaction.PaymentTxn(admin.address, suggested(market.algod), tc.address, ACCOUNT_MBR)
    atc2 = AtomicTransactionComposer()
    atc2.add_transaction(twsig(pay, admin))
    execute(market.algod, atc2)
    return tc


def _install_raw(
    market: Market, tc: TemplateClient, who: Signer, offset: int, chunk: bytes, pay: int
) -> None:
    """[pay who->Template, appl install_job(offset, chunk)] built by hand."""
    from algosdk import abi

    sp = suggested(market.algod)
    method = tc.prog.method("install_job")
    call = transaction.ApplicationCallTxn(
        who.address,
        sp,
        tc.app_id,
        transaction.OnComplete.NoOpOC,
        app_args=[
            method.get_selector(),
            offset.to_bytes(8, "big"),
            abi.ABIType.from_string("byte[]").encode(chunk),
        ],
        boxes=tc.code_refs(),
    )
    txns = [transaction.PaymentTxn(who.address, sp, tc.address, pay), call]
    transaction.assign_group_id(txns)
    try:
        txid = market.algod.send_transactions([t.sign(who.private_key) for t in txns])  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(market.algod, txid, 4)
    except AlgodHTTPError as exc:
        from mob.contracts.clients.client_base import map_error

        raise map_error(market.algod, exc, {"x": tc.app_id}) from exc
