"""End to end on the localnet with three robot daemon processes competing over Zenoh + chain:
descending auction with re-bids (the robot with the lowest floor wins), award, escrow funded by
rekey, simulated execution, IPFS + NFT, verification, payment; a client that rejects valid
work; a forged Zenoh message dropped and logged by every robot."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import pytest
from typer.testing import CliRunner

from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.template_client import JobInfo
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.mesh.transport import MeshConfig, MeshTransport
from tests.robot_client.robot.daemon_helpers import (
    Robot,
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
    zenoh_router,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

CELL_A = cell_xy(cell_near(12.0, 8.0))  # task cell centre, metres east/north of the lander


@pytest.fixture(scope="module")
def fleet(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[dict[str, Any]]:
    assert ipfs_node.api
    root = tmp_path_factory.mktemp("fleet")
    tc, client = new_market(localnet, step_bps=300)
    with zenoh_router() as router:
        mk = lambda name, ds, at: make_robot(  # noqa: E731
            localnet, root, name, ds, tc.app_id, str(ipfs_node.api), at, mesh_connect=[router]
        )
        robots = {
            # same robot type 2 m vs 3 m from the cell: costs within the 20 % margin, so they
            # undercut each other until the rival reaches its floor
            "near": mk("near", "j100_0003", (CELL_A[0] - 2.0, CELL_A[1])),
            "rival": mk("rival", "j100_0003", (CELL_A[0] + 3.0, CELL_A[1])),
            "far": mk("far", "a200_0001", (-30.0, -25.0)),
        }
        for r in robots.values():
            r.start()
        for r in robots.values():
            r.wait_ready()
        mesh = MeshTransport(MeshConfig(connect=[router]), client.private_key)
        ipfs = IpfsClient(ipfs_node.api)
        buyer = Buyer(
            localnet.algod(), tc.app_id, client, ipfs=ipfs, mesh=mesh, orders_dir=root / "orders"
        )
        try:
            yield {"tc": tc, "client": client, "robots": robots, "buyer": buyer, "router": router}
        finally:
            for r in robots.values():
                r.stop()
            mesh.close()
            ipfs.close()


def _order(cell: str, **over: Any) -> OrderRequest:
    fields: dict[str, Any] = {
        "cell": cell,
        "reserve_microalgo": 400_000_000,
        "bid_window_s": 14,
        "exec_window_s": 90,
        "review_window_s": 8,
    }
    fields.update(over)
    return OrderRequest(**fields)


def test_three_robots_compete_lowest_floor_wins_and_job_settles(
    fleet: dict[str, Any], localnet: LocalnetHandle
) -> None:
    buyer: Buyer = fleet["buyer"]
    robots: dict[str, Robot] = fleet["robots"]
    # a long window: the re-bid war must end at the rival's floor, not at the deadline
    res = buyer.run(_order(cell_near(*CELL_A), bid_window_s=22), policy=Policy.VERIFY, tidy=False)
    assert res.outcome == "settled", res
    near, rival = robots["near"], robots["rival"]
    assert res.winner == near.address
    chain_bids = [b for b in res.bids if b.source == "chain"]
    # the two j100_0003 robots undercut each other: re-bids happened, prices only went down
    assert len({b.bidder for b in chain_bids}) >= 2 and len(chain_bids) >= 3
    prices = [b.price_microalgo for b in chain_bids]
    assert prices == sorted(prices, reverse=True) and len(set(prices)) == len(prices)
    assert res.verify_ok and res.failed_checks == []
    # mesh: the client heard signed bid notices (they only confirm chain bids); robots heard
    # the announcement
    assert all(b.source == "chain" for b in res.bids)
    assert any(b.notice for b in res.bids)
    st_near, st_rival = near.status(), rival.status()
    assert st_near.announcements_heard >= 1
    rec = st_near.jobs[res.job_id]
    assert rec.floor_microalgo is not None and res.price_microalgo >= rec.floor_microalgo
    rival_rec = st_rival.jobs[res.job_id]
    assert rival_rec.floor_microalgo is not None
    assert res.price_microalgo < (rival_rec.my_best_microalgo or 0)
    assert rec.floor_microalgo < rival_rec.floor_microalgo  # closer robot, cheaper
    # the war ended because the rival hit its floor: one more 3 % step would go below it
    assert res.price_microalgo < rival_rec.floor_microalgo * 1.04 + 1_000
    # payment, NFT and reputation on chain
    tc = fleet["tc"]
    algod = localnet.algod()
    st = JobClient(algod, res.job_app).state()
    assert st.status == Status.SETTLED and st.nft == res.asset_id
    held: Any = algod.account_asset_info(fleet["client"].address, res.asset_id)
    assert held["asset-holding"]["amount"] == 1
    rep = tc.reputation(near.address)
    assert rep is not None and (rep.completed, rep.earned) == (1, res.price_microalgo)
    assert len(created_assets(localnet, near.address)) == 1
    # the robot drove there in the simulation and its status says so
    wait_until(lambda: near.status().jobs[res.job_id].outcome == "settled", 15, "near settled")
    assert near.status().distance_m > 5.0
    # outbid robots withdraw the collateral the Template credited them
    wait_until(lambda: tc.reputation(rival.address).refundable == 0, 15, "refund withdrawn")  # type: ignore[union-attr]
    # and their record of the job ends too: outbid is "lost", not open for ever
    wait_until(lambda: rival.status().jobs[res.job_id].outcome == "lost", 15, "rival lost")
    # closing the job deletes the Job app and credits the client the minimum balances
    with buyer.reopen(str(res.state_dir)) as run:
        run.tidy(res.job_id)
    assert not tc.job_exists(res.job_id)
    assert tc.reputation(fleet["client"].address).refundable == 0  # type: ignore[union-attr]
    # `mob robot status` shows the same state
    from mob.scripts.cli import app

    out = CliRunner().invoke(
        app, ["robot", "status", "--state-dir", str(near.cfg.state_dir), "--json"]
    )
    assert out.exit_code == 0, out.output
    shown = json.loads(out.stdout)[0]
    assert shown["alive"] is True and shown["jobs"][str(res.job_id)]["outcome"] == "settled"


def test_client_rejecting_valid_work_shows_in_its_reputation(
    fleet: dict[str, Any], localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    """Through the CLI: `mob order run --auto --policy reject` against the same market."""
    from mob.core.keys import write_key
    from mob.scripts.cli import app

    tc = fleet["tc"]
    client = fleet["client"]
    before = tc.reputation(client.address)
    key = write_key(tmp_path / "client.key", client.private_key)
    cell = cell_near(CELL_A[0] + 6, CELL_A[1] - 4)
    args = [
        "order",
        "run",
        "--cell",
        cell,
        "--reserve",
        "400",
        "--bid-window",
        "14",
        "--exec-window",
        "90",
        "--review-window",
        "8",
        "--key",
        str(key),
        "--app-id",
        str(tc.app_id),
        "--ipfs-api",
        str(ipfs_node.api),
        "--connect",
        fleet["router"],
        "--auto",
        "--policy",
        "reject",
        "--json",
    ]
    env = {
        "ALGOD_SERVER": localnet.algod_server,
        "ALGOD_TOKEN": localnet.token,
        "MOB_HOME": str(tmp_path / "mob"),  # the order's journal lives here, not in ~
    }
    out = CliRunner().invoke(app, args, env=env)
    assert out.exit_code == 0, out.output
    res = json.loads(out.stdout)
    assert res["outcome"] == "rejected" and res["verify_ok"] is True  # the map was fine
    assert res["reason"] == "client policy: reject every delivery"
    assert res["collateral_received_microalgo"] == res["collateral_microalgo"] > 0
    after = tc.reputation(client.address)
    assert after is not None
    assert after.rejections_as_client == (before.rejections_as_client if before else 0) + 1
    winner = tc.reputation(str(res["winner"]))
    assert winner is not None and winner.rejected_as_provider == 1


def test_forged_zenoh_message_is_dropped_and_logged(fleet: dict[str, Any], tmp_path: Path) -> None:
    import base64

    from algosdk import account

    from mob.robot_client.mesh.transport import JobAnnouncement, key_expr, sign_message

    tc = fleet["tc"]
    sk, _ = account.generate_account()  # type: ignore[no-untyped-call]
    body = JobAnnouncement(
        market=tc.app_id,
        job_id=999,
        kind="map",
        cell=cell_near(0, 0),
        reserve_microalgo=1,
        bid_deadline=0,
    )
    env = json.loads(sign_message("job", body, sk))
    env["sender"] = fleet["client"].address  # speak for the client: the signature cannot match
    forged = json.dumps(env).encode()
    assert base64.b64decode(env["sig"])
    with MeshTransport(MeshConfig(connect=[fleet["router"]])) as mesh:
        wait_until(
            lambda: (
                (mesh.session.put(key_expr(tc.app_id, "job", 999), forged), True)[1]
                and all(r.status().dropped_messages >= 1 for r in fleet["robots"].values())
            ),
            15,
            "robots to drop the forged message",
            every=1.0,
        )
    for r in fleet["robots"].values():
        st = r.status()
        assert any("sig" in reason for reason in st.dropped_reasons), st.dropped_reasons
        assert 999 not in st.jobs  # never acted on
        assert "dropped message" in r.log_text()


def test_silent_client_robot_claims_after_review_window(
    fleet: dict[str, Any], localnet: LocalnetHandle
) -> None:
    """The client funds and then says nothing: the winner claims once the window is over."""
    buyer: Buyer = fleet["buyer"]
    tc = fleet["tc"]
    order = _order(cell_near(CELL_A[0] - 6, CELL_A[1] + 5), review_window_s=4)
    # the journalled steps of Algorithm 2 up to the delivery, and no review
    with buyer.place(order, name="silent") as run:
        job_id = run.post()
        job = cast(JobInfo, run.watch(job_id))  # the box outlives the auction
        assert job.best_bidder is not None
        before = tc.reputation(job.best_bidder)
        jc = run.award(job)
        run.fund(jc)
        st = run.wait_delivery(jc)
    assert st.status == Status.DELIVERED
    wait_until(lambda: jc.state().status == Status.SETTLED, 40, "the robot to claim")
    after = tc.reputation(job.best_bidder)
    assert after is not None and after.completed == (before.completed if before else 0) + 1
    # the client was never opted in: the NFT waits in the Job until it collects it (pull)
    jc.collect_nft(fleet["client"])
    held: Any = localnet.algod().account_asset_info(fleet["client"].address, st.nft)
    assert held["asset-holding"]["amount"] == 1
    # `mob order show` reads the same job from the chain
    from mob.scripts.cli import app

    env = {"ALGOD_SERVER": localnet.algod_server, "ALGOD_TOKEN": localnet.token}
    out = CliRunner().invoke(
        app, ["order", "show", str(job_id), "--app-id", str(tc.app_id), "--json"], env=env
    )
    assert out.exit_code == 0, out.output
    shown = json.loads(out.stdout)
    assert shown["job"]["status"] == "SETTLED" and shown["job_app"]["status"] == "SETTLED"
    assert shown["job_app"]["nft"] == st.nft and shown["job"]["best_bidder"] == job.best_bidder


def test_audit_verify_rechecks_every_delivered_nft(
    fleet: dict[str, Any], localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    """`mob audit verify` finds the deliveries from blocks alone and re-verifies each NFT."""
    from mob.robot_client.audit.indexer import AuditIndex
    from mob.robot_client.audit.reports import delivered_assets
    from mob.scripts.cli import app

    tc = fleet["tc"]
    index = AuditIndex(tmp_path / "audit.sqlite")
    index.sync(localnet.algod())
    if not delivered_assets(index, tc.app_id):  # run alone: make one delivery first
        res = fleet["buyer"].run(
            _order(cell_near(CELL_A[0] - 5, CELL_A[1] + 5)), policy=Policy.VERIFY
        )
        assert res.outcome == "settled", res
    env = {
        "ALGOD_SERVER": localnet.algod_server,
        "ALGOD_TOKEN": localnet.token,
        "IPFS_API": str(ipfs_node.api),
        "MOB_HOME": str(tmp_path / "home"),
    }
    out = CliRunner().invoke(app, ["audit", "verify", "--app", str(tc.app_id), "--json"], env=env)
    assert out.exit_code == 0, out.output
    report = json.loads(out.stdout)
    assert report["verified"] >= 1 and report["all_ok"] is True
    assert all(a["ok"] and a["failed"] == [] for a in report["assets"])
    assert {a["asset"] for a in report["assets"]} <= {
        int(a["index"])
        for r in fleet["robots"].values()
        for a in created_assets(localnet, r.address)
    }
