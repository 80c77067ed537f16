"""Issue 12, finding 2 (high): a provider ran `prepare_delivery` alone (the Job opted in to
its ASA), destroyed the ASA, and `liquidate` failed for good (it closed the empty holding to
the creator of a deleted asset, the zero "address"): the client's escrow stayed rekeyed to a
Job stuck in FUNDED. Now prepare_delivery requires `deliver` two places later in its group
(`deliver_in_group`): a FUNDED Job never holds an asset, so liquidation pays the client
whatever happens to the asset. Attacks are hand-built algosdk groups."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.job_client import INNER, JobClient
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import Status
from tests.contracts.conftest import EXEC_WINDOW, Job, Market
from tests.contracts.helpers import MIN_FEE, fails

MBR = 100_000


def _pay(market: Market, who: Signer, to: str, amount: int) -> TransactionWithSigner:
    return twsig(transaction.PaymentTxn(who.address, suggested(market.algod), to, amount), who)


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


def _destroy(market: Market, creator: Signer, asset: int) -> None:
    txn = transaction.AssetConfigTxn(
        creator.address, suggested(market.algod), index=asset, strict_empty_address_check=False
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, creator))
    execute(market.algod, atc)


def _untouched(job: Job) -> None:
    assert job.app is not None
    st = job.app.state()
    assert st.status == Status.FUNDED and st.nft == 0 and st.held_mbr == 0


def test_fail_deliver_in_group(market: Market, shared_funded_job: Job) -> None:
    """prepare_delivery alone, followed by a plain payment instead of deliver, or by a
    `deliver` call of another app: refused, nothing opted in."""
    job = shared_funded_job
    assert job.provider is not None and job.app is not None
    nft = market.mint(job.provider, job.cell)
    atc = AtomicTransactionComposer()  # alone
    _prepare(atc, market, job, nft)
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    atc = AtomicTransactionComposer()  # the transfer, then no deliver call
    _prepare(atc, market, job, nft)
    sp = suggested(market.algod)
    xfer = transaction.AssetTransferTxn(job.provider.address, sp, job.app.address, 1, nft)
    atc.add_transaction(twsig(xfer, job.provider))
    atc.add_transaction(_pay(market, job.provider, job.provider.address, 0))
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    other = market.awarded_job()  # `deliver` on another Job at +2
    assert other.app is not None
    atc = AtomicTransactionComposer()
    _prepare(atc, market, job, nft)
    call = transaction.ApplicationCallTxn(
        job.provider.address,
        sp,
        other.app.app_id,
        transaction.OnComplete.NoOpOC,
        app_args=[other.app.prog.method("deliver").get_selector()],
    )
    xfer = transaction.AssetTransferTxn(job.provider.address, sp, job.app.address, 1, nft)
    atc.add_transaction(twsig(xfer, job.provider))
    atc.add_transaction(twsig(call, job.provider))
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    _untouched(job)
    assert market.asset_amount(job.app.address, nft) is None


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


def test_pass_deliver_group(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The one legitimate shape [pay MBR, prepare_delivery, axfer NFT, deliver]: the provider
    pays exactly the opt-in MBR and 4 fees (prepare's covers its one inner opt-in)."""
    job = market.funded_job()
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    nft = market.mint(provider, job.cell)
    d = deltas(provider.address, jc.address)
    jc.deliver(provider, nft)
    assert d() == {provider.address: -ASSET_OPTIN_MBR - 5 * MIN_FEE, jc.address: ASSET_OPTIN_MBR}
    st = JobClient(market.algod, jc.app_id).state()
    assert (st.status, st.nft, st.held_mbr) == (Status.DELIVERED, nft, ASSET_OPTIN_MBR)
    assert market.asset_amount(jc.address, nft) == 1
    assert market.asset_amount(provider.address, nft) == 0
