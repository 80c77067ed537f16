"""Job.liquidate: no delivery by the execution deadline (LIQUIDATED), or never funded (LAPSED)."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.job_client import INNER
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import Status, pioneer_box_name
from tests.contracts.conftest import EXEC_WINDOW, Job, Market
from tests.contracts.helpers import (
    MBR,
    MIN_FEE,
    _bought_and_funded,
    _opt_out,
    _parts,
    _prepare,
    fails,
)


def test_pass_liquidate(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.funded_job()
    jc, client, provider, escrow = _parts(job)
    st = jc.state()
    (anyone,) = market.accounts(1)
    market.ln.advance_time(EXEC_WINDOW + 5)
    d = deltas(client.address, provider.address, escrow.address, jc.address, anyone.address)
    res = jc.liquidate(anyone)
    assert d() == {
        client.address: st.price + MBR + st.collateral,
        provider.address: 0,
        escrow.address: -(st.price + MBR),
        jc.address: -st.collateral,
        anyone.address: -6 * MIN_FEE,
    }
    assert jc.state().status == Status.LIQUIDATED
    assert market.tc.reputation(provider.address).failed == 1  # type: ignore[union-attr]
    assert sorted(e["event"] for e in res.events) == ["JobReported", "Liquidated"]


def test_pass_lapse_when_never_funded(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.awarded_job()
    assert job.app is not None and job.provider is not None
    st = job.app.state()
    market.ln.advance_time(EXEC_WINDOW + 5)
    d = deltas(job.provider.address, job.app.address)
    job.app.liquidate(job.provider)
    assert d() == {
        job.provider.address: st.collateral - 6 * MIN_FEE,
        job.app.address: -st.collateral,
    }
    assert job.app.state().status == Status.LAPSED
    rep = market.tc.reputation(job.provider.address)
    assert rep is not None and rep.failed == 0


def test_fail_liquidate_after_deadline(market: Market) -> None:
    job = market.funded_job()
    jc, client, _, _ = _parts(job)
    with fails("liquidate_after_deadline"):
        jc.liquidate(client)


def test_fail_liquidate_status(market: Market) -> None:
    job = market.delivered_job()
    jc, client, _, _ = _parts(job)
    market.ln.advance_time(EXEC_WINDOW + 5)
    with fails("liquidate_status"):  # a delivered job is reviewed, not liquidated
        jc.liquidate(client)


def _destroy(market: Market, creator: Signer, asset: int) -> None:
    txn = transaction.AssetConfigTxn(
        creator.address, suggested(market.algod), index=asset, strict_empty_address_check=False
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, creator))
    execute(market.algod, atc)


def test_pass_liquidate_after_provider_destroys_its_asset(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The audit's attack end to end: the lone prepare is refused, the provider destroys its
    ASA, and after the deadline anyone's liquidation pays the client escrow + collateral
    (exact balances); the provider's collateral is the client's compensation."""
    job = market.funded_job()
    jc, provider, client, escrow = job.app, job.provider, job.client, job.escrow
    assert jc is not None and provider is not None and escrow is not None
    nft = market.mint(provider, job.cell)
    atc = AtomicTransactionComposer()
    _prepare(atc, market, job, nft)
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    _destroy(market, provider, nft)
    assert market.asset_amount(provider.address, nft) is None
    st = jc.state()
    (anyone,) = market.accounts(1)
    market.ln.advance_time(EXEC_WINDOW + 5)
    d = deltas(client.address, provider.address, escrow.address, jc.address, anyone.address)
    res = jc.liquidate(anyone)
    assert d() == {
        client.address: st.price + MBR + st.collateral,
        provider.address: 0,
        escrow.address: -(st.price + MBR),
        jc.address: -st.collateral,
        anyone.address: -(1 + INNER["liquidate"]) * MIN_FEE,
    }
    assert jc.state().status == Status.LIQUIDATED
    assert [t["type"] for t in res.inner_txns] == ["pay", "pay", "appl"]
    assert market.tc.job(job.job_id).status == Status.LIQUIDATED
    assert market.tc.reputation(provider.address).failed == 1  # type: ignore[union-attr]


def test_pass_liquidate_after_prepare_alone_refused(market: Market, settled: Job) -> None:
    """prepare_delivery alone (the issue 12 escrow lock: opt in, then give the map away or
    destroy it) is refused (`deliver_in_group`); the Job never holds an empty holding, so
    liquidation pays the client whatever happens to the asset."""
    from algosdk import transaction
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, suggested, twsig
    from tests.contracts.conftest import EXEC_WINDOW

    job, reseller = _bought_and_funded(market, settled)
    jc = job.app
    assert jc is not None and settled.provider is not None
    st = jc.state()
    atc = AtomicTransactionComposer()
    mbr = transaction.PaymentTxn(
        reseller.address, suggested(market.algod), jc.address, ASSET_OPTIN_MBR
    )
    jc.add_call(
        atc,
        reseller,
        "prepare_delivery",
        [twsig(mbr, reseller), settled.nft],
        inner=2,
        st=st,
        template_boxes=[pioneer_box_name(st.cell, st.kind)],
    )
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    pioneer = settled.provider.address
    _opt_out(market, reseller, settled.nft, pioneer)  # the unit goes to the pioneer
    market.ln.advance_time(EXEC_WINDOW + 5)
    before = market.balance(job.client.address)
    jc.liquidate(job.client)
    assert jc.state().status == Status.LIQUIDATED
    assert market.asset_amount(jc.address, settled.nft) is None  # never opted in
    assert market.balance(job.client.address) - before > st.collateral  # + escrow back
