"""A relay hired on the market by the robot daemon itself (issue 13), on the localnet over a real
Zenoh router: the robot that wins a map behind a ridge hears where the other robot is, finds
with BackPropagation that its goal is out of the lander's reach, and requests a RELAY job with
its own key; the other robot wins it, drives to the relay point, holds it and is paid; nobody
bids on their own job and a restart of the hiring robot mid-order places no second relay."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pytest

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.customer import Buyer, OrderRequest, Policy, read_order
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.mesh.transport import MeshConfig, MeshTransport
from mob.robot_client.robot.config import RelayPolicy
from mob.robot_client.robot.facts import Facts
from mob.simulation.emulation.scenario import HostSpec, MeshScenario, Ridge, TerrainSpec
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    make_robot,
    new_market,
    wait_until,
    zenoh_router,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

RIDGE = Ridge(x0=55.0, y0=-5.0, x1=55.0, y1=90.0, height_m=15.0, width_m=6.0)
FAR = cell_near(105.0, 30.0)


def test_the_robot_cut_off_by_the_ridge_hires_a_relay_on_the_market(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    scn = tmp_path / "scenario.json"
    scn.write_text(
        MeshScenario(
            name="ridge",
            hosts=[HostSpec(name="lander", role="lander"), HostSpec(name="r1")],
            terrain=TerrainSpec(kind="flat", size_m=600.0, ridges=[RIDGE]),
        ).model_dump_json()
    )
    tc, client = new_market(localnet, step_bps=300)
    policy = RelayPolicy(
        reserve_microalgo=4_000_000_000,  # the helper's floor for 300 s: ~1100 Algo
        hold_s=300.0,
        bid_window_s=6,
        exec_window_s=120,
        review_window_s=10,
    )
    with zenoh_router() as router:
        mk = lambda name, at: make_robot(  # noqa: E731
            localnet,
            tmp_path,
            name,
            "j100_0003",
            tc.app_id,
            str(ipfs_node.api),
            at,
            mesh_connect=[router],
            scenario=scn,
            relay=policy,
            time_scale=100.0,
        )
        # the scout is nearer the far cell: it wins the map; the helper is the only candidate
        # relay, and the only robot free to bid on the RELAY job
        scout, helper = mk("scout", (30.0, 5.0)), mk("helper", (-10.0, -10.0))
        robots = [scout, helper]
        for r in robots:
            localnet.fund(r.address, 4_000_000_000)  # the relay's price, its collateral
            r.start()
        mesh = MeshTransport(MeshConfig(connect=[router]), client.private_key)
        ipfs = IpfsClient(ipfs_node.api)
        try:
            for r in robots:
                r.wait_ready()
            # each robot has heard the other's position before the first job
            wait_until(lambda: all(r.status().peers_heard > 0 for r in robots), 20, "peers")
            buyer = Buyer(
                localnet.algod(),
                tc.app_id,
                client,
                ipfs=ipfs,
                mesh=mesh,
                orders_dir=tmp_path / "orders",
            )
            order = OrderRequest(
                cell=FAR,
                reserve_microalgo=1_500_000_000,
                bid_window_s=10,
                exec_window_s=150,
                review_window_s=10,
            )
            res = buyer.run(order, policy=Policy.VERIFY)
            assert res.outcome == "settled", res
            assert res.winner == scout.address

            def relay_state() -> Any:
                return scout.status().relays.get(res.job_id)

            wait_until(lambda: relay_state() is not None, 20, "the relay decision")
            st = relay_state()
            assert st.needed and st.peers == 1 and st.order == f"relay-{res.job_id}"
            # a restart of the hiring robot in the middle of its order: it resumes the same
            # order from its journal, it does not place a second one
            wait_until(lambda: relay_state().relay_job_id > 0, 30, "the RELAY job requested")
            scout.kill9()
            scout.start()
            wait_until(lambda: bool(relay_state() and relay_state().outcome), 150, "relay ended")
            st = relay_state()
            assert st.outcome == "settled" and st.verify_ok, st
            assert st.winner == helper.address
            # two jobs on the Template, the map and one RELAY job (also after the kill -9)
            assert tc.job_counter() == 2 and {res.job_id, st.relay_job_id} == {1, 2}
            assert [p.name for p in (scout.cfg.state_dir / "orders").iterdir()] == [st.order]
            relay = read_order(scout.cfg.state_dir / "orders" / st.order)
            assert relay is not None and relay.done and relay.result is not None
            got = relay.result
            assert (got.kind, got.cell, got.outcome) == ("relay", st.cell, "settled")
            assert got.winner == helper.address and got.job_id == st.relay_job_id
            assert got.resumes >= 1
            # the scout drove into the ridge's shadow only once its relay was paid for
            j = TxnJournal(scout.cfg.state_dir / "journal.sqlite")
            try:
                drive = Facts(j).drive(res.job_id)
            finally:
                j.close()
            assert drive is not None and drive.simulated
            started = drive.ended_at - (drive.time_s + drive.stationary_s) / 100.0
            assert started >= relay.record.created + got.timeline_s["funded"] - 0.5
            # nobody bid on their own job; the helper drove to the relay cell and held it
            rec = scout.status().jobs.get(st.relay_job_id)
            assert rec is None or rec.decision_text == "declined:own_job"
            wait_until(
                lambda: helper.status().jobs[st.relay_job_id].outcome == "settled", 20, "paid"
            )
            hx, hy = helper.status().x_m, helper.status().y_m
            cx, cy = cell_xy(st.cell)
            assert abs(hx - cx) < 3.0 and abs(hy - cy) < 3.0
            rep = tc.reputation(helper.address)
            assert rep is not None and rep.completed == 1 and rep.earned == st.price_microalgo
            # its job over, the scout drove back into reach, to where it decided (30, 5) m
            wait_until(lambda: relay_state().returned, 30, "the scout back in reach")
            s = scout.status()
            assert st.start is not None and math.dist((s.x_m, s.y_m), st.start) < 1.0
            assert math.dist(st.start, (30.0, 5.0)) < 1.0
        finally:
            for r in robots:
                r.stop()
            mesh.close()
            ipfs.close()
