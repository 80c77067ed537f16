"""Template.delist: the seller takes its NFT and the listing MBR back."""

from __future__ import annotations

from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import LISTING_BOX, box_mbr, listing_box_name
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import MIN_FEE, fails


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
