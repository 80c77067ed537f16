"""Template.buy: resale of a registered map NFT with the pioneer's commission ("buy" instead
of "make")."""

from __future__ import annotations

from typing import Any

from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import LISTING_BOX, box_mbr, listing_box_name, pioneer_box_name
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import MIN_FEE, fails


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


def test_cli_sell_listings_buy_delist(market: Market, settled: Job, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`mob nft sell|listings|buy|delist`: the resale market by hand, errors naming the field."""
    import json

    from typer.testing import CliRunner

    from mob.core.keys import write_key
    from mob.scripts.cli import app

    tc = market.tc
    (buyer,) = market.accounts(1)
    seller_key = write_key(tmp_path / "seller.key", settled.client.private_key)
    buyer_key = write_key(tmp_path / "buyer.key", buyer.private_key)
    env = {"ALGOD_SERVER": market.ln.algod_server, "ALGOD_TOKEN": market.ln.token}
    app_args = ["--app-id", str(tc.app_id)]

    def mob(*args: str) -> Any:
        out = CliRunner().invoke(app, [*args, *app_args, "--json"], env=env)
        return out.exit_code, (json.loads(out.stdout) if out.exit_code == 0 else out.output)

    code, err = mob(
        "nft", "sell", str(settled.nft + 10_000), "--price", "3", "--key", str(seller_key)
    )
    assert code == 2 and "asset_id" in err and "not a registered map" in err
    code, err = mob("nft", "sell", str(settled.nft), "--price", "3", "--key", str(buyer_key))
    assert code == 2 and "does not hold" in err
    code, listed = mob("nft", "sell", str(settled.nft), "--price", "3", "--key", str(seller_key))
    assert code == 0 and listed["price_microalgo"] == 3_000_000 and listed["kind"] == "map"
    code, rows = mob("nft", "listings")
    row = next(r for r in rows if r["asset"] == settled.nft)
    assert row["active"] and row["pioneer"] == settled.provider.address  # type: ignore[union-attr]
    code, err = mob("nft", "buy", str(settled.nft), "--max-price", "2.5", "--key", str(buyer_key))
    assert (
        code == 2
        and "--max-price" in err
        and market.asset_amount(buyer.address, settled.nft) is None
    )
    code, err = mob("nft", "sell", str(settled.nft), "--price", "nan", "--key", str(seller_key))
    assert code == 2 and "--price" in err
    code, bought = mob("nft", "buy", str(settled.nft), "--key", str(buyer_key))
    assert code == 0 and bought["commission_microalgo"] == 3_000_000 * 500 // 10_000
    assert market.asset_amount(buyer.address, settled.nft) == 1
    code, err = mob("nft", "delist", str(settled.nft), "--key", str(seller_key))
    assert code == 2 and "not listed" in err
    # the buyer can resell it in turn and take it back
    code, relisted = mob("nft", "sell", str(settled.nft), "--price", "4", "--key", str(buyer_key))
    assert code == 0 and relisted["seller"] == buyer.address
    assert market.asset_amount(buyer.address, settled.nft) == 0  # escrowed by the Template
    code, delisted = mob("nft", "delist", str(settled.nft), "--key", str(buyer_key))
    assert code == 0 and delisted["asset"] == settled.nft
    assert market.asset_amount(buyer.address, settled.nft) == 1
