"""Faults and adversaries on the localnet (issue item 7): a robot killed mid-task (the job is
liquidated, the client receives the collateral) and a robot that bids below its own cost and
never delivers (it loses its collateral and its reputation shows it). The lost announcement and
the restarted robot are in test_daemon_kill9.py; the forged Zenoh message and the client that
rejects valid work in test_daemon_lifecycle.py."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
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
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")


def test_crashed_robot_is_liquidated_and_underbidder_loses_collateral(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    tc, client = new_market(localnet)
    cell1, cell2 = cell_near(20.0, -10.0), cell_near(-20.0, 10.0)
    (x1, y1), (x2, y2) = cell_xy(cell1), cell_xy(cell2)
    api = str(ipfs_node.api)
    # the adversary sits by cell 1 and bids half its cost; the crasher sits by cell 2
    cheat = make_robot(
        localnet,
        tmp_path,
        "cheat",
        "j100_0003",
        tc.app_id,
        api,
        (x1 - 2, y1),
        fault="never-deliver",
        floor_margin=-0.5,
    )
    crash = make_robot(
        localnet,
        tmp_path,
        "crash",
        "j100_0003",
        tc.app_id,
        api,
        (x2 - 2, y2),
        fault="crash-after-funded",
    )
    for r in (cheat, crash):
        r.start()
    for r in (cheat, crash):
        r.wait_ready()
    results: dict[int, OrderResult] = {}
    try:
        with IpfsClient(ipfs_node.api) as ipfs:
            buyer = Buyer(localnet.algod(), tc.app_id, client, ipfs=ipfs)
            orders = tmp_path / "orders"  # one state directory per order

            def run(i: int, cell: str) -> None:
                req = OrderRequest(
                    cell=cell,
                    reserve_microalgo=300_000_000,
                    bid_window_s=6,
                    exec_window_s=12,
                    review_window_s=5,
                )
                results[i] = buyer.run(
                    req, policy=Policy.VERIFY, tidy=False, state_dir=orders / f"order-{i}"
                )

            t1 = threading.Thread(target=run, args=(1, cell1))
            t1.start()
            # job 2 only once the cheat leads job 1 (one auction at a time per robot)
            wait_until(
                lambda: tc.job_counter() >= 1 and tc.job(1).best_bidder == cheat.address,
                10,
                "the cheat to lead job 1",
            )
            t2 = threading.Thread(target=run, args=(2, cell2))
            t2.start()
            t1.join(timeout=90)
            t2.join(timeout=90)
        assert crash.proc is not None and crash.proc.wait(timeout=10) == 137  # died mid-task
    finally:
        cheat.stop()
        crash.stop()
    r1, r2 = results[1], results[2]
    assert (r1.winner, r2.winner) == (cheat.address, crash.address)
    for res in (r1, r2):
        assert res.outcome == "liquidated", res
        assert res.asset_id == 0 and res.collateral_microalgo > 0
        assert res.collateral_received_microalgo == res.collateral_microalgo  # the client got it
        st = JobClient(localnet.algod(), res.job_app).state()
        assert st.status == Status.LIQUIDATED and st.escrow is not None
        assert localnet.algod().account_info(st.escrow)["amount"] == 0  # type: ignore[index, call-overload]
    # the cheat bid below its own cost (its floor is half the cost) and never minted anything
    rec = cheat.status().jobs[1]
    assert rec.cost_usd is not None and rec.last_bid_microalgo is not None
    cost_microalgo = rec.cost_usd * 1_000_000 / 0.2
    assert rec.last_bid_microalgo < cost_microalgo * 0.6
    assert created_assets(localnet, cheat.address) == []
    for robot in (cheat, crash):
        rep = tc.reputation(robot.address)
        assert rep is not None and (rep.failed, rep.completed, rep.earned) == (1, 0, 0)
