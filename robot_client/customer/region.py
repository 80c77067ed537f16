"""A region of the Moon as the client sees it: its cells (Algorithm 2's decomposition of an area
into cell tasks), the verified maps delivered for them on chain, and their mosaic.

The mosaic itself is `mob.robot_client.maps.mosaic`; here the client finds which NFTs to merge
(every map delivered to a Job of this market for a cell of the region, from the audit index:
blocks alone), verifies each one trustlessly (`verify_asset`, the bytes it checked are the
bytes merged), writes the GeoTIFF, the preview and the manifest, and optionally pins all three
on IPFS (the manifest, which cites the cell NFTs and the files' CIDs, is the artefact's CID).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h3
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, Field

from mob.robot_client.audit.indexer import AuditIndex
from mob.robot_client.audit.reports import delivered_assets, requested_cells
from mob.robot_client.customer.buyer import Buyer
from mob.robot_client.customer.order import TASK_RESOLUTION, OrderRequest
from mob.robot_client.customer.reauction import RetryPolicy
from mob.robot_client.customer.review import Policy
from mob.robot_client.errors import MapArtifactError, OrderError
from mob.robot_client.maps.mosaic import (
    CellMap,
    Mosaic,
    Rule,
    build_mosaic,
    geotiff_bytes,
    manifest,
    preview_png,
)

log = logging.getLogger(__name__)


def parse_region(text: str, field: str = "region") -> tuple[float, float, float]:
    """'LAT,LON,RADIUS_M' -> (lat, lon, radius_m), naming `field` on bad input."""
    try:
        lat_s, lon_s, r_s = text.split(",")
        lat, lon, radius = float(lat_s), float(lon_s), float(r_s)
    except ValueError:
        raise OrderError(f"{field}: expected LAT,LON,RADIUS_M, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise OrderError(f"{field}: {text!r} is outside lat [-90, 90], lon [-180, 180]")
    if not 0 <= radius <= 1000:
        raise OrderError(f"{field}: radius {r_s!r} m must be within [0, 1000]")
    return lat, lon, radius


def region_cells(lat: float, lon: float, radius_m: float) -> list[str]:
    """The task cells (resolution 12) whose centres lie within `radius_m` of (lat, lon)."""
    from mob.goldberg import MoonGrid

    return MoonGrid().region(lat, lon, radius_m, TASK_RESOLUTION)


def delivered_maps(index: AuditIndex, template: int, cells: list[str]) -> dict[str, list[int]]:
    """Asset ids of the maps delivered to this market's Jobs for each cell, oldest first."""
    want = {h3.str_to_int(c): c for c in cells}
    job_cell = requested_cells(index, template)
    out: dict[str, list[int]] = {c: [] for c in cells}
    for d in delivered_assets(index, template):
        cell = want.get(job_cell.get(int(d["job_id"]), -1))
        if cell is not None and d["asset"] not in out[cell]:
            out[cell].append(int(d["asset"]))
    return out


class Skipped(BaseModel):
    cell: str
    asset_id: int
    why: str


class MosaicOutput(BaseModel):
    """What `mob map mosaic` reports."""

    cells: list[str]
    sources: list[dict[str, Any]]
    skipped: list[Skipped] = Field(default_factory=list)  # maps that failed verification
    missing_cells: list[str]
    gap_pixels: int
    region_pixels: int
    gap_share: float
    width_px: int
    height_px: int
    metres_per_pixel: float
    rule: str
    files: dict[str, str]  # geotiff / preview / manifest -> path
    cids: dict[str, str] = Field(default_factory=dict)  # the same, on IPFS (--publish)


def verified_maps(
    algod: AlgodClient,
    ipfs: Any,
    assets: dict[str, list[int]],
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[CellMap], list[Skipped]]:
    """Every candidate map verified end to end; the ones that fail are skipped, with why."""
    from mob.robot_client.maps.verify import verify_asset

    maps, skipped = [], []
    todo = [(c, a) for c, ids in sorted(assets.items()) for a in ids]
    for n, (cell, asset) in enumerate(todo):
        blobs: dict[str, bytes] = {}
        rep = verify_asset(asset, algod=algod, ipfs=ipfs, keep=blobs)
        if progress:
            progress(n + 1, len(todo))
        if not rep.ok or "map" not in blobs or "sidecar" not in blobs:
            skipped.append(Skipped(cell=cell, asset_id=asset, why=", ".join(rep.failed)))
            continue
        maps.append(
            CellMap(
                cell=cell,
                asset_id=asset,
                metadata_cid=rep.metadata_cid,
                provider=rep.provider,
                raster=blobs["map"],
                sidecar=blobs["sidecar"],
            )
        )
    return maps, skipped


def mosaic_files(mosaic: Mosaic) -> dict[str, bytes]:
    """The GeoTIFF, the preview and the manifest (which holds the other two's sha256 and
    CIDs), as bytes."""
    from mob.robot_client.ipfs.unixfs import compute_cid

    files = {"geotiff": geotiff_bytes(mosaic), "preview": preview_png(mosaic)}
    cids = {k: compute_cid(v) for k, v in files.items()}
    return {**files, "manifest": manifest(mosaic, files, cids)}


def write_mosaic(
    mosaic: Mosaic,
    out: Path,
    skipped: list[Skipped],
    ipfs: Any = None,
) -> MosaicOutput:
    """Write `out` (GeoTIFF), `out` with `.png` (preview) and `.json` (manifest); pin them
    on IPFS too when `ipfs` is given."""
    files = mosaic_files(mosaic)
    paths = {
        "geotiff": out,
        "preview": out.with_suffix(".png"),
        "manifest": out.with_suffix(".json"),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    for k, p in paths.items():
        p.write_bytes(files[k])
    cids: dict[str, str] = {}
    if ipfs is not None:
        for k, p in paths.items():
            cids[k] = ipfs.add(files[k], name=p.name).cid
    return MosaicOutput(
        cells=mosaic.cells,
        sources=[s.model_dump(mode="json") for s in mosaic.sources],
        skipped=skipped,
        missing_cells=mosaic.missing_cells,
        gap_pixels=mosaic.gap_pixels,
        region_pixels=mosaic.region_pixels,
        gap_share=round(mosaic.gap_share, 6),
        width_px=mosaic.shape[1],
        height_px=mosaic.shape[0],
        metres_per_pixel=mosaic.metres_per_pixel,
        rule=mosaic.rule,
        files={k: str(p) for k, p in paths.items()},
        cids=cids,
    )


def region_mosaic(
    algod: AlgodClient,
    ipfs: Any,
    index: AuditIndex,
    template: int,
    cells: list[str],
    out: Path,
    *,
    rule: Rule = "finest",
    metres_per_pixel: float | None = None,
    publish: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> MosaicOutput:
    """The mosaic of `cells` from the maps delivered for them in market `template`."""
    assets = delivered_maps(index, template, cells)
    maps, skipped = verified_maps(algod, ipfs, assets, progress)
    if not maps:
        raise MapArtifactError(
            f"cells: no verified map delivered for any of the {len(cells)} cells in Template "
            f"{template}" + (f" ({len(skipped)} failed verification)" if skipped else "")
        )
    mosaic = build_mosaic(maps, cells, rule=rule, metres_per_pixel=metres_per_pixel)
    return write_mosaic(mosaic, out, skipped, ipfs if publish else None)


def _recorded() -> Any:
    raise OrderError("a recorded buy must not be signed again")


# -- region orders ----------------------------------------------------------------------------
REGION_FILE = "region.json"
NO_BIDS_PASSES = 3  # times a cell is ordered while nobody bids (robots busy with the region)
CellFate = str  # bought | settled | <the order's outcome> | open


class RegionRecord(BaseModel):
    """What a region order is (`region.json`, written before anything is bought or ordered)."""

    name: str
    lat: float
    lon: float
    radius_m: float
    cells: list[str]
    order: OrderRequest  # the per-cell order (its cell is the first cell's; each child has its own)
    app_id: int
    client: str
    parallel: int = Field(default=2, ge=1, le=32)
    policy: Policy = Policy.VERIFY
    retry: RetryPolicy = Field(default_factory=RetryPolicy)
    created: float


class CellResult(BaseModel):
    cell: str
    fate: CellFate
    asset_id: int = 0
    price_microalgo: int = 0
    job_id: int = 0  # the order's job (0 for a bought map)
    order: str | None = None  # the child order's name


class RegionResult(BaseModel):
    name: str
    cells: list[CellResult]
    spent_microalgo: int  # prices paid (orders settled + maps bought)
    mosaic: MosaicOutput | None = None
    missing_cells: list[str] = Field(default_factory=list)  # no map at the end


class RegionOrder:
    """Map a region: buy every cell's listed map that passes verification at or below the
    reserve, order the other cells (each a journalled `OrderRun` in `<dir>/<cell>`, at most
    `parallel` at once), and once every cell has a verified map, build the mosaic
    (`<dir>/mosaic.tif`, pinned on IPFS with the client's IPFS node).

    Crash-safe: the record is written first; every buy is a journalled group in
    `<dir>/buys.sqlite` (the same intents as an order's: recorded bytes resent, never
    re-signed while they may commit); every cell order has its own journal and is resumed, not
    placed again, when its directory holds one. Running it again on the same directory
    continues it."""

    def __init__(self, buyer: Buyer, state_dir: Path, record: RegionRecord) -> None:
        self.buyer = buyer
        self.dir = state_dir
        self.rec = record

    @classmethod
    def open(
        cls,
        buyer: Buyer,
        state_dir: Path,
        *,
        name: str,
        lat: float,
        lon: float,
        radius_m: float,
        order: OrderRequest,
        parallel: int = 2,
        policy: Policy = Policy.VERIFY,
        retry: RetryPolicy | None = None,
    ) -> RegionOrder:
        """The region order of `state_dir`: created (record written) or, when the directory
        holds the same region, reopened; another region there is refused."""
        import time

        cells = region_cells(lat, lon, radius_m)
        path = state_dir / REGION_FILE
        if path.is_file():
            rec = RegionRecord.model_validate_json(path.read_text())
            if (rec.cells, rec.app_id, rec.client) != (
                cells,
                buyer.tc.app_id,
                buyer.client.address,
            ):
                raise OrderError(
                    f"state_dir: {state_dir} holds region order {rec.name!r} of other cells, "
                    "Template or client; choose another --name or --state-dir"
                )
            return cls(buyer, state_dir, rec)
        if order.kind.value != "map":
            raise OrderError("kind: a region order maps its cells (--kind map)")
        rec = RegionRecord(
            name=name,
            lat=lat,
            lon=lon,
            radius_m=radius_m,
            cells=cells,
            order=order,
            app_id=buyer.tc.app_id,
            client=buyer.client.address,
            parallel=parallel,
            policy=policy,
            retry=retry or RetryPolicy(),
            created=time.time(),
        )
        state_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(rec.model_dump_json(indent=1))
        tmp.replace(path)  # atomic: a record is whole or absent
        return cls(buyer, state_dir, rec)

    def _child_dir(self, cell: str) -> Path:
        return self.dir / cell

    @classmethod
    def reopen(cls, buyer: Buyer, state_dir: Path) -> RegionOrder:
        """The region order recorded in `state_dir` (`mob order resume`)."""
        path = state_dir / REGION_FILE
        if not path.is_file():
            raise OrderError(f"state_dir: {state_dir} holds no region order ({REGION_FILE})")
        rec = RegionRecord.model_validate_json(path.read_text())
        if (rec.app_id, rec.client) != (buyer.tc.app_id, buyer.client.address):
            raise OrderError(
                f"key: region order {rec.name!r} was placed by {rec.client} on Template "
                f"{rec.app_id}"
            )
        return cls(buyer, state_dir, rec)

    def run(
        self,
        *,
        rule: Rule = "finest",
        publish: bool = True,
        progress: Callable[[str, str], None] | None = None,
        before_order: Callable[[str], None] | None = None,
    ) -> RegionResult:
        """Buy, order, then merge; returns every cell's fate and the mosaic (None while a
        cell has no verified map). `before_order(cell)` runs before each cell's order is placed
        or resumed (the demo waits there for idle robots, so that one cell after the other, a
        seed fixes who wins which)."""
        from concurrent.futures import ThreadPoolExecutor

        say = progress or (lambda cell, what: None)
        fates: dict[str, CellResult] = {}
        bought = self._buy_listed(say)
        for cell in self.rec.cells:
            if cell in bought:
                fates[cell] = bought[cell]
        todo = [c for c in self.rec.cells if c not in fates]

        def one(cell: str) -> CellResult:
            if before_order is not None:
                before_order(cell)
            res = self._order_cell(cell, self.rec.policy, self.rec.retry, say)
            say(cell, res.fate)
            return res

        with ThreadPoolExecutor(max_workers=self.rec.parallel) as pool:
            for res in pool.map(one, todo):
                fates[res.cell] = res
        cells = [fates[c] for c in self.rec.cells]
        spent = sum(c.price_microalgo for c in cells if c.fate in ("bought", "settled"))
        have = {c.cell: [c.asset_id] for c in cells if c.asset_id}
        out = RegionResult(name=self.rec.name, cells=cells, spent_microalgo=spent)
        out.missing_cells = [c for c in self.rec.cells if c not in have]
        if out.missing_cells:
            log.warning(
                "region %s: no map for %d cells (%s): no mosaic yet",
                self.rec.name,
                len(out.missing_cells),
                ", ".join(out.missing_cells),
            )
            return out
        say("*", "merging")
        maps, skipped = verified_maps(self.buyer.algod, self.buyer.ipfs, have)
        if skipped:
            out.missing_cells = sorted({s.cell for s in skipped})
            return out
        mosaic = build_mosaic(maps, self.rec.cells, rule=rule)
        out.mosaic = write_mosaic(
            mosaic, self.dir / "mosaic.tif", skipped, self.buyer.ipfs if publish else None
        )
        return out

    def _buy_listed(self, say: Callable[[str, str], None]) -> dict[str, CellResult]:
        """Every cell's cheapest active listing at or below the reserve whose map verifies,
        bought through a journalled group (`buy:<asset>`); a cell keeps the map it bought."""
        from mob.contracts.clients.client_base import asset_holding, signed_group
        from mob.robot_client.chain.journal import TxnJournal
        from mob.robot_client.chain.market import Market
        from mob.robot_client.customer.intents import Intents
        from mob.robot_client.maps.verify import verify_asset

        tc, algod, me = self.buyer.tc, self.buyer.algod, self.buyer.client
        by_cell = {h3.str_to_int(c): c for c in self.rec.cells}
        journal = TxnJournal(self.dir / "buys.sqlite")
        try:
            intents = Intents(algod, journal, Market(algod, tc.app_id, me, journal))
            out: dict[str, CellResult] = {}
            # a buy recorded before a crash is finished first, whatever the listings say now
            for i in journal.intents(purpose="buy"):
                cell = str(i.meta.get("cell"))
                done = intents.act(i.key, "buy", _recorded)  # the recorded bytes, resent
                if done.state == "confirmed" and cell in self.rec.cells:
                    out[cell] = CellResult(
                        cell=cell,
                        fate="bought",
                        asset_id=int(i.key.split(":")[1]),
                        price_microalgo=int(i.meta.get("price", 0)),
                    )
            offers = sorted(
                (lst.price, asset, by_cell[lst.cell])
                for asset, lst in tc.listings().items()
                if lst.active and lst.cell in by_cell and lst.kind == 0
                if lst.price <= self.rec.order.reserve_microalgo and lst.seller != me.address
            )
            for price, asset, cell in offers:
                if cell in out or self._child_has_order(cell):
                    continue
                if asset_holding(algod, me.address, asset) == 1:
                    out[cell] = CellResult(cell=cell, fate="bought", asset_id=asset)
                    continue
                rep = verify_asset(asset, algod=algod, ipfs=self.buyer.ipfs)
                if not rep.ok:
                    say(cell, f"listed map {asset} fails verification ({', '.join(rep.failed)})")
                    continue
                say(cell, f"buying listed map {asset} at {price:,} µAlgo")
                done = intents.act(
                    f"buy:{asset}",
                    "buy",
                    functools.partial(signed_group, tc.add_buy, me, asset, max_price=price),
                    {"cell": cell, "price": price},
                )
                if done.state == "confirmed":
                    out[cell] = CellResult(
                        cell=cell, fate="bought", asset_id=asset, price_microalgo=price
                    )
                    say(cell, "bought")
            return out
        finally:
            journal.close()

    def _child_has_order(self, cell: str) -> bool:  # ordered before: it keeps its order
        from mob.robot_client.customer.record import JOURNAL_FILE

        return (self._child_dir(cell) / JOURNAL_FILE).is_file()

    def _order_cell(
        self,
        cell: str,
        policy: Policy,
        retry: RetryPolicy | None,
        say: Callable[[str, str], None],
    ) -> CellResult:
        """The cell's order: placed, or resumed from its journal; a finished one is read. An
        order nobody bid on (every robot busy with the region's other cells) is placed again,
        up to NO_BIDS_PASSES times, each in its own directory (`<cell>`, `<cell>.1`, ...)."""
        from mob.robot_client.customer.record import read_order

        for k in range(NO_BIDS_PASSES):
            sdir = self._child_dir(cell) if k == 0 else self.dir / f"{cell}.{k}"
            name = f"{self.rec.name}-{cell}" + (f".{k}" if k else "")
            held = read_order(sdir)
            if held is not None and held.done and held.result is not None:
                res = held.result
            elif held is not None:
                say(cell, "resuming its order")
                res = self.buyer.resume(sdir)
            else:
                say(cell, "ordering" if k == 0 else f"no bids: ordering again ({k + 1})")
                order = self.rec.order.model_copy(update={"cell": cell})
                res = self.buyer.run(order, policy=policy, state_dir=sdir, name=name, retry=retry)
            if res.outcome != "no_bids":
                break
        return CellResult(
            cell=cell,
            fate=res.outcome,
            asset_id=res.asset_id if res.outcome == "settled" else 0,
            price_microalgo=res.price_microalgo if res.outcome == "settled" else 0,
            job_id=res.job_id,
            order=name,
        )
