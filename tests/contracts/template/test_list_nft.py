"""Template.list_nft: the second call of the listing group activates the listing at a price."""

from __future__ import annotations

import pytest

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import LISTING_BOX, MAX_PRICE, box_mbr, listing_box_name
from tests.contracts.conftest import LIST_PRICE, PARAMS, Job, Market, fresh_cell
from tests.contracts.helpers import _axfer, _list, fails


@pytest.mark.parametrize("method", ["list_nft", "delist"])
def test_fail_listing_prepared(market: Market, method: str) -> None:
    """Listing without prepare_listing (no registry check, no MBR: the NFT only moves to
    the seller itself), or delisting something never listed."""
    (owner,) = market.accounts(1)
    nft = market.mint(owner, fresh_cell())
    with fails("listing_prepared"):
        if method == "list_nft":
            _list(market, owner, _axfer(market, owner, owner.address, 1, nft))
        else:
            market.tc.delist(owner, nft)
    assert market.tc.listing(nft) is None


def test_fail_list_by_seller(market: Market, prepared_a: Job, mallory: Signer) -> None:
    """A stranger cannot activate someone else's prepared listing at a price of its choice
    (its transfer argument: its own opt-in to the NFT; list_nft is where list_in_group
    expects it)."""
    optin = _axfer(market, mallory, mallory.address, 0, prepared_a.nft)
    with fails("list_by_seller"):
        _list(market, mallory, optin, price=1, prepare=prepared_a)
    assert market.tc.listing(prepared_a.nft) is None


def test_fail_listing_inactive(market: Market, listed_b: Job) -> None:
    """An active listing cannot be listed again (e.g. to change its price under a buyer)."""
    seller = listed_b.client
    with fails("listing_inactive"):
        _list(market, seller, _axfer(market, seller, market.tc.address, 0, listed_b.nft), price=1)
    assert market.tc.listing(listed_b.nft).price == LIST_PRICE  # type: ignore[union-attr]


def test_fail_price_range(market: Market, prepared_a: Job) -> None:
    """Below the protocol minimum balance a listing paid the pioneer 0 commission (issue 12
    finding 4); above MAX_PRICE the commission arithmetic could overflow."""
    seller = prepared_a.client
    for price in (0, 19, 99_999, MAX_PRICE + 1):
        xfer = _axfer(market, seller, market.tc.address, 1, prepared_a.nft)
        with fails("price_range"):
            _list(market, seller, xfer, price=price, prepare=prepared_a)
    assert market.asset_amount(seller.address, prepared_a.nft) == 1


def test_pass_commission_fixed_at_listing(market: Market, settled: Job, deltas) -> None:  # type: ignore[no-untyped-def]
    """Re-audit F3: the commission is the one in force when the seller listed. An admin who
    raises it to 100 % before (or front-running) a sale takes nothing from a live listing."""
    tc = market.tc
    seller, pioneer, nft = settled.client, settled.provider, settled.nft
    assert pioneer is not None
    (buyer,) = market.accounts(1)
    price = 2_000_000
    listing_mbr = ASSET_OPTIN_MBR + box_mbr(listing_box_name(nft), LISTING_BOX.fixed_size)
    tc.list_nft(seller, nft, settled.cell, 0, price)
    tc.set_params(market.admin, PARAMS.model_copy(update={"commission_bps": 10_000}))
    try:
        credit = tc.reputation(pioneer.address).refundable  # type: ignore[union-attr]
        d = deltas(seller.address)
        tc.buy(buyer, nft)
        commission = price * PARAMS.commission_bps // 10_000
        assert d() == {seller.address: price - commission + listing_mbr}
        assert tc.reputation(pioneer.address).refundable - credit == commission  # type: ignore[union-attr]
    finally:
        tc.set_params(market.admin, PARAMS)
