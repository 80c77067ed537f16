"""Transient outages are ridden out without a restart (the failure policy, docs/faults.md):
the robot's IPFS node goes away while it publishes the map and comes back; the robot waits,
shows it in its status, then pins, mints and delivers, and the job settles - one process, one
NFT. The in-process retry of the client is checked beside it with a test double."""

from __future__ import annotations

import os
import threading
import urllib.error
from pathlib import Path
from typing import Any

import pytest

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
from mob.robot_client.customer.record import WAITING_FACT, read_order
from mob.robot_client.customer.run import OrderRun
from mob.robot_client.ipfs import node as ipfs_nodes
from mob.robot_client.ipfs.client import IpfsClient
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")


def test_robot_rides_out_an_ipfs_outage_while_publishing(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    node_dir = tmp_path / "ipfs"
    node = ipfs_nodes.start(node_dir, api_port=None, swarm_port=None)
    assert node.api
    api_port = int(node.api.rsplit(":", 1)[1])
    try:
        tc, client = new_market(localnet)
        cell = cell_near(12.0, -9.0)
        cx, cy = cell_xy(cell)
        robot = make_robot(
            localnet,
            tmp_path,
            "patient",
            "j100_0003",
            tc.app_id,
            node.api,
            (cx - 30.0, cy),
            time_scale=8.0,  # a drive of several seconds: time to take the node away
        )
        robot.start()
        robot.wait_ready()
        out: dict[str, Any] = {}
        with IpfsClient(node.api) as ipfs:
            buyer = Buyer(
                localnet.algod(), tc.app_id, client, ipfs=ipfs, orders_dir=tmp_path / "orders"
            )
            order = OrderRequest(
                cell=cell,
                reserve_microalgo=300_000_000,
                bid_window_s=5,
                exec_window_s=150,
                review_window_s=5,
            )
            t = threading.Thread(
                target=lambda: out.update(res=buyer.run(order, policy=Policy.VERIFY, tidy=False))
            )
            t.start()
            wait_until(lambda: robot.status().state == "driving", 60, "the robot to drive")
            ipfs_nodes.stop(node_dir)
            st = wait_until(
                lambda: (s := robot.status()) and any(w.service == "ipfs" for w in s.waiting) and s,
                90,
                "the robot to wait for IPFS",
            )
            assert st.alive and st.state == "mapping", st
            assert robot.proc is not None and robot.proc.poll() is None
            back = ipfs_nodes.start(node_dir, api_port=api_port, swarm_port=None)
            assert back.api == node.api
            t.join(timeout=150)
            assert not t.is_alive(), "the order did not finish"
        res: OrderResult = out["res"]
        assert res.outcome == "settled" and res.verify_ok, (res, robot.log_text()[-3000:])
        assert robot.starts == 1 and robot.proc.poll() is None  # never restarted
        assert len(created_assets(localnet, robot.address)) == 1
        wait_until(lambda: not robot.status().waiting, 20, "the status to clear")
        log = robot.log_text()
        assert log.count("ipfs unavailable") == 1 and "ipfs is back" in log, log[-3000:]
        robot.stop()
    finally:
        ipfs_nodes.stop(node_dir)


class _Flaky(OrderRun):
    """The steps fail twice with algod unreachable, then finish (a unit-test double of the
    outage; the real restart of the localnet is a cell of `mob bench faults`)."""

    fails = 2
    seen: list[Any]

    def _steps(self) -> OrderResult:
        if self.fails:
            self.fails -= 1
            self.seen.append(self.journal.fact(WAITING_FACT))
            raise urllib.error.URLError(ConnectionRefusedError(111, "Connection refused"))
        self.seen.append(self.journal.fact(WAITING_FACT))
        return self.res


def test_order_run_waits_out_algod_and_shows_it(localnet: LocalnetHandle, tmp_path: Path) -> None:
    from mob.robot_client.customer.record import open_order_journal

    tc, client = new_market(localnet)
    buyer = Buyer(localnet.algod(), tc.app_id, client)
    order = OrderRequest(cell=cell_near(0.0, 0.0), reserve_microalgo=1_000_000)
    sdir = tmp_path / "o"
    with open_order_journal(sdir) as journal:
        run = _Flaky.place(buyer, journal, sdir, order, name="flaky")
        run.seen = []
        assert run.drive() is run.res
    first, second, last = run.seen
    assert first is None
    assert [w["service"] for w in second] == ["algod"] and second[0]["attempts"] == 1
    assert last[0]["attempts"] == 2
    st = read_order(sdir)
    assert st is not None and st.waiting == [] and st.pid is None
