"""Make *or buy* on chain: a robot daemon buys the cell's existing map instead of making one.

A first client orders a map and, once it holds the pioneer's NFT, lists it on the Template's
resale market. A second client orders the same cell: the robots' make-or-buy engines price the
listed map (reviewed against the spec on IPFS) below their cost of driving there, the winner
bids in Buy mode, buys the NFT (the pioneer earns its commission) and delivers it; the Job
accepts it through the registry check, the second client verifies its lineage and pays. The
audit shows the delivery as `bought`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h3
import pytest

from mob.contracts.clients.client_base import asset_holding
from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from tests.robot_client.robot.daemon_helpers import (
    Robot,
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

CELL = cell_near(-10.0, 14.0)
LIST_PRICE = 20_000_000  # 20 Algo against ~100+ Algo to drive there and map


def _relist(market: dict[str, Any], holder: str) -> int:
    """The cell's registered map listed again by the client holding it, every robot restarted
    to crash right after buying; returns the map's asset id."""
    cell_int = int(h3.str_to_int(CELL))
    pioneer = market["tc"].pioneer(cell_int, 0)
    assert pioneer is not None
    market["tc"].list_nft(market[holder], pioneer.asset, cell_int, 0, LIST_PRICE)
    _restart(market["robots"], "crash-after-buy")
    return int(pioneer.asset)


def _restart(robots: dict[str, Robot], fault: str) -> None:
    """Every robot restarted with `fault` (`none`: healed), and ready."""
    for r in robots.values():
        r.stop()
        r.cfg = r.cfg.model_copy(update={"fault": fault})
        r.start()
    for r in robots.values():
        r.wait_ready()


def _order(**over: Any) -> OrderRequest:
    fields: dict[str, Any] = {
        "cell": CELL,
        "reserve_microalgo": 400_000_000,
        "bid_window_s": 10,
        "exec_window_s": 90,
        "review_window_s": 6,
    }
    fields.update(over)
    return OrderRequest(**fields)


@pytest.fixture(scope="module")
def market(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[dict[str, Any]]:
    assert ipfs_node.api
    root = tmp_path_factory.mktemp("buy")
    tc, client1 = new_market(localnet, commission_bps=500)
    csk, caddr = localnet.new_account(3_000_000_000)
    from mob.contracts.clients.client_base import Signer

    client2 = Signer(caddr, csk)
    x, y = cell_xy(CELL)
    robots = {
        "maker": make_robot(
            localnet, root, "maker", "j100_0003", tc.app_id, str(ipfs_node.api), (x + 3, y)
        ),
        "other": make_robot(
            localnet, root, "other", "a200_0001", tc.app_id, str(ipfs_node.api), (x - 25, y - 20)
        ),
    }
    for r in robots.values():
        r.start()
    for r in robots.values():
        r.wait_ready()
    ipfs = IpfsClient(ipfs_node.api)
    try:
        yield {
            "tc": tc,
            "client1": client1,
            "client2": client2,
            "robots": robots,
            "ipfs": ipfs,
            "orders": root / "orders",  # the clients' order journals
        }
    finally:
        for r in robots.values():
            r.stop()
        ipfs.close()


def test_robot_buys_the_listed_map_instead_of_making_it(
    market: dict[str, Any], localnet: LocalnetHandle
) -> None:
    tc = market["tc"]
    algod = localnet.algod()
    robots: dict[str, Robot] = market["robots"]
    ipfs = market["ipfs"]
    # 1. make: the first order is mapped by a robot that drives there
    first = Buyer(algod, tc.app_id, market["client1"], ipfs=ipfs, orders_dir=market["orders"]).run(
        _order(), policy=Policy.VERIFY, tidy=False, name="first"
    )
    assert first.outcome == "settled", first
    maker = next(r for r in robots.values() if r.address == first.winner)
    cell_int, nft = int(h3.str_to_int(CELL)), first.asset_id
    pioneer = tc.pioneer(cell_int, 0)
    assert pioneer is not None and (pioneer.provider, pioneer.asset) == (maker.address, nft)
    wait_until(lambda: maker.status().jobs[first.job_id].outcome == "settled", 20, "maker done")
    assert maker.status().jobs[first.job_id].mode == "make"

    # 2. the first client lists the pioneer's map on the resale market
    tc.list_nft(market["client1"], nft, cell_int, 0, LIST_PRICE)
    seller_before = algod.account_info(market["client1"].address)["amount"]  # type: ignore[index, call-overload]
    credit_before = tc.reputation(maker.address).refundable  # type: ignore[union-attr]
    minted_before = {r.name: len(created_assets(localnet, r.address)) for r in robots.values()}
    driven_before = {r.name: r.status().distance_m for r in robots.values()}

    # 3. buy: a second client orders the same cell; the winner buys and delivers that NFT
    second = Buyer(algod, tc.app_id, market["client2"], ipfs=ipfs, orders_dir=market["orders"]).run(
        _order(), policy=Policy.VERIFY, tidy=False, name="second"
    )
    assert second.outcome == "settled", (second.reason, second.failed_checks)
    assert second.verify_ok and second.failed_checks == []
    assert second.asset_id == nft  # the very NFT the pioneer minted
    winner = next(r for r in robots.values() if r.address == second.winner)
    rec = wait_until(
        lambda: (j := winner.status().jobs[second.job_id]).outcome == "settled" and j, 20, "done"
    )
    assert rec.mode == "buy" and rec.buy_asset == nft and rec.asset_id == nft
    assert second.price_microalgo < first.price_microalgo  # buying beat driving
    # priced on the listing: never below what the map cost it
    assert second.price_microalgo >= LIST_PRICE
    # nothing minted, nothing driven for the bought job
    assert len(created_assets(localnet, winner.address)) == minted_before[winner.name]
    assert winner.status().distance_m == pytest.approx(driven_before[winner.name])
    assert "bought map asset" in winner.log_text()

    # money and registry: seller paid, pioneer's commission credited, pioneer unchanged
    commission = LIST_PRICE * 500 // 10_000
    seller_after = algod.account_info(market["client1"].address)["amount"]  # type: ignore[index, call-overload]
    assert seller_after - seller_before >= LIST_PRICE - commission  # + listing MBR back
    if winner.address != maker.address:  # a pioneer buying its own map owes itself nothing
        credited = tc.reputation(maker.address).refundable  # type: ignore[union-attr]
        withdrawn = credited < credit_before + commission
        assert withdrawn or credited - credit_before == commission
    held: Any = algod.account_asset_info(market["client2"].address, nft)
    assert held["asset-holding"]["amount"] == 1
    # the pioneer is unchanged; the sale recorded its buyer (who alone may deliver it)
    assert tc.pioneer(cell_int, 0) == pioneer.model_copy(update={"buyer": winner.address})
    # nothing stranded: the buyer closes out of the delivered map's asset, so its opt-in's
    # 0.1 Algo is free again (a pioneer buying its own mint stays in: a creator cannot leave)
    if winner.address != maker.address:
        wait_until(lambda: asset_holding(algod, winner.address, nft) is None, 20, "closed out")
        assert f"closed out of bought asset {nft}" in winner.log_text()
    else:
        assert asset_holding(algod, winner.address, nft) == 0
    st = JobClient(algod, second.job_app).state()
    assert st.status == Status.SETTLED and st.nft == nft


def test_audit_cell_shows_made_then_bought(
    market: dict[str, Any], localnet: LocalnetHandle, tmp_path: Path
) -> None:
    from mob.robot_client.audit.indexer import AuditIndex
    from mob.robot_client.audit.reports import cell_report

    tc = market["tc"]
    idx = AuditIndex(tmp_path / "audit.sqlite")
    idx.sync(localnet.algod())
    rep = cell_report(idx, tc.app_id, int(h3.str_to_int(CELL)))
    (lineage,) = rep["nfts"]
    origins = [d["origin"] for d in lineage["deliveries"]]
    assert origins == ["made", "bought"]
    (sale,) = lineage["sales"]
    assert sale["price"] == LIST_PRICE and sale["commission"] == LIST_PRICE * 500 // 10_000
    assert lineage["commissions_microalgo"] == sale["commission"]


def test_crash_right_after_buying_neither_loses_nor_rebuys_the_map(
    market: dict[str, Any], localnet: LocalnetHandle
) -> None:
    """kill -9 equivalent between the confirmed purchase and anything the daemon notes besides
    its journal: the restarted robot delivers the NFT it bought, and buys nothing twice."""
    import threading

    from mob.robot_client.chain.journal import TxnJournal

    tc = market["tc"]
    algod = localnet.algod()
    robots: dict[str, Robot] = market["robots"]
    cell_int = int(h3.str_to_int(CELL))
    # the second client now holds the map: it lists it in turn
    nft = _relist(market, "client2")
    out: dict[str, Any] = {}
    buyer = Buyer(algod, tc.app_id, market["client1"], ipfs=market["ipfs"])
    sdir = market["orders"] / "after-crash"
    t = threading.Thread(
        target=lambda: out.update(res=buyer.run(_order(), tidy=False, state_dir=sdir))
    )
    t.start()
    crashed: list[str] = []
    while t.is_alive():
        for r in robots.values():
            assert r.proc is not None
            if r.proc.poll() is not None:
                assert r.proc.returncode == 137, r.log_text()[-2000:]
                crashed.append(r.name)
                r.start()
        t.join(timeout=0.3)
    res = out["res"]
    assert res.outcome == "settled", (res.reason, res.failed_checks)
    winner = next(r for r in robots.values() if r.address == res.winner)
    assert crashed == [winner.name]  # it crashed once, right after buying
    assert (
        res.asset_id == nft
        and algod.account_asset_info(  # type: ignore[index, call-overload]
            market["client1"].address, nft
        )["asset-holding"]["amount"]
        == 1
    )
    journal = TxnJournal(winner.cfg.state_dir / "journal.sqlite")
    try:
        buys = [i for i in journal.intents(purpose="buy") if i.key == f"buy:{res.job_id}"]
        assert [i.state for i in buys] == ["confirmed"]
        assert len(journal.intents(purpose="deliver")) >= 1
    finally:
        journal.close()
    # on chain: one sale of this listing, to the winner
    from mob.robot_client.audit.indexer import AuditIndex
    from mob.robot_client.audit.reports import cell_report

    idx = AuditIndex(winner.cfg.state_dir / "audit.sqlite")
    idx.sync(algod)
    (lineage,) = cell_report(idx, tc.app_id, cell_int)["nfts"]
    assert [s["buyer"] for s in lineage["sales"]].count(winner.address) >= 1
    assert len(lineage["sales"]) == 2  # one per listing: nothing bought twice
    assert [d["origin"] for d in lineage["deliveries"]] == ["made", "bought", "bought"]


def test_a_bought_map_whose_job_failed_is_reused_for_the_next_job(
    market: dict[str, Any], localnet: LocalnetHandle
) -> None:
    """Nothing stranded (issue 17 item 4): the robot that bought the listed map dies before
    delivering, its job is liquidated, and it keeps the NFT. Back up, it prices the next job
    on the cell on the map it holds (it is the map's last buyer, so `map_bought_by_provider`
    lets it deliver), wins, and delivers that NFT without buying anything again."""
    import threading

    tc = market["tc"]
    algod = localnet.algod()
    robots: dict[str, Robot] = market["robots"]
    cell_int = int(h3.str_to_int(CELL))
    nft = _relist(market, "client1")
    buyer = Buyer(algod, tc.app_id, market["client2"], ipfs=market["ipfs"])
    out: dict[str, Any] = {}
    t = threading.Thread(
        target=lambda: out.update(
            res=buyer.run(_order(exec_window_s=12), state_dir=market["orders"] / "lost-buy")
        )
    )
    t.start()
    t.join(timeout=120)
    first = out["res"]
    assert first.outcome == "liquidated", first
    holder = next(r for r in robots.values() if r.address == first.winner)
    assert holder.proc is not None and holder.proc.poll() == 137  # died right after buying
    assert tc.pioneer(cell_int, 0).buyer == holder.address  # type: ignore[union-attr]
    assert asset_holding(algod, holder.address, nft) == 1  # the map is still the robot's
    _restart(robots, "none")
    res = buyer.run(_order(), state_dir=market["orders"] / "reused")
    assert res.outcome == "settled" and res.winner == holder.address, res
    assert res.asset_id == nft and asset_holding(algod, market["client2"].address, nft) == 1
    rec = holder.status().jobs[res.job_id]
    assert rec.mode == "buy" and rec.buy_asset == nft and rec.buy_price == 0
    from mob.robot_client.chain.journal import TxnJournal

    journal = TxnJournal(holder.cfg.state_dir / "journal.sqlite")
    try:  # bought once, for the failed job; nothing for the job it reused the map in
        assert [i.key for i in journal.intents(purpose="buy")].count(f"buy:{res.job_id}") == 0
        assert f"buy:{first.job_id}" in [i.key for i in journal.intents(purpose="buy")]
    finally:
        journal.close()
