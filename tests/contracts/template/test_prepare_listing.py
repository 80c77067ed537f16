"""Template.prepare_listing: the first call of the listing group (holder, registered NFT,
MBR, list_nft two places later)."""

from __future__ import annotations

from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import box_value, execute
from mob.contracts.constants import LISTING_BOX, listing_box_name
from tests.contracts.conftest import LIST_PRICE, PARAMS, Job, Market
from tests.contracts.helpers import (
    _add_list_nft,
    _add_prepare_listing,
    _axfer,
    _lmbr,
    _pay,
    fails,
)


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


def _listing_group(
    market: Market,
    job: Job,
    params_version: int | None = None,
    atc: AtomicTransactionComposer | None = None,
) -> AtomicTransactionComposer:
    """[pay, prepare_listing(params_version), axfer, list_nft] by `job`'s client (into
    `atc`, after what it holds)."""
    seller, tc = job.client, market.tc
    atc = atc or AtomicTransactionComposer()
    pay = _pay(market, seller, tc.address, _lmbr())
    _add_prepare_listing(market, atc, seller, job, pay, params_version=params_version)
    _add_list_nft(market, atc, seller, _axfer(market, seller, tc.address, 1, job.nft))
    return atc


def test_fail_params_current(market: Market, prepared_a: Job) -> None:
    """Second re-audit (Low): an admin raising the commission to 10000 bps just before a
    seller's listing left it only the freed MBR. A listing built with the version the seller
    read is refused once a set_params landed first, in the same group or before it."""
    tc = market.tc
    old = tc.params_version()
    atc = AtomicTransactionComposer()
    tc.add_set_params(atc, market.admin, PARAMS.model_copy(update={"commission_bps": 10_000}))
    _listing_group(market, prepared_a, params_version=old, atc=atc)
    with fails("params_current"):
        execute(market.algod, atc)
    assert tc.params_version() == old and tc.params() == PARAMS
    tc.set_params(market.admin, PARAMS.model_copy(update={"commission_bps": 10_000}))
    try:
        with fails("params_current"):
            execute(market.algod, _listing_group(market, prepared_a, params_version=old))
        with fails("params_current"):
            tc.list_nft(
                prepared_a.client,
                prepared_a.nft,
                prepared_a.cell,
                0,
                LIST_PRICE,
                params_version=old,
            )
    finally:
        tc.set_params(market.admin, PARAMS)
    assert tc.listing(prepared_a.nft) is None
    assert market.asset_amount(prepared_a.client.address, prepared_a.nft) == 1


def test_pass_params_current_after_set_params(market: Market, settled: Job) -> None:
    """After a set_params, a listing with the current version is accepted and snapshots the
    new commission."""
    tc = market.tc
    old = tc.params_version()
    tc.set_params(market.admin, PARAMS.model_copy(update={"commission_bps": 700}))
    try:
        execute(market.algod, _listing_group(market, settled, params_version=old + 1))
        listing = tc.listing(settled.nft)
        assert listing is not None and listing.active
        raw = box_value(market.algod, tc.app_id, listing_box_name(settled.nft))
        assert raw is not None and LISTING_BOX.decode(raw)["commission_bps"] == 700
    finally:
        tc.set_params(market.admin, PARAMS)
