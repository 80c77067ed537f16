"""The resale market of registered maps (the "buy" side a client or robot can use by hand).

Only a map the Template's pioneer registry records can be listed (the contract's
`list_registered_nft` rule); its (cell, kind) is found in the registry, so a seller names just
the asset. Proceeds go to the seller minus the pioneer's commission, credited to the pioneer.
"""

from __future__ import annotations

from typing import Any

import h3

from mob.contracts.clients.client_base import Signer, asset_holding
from mob.contracts.clients.template_client import ACCOUNT_MBR, TemplateClient
from mob.contracts.constants import MAX_PRICE
from mob.contracts.constants import TaskKind as ChainKind
from mob.robot_client.errors import ResaleError


def sell(tc: TemplateClient, seller: Signer, asset_id: int, price_microalgo: int) -> dict[str, Any]:
    """List `asset_id` (held by `seller`) at `price_microalgo`; the NFT is escrowed by the
    Template until it is bought or delisted."""
    # the Template's `price_range`: at least the protocol minimum balance (the pioneer's
    # commission is never 0 and the proceeds can always be paid), at most MAX_PRICE
    if not ACCOUNT_MBR <= price_microalgo <= MAX_PRICE:
        raise ResaleError(f"price: must be {ACCOUNT_MBR}..{MAX_PRICE} µAlgo, got {price_microalgo}")
    entry = tc.registry_entry(asset_id)
    if entry is None:
        raise ResaleError(
            f"asset_id: {asset_id} is not a registered map of Template {tc.app_id} "
            "(only a cell's pioneer map can be resold)"
        )
    if asset_holding(tc.algod, seller.address, asset_id) != 1:
        raise ResaleError(f"asset_id: {seller.address} does not hold asset {asset_id}")
    cell, kind = entry
    res = tc.list_nft(seller, asset_id, cell, kind, price_microalgo)
    return {
        "asset": asset_id,
        "cell": h3.int_to_str(cell),
        "kind": ChainKind(kind).name.lower(),
        "seller": seller.address,
        "price_microalgo": price_microalgo,
        "txids": res.txids,
        "round": res.round,
    }


def buy(
    tc: TemplateClient, buyer: Signer, asset_id: int, max_price: int | None = None
) -> dict[str, Any]:
    """Buy a listed map; `max_price` (µAlgo) refuses a listing that costs more."""
    listing = tc.listing(asset_id)
    if listing is None or not listing.active:
        raise ResaleError(f"asset_id: {asset_id} is not listed on Template {tc.app_id}")
    # never more than the limit, nor than the price just read (a relisting in between is
    # refused before signing: mob.contracts.errors.PriceError names max_price)
    limit = listing.price if max_price is None else min(max_price, listing.price)
    res = tc.buy(buyer, asset_id, max_price=limit)
    sold = next((e for e in res.events if e["event"] == "Sold"), {})
    return {
        "asset": asset_id,
        "seller": listing.seller,
        "buyer": buyer.address,
        "price_microalgo": listing.price,
        "commission_microalgo": int(sold.get("commission", 0)),
        "txids": res.txids,
        "round": res.round,
    }


def delist(tc: TemplateClient, seller: Signer, asset_id: int) -> dict[str, Any]:
    listing = tc.listing(asset_id)
    if listing is None:
        raise ResaleError(f"asset_id: {asset_id} is not listed on Template {tc.app_id}")
    if listing.seller != seller.address:
        raise ResaleError(f"asset_id: listed by {listing.seller}, not by {seller.address}")
    res = tc.delist(seller, asset_id)
    return {"asset": asset_id, "seller": seller.address, "txids": res.txids, "round": res.round}


def listings(tc: TemplateClient) -> list[dict[str, Any]]:
    """Every listing with the map's cell, kind and pioneer."""
    pioneers = {(c, k): p for c, k, p in tc.registry()}
    out = []
    for asset, ls in sorted(tc.listings().items()):
        p = pioneers.get((ls.cell, ls.kind))
        out.append(
            {
                "asset": asset,
                "cell": h3.int_to_str(ls.cell),
                "kind": ChainKind(ls.kind).name.lower(),
                "seller": ls.seller,
                "price_microalgo": ls.price,
                "active": ls.active,
                "pioneer": p.provider if p else None,
            }
        )
    return out
