"""Mesh messages are hints: a flood of validly signed fake job announcements and bid notices
from strangers changes nothing the client or the robot reports, and costs bounded memory and a
bounded number of log lines (real localnet, real Zenoh, a real robot daemon)."""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path
from typing import Any, cast

import pytest
from algosdk import account

from mob.contracts.clients.template_client import TemplateClient
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.follower import EventFollower
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
from mob.robot_client.customer.auction import MAX_NOTICES_PER_JOB
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.mesh.transport import (
    BidNotice,
    JobAnnouncement,
    MeshConfig,
    MeshTransport,
    key_expr,
    sign_message,
)
from mob.robot_client.robot.hints import AnnouncementCheck
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    make_robot,
    new_market,
    wait_until,
    zenoh_router,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

FLOOD = 10_000
SYBILS = 50  # strangers with a key each: under every per-sender limit


def _announcement(tc: TemplateClient, job_id: int, cell: str, kind: str = "map") -> JobAnnouncement:
    return JobAnnouncement(
        market=tc.app_id,
        job_id=job_id,
        kind=kind,  # type: ignore[arg-type]
        cell=cell,
        reserve_microalgo=1,
        bid_deadline=0,
    )


def test_an_announcement_counts_only_for_a_job_on_chain_as_announced(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    tc, client = new_market(localnet)
    cell = cell_near(5.0, 5.0)
    buyer = Buyer(localnet.algod(), tc.app_id, client, orders_dir=tmp_path)
    reads = {"counter": 0}
    real_counter = tc.job_counter

    def counting_counter() -> int:
        reads["counter"] += 1
        return real_counter()

    tc.job_counter = counting_counter  # type: ignore[method-assign]
    check = AnnouncementCheck(tc, lambda: 0, counter_every_s=3600.0)
    assert "not on chain" in (check.why_false(_announcement(tc, 1, cell)) or "")
    order = OrderRequest(cell=cell, reserve_microalgo=1_000_000, bid_window_s=30)
    with buyer.place(order, tidy=False) as run:
        job_id = run.post()
    # the counter was read once, an hour ago as far as the check knows: still refused
    assert "not on chain" in (check.why_false(_announcement(tc, job_id, cell)) or "")
    assert reads["counter"] == 1
    check = AnnouncementCheck(tc, lambda: 0, counter_every_s=0.0)
    assert check.why_false(_announcement(tc, job_id, cell)) is None
    assert "not map on" in (check.why_false(_announcement(tc, job_id, cell_near(90, 90))) or "")
    assert "not image" in (check.why_false(_announcement(tc, job_id, cell, "image")) or "")
    assert "not on chain" in (check.why_false(_announcement(tc, job_id + 1, cell)) or "")
    other = _announcement(tc, job_id, cell).model_copy(update={"market": tc.app_id + 1})
    assert "not Template" in (check.why_false(other) or "")
    # the box is read once per job id, however many announcements name it
    calls = {"n": 0}
    real_job = tc.job

    def counting_job(j: int) -> Any:
        calls["n"] += 1
        return real_job(j)

    tc.job = counting_job  # type: ignore[method-assign,assignment]
    check = AnnouncementCheck(tc, lambda: job_id)
    for _ in range(100):
        check.why_false(_announcement(tc, job_id, cell))
    assert calls["n"] == 1


def _chain_bids(
    tc: TemplateClient, algod: Any, job_id: int, from_round: int
) -> list[tuple[str, int]]:
    evs = EventFollower(algod, tc.app_id, from_round).poll(max_blocks=100_000)
    return [
        (e["bidder"], int(e["price"]))
        for e in evs
        if e["event"] == "BidPlaced" and e["job_id"] == job_id
    ]


def test_a_flood_of_signed_fakes_changes_nothing_the_client_reports(
    localnet: LocalnetHandle,
    ipfs_node: NodeStatus,
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
) -> None:
    assert ipfs_node.api
    tc, client = new_market(localnet)
    algod = localnet.algod()
    cell = cell_near(-9.0, 4.0)
    cx, cy = cell_xy(cell)
    job_id = tc.job_counter() + 1  # the order below posts the next job
    first_round = int(cast(dict[str, Any], algod.status())["last-round"])
    sk, stranger = account.generate_account()
    sybils = [account.generate_account() for _ in range(SYBILS)]
    # signed before the auction so the flood lands inside the bid window
    fake_notices = [
        sign_message("bid", BidNotice(market=tc.app_id, job_id=job_id, price_microalgo=p), sk)
        for p in range(1, FLOOD + 1)
    ]
    sybil_notices = [
        (
            addr,
            sign_message("bid", BidNotice(market=tc.app_id, job_id=job_id, price_microalgo=p), s),
        )
        for s, addr in sybils
        for p in range(1, 21)
    ]
    fake_jobs = [
        sign_message("job", _announcement(tc, 1000 + i, cell), sk) for i in range(FLOOD // 10)
    ]
    wrong_cell = [
        sign_message("job", _announcement(tc, job_id, cell_near(80.0, -80.0)), s) for s, _ in sybils
    ]
    with zenoh_router() as router:
        robot = make_robot(
            localnet,
            tmp_path,
            "honest",
            "j100_0003",
            tc.app_id,
            str(ipfs_node.api),
            (cx - 4.0, cy),
            mesh_connect=[router],
        )
        robot.start()
        robot.wait_ready()
        out: dict[str, Any] = {}
        with (
            caplog.at_level(logging.INFO, logger="mob.robot_client"),
            MeshTransport(MeshConfig(connect=[router]), client.private_key) as mesh,
            MeshTransport(MeshConfig(connect=[router]), sk) as flooder,
            IpfsClient(ipfs_node.api) as ipfs,
        ):
            buyer = Buyer(algod, tc.app_id, client, ipfs=ipfs, mesh=mesh, orders_dir=tmp_path)
            order = OrderRequest(
                cell=cell,
                reserve_microalgo=300_000_000,
                bid_window_s=14,
                exec_window_s=90,
                review_window_s=6,
            )
            t = threading.Thread(
                target=lambda: out.update(res=buyer.run(order, policy=Policy.VERIFY, tidy=False))
            )
            t.start()
            # the robot heard the real announcement and bid: now the strangers speak
            wait_until(lambda: tc.job_counter() >= job_id and tc.job(job_id).bid_count >= 1, 30,
                       "the robot's first bid")  # fmt: skip
            flood_start = time.monotonic()
            for data in fake_notices:
                flooder.session.put(key_expr(tc.app_id, "bid", job_id, stranger), data)
            for addr, data in sybil_notices:
                flooder.session.put(key_expr(tc.app_id, "bid", job_id, addr), data)
            for data in fake_jobs:
                flooder.session.put(key_expr(tc.app_id, "job", 1000), data)
            for data in wrong_cell:
                flooder.session.put(key_expr(tc.app_id, "job", job_id), data)
            flood_s = time.monotonic() - flood_start
            assert tc.job(job_id).status == Status.OPEN, "the flood must land inside the bid window"
            # bounded memory while the auction is still open
            assert buyer.notices is not None
            assert buyer.notices.size() <= MAX_NOTICES_PER_JOB
            assert len(mesh.dropped) <= 20 and len(mesh.verifier._seen) <= 10_000
            t.join(timeout=150)
            assert not t.is_alive(), "the order did not finish"
            client_drops = mesh.drops.stats()
        res: OrderResult = out["res"]
        wait_until(lambda: robot.status().jobs[job_id].outcome == "settled", 30, "robot settled")
        status = robot.status()
        robot.stop()
    assert res.outcome == "settled" and res.winner == robot.address, res
    # the client's bids are exactly the bids on chain, in order; the notices only confirm
    assert [(b.bidder, b.price_microalgo) for b in res.bids] == _chain_bids(
        tc, algod, job_id, first_round
    )
    assert all(b.source == "chain" and b.bidder == robot.address for b in res.bids)
    assert res.price_microalgo == res.bids[-1].price_microalgo
    assert any(b.notice for b in res.bids)  # the honest robot's notices were heard too
    assert "unconfirmed" not in res.model_dump_json()  # a flood changes nothing reported
    assert any("match no bid on chain" in r.getMessage() for r in caplog.records)
    assert client_drops.get("rate", 0) > 0 and client_drops.get("hint", 0) > 0
    # the robot counted only the real announcement; the fakes were dropped, not woken on
    assert status.announcements_heard == 1, status
    assert status.announcements_dropped >= SYBILS
    assert status.dropped_by_reason.get("hint", 0) >= SYBILS
    assert status.dropped_by_reason.get("rate", 0) > 0
    text = robot.log_text()
    assert "heard announcement of job 10" not in text
    assert text.count("dropped") <= 10, [ln for ln in text.splitlines() if "dropped" in ln]
    # the client's log: a few lines for 10 000+ drops, not one per message
    dropped = [r for r in caplog.records if "dropped" in r.getMessage()]
    assert len(dropped) <= 10, [r.getMessage() for r in dropped]
    print(f"flood sent in {flood_s:.1f} s; client drops {client_drops}; robot drops "
          f"{status.dropped_by_reason}")  # fmt: skip
