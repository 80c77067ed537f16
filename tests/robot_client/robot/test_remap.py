"""Mapping a cell again (issue 20): one robot, three successive make orders for the same cell.

Each job gets its own artefact and NFT (the sidecar and the metadata name the job, the robot
and the survey time), each settles - none is liquidated - and the audit shows three made maps
of the cell, one delivery each, with the first one the cell's pioneer.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from typing import Any

import h3
import pytest

from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.maps.arc3 import cid_from_url, parse_metadata
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

CELL = cell_near(9.0, -11.0)


def _order(**over: Any) -> OrderRequest:
    fields: dict[str, Any] = {
        "cell": CELL,
        "reserve_microalgo": 400_000_000,
        "bid_window_s": 8,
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
    root = tmp_path_factory.mktemp("remap")
    tc, client = new_market(localnet)
    x, y = cell_xy(CELL)
    robot = make_robot(
        localnet, root, "mapper", "j100_0003", tc.app_id, str(ipfs_node.api), (x + 3, y)
    )
    robot.start()
    robot.wait_ready()
    ipfs = IpfsClient(ipfs_node.api)
    try:
        yield {"tc": tc, "client": client, "robot": robot, "ipfs": ipfs, "root": root}
    finally:
        robot.stop()
        ipfs.close()


def test_one_robot_maps_the_same_cell_three_times_each_job_settles_with_its_own_nft(
    market: dict[str, Any], localnet: LocalnetHandle
) -> None:
    tc, client, robot, ipfs = market["tc"], market["client"], market["robot"], market["ipfs"]
    algod = localnet.algod()
    buyer = Buyer(algod, tc.app_id, client, ipfs=ipfs, orders_dir=market["root"] / "orders")
    results = []
    for n in range(3):
        res = buyer.run(_order(), policy=Policy.VERIFY, tidy=False, name=f"remap-{n}")
        assert res.outcome == "settled", (n, res.reason, res.failed_checks)
        assert res.verify_ok and res.failed_checks == [] and res.winner == robot.address
        results.append(res)
        wait_until(
            lambda r=res: robot.status().jobs[r.job_id].outcome == "settled", 20, "robot settled"
        )
    assets = [r.asset_id for r in results]
    assert len(set(assets)) == 3  # a new NFT per job, never the one a previous job delivered
    assert len(created_assets(localnet, robot.address)) == 3
    survey_times = set()
    for res in results:
        st = JobClient(algod, res.job_app).state()
        assert st.status == Status.SETTLED and st.nft == res.asset_id
        held: Any = algod.account_asset_info(client.address, res.asset_id)
        assert held["asset-holding"]["amount"] == 1
        prm: Any = algod.asset_info(res.asset_id)
        meta = parse_metadata(ipfs.cat(cid_from_url(prm["params"]["url"]))).properties
        assert (meta.cell, meta.job_app_id, meta.provider) == (CELL, res.job_app, robot.address)
        assert meta.survey_time
        sidecar = json.loads(ipfs.cat(meta.files["sidecar"].cid))
        assert sidecar["survey"] == {
            "job_app_id": res.job_app,
            "provider": robot.address,
            "time": meta.survey_time,
        }
        survey_times.add(meta.survey_time)
        assert robot.status().jobs[res.job_id].mode == "make"
    assert len(survey_times) == 3
    # the first job's map is the cell's pioneer; later ones do not replace it
    pioneer = tc.pioneer(int(h3.str_to_int(CELL)), 0)
    assert pioneer is not None and (pioneer.provider, pioneer.asset) == (robot.address, assets[0])
    rep = tc.reputation(robot.address)
    assert rep is not None and rep.completed == 3
    assert rep.earned == sum(r.price_microalgo for r in results)
    log = robot.log_text()
    assert "underflow" not in log and "giving up" not in log
    assert log.count("already minted for this job") == 0


def test_audit_shows_three_made_maps_of_the_cell(
    market: dict[str, Any], localnet: LocalnetHandle, tmp_path: Any
) -> None:
    from mob.robot_client.audit.indexer import AuditIndex
    from mob.robot_client.audit.reports import cell_report

    tc = market["tc"]
    idx = AuditIndex(tmp_path / "audit.sqlite")
    idx.sync(localnet.algod())
    rep = cell_report(idx, tc.app_id, int(h3.str_to_int(CELL)))
    lineages = rep["nfts"]
    assert len(lineages) == 3
    for lineage in lineages:
        assert [d["origin"] for d in lineage["deliveries"]] == ["made"]
        assert lineage["sales"] == []
