"""Template.prepare_listing: the first call of the listing group (holder, registered NFT,
MBR, list_nft two places later)."""

from __future__ import annotations

from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import _add_prepare_listing, _axfer, _lmbr, _pay, fails


def test_fail_list_in_group(market: Market, prepared_a: Job) -> None:
    """prepare_listing alone (issue 12 finding 4: the inactive listing box it left behind
    blocked the NFT's next holder from listing, `listing_free`) or followed by anything but
    list_nft is refused; nothing is left behind."""
    seller, tc = prepared_a.client, market.tc
    atc = AtomicTransactionComposer()
    _add_prepare_listing(market, atc, seller, prepared_a, _pay(market, seller, tc.address, _lmbr()))
    with fails("list_in_group"):
        execute(market.algod, atc)
    atc = AtomicTransactionComposer()
    _add_prepare_listing(market, atc, seller, prepared_a, _pay(market, seller, tc.address, _lmbr()))
    atc.add_transaction(_axfer(market, seller, tc.address, 1, prepared_a.nft))
    atc.add_transaction(_pay(market, seller, seller.address, 0))  # not list_nft
    with fails("list_in_group"):
        execute(market.algod, atc)
    assert tc.listing(prepared_a.nft) is None
    assert market.asset_amount(seller.address, prepared_a.nft) == 1


def test_fail_list_registered_nft(market: Market) -> None:
    """Only the NFT recorded in the pioneer registry for (cell, kind) can be resold."""
    (owner,) = market.accounts(1)
    job = market.request(owner)  # creates the (empty) pioneer box of the cell
    nft = market.mint(owner, job.cell)
    with fails("list_registered_nft"):
        market.tc.list_nft(owner, nft, job.cell, 0, 1_000_000)


def test_fail_list_by_owner(market: Market, settled: Job) -> None:
    (mallory,) = market.accounts(1)
    with fails("list_by_owner"):
        market.tc.list_nft(mallory, settled.nft, settled.cell, 0, 1_000_000)
