"""`mob demo --moves`: after the market demo's orders, the market's other moves (issue 17).

1. **A re-auction.** A seventh robot joins next to a fresh cell; it is the nearest, so it wins
   the cell's map, and it dies (a hard exit, as a kill -9 would) the moment its job is funded.
   The client liquidates the job at its deadline, takes the collateral, and - ordered with
   `retries=1` - requests the same task again with the dead robot excluded on chain; the
   nearest of the others wins it and delivers.
2. **A region order.** The client orders the region around a point between two cells: every
   task cell whose centre lies within the radius is ordered (two, one after the other, as the
   demo's orders are), and once each map
   is delivered and verified they are merged into one georeferenced mosaic (GeoTIFF, PNG
   preview, manifest citing the cell NFTs), pinned on IPFS.

Both run on the demo's localnet, IPFS node, Zenoh router and robot daemons; with the demo's
seed and its sequential single bids, the cells, winners and prices repeat run after run.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any, cast

from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import TemplateClient
from mob.engine.task import TaskKind
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy, RetryPolicy
from mob.robot_client.robot.config import DaemonConfig
from mob.robot_client.robot.state import read_status

#: `demo` below is the running `market_demo.MarketDemo` (its processes, names, scratch root and
#: `say`), `opts` its `DemoOptions`: duck-typed, so that this module does not import the demo
#: that imports it
MarketDemo = Any
DemoOptions = Any

log = logging.getLogger(__name__)

LOST_ROBOT = "lost_robot"  # the seventh robot's name in the summary
LOST_DATASHEET = "j100_0003"  # Table 4.7's fast, cheap, light robot
REAUCTION_EXEC_WINDOW_S = 20  # short: the dead robot's job is liquidated soon after
REGION_RADIUS_M = 3.0  # around the midpoint of two cells: those two cells


def _xy(demo: MarketDemo, cell: str) -> tuple[float, float]:
    from mob.goldberg import LocalTangentPlane, MoonGrid
    from mob.robot_client.maps.artifact import MOON_RADIUS_M

    lat, lon = MoonGrid().centre(cell)
    plane = LocalTangentPlane(demo.opts.lander[0], demo.opts.lander[1], radius_m=MOON_RADIUS_M)
    e = plane.to_enu([lat], [lon])[0]
    return float(e[0]), float(e[1])


def pick_cells(demo: MarketDemo, dirs: list[Path], used: set[str]) -> tuple[str, tuple[str, str]]:
    """The re-auction's cell - of the cells 3 to 5 rings from the lander's not ordered yet,
    the one farthest from every robot where it stands now - and two neighbouring cells for
    the region, as far from that one as the ring allows."""
    from mob.goldberg import MoonGrid

    g = MoonGrid()
    home = g.cell(*demo.opts.lander)
    ring = sorted(c for k in (3, 4, 5) for c in g.ring(home, k) if c not in used)
    robots = []
    for d in dirs:
        st = read_status(d)
        robots.append((st.x_m, st.y_m))

    def clearance(c: str) -> float:
        x, y = _xy(demo, c)
        return min(math.hypot(x - rx, y - ry) for rx, ry in robots)

    lost = max(ring, key=lambda c: (round(clearance(c), 3), c))
    at = _xy(demo, lost)
    far = [c for c in ring if c != lost and c not in g.ring(lost, 1)]
    first = max(far, key=lambda c: (round(math.dist(_xy(demo, c), at), 3), c))
    second = min(c for c in g.ring(first, 1) if c not in used and c != lost)
    return lost, (first, second)


def start_lost_robot(
    demo: MarketDemo, algod: AlgodClient, app_id: int, owner: Signer, ipfs_api: str,
    router: str, cell: str,
) -> Path:  # fmt: skip
    """The seventh daemon, at `cell`'s centre, with margin 0 and the `crash-after-funded`
    fault: it wins the cell and exits hard once its job is funded."""
    from mob.core.keys import write_key
    from mob.goldberg import MoonGrid

    d = demo.root / "robots" / LOST_ROBOT
    d.mkdir(parents=True, exist_ok=True)
    cfg = DaemonConfig(
        datasheet=LOST_DATASHEET,
        key_file=write_key(d / "owner.key", owner.private_key),
        state_dir=d,
        start=MoonGrid().centre(cell),
        lander=demo.opts.lander,
        app_id=app_id,
        algod_server=cast(str, algod.algod_address),
        algod_token=cast(str, algod.algod_token),
        ipfs_api=ipfs_api,
        mesh_connect=[router],
        time_scale=demo.opts.time_scale,
        terrain_seed=demo.opts.seed,
        bidding=demo.opts.auction,
        margin=0.0,
        fault="crash-after-funded",
    )
    demo.spawn(LOST_ROBOT, cfg, owner.address)
    return d


def run_moves(
    demo: MarketDemo,
    algod: AlgodClient,
    tc: TemplateClient,
    buyer: Buyer,
    lost_owner: Signer,
    ipfs_api: str,
    router: str,
    dirs: list[Path],
    used: set[str],
    progress: Any,
    opts: DemoOptions,
    reserve: int,
) -> dict[str, Any]:
    """Both moves, one after the other; returns what the summary shows of them."""
    say, name = demo.say, demo.names.get
    lost_cell, (c1, c2) = pick_cells(demo, dirs, used)

    # -- 1. a robot dies mid-task; its job is liquidated and re-auctioned ---------------------
    lost_dir = start_lost_robot(demo, algod, tc.app_id, lost_owner, ipfs_api, router, lost_cell)
    demo.wait_robots([lost_dir])
    say(f"{LOST_ROBOT} ({LOST_DATASHEET}) joins at cell {lost_cell}; it will die once funded")
    order = OrderRequest(
        kind=TaskKind.MAP,
        cell=lost_cell,
        reserve_microalgo=reserve,
        bid_window_s=opts.bid_window_s,
        exec_window_s=REAUCTION_EXEC_WINDOW_S,
        review_window_s=opts.review_window_s,
    )
    say(f"client orders map of cell {lost_cell} with one re-auction allowed (--retries 1)")
    res: OrderResult = buyer.run(
        order,
        policy=Policy.VERIFY,
        progress=progress,
        name="reauction",
        retry=RetryPolicy(retries=1),
    )
    proc = demo.procs[LOST_ROBOT]
    # the finished attempts, then the last one (the order's own result)
    attempts = [
        {
            "attempt": a.attempt + 1,
            "job": a.job_id,
            "winner": name(a.winner or "", "-"),
            "price_algo": a.price_microalgo / 1e6,
            "collateral_received_algo": a.collateral_received_microalgo / 1e6,
            "outcome": a.outcome,
        }
        for a in res.attempts
    ] + [
        {
            "attempt": res.attempt + 1,
            "job": res.job_id,
            "winner": name(res.winner or "", "-"),
            "price_algo": res.price_microalgo / 1e6,
            "collateral_received_algo": 0.0,
            "outcome": res.outcome,
        }
    ]
    reauction = {
        "cell": lost_cell,
        "lost_robot_exit": proc.poll(),
        "attempts": attempts,
        "excluded": [name(x, x) for x in res.excluded],
        "outcome": res.outcome,
        "winner": name(res.winner or "", ""),
        "job": res.job_id,
        "price_algo": res.price_microalgo / 1e6,
        "verified": res.verify_ok,
    }
    say(
        "re-auction: "
        + "; ".join(f"job {a['job']} {a['outcome']} ({a['winner']})" for a in attempts)
        + f"; {res.outcome}"
    )

    # -- 2. a region order, merged into one mosaic ---------------------------------------------
    demo.wait_idle(dirs)
    region = _region(demo, buyer, c1, c2, opts, reserve, dirs)
    return {"reauction": reauction, "region": region}


def _region(
    demo: MarketDemo,
    buyer: Buyer,
    c1: str,
    c2: str,
    opts: DemoOptions,
    reserve: int,
    dirs: list[Path],
) -> dict[str, Any]:
    from mob.goldberg import MoonGrid
    from mob.robot_client.customer.region import RegionOrder

    g = MoonGrid()
    (la1, lo1), (la2, lo2) = g.centre(c1), g.centre(c2)
    lat, lon = (la1 + la2) / 2, (lo1 + lo2) / 2
    say = demo.say
    order = OrderRequest(
        kind=TaskKind.MAP,
        cell=c1,
        reserve_microalgo=reserve,
        bid_window_s=opts.bid_window_s,
        exec_window_s=opts.exec_window_s,
        review_window_s=opts.review_window_s,
    )
    say(f"client orders the region {lat:.6f},{lon:.6f} radius {REGION_RADIUS_M:g} m")
    t0 = time.monotonic()
    ro = RegionOrder.open(
        buyer,
        demo.root / "orders" / "client" / "region",
        name="region",
        lat=lat,
        lon=lon,
        radius_m=REGION_RADIUS_M,
        order=order,
        # one cell after the other, each once every robot is idle (as the demo's orders): which
        # robot takes which cell is then a function of the seed, not of who priced first
        parallel=1,
    )
    out = ro.run(
        progress=lambda cell, what: say(f"region cell {cell}: {what}"),
        before_order=lambda cell: demo.wait_idle(dirs),
    )
    m = out.mosaic
    cells = [
        {
            "cell": c.cell,
            "fate": c.fate,
            "job": c.job_id,
            "asset": c.asset_id,
            "price_algo": c.price_microalgo / 1e6,
            "winner": _winner(demo, ro.dir, c.order),
        }
        for c in out.cells
    ]
    region = {
        "centre": [round(lat, 7), round(lon, 7)],
        "radius_m": REGION_RADIUS_M,
        "cells": cells,
        "spent_algo": out.spent_microalgo / 1e6,
        "missing_cells": out.missing_cells,
        "elapsed_s": round(time.monotonic() - t0, 1),
        "mosaic": None
        if m is None
        else {
            "width_px": m.width_px,
            "height_px": m.height_px,
            "metres_per_pixel": m.metres_per_pixel,
            "gap_pixels": m.gap_pixels,
            "sources": len(m.sources),
            "files": m.files,
            "cids": m.cids,
        },
    }
    if m is not None:
        say(
            f"region mosaic: {len(m.sources)} cell maps, {m.width_px}x{m.height_px} px at "
            f"{m.metres_per_pixel:g} m/px, {m.gap_pixels} gap pixels; GeoTIFF "
            f"{m.cids.get('geotiff', m.files.get('geotiff'))}"
        )
    return region


def _winner(demo: MarketDemo, region_dir: Path, order: str | None) -> str:
    """Who delivered a region cell's order (its journalled result): the order `region-<cell>`
    lives in `<region_dir>/<cell>`."""
    if not order:
        return ""
    from mob.robot_client.customer import read_order

    st = read_order(region_dir / order.removeprefix("region-"))
    if st is None or st.result is None:
        return ""
    return demo.names.get(st.result.winner or "", "")
