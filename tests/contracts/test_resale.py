"""Resale of registered map NFTs with the pioneer's commission ("buy" instead of "make")."""

from __future__ import annotations

import pytest

from contracts.constants import LISTING_BOX, box_mbr, listing_box_name, pioneer_box_name
from contracts.template_client import ASSET_OPTIN_MBR
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import MIN_FEE, fails


@pytest.fixture
def settled(market: Market) -> Job:
    """A confirmed job: the client holds the NFT, the provider is the cell's pioneer."""
    job = market.delivered_job()
    assert job.app is not None
    job.app.confirm(job.client, 5)
    return job


def test_pass_resale_with_pioneer_commission(market: Market, settled: Job, deltas) -> None:  # type: ignore[no-untyped-def]
    tc = market.tc
    seller, pioneer, nft = settled.client, settled.provider, settled.nft
    assert pioneer is not None
    (buyer,) = market.accounts(1)
    price = 3_000_000
    listing_mbr = ASSET_OPTIN_MBR + box_mbr(listing_box_name(nft), LISTING_BOX.fixed_size)
    d = deltas(seller.address, tc.address)
    res = tc.list_nft(seller, nft, settled.cell, 0, price)
    assert d() == {seller.address: -listing_mbr - 5 * MIN_FEE, tc.address: listing_mbr}
    listing = tc.listing(nft)
    assert listing is not None and listing.active and listing.price == price
    assert market.asset_amount(tc.address, nft) == 1
    assert [e["event"] for e in res.events] == ["Listed"]

    commission = price * 500 // 10_000
    before_credit = tc.reputation(pioneer.address).refundable  # type: ignore[union-attr]
    d = deltas(seller.address, buyer.address, pioneer.address, tc.address)
    res = tc.buy(buyer, nft)
    assert d() == {
        seller.address: price - commission + listing_mbr,
        buyer.address: -price - 5 * MIN_FEE,  # opt-in, payment, call (+2 inner)
        pioneer.address: 0,  # credited, withdrawn later (pull)
        tc.address: commission - listing_mbr,
    }
    assert tc.reputation(pioneer.address).refundable - before_credit == commission  # type: ignore[union-attr]
    assert market.asset_amount(buyer.address, nft) == 1
    assert market.asset_amount(tc.address, nft) is None  # holding closed, MBR released
    assert tc.listing(nft) is None
    (sold,) = [e for e in res.events if e["event"] == "Sold"]
    assert sold == {
        "event": "Sold",
        "asset": nft,
        "seller": seller.address,
        "buyer": buyer.address,
        "price": price,
        "commission": commission,
    }
    with fails("listing_active"):  # no second sale of the same listing
        tc.call(
            buyer,
            "buy",
            [tc.payment(buyer, price), nft, seller.address],
            inner=2,
            boxes=[listing_box_name(nft), pioneer_box_name(settled.cell, 0)],
        )


def test_pass_delist(market: Market, settled: Job, deltas) -> None:  # type: ignore[no-untyped-def]
    tc = market.tc
    tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    listing_mbr = ASSET_OPTIN_MBR + box_mbr(listing_box_name(settled.nft), LISTING_BOX.fixed_size)
    (other,) = market.accounts(1)
    with fails("delist_by_seller"):
        tc.delist(other, settled.nft)
    d = deltas(settled.client.address)
    tc.delist(settled.client, settled.nft)
    assert d() == {settled.client.address: listing_mbr - 3 * MIN_FEE}
    assert market.asset_amount(settled.client.address, settled.nft) == 1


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


def test_fail_pay_price_and_not_seller(market: Market, settled: Job) -> None:
    tc = market.tc
    tc.list_nft(settled.client, settled.nft, settled.cell, 0, 2_000_000)
    (buyer,) = market.accounts(1)
    boxes = [listing_box_name(settled.nft), pioneer_box_name(settled.cell, 0)]
    with fails("pay_price"):
        tc.call(
            buyer,
            "buy",
            [tc.payment(buyer, 1_999_999), settled.nft, settled.client.address],
            inner=2,
            boxes=boxes,
        )
    with fails("buy_not_seller"):
        tc.call(
            settled.client,
            "buy",
            [tc.payment(settled.client, 2_000_000), settled.nft, settled.client.address],
            inner=2,
            boxes=boxes,
        )
    with fails("buy_seller"):  # proceeds can only go to the recorded seller
        tc.call(
            buyer,
            "buy",
            [tc.payment(buyer, 2_000_000), settled.nft, buyer.address],
            inner=2,
            boxes=boxes,
        )
