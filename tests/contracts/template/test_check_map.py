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
    box = [pioneer_box_name(settled.cell, 0)]
    tc.call(anyone, "check_map", [settled.nft, settled.cell, 0], boxes=box)
    with fails("map_registered"):
        tc.call(anyone, "check_map", [settled.nft + 1, settled.cell, 0], boxes=box)
