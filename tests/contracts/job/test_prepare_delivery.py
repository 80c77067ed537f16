"""Job.prepare_delivery: the first call of the delivery group (NFT shape, opt-in MBR, made or
bought map, deliver two places later).

Issue 12, finding 2 (high): a provider ran `prepare_delivery` alone (the Job opted in to
its ASA), destroyed the ASA, and `liquidate` failed for good (it closed the empty holding to
the creator of a deleted asset, the zero "address"): the client's escrow stayed rekeyed to a
Job stuck in FUNDED. Now prepare_delivery requires `deliver` two places later in its group
(`deliver_in_group`): a FUNDED Job never holds an asset, so liquidation pays the client
whatever happens to the asset. Attacks are hand-built algosdk groups."""

from __future__ import annotations

from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.nft import cell_unit_name, metadata_hash
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import Status
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import (
    MIN_FEE,
    _as,
    _assert_funded_untouched,
    _atc,
    _delivery,
    _parts,
    _pay,
    _prepare,
    fails,
)


def _mint(market: Market, creator: Signer, cell: int, **over: Any) -> int:
    """A map NFT of the right shape for `cell`, with AssetConfigTxn overrides (e.g. freeze,
    which `mob.contracts.clients.nft.mint_map_nft` does not expose)."""
    unit = cell_unit_name(cell)
    cid = "QmMap" + str(cell)[:41]
    fields: dict[str, Any] = {
        "total": 1,
        "decimals": 0,
        "default_frozen": False,
        "unit_name": unit,
        "asset_name": f"mob map {unit}",
        "manager": creator.address,
        "reserve": None,
        "freeze": None,
        "clawback": None,
        "url": f"ipfs://{cid}#arc3",
        "metadata_hash": metadata_hash({"name": f"map {unit}", "image": f"ipfs://{cid}"}),
        "strict_empty_address_check": False,
    }
    fields.update(over)
    txn = transaction.AssetConfigTxn(sender=creator.address, sp=suggested(market.algod), **fields)
    res = execute(market.algod, _atc(twsig(txn, creator)))
    return int(market.algod.pending_transaction_info(res.txids[0])["asset-index"])  # type: ignore[index, call-overload]


def test_fail_deliver_in_group_twice(market: Market, shared_funded_job: Job) -> None:
    """A second prepare_delivery in the same group cannot swap the prepared NFT: the first
    one's +2 is not deliver (`deliver_in_group`; `deliver_once` is behind it)."""
    job = shared_funded_job
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    first, second = market.mint(provider, job.cell), market.mint(provider, job.cell)
    st = jc.state()
    atc = AtomicTransactionComposer()
    for nft in (first, second):
        pay = _pay(market, provider, jc.address, ASSET_OPTIN_MBR, note=b"%d" % nft)
        jc.add_call(atc, provider, "prepare_delivery", [pay, nft], inner=1, st=st)
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    _assert_funded_untouched(job)


def _mbr_attack(market: Market, job: Job, pay: TransactionWithSigner, **kw: Any) -> None:
    assert job.provider is not None
    if "nft" not in kw:  # a good NFT: only the payment is bad
        kw["nft"] = market.mint(job.provider, job.cell)
    try:
        _delivery(market, job, pay=pay, **kw)
    finally:
        _assert_funded_untouched(job)


def test_fail_mbr_receiver(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    job = shared_funded_job
    assert job.provider is not None
    with fails("mbr_receiver"):
        _mbr_attack(market, job, _pay(market, job.provider, mallory.address, ASSET_OPTIN_MBR))


def test_fail_mbr_sender(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    """Someone else's payment cannot stand for the opt-in MBR the Job refunds to the
    provider at settlement (that would pay the provider from a stranger)."""
    job = shared_funded_job
    assert job.app is not None
    with fails("mbr_sender"):
        _mbr_attack(market, job, _pay(market, mallory, job.app.address, ASSET_OPTIN_MBR))


def test_fail_mbr_rekey_to_zero(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    job = shared_funded_job
    assert job.app is not None and job.provider is not None
    pay = _pay(market, job.provider, job.app.address, ASSET_OPTIN_MBR, rekey_to=mallory.address)
    with fails("mbr_rekey_to_zero"):
        _mbr_attack(market, job, pay, caller=_as(job.provider, mallory))


def test_fail_mbr_close_to_zero(market: Market, clean_funded: Job, mallory: Signer) -> None:
    """A payment that also closes the provider's account to mallory (the provider holds no
    asset yet, else the protocol refuses the close first); the NFT is anyone's."""
    job = clean_funded
    assert job.app is not None and job.provider is not None
    nft = market.mint(mallory, job.cell)
    pay = _pay(
        market,
        job.provider,
        job.app.address,
        ASSET_OPTIN_MBR,
        close_remainder_to=mallory.address,
        fee=3 * MIN_FEE,
    )
    with fails("mbr_close_to_zero"):
        _mbr_attack(market, job, pay, nft=nft, deliver=False, zero_fees=True)
    assert market.balance(job.provider.address) > 0


def test_fail_mbr_amount(market: Market, shared_funded_job: Job) -> None:
    """The opt-in MBR the Job measures (100_000 here) must be paid in full by the provider."""
    job = shared_funded_job
    assert job.app is not None and job.provider is not None
    pay = _pay(market, job.provider, job.app.address, ASSET_OPTIN_MBR - 1)
    with fails("mbr_amount"):
        _mbr_attack(market, job, pay)


def test_fail_nft_no_freeze(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    """A freeze address could freeze the client's map after settlement."""
    job = shared_funded_job
    assert job.provider is not None
    nft = _mint(market, job.provider, job.cell, freeze=mallory.address)
    with fails("nft_no_freeze"):
        _delivery(market, job, nft=nft)
    _assert_funded_untouched(job)


def test_fail_nft_url_length(market: Market, shared_funded_job: Job) -> None:
    """`ipfs://#arc3` has the right prefix and suffix but no CID."""
    job = shared_funded_job
    assert job.provider is not None
    nft = market.mint(job.provider, job.cell, url="ipfs://#arc3")
    with fails("nft_url_length"):
        _delivery(market, job, nft=nft)
    _assert_funded_untouched(job)


def _deliver_bad(market: Market, job: Job, rule: str, **mint: object) -> None:
    jc, _, provider, _ = _parts(job)
    nft = market.mint(provider, job.cell, **mint)  # type: ignore[arg-type]
    with fails(rule):
        jc.deliver(provider, nft)
    assert jc.state().status == Status.FUNDED


def test_fail_nft_total_one(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_total_one", total=2)


def test_fail_nft_decimals_zero(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_decimals_zero", decimals=1)


def test_fail_nft_url_arc3(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_url_arc3", url="ipfs://QmSomethingElse")


def test_fail_nft_url_ipfs(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_url_ipfs", url="https://example.org/m#arc3")


def test_fail_nft_metadata_hash(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_metadata_hash", mhash=b"")


def test_fail_nft_unit_name_cell(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_unit_name_cell", unit_name="WRONG")


def test_fail_nft_no_clawback(market: Market, shared_funded_job: Job) -> None:
    (c,) = market.accounts(1)
    _deliver_bad(market, shared_funded_job, "nft_no_clawback", clawback=c.address)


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


def test_pass_deliver_bought_map(market: Market, settled: Job, deltas) -> None:  # type: ignore[no-untyped-def]
    """Buy instead of make: the winner of a second job on the same cell buys the registered
    map on the resale market and delivers it; the second client ends up with the pioneer's
    NFT, the registry keeps the pioneer, and every µAlgo is where it should be."""
    tc = market.tc
    nft, pioneer = settled.nft, settled.provider
    assert pioneer is not None
    list_price = 2_000_000
    tc.list_nft(settled.client, nft, settled.cell, 0, list_price)
    job = market.funded_job(cell=settled.cell)
    jc, client2, reseller = job.app, job.client, job.provider
    assert jc is not None and reseller is not None and reseller.address != pioneer.address
    tc.buy(reseller, nft)
    st = jc.state()

    d = deltas(reseller.address, jc.address, tc.address)
    res = jc.deliver(reseller, nft)
    # opt-in MBR in; 4 outer fees + prepare_delivery paying its 2 inner (opt-in, check_map)
    assert d() == {
        reseller.address: -ASSET_OPTIN_MBR - 6 * MIN_FEE,
        jc.address: ASSET_OPTIN_MBR,
        tc.address: 0,
    }
    calls = [t for t in res.inner_txns if t["type"] == "appl"]
    assert len(calls) == 1 and calls[0]["apid"] == tc.app_id  # the registry check
    assert jc.state().status == Status.DELIVERED and jc.state().nft == nft

    d = deltas(client2.address, reseller.address, settled.client.address)
    res = jc.confirm(client2, rating=5)
    assert d() == {
        client2.address: ASSET_OPTIN_MBR - 8 * MIN_FEE,  # escrow min balance back; 2 txns
        reseller.address: st.price + st.collateral + ASSET_OPTIN_MBR,
        settled.client.address: 0,
    }
    assert market.asset_amount(client2.address, nft) == 1
    assert market.asset_amount(reseller.address, nft) == 0
    record = tc.pioneer(settled.cell, 0)
    assert record is not None and (record.provider, record.asset) == (pioneer.address, nft)
    assert sorted(e["event"] for e in res.events) == ["JobReported", "Settled"]
    rep = tc.reputation(reseller.address)
    assert rep is not None and (rep.completed, rep.earned) == (1, st.price)
