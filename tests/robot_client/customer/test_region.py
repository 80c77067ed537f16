"""Region orders (issue 17 item 2) between real daemons: a region whose one cell has a listed
map and two cells without. The client buys the listed map (it verifies, it is under the
reserve), orders the other two, and merges the three verified maps into one GeoTIFF mosaic
pinned on IPFS; run again, the region order changes nothing (crash-safe: journals)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mob.contracts.clients.client_base import Signer, asset_holding
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy
from mob.robot_client.customer.region import RegionOrder, region_cells
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.maps import resale
from tests.robot_client.robot.daemon_helpers import cell_xy, latlon, make_robot, new_market

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

CENTRE = (12.0, 12.0)  # m east / north of the lander
RADIUS_M = 4.0  # the cell of the point and its two nearest neighbours


def test_region_order_buys_orders_and_merges(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    api = str(ipfs_node.api)
    algod = localnet.algod()
    lat, lon = latlon(*CENTRE)
    cells = region_cells(lat, lon, RADIUS_M)
    assert len(cells) == 3, cells
    tc, seller = new_market(localnet)
    sk, addr = localnet.new_account(3_000_000_000)
    client = Signer(addr, sk)
    x, y = cell_xy(cells[0])
    robots = [
        make_robot(localnet, tmp_path, n, "j100_0003", tc.app_id, api, (x + dx, y))
        for n, dx in (("r1", 3.0), ("r2", -3.0))
    ]
    for r in robots:
        r.start()
    for r in robots:
        r.wait_ready()
    windows = {"bid_window_s": 8, "exec_window_s": 90, "review_window_s": 5}
    try:
        with IpfsClient(ipfs_node.api) as ipfs:
            # another client had cells[0] mapped and lists the map for resale
            first = Buyer(algod, tc.app_id, seller, ipfs=ipfs).run(
                OrderRequest(cell=cells[0], reserve_microalgo=300_000_000, **windows),
                policy=Policy.VERIFY,
                state_dir=tmp_path / "seller-order",
            )
            assert first.outcome == "settled", first
            resale.sell(tc, seller, first.asset_id, 20_000_000)
            buyer = Buyer(algod, tc.app_id, client, ipfs=ipfs)
            order = OrderRequest(cell=cells[0], reserve_microalgo=300_000_000, **windows)
            sdir = tmp_path / "region"
            ro = RegionOrder.open(
                buyer, sdir, name="r", lat=lat, lon=lon, radius_m=RADIUS_M, order=order
            )
            hooked: list[str] = []
            res = ro.run(before_order=hooked.append)
            again = RegionOrder.open(
                buyer, sdir, name="r", lat=lat, lon=lon, radius_m=RADIUS_M, order=order
            ).run()
    finally:
        for r in robots:
            r.stop()
    fates = {c.cell: c for c in res.cells}
    # the hook ran once before each cell's order, never for the cell bought
    assert sorted(hooked) == sorted(cells[1:])
    assert fates[cells[0]].fate == "bought" and fates[cells[0]].asset_id == first.asset_id
    assert fates[cells[0]].price_microalgo == 20_000_000
    for c in cells[1:]:
        assert fates[c].fate == "settled" and fates[c].asset_id and fates[c].job_id, fates[c]
    assert res.spent_microalgo == sum(c.price_microalgo for c in res.cells)
    for c in res.cells:  # the client holds every cell's map
        assert asset_holding(algod, client.address, c.asset_id) == 1
    # one job for the seller's order and one per cell order (a cell nobody bid on is ordered
    # again, in its own journal): nothing twice
    orders = [d for d in sdir.iterdir() if (d / "journal.sqlite").is_file()]
    assert len(orders) >= 2 and tc.job_counter() == 1 + len(orders)
    m = res.mosaic
    assert m is not None and m.missing_cells == [] and m.gap_pixels == 0
    assert {s["cell"] for s in m.sources} == set(cells)
    assert set(m.cids) == {"geotiff", "preview", "manifest"}
    # the manifest cites the cell NFTs and the files it describes (by sha256 and CID)
    doc = json.loads(Path(m.files["manifest"]).read_text())
    assert sorted(s["asset_id"] for s in doc["sources"]) == sorted(c.asset_id for c in res.cells)
    import hashlib

    tif = Path(m.files["geotiff"]).read_bytes()
    assert doc["files"]["geotiff"]["sha256"] == hashlib.sha256(tif).hexdigest()
    assert doc["files"]["geotiff"]["cid"] == m.cids["geotiff"]
    with IpfsClient(ipfs_node.api) as ipfs:
        assert ipfs.cat(m.cids["geotiff"]) == tif  # pinned: the same bytes
    tifffile = pytest.importorskip("tifffile")
    arr = tifffile.imread(io.BytesIO(tif))
    assert arr.shape == (m.height_px, m.width_px) and np.isfinite(arr).sum() >= m.region_pixels
    # run again: the same fates, the same mosaic bytes, nothing bought or ordered again
    assert [c.model_dump() for c in again.cells] == [c.model_dump() for c in res.cells]
    assert again.mosaic is not None and again.mosaic.cids == m.cids

    # `mob map mosaic --region` finds the same maps on chain (every delivered map of the
    # cells: the seller's too) and writes the same raster
    from mob.scripts.cli import app

    env = {
        "ALGOD_SERVER": localnet.algod_server,
        "ALGOD_TOKEN": localnet.token,
        "IPFS_API": api,
        "MOB_HOME": str(tmp_path / "home"),
    }
    out = tmp_path / "cli" / "m.tif"
    cli = CliRunner().invoke(
        app,
        ["map", "mosaic", "--region", f"{lat},{lon},{RADIUS_M}", "--app-id", str(tc.app_id),
         "--out", str(out), "--json"],
        env=env,
    )  # fmt: skip
    assert cli.exit_code == 0, cli.output
    rep = json.loads(cli.stdout)
    assert rep["missing_cells"] == [] and rep["gap_pixels"] == 0 and rep["skipped"] == []
    assert out.read_bytes() == tif
