"""Template.check_map: a Job accepts a bought map only if it is the registered NFT of the job's
(cell, kind)."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute, suggested, twsig
from mob.contracts.constants import Status, pioneer_box_name
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import _parts, fails


def test_fail_map_registered(market: Market, shared_funded_job: Job) -> None:
    """An NFT the provider did not mint passes only as the cell's registered (bought) map:
    someone else's unregistered token with the right shape and unit name is refused by the
    Template's registry check, called from the Job."""
    job = shared_funded_job
    jc, _, provider, _ = _parts(job)
    (other,) = market.accounts(1)
    nft = market.mint(other, job.cell)
    # give the provider the NFT so only the origin rule can object
    optin = transaction.AssetTransferTxn(
        provider.address, suggested(market.algod), provider.address, 0, nft
    )
    xfer = transaction.AssetTransferTxn(
        other.address, suggested(market.algod), provider.address, 1, nft
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(optin, provider))
    atc.add_transaction(twsig(xfer, other))
    execute(market.algod, atc)
    with fails("map_registered"):
        jc.deliver(provider, nft)
    assert jc.state().nft == 0 and jc.state().status == Status.FUNDED


def test_fail_map_registered_other_kind(market: Market, settled: Job) -> None:
    """The registry entry is per (cell, kind): the cell's *map* NFT does not pass as its
    imaging product."""
    from mob.contracts.constants import TaskKind

    tc = market.tc
    tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    job = market.funded_job(cell=settled.cell, kind=TaskKind.IMAGE)
    assert job.app is not None and job.provider is not None
    tc.buy(job.provider, settled.nft)
    with fails("map_registered"):
        job.app.deliver(job.provider, settled.nft)


def test_check_map_read(market: Market, settled: Job) -> None:
    """`check_map` as a plain call answers for anyone (read-only, changes nothing)."""
    tc = market.tc
    (anyone,) = market.accounts(1)
    assert settled.provider is not None
    pioneer = settled.provider.address
    box = [pioneer_box_name(settled.cell, 0)]
    tc.call(anyone, "check_map", [settled.nft, settled.cell, 0, pioneer], boxes=box)
    with fails("map_registered"):
        tc.call(anyone, "check_map", [settled.nft + 1, settled.cell, 0, pioneer], boxes=box)
    with fails("map_bought_by_provider"):  # the registered map, but nobody sold it to anyone
        tc.call(anyone, "check_map", [settled.nft, settled.cell, 0, anyone.address], boxes=box)


def test_fail_map_bought_by_provider(market: Market, settled: Job) -> None:
    """The pioneer's registered map passed on off the market - here the client who got it
    from its job hands it to a robot by a plain transfer - cannot be delivered: the pioneer
    would earn no commission. Refused by the Template, called from the Job; nothing moves."""
    job = market.funded_job(cell=settled.cell)
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    optin = transaction.AssetTransferTxn(
        provider.address, suggested(market.algod), provider.address, 0, settled.nft
    )
    xfer = transaction.AssetTransferTxn(
        settled.client.address, suggested(market.algod), provider.address, 1, settled.nft
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(optin, provider))
    atc.add_transaction(twsig(xfer, settled.client))
    execute(market.algod, atc)
    assert market.tc.pioneer(settled.cell, 0).buyer is None  # type: ignore[union-attr]
    with fails("map_bought_by_provider"):
        jc.deliver(provider, settled.nft)
    assert jc.state().nft == 0 and jc.state().status == Status.FUNDED
    assert market.asset_amount(provider.address, settled.nft) == 1  # still the robot's


def test_pass_buy_records_the_buyer(market: Market, settled: Job) -> None:
    """A sale writes its buyer in the pioneer box, and only the last buyer (or the pioneer)
    passes `check_map` afterwards; the pioneer itself is unchanged."""
    tc = market.tc
    a, b = market.accounts(2)
    assert settled.provider is not None
    before = tc.pioneer(settled.cell, 0)
    assert before is not None and before.buyer is None
    tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    tc.buy(a, settled.nft)
    after = tc.pioneer(settled.cell, 0)
    assert after is not None and after.buyer == a.address
    assert (after.provider, after.asset, after.round, after.job_id) == (
        before.provider,
        before.asset,
        before.round,
        before.job_id,
    )
    tc.check_map(b, settled.nft, settled.cell, 0, a.address)  # the buyer may deliver it
    tc.check_map(b, settled.nft, settled.cell, 0, settled.provider.address)  # the pioneer too
    with fails("map_bought_by_provider"):
        tc.check_map(b, settled.nft, settled.cell, 0, settled.client.address)  # the seller not
