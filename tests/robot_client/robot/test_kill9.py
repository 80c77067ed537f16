"""Crash safety: kill -9 the robot daemon at random points of a whole job lifecycle, many times,
restart it each time; no bid, payment or NFT is lost or duplicated and the job completes.

The client never announces the job on Zenoh (a lost announcement): the robot, which listens on
the mesh, finds the job by following the Template on chain."""

from __future__ import annotations

import os
import random
import threading
from pathlib import Path
from typing import Any

import pytest

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
    zenoh_router,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

SEED = 20261213


def test_kill9_at_random_points_loses_and_duplicates_nothing(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    tc, client = new_market(localnet)
    cell = cell_near(-14.0, 6.0)
    cx, cy = cell_xy(cell)
    with zenoh_router() as router:
        robot = make_robot(
            localnet,
            tmp_path,
            "victim",
            "j100_0003",
            tc.app_id,
            str(ipfs_node.api),
            (cx - 8.0, cy - 3.0),
            time_scale=6.0,
            mesh_connect=[router],
        )
        robot.start()
        try:
            robot.wait_ready()
            out: dict[str, Any] = {}
            with IpfsClient(ipfs_node.api) as ipfs:
                buyer = Buyer(
                    localnet.algod(), tc.app_id, client, ipfs=ipfs, orders_dir=tmp_path / "orders"
                )
                order = OrderRequest(
                    cell=cell,
                    reserve_microalgo=300_000_000,
                    bid_window_s=12,  # restarts take 1.5-5 s each: leave room to bid between kills
                    exec_window_s=150,
                    review_window_s=6,
                )

                def run() -> None:
                    out["res"] = buyer.run(order, policy=Policy.VERIFY, tidy=False)

                t = threading.Thread(target=run)
                t.start()
                rng = random.Random(SEED)
                while t.is_alive() and robot.kills < 8:
                    # every third kill lands during start-up (journal replay, sweep); the others
                    # at a random point of a life that got as far as ready. Timing kills from the
                    # start alone let a loaded machine (CI: start-ups of 4-5 s) kill the robot
                    # before it ever bid, and the order ended without bids.
                    if robot.kills % 3 == 2:
                        t.join(timeout=rng.uniform(0.1, 1.0))
                    else:
                        robot.wait_ready()
                        t.join(timeout=rng.uniform(0.4, 3.5))
                    if t.is_alive():
                        robot.kill9()
                        robot.start()
                t.join(timeout=150)
                assert not t.is_alive(), "the order did not finish"
            robot.wait_ready()
            res: OrderResult = out["res"]
            assert res.outcome == "settled", (res, robot.log_text()[-3000:])
            wait_until(
                lambda: robot.status().jobs[res.job_id].outcome,
                60,
                "robot to see the outcome",
                detail=lambda: robot.log_text()[-3000:],
            )
            status = robot.status()
        finally:
            robot.stop()
    assert robot.kills >= 3, f"only {robot.kills} kills landed"
    assert res.winner == robot.address and res.verify_ok
    # exactly one NFT minted, held by the client; paid exactly once
    assert len(created_assets(localnet, robot.address)) == 1
    held: Any = localnet.algod().account_asset_info(client.address, res.asset_id)
    assert held["asset-holding"]["amount"] == 1
    rep = tc.reputation(robot.address)
    assert rep is not None and (rep.completed, rep.earned) == (1, res.price_microalgo)
    # the journal: every intent settled, one delivery, bids all distinct and confirmed on chain
    j = TxnJournal(robot.cfg.state_dir / "journal.sqlite")
    try:
        assert j.intents("pending") == []
        assert [i.state for i in j.intents(purpose="deliver")] == ["confirmed"]
        bids = [i for i in j.intents(purpose="bid") if i.state == "confirmed"]
        chain_bids = [b for b in res.bids if b.source == "chain"]
        assert len(bids) == len({i.meta["price"] for i in bids}) >= 1
        assert {b.price_microalgo for b in chain_bids} <= {i.meta["price"] for i in bids}
    finally:
        j.close()
    # the announcement was never sent, the chain alone carried the job
    assert status.announcements_heard == 0 and status.mesh is True
    assert status.jobs[res.job_id].outcome == "settled"
    print(f"seed {SEED}: {robot.kills} kills, {robot.starts} starts")
