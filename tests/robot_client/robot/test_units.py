"""The daemon's pieces in-process: journalled signed groups (built before sending, sent once,
resumed from the recorded bytes), the event decoding, the simulated execution and the Frame."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mob.contracts.clients.client_base import Signer
from mob.engine.datasheet import get_datasheet
from mob.engine.task import TaskKind
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.follower import EventFollower
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.chain.market import Market, chain_now
from mob.robot_client.customer import Buyer, OrderRequest
from mob.robot_client.robot.config import DEFAULT_LANDER
from mob.robot_client.robot.executor import Frame, build_artifact, execute_task
from tests.robot_client.robot.daemon_helpers import cell_near, new_market

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")


def test_bid_group_is_journalled_sent_once_and_resumed(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    tc, client = new_market(localnet)
    follower = EventFollower(localnet.algod(), tc.app_id)  # from the next round on
    # no IPFS: spec CID computed locally; the request is the journalled step of an order
    buyer = Buyer(localnet.algod(), tc.app_id, client, orders_dir=tmp_path / "orders")
    order = OrderRequest(cell=cell_near(5, 5), reserve_microalgo=50_000_000, bid_window_s=60)
    with buyer.place(order) as run:
        job_id = run.post()
    sk, addr = localnet.new_account(200_000_000)
    journal = TxnJournal(tmp_path / "j.sqlite")
    m = Market(localnet.algod(), tc.app_id, Signer(addr, sk), journal)
    job = tc.job(job_id)
    intent = m.send("bid:a", "bid", lambda: m.build_bid(job, 40_000_000))
    assert intent.state == "confirmed"
    (ev,) = [e for e in m.events(intent) if e["event"] == "BidPlaced"]
    assert (ev["job_id"], ev["bidder"], ev["price"], ev["collateral"]) == (
        job_id,
        addr,
        40_000_000,
        8_000_000,
    )

    def never() -> list[object]:
        raise AssertionError("a recorded key must not be signed again")

    assert m.send("bid:a", "bid", never).state == "confirmed"  # type: ignore[arg-type]
    assert tc.job(job_id).bid_count == 1
    # recorded but never sent (a crash right after `record`): the next send resends those bytes
    lower = m.build_bid(tc.job(job_id), 30_000_000)
    journal.record("bid:b", "bid", lower)
    again = m.send("bid:b", "bid", never)  # type: ignore[arg-type]
    assert again.state == "confirmed" and again.txids == [str(s.get_txid()) for s in lower]  # type: ignore[no-untyped-call]
    st = tc.job(job_id)
    assert (st.bid_count, st.best_price, st.best_bidder) == (2, 30_000_000, addr)
    # a refused group is marked failed, never retried under the same key
    refused = m.send("bid:c", "bid", lambda: m.build_bid(tc.job(job_id), 30_000_000))
    assert refused.state == "failed" and "pc=" in (refused.error or "")
    assert tc.job(job_id).bid_count == 2
    assert abs(chain_now(localnet.algod()) - localnet.latest_timestamp()) < 30
    # the block follower saw the request and both bids (not the refused one), in order
    events = [e for e in follower.poll() if e["event"] in ("JobRequested", "BidPlaced")]
    assert [(e["event"], e.get("price")) for e in events] == [
        ("JobRequested", None),
        ("BidPlaced", 40_000_000),
        ("BidPlaced", 30_000_000),
    ]
    assert events[0]["job_id"] == job_id and events[1]["round"] < events[2]["round"]
    assert follower.poll() == []  # nothing is read twice
    journal.close()


def test_a_bid_built_on_a_stale_read_lands_when_it_names_the_rival_who_led_first(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    """Two robots read the same job and bid at once; the first to land leads, and the bid
    credits the leader's collateral, so the second must reference the first's rep box. From
    the stale read alone it is refused; naming the announced rival (`rivals=`), the same lower
    bid is taken."""
    tc, client = new_market(localnet)
    buyer = Buyer(localnet.algod(), tc.app_id, client, orders_dir=tmp_path / "orders")
    order = OrderRequest(cell=cell_near(5, 5), reserve_microalgo=50_000_000, bid_window_s=60)
    with buyer.place(order) as run:
        job_id = run.post()
    markets = []
    for name in "abc":
        sk, addr = localnet.new_account(200_000_000)
        markets.append(Market(localnet.algod(), tc.app_id, Signer(addr, sk), TxnJournal(tmp_path / f"{name}.sqlite")))  # fmt: skip
    first, blind, named = markets
    stale = tc.job(job_id)  # nobody leads yet
    assert (
        first.send("bid:1", "bid", lambda: first.build_bid(stale, 40_000_000)).state == "confirmed"
    )
    refused = blind.send("bid:1", "bid", lambda: blind.build_bid(stale, 30_000_000))
    assert refused.state == "failed" and "invalid Box reference" in (refused.error or "")
    rivals = [blind.me.address, first.me.address]
    taken = named.send("bid:1", "bid", lambda: named.build_bid(stale, 30_000_000, rivals))
    assert taken.state == "confirmed"
    st = tc.job(job_id)
    assert (st.bid_count, st.best_price, st.best_bidder) == (2, 30_000_000, named.me.address)
    for m in markets:
        m.journal.close()


def test_an_expiry_refused_because_a_bid_landed_after_the_read_awards_the_bid(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    """The client read the job with no bids, then a bid landed before the deadline: its expiry
    (built from that read, so naming no leader's rep box) is refused, and `expire` says so
    (None: award it) instead of ending the order `no_bids` over a live bid."""
    import time

    from mob.contracts.constants import Status

    tc, client = new_market(localnet)
    buyer = Buyer(localnet.algod(), tc.app_id, client, orders_dir=tmp_path / "orders")
    order = OrderRequest(cell=cell_near(5, 5), reserve_microalgo=50_000_000, bid_window_s=4)
    sk, addr = localnet.new_account(200_000_000)
    m = Market(localnet.algod(), tc.app_id, Signer(addr, sk), TxnJournal(tmp_path / "r.sqlite"))
    with buyer.place(order) as run:
        job_id = run.post()
        stale = tc.job(job_id)
        assert stale.bid_count == 0
        assert m.send("bid:1", "bid", lambda: m.build_bid(stale, 40_000_000)).state == "confirmed"
        time.sleep(max(0.0, stale.bid_deadline - chain_now(localnet.algod())) + 1.5)
        assert run.expire(stale) is None
        st = tc.job(job_id)
        assert (st.status, st.bid_count, st.best_bidder) == (Status.OPEN, 1, addr)
    m.journal.close()


def test_the_client_reads_the_auction_as_final_only_after_a_block_stamped_past_its_deadline(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    """A block's programs see the previous block's time, so a bid can land in the first block
    stamped after the deadline. `watch` returns once such a block exists (here made by a
    payment 1.5 s after the deadline), so the read it returns is final."""
    import threading
    import time

    from algosdk import transaction

    tc, client = new_market(localnet)
    buyer = Buyer(localnet.algod(), tc.app_id, client, orders_dir=tmp_path / "orders")
    order = OrderRequest(cell=cell_near(6, 5), reserve_microalgo=50_000_000, bid_window_s=3)
    algod = localnet.algod()
    with buyer.place(order) as run:
        job_id = run.post()
        deadline = tc.job(job_id).bid_deadline

        def later_block() -> None:
            time.sleep(max(0.0, deadline - chain_now(algod)) + 1.5)
            pay = transaction.PaymentTxn(
                client.address, algod.suggested_params(), client.address, 0
            )
            algod.send_transaction(pay.sign(client.private_key))  # type: ignore[no-untyped-call]

        t = threading.Thread(target=later_block)
        t.start()
        job = run.watch(job_id)
        last = algod.status()["last-round"]
        stamped = algod.block_info(last)["block"]["ts"]
        t.join()
    assert job is not None and job.bid_count == 0
    assert stamped >= deadline


def test_execution_is_simulated_and_the_artefact_deterministic() -> None:
    ds = get_datasheet("j100_0003")
    frame = Frame(DEFAULT_LANDER)
    lat, lon = frame.to_latlon(12.5, -7.25)
    x, y = frame.to_xy(lat, lon)
    assert abs(x - 12.5) < 1e-6 and abs(y + 7.25) < 1e-6
    cell = cell_near(10.0, 4.0)
    wps = frame.task_waypoints(cell, TaskKind.MAP)
    assert len(wps) >= 7  # centre + one centroid per triangle
    res = execute_task(ds, frame, (0.0, 0.0), cell, TaskKind.MAP, time_scale=10_000)
    straight = sum(
        ((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
        for a, b in zip([(0.0, 0.0), *wps[:-1]], wps, strict=True)
    )
    assert res.simulated and res.distance_m >= straight - 1e-6
    assert res.time_s == pytest.approx(res.distance_m / ds.speed_m_s, rel=0.05)
    img = execute_task(
        get_datasheet("j100_0005"), frame, (0.0, 0.0), cell, TaskKind.IMAGE, time_scale=10_000
    )
    assert img.stationary_s == get_datasheet("j100_0005").picture_time_s
    a = build_artifact(cell, TaskKind.MAP, DEFAULT_LANDER, terrain_seed=3)
    b = build_artifact(cell, TaskKind.MAP, DEFAULT_LANDER, terrain_seed=3)
    assert a.raster.data == b.raster.data and a.sidecar.data == b.sidecar.data
