"""Resale of registered map NFTs with the pioneer's commission ("buy" instead of "make")."""

from __future__ import annotations

from typing import Any

import pytest

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import LISTING_BOX, Status, box_mbr, listing_box_name, pioneer_box_name
from tests.contracts.conftest import PARAMS, Job, Market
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


def test_cli_sell_listings_buy_delist(market: Market, settled: Job, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`mob nft sell|listings|buy|delist`: the resale market by hand, errors naming the field."""
    import json

    from typer.testing import CliRunner

    from mob.localnet.keys import write_key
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
        code == 2 and "max_price" in err and market.asset_amount(buyer.address, settled.nft) is None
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


def _opt_out(market: Market, who: Signer, nft: int, to: str) -> None:
    from algosdk import transaction
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, suggested, twsig

    atc = AtomicTransactionComposer()
    out = transaction.AssetTransferTxn(
        who.address, suggested(market.algod), to, 0, nft, close_assets_to=to
    )
    atc.add_transaction(twsig(out, who))
    execute(market.algod, atc)


def _bought_and_funded(market: Market, settled: Job) -> tuple[Job, Signer]:
    """A funded job on the settled job's cell whose winner bought the registered map."""
    market.tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    job = market.funded_job(cell=settled.cell)
    assert job.provider is not None
    market.tc.buy(job.provider, settled.nft)
    return job, job.provider


def test_pass_reject_bought_map_after_provider_opted_out(
    market: Market, settled: Job, deltas
) -> None:  # type: ignore[no-untyped-def]
    """A reseller that opts out of the map after delivering cannot block the client's reject:
    the NFT goes back to its creator (the pioneer) instead, the client gets the collateral."""
    job, reseller = _bought_and_funded(market, settled)
    jc = job.app
    assert jc is not None and settled.provider is not None
    jc.deliver(reseller, settled.nft)
    pioneer = settled.provider.address
    _opt_out(market, reseller, settled.nft, pioneer)  # holds 0 now: closing frees its MBR
    assert market.asset_amount(reseller.address, settled.nft) is None
    st = jc.state()
    held_by_pioneer = market.asset_amount(pioneer, settled.nft) or 0
    assert st.escrow is not None
    escrow = market.balance(st.escrow)  # the price + its minimum balance, closed back
    d = deltas(job.client.address, reseller.address, jc.address)
    res = jc.reject(job.client, "wrong resolution")
    assert d() == {
        job.client.address: st.collateral + escrow - MIN_FEE * 6,  # call + 5 inner
        reseller.address: ASSET_OPTIN_MBR,  # its opt-in MBR back; no NFT, no collateral
        jc.address: -(st.collateral + ASSET_OPTIN_MBR),
    }
    assert market.asset_amount(pioneer, settled.nft) == held_by_pioneer + 1
    assert jc.state().status == Status.REJECTED
    first = res.inner_txns[0]
    assert first["type"] == "axfer" and first["arcv"] == pioneer and first["aclose"] == pioneer


def test_pass_liquidate_after_prepare_alone_refused(market: Market, settled: Job) -> None:
    """prepare_delivery alone (the issue 12 escrow lock: opt in, then give the map away or
    destroy it) is refused (`deliver_in_group`); the Job never holds an empty holding, so
    liquidation pays the client whatever happens to the asset."""
    from algosdk import transaction
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, suggested, twsig
    from tests.contracts.conftest import EXEC_WINDOW

    job, reseller = _bought_and_funded(market, settled)
    jc = job.app
    assert jc is not None and settled.provider is not None
    st = jc.state()
    atc = AtomicTransactionComposer()
    mbr = transaction.PaymentTxn(
        reseller.address, suggested(market.algod), jc.address, ASSET_OPTIN_MBR
    )
    jc.add_call(
        atc,
        reseller,
        "prepare_delivery",
        [twsig(mbr, reseller), settled.nft],
        inner=2,
        st=st,
        template_boxes=[pioneer_box_name(st.cell, st.kind)],
    )
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    pioneer = settled.provider.address
    _opt_out(market, reseller, settled.nft, pioneer)  # the unit goes to the pioneer
    market.ln.advance_time(EXEC_WINDOW + 5)
    before = market.balance(job.client.address)
    jc.liquidate(job.client)
    assert jc.state().status == Status.LIQUIDATED
    assert market.asset_amount(jc.address, settled.nft) is None  # never opted in
    assert market.balance(job.client.address) - before > st.collateral  # + escrow back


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
