"""One map of a region from its verified cell maps (REALMS, thesis chapter 3: the operators
merged the rovers' maps into one): a georeferenced elevation mosaic, a preview and a manifest
citing every cell NFT it was made from.

Input: cell maps as delivered (`mob-map-raster/1`: elevation PNG + sidecar, see `artifact`),
each one verified first (`verify.verify_asset`). They may differ in pixel size and in the
origin of their local tangent plane; the mosaic samples each of them nearest-neighbour on one
grid in the frame of the map that ranks first under the overlap rule (or a given origin),
through selenographic coordinates. Inside a map's hexagon, a mosaic pixel whose nearest source
pixel is nodata (the hexagon's edge) takes the nearest valid one within a pixel: no seams.

**Overlaps** (documented rule, `rule=`): a cell map holds data only inside its hexagon, so two
maps of *different* cells meet only along their shared edge; two maps of the *same* cell (a
re-mapped cell) cover each other. Where several maps have a value for one mosaic pixel:

* `finest` (default): the map with the smallest pixel size wins, then the newest survey, then
  the lowest asset id;
* `newest`: the newest survey wins, then the smallest pixel size, then the lowest asset id.

**Gaps**: the cells asked for without a verified map (`missing_cells`), and the mosaic pixels
inside the asked cells' hexagons that no map covers (`gap_pixels`, `gap_share`).

Output: a float32 GeoTIFF (NaN = nodata; GeoTIFF tags ModelPixelScale, ModelTiepoint and a
GeoKey directory naming a user-defined projected CRS, the Moon's local tangent plane, whose
origin and sphere are in the citation and in the manifest; written with tifffile), a hillshade
PNG preview and a canonical JSON manifest (`mob-map-mosaic/1`) with the sha256 of both files.
The same inputs give the same bytes.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field

from mob.robot_client.errors import MapArtifactError
from mob.robot_client.maps.arc3 import canonical_json
from mob.robot_client.maps.artifact import MOON_RADIUS_M, SIDECAR_FORMAT, _hillshade

log = logging.getLogger(__name__)

MOSAIC_FORMAT = "mob-map-mosaic/1"
MAX_MOSAIC_SIDE_PX = 8192
Rule = Literal["finest", "newest"]

# GeoTIFF tags and keys (OGC GeoTIFF 1.1)
_TAG_PIXEL_SCALE, _TAG_TIEPOINT, _TAG_GEOKEYS, _TAG_ASCII = 33550, 33922, 34735, 34737
_TAG_GDAL_NODATA = 42113
_KEY_MODEL_TYPE, _KEY_RASTER_TYPE, _KEY_CITATION = 1024, 1025, 1026
_KEY_PROJECTED_CRS, _KEY_LINEAR_UNITS = 3072, 3076
_USER_DEFINED, _MODEL_PROJECTED, _PIXEL_IS_AREA, _LINEAR_METRE = 32767, 1, 1, 9001


class CellMap(BaseModel):
    """One verified cell map: its NFT and the bytes of its elevation raster and sidecar."""

    model_config = ConfigDict(frozen=True)

    cell: str
    asset_id: int
    metadata_cid: str | None = None
    provider: str | None = None
    raster: bytes
    sidecar: bytes


class MosaicSource(BaseModel):
    """A cell map as the manifest cites it."""

    cell: str
    asset_id: int
    metadata_cid: str | None
    provider: str | None
    metres_per_pixel: float
    survey_time: str  # ISO-8601 UTC ("" when the map names none)
    pixels_used: int  # mosaic pixels this map supplied after the overlap rule


class Mosaic(BaseModel):
    """The merged raster and what it is made of."""

    model_config = ConfigDict(arbitrary_types_allowed=True)

    heights: Any = Field(repr=False)  # (rows, cols) float32, row 0 north, NaN = nodata
    metres_per_pixel: float
    origin_lat: float
    origin_lon: float
    x_left_m: float  # west edge of column 0, local frame
    y_top_m: float  # north edge of row 0
    rule: Rule
    cells: list[str]  # asked for
    sources: list[MosaicSource]
    missing_cells: list[str]
    gap_pixels: int
    region_pixels: int  # mosaic pixels inside the asked cells' hexagons

    @property
    def gap_share(self) -> float:
        return self.gap_pixels / self.region_pixels if self.region_pixels else 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.heights.shape[0]), int(self.heights.shape[1]))


class _Decoded(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True)

    src: CellMap
    heights: Any  # float64, NaN = nodata
    mpp: float
    x0: float  # centre of column 0
    y0: float  # centre of row 0 (north)
    origin: tuple[float, float]
    polygon: list[list[float]]
    survey_time: str  # ISO-8601 UTC, "" if none: sorts oldest


def _decode(m: CellMap) -> _Decoded:
    try:
        sc = json.loads(m.sidecar)
    except ValueError as exc:
        raise MapArtifactError(f"asset {m.asset_id}: sidecar is not JSON: {exc}") from exc
    if sc.get("format") != SIDECAR_FORMAT or sc.get("layer") != "elevation":
        raise MapArtifactError(
            f"asset {m.asset_id}: not an elevation map ({sc.get('format')}, {sc.get('layer')})"
        )
    enc, tr, crs = sc["encoding"], sc["transform"], sc["crs"]
    if crs.get("body") != "Moon" or abs(float(crs["sphere_radius_m"]) - MOON_RADIUS_M) > 1e-6:
        raise MapArtifactError(f"asset {m.asset_id}: not on the Moon's sphere")
    raw = np.asarray(Image.open(io.BytesIO(m.raster)), dtype=np.float64)
    if raw.shape != (int(sc["height_px"]), int(sc["width_px"])):
        raise MapArtifactError(f"asset {m.asset_id}: raster {raw.shape} vs sidecar size")
    h = np.where(raw == enc["nodata"], np.nan, enc["offset_m"] + (raw - 1.0) * enc["scale_m"])
    survey = sc.get("survey") or {}
    return _Decoded(
        src=m,
        heights=h,
        mpp=float(tr["pixel_size_m"]),
        x0=float(tr["first_pixel_centre_x_m"]),
        y0=float(tr["first_pixel_centre_y_m"]),
        origin=(float(crs["origin_lat"]), float(crs["origin_lon"])),
        polygon=sc["cell_polygon_enu_m"],
        survey_time=str(survey.get("time") or ""),
    )


def _priority(d: _Decoded, rule: Rule) -> tuple[Any, ...]:
    """Sort key, best first (ISO-8601 UTC times of one format sort as text; newest first)."""
    newest = (*tuple(-ord(ch) for ch in d.survey_time), 1)  # "" (no time) sorts last
    if rule == "newest":
        return (newest, d.mpp, d.src.asset_id)
    return (d.mpp, newest, d.src.asset_id)


def build_mosaic(
    maps: list[CellMap],
    cells: list[str] | None = None,
    *,
    rule: Rule = "finest",
    metres_per_pixel: float | None = None,
    origin: tuple[float, float] | None = None,
) -> Mosaic:
    """Merge verified cell maps into one raster (see the module for the overlap rule).
    `cells`: the cells asked for (default: those of the maps) - gaps are counted over them."""
    from mob.goldberg import LocalTangentPlane, MoonGrid
    from mob.robot_client.maps.artifact import _inside_polygon

    if not maps:
        raise MapArtifactError("maps: no verified cell map to merge")
    dec = sorted((_decode(m) for m in maps), key=lambda d: _priority(d, rule))
    asked = sorted({c.lower() for c in (cells or [m.cell for m in maps])})
    mpp = metres_per_pixel or min(d.mpp for d in dec)
    org = origin or dec[0].origin
    plane = LocalTangentPlane(org[0], org[1], radius_m=MOON_RADIUS_M)
    grid = MoonGrid()
    polys = {}
    for c in asked:
        # the hexagon as the best map of the cell states it (so a pixel on an edge belongs
        # to the region exactly when it belongs to a map), else from the grid
        best = next((d for d in dec if d.src.cell.lower() == c), None)
        if best is not None:
            polys[c] = _in_frame(best, org, np.asarray(best.polygon))
        else:
            b = grid.boundary(c)
            polys[c] = plane.to_enu([p[0] for p in b], [p[1] for p in b])[:, :2]
    extent = np.vstack(list(polys.values()))
    for d in dec:  # maps of cells not asked for still count towards the extent
        extent = np.vstack([extent, _in_frame(d, org, np.asarray(d.polygon))])
    x_min, y_min = extent.min(axis=0)
    x_max, y_max = extent.max(axis=0)
    nx = max(1, math.ceil((x_max - x_min) / mpp))
    ny = max(1, math.ceil((y_max - y_min) / mpp))
    if max(nx, ny) > MAX_MOSAIC_SIDE_PX:
        raise MapArtifactError(
            f"metres_per_pixel: {mpp:g} m gives a {nx}x{ny} mosaic, over the "
            f"{MAX_MOSAIC_SIDE_PX} px limit"
        )
    xs = float(x_min) + (np.arange(nx) + 0.5) * mpp
    ys = float(y_max) - (np.arange(ny) + 0.5) * mpp
    gx, gy = np.meshgrid(xs, ys)
    out = np.full((ny, nx), np.nan)
    owner = np.full((ny, nx), -1, dtype=np.int64)
    # paint best first; a pixel keeps the first value it gets
    for k, d in enumerate(dec):
        sx, sy = _reframe(org, d.origin, gx, gy)
        col = np.rint((sx - d.x0) / d.mpp).astype(np.int64)
        row = np.rint((d.y0 - sy) / d.mpp).astype(np.int64)
        val = _sample(d.heights, row, col)
        # a map's pixel grid is aligned to its own cell: along a hexagon edge the nearest
        # source pixel can fall just outside it (nodata). Inside the hexagon the nearest valid
        # pixel within one source pixel is taken instead, so shared edges leave no seam.
        hexagon = _inside_polygon(sx, sy, np.asarray(d.polygon))
        for dr, dc in _NEIGHBOURS:
            hole = hexagon & np.isnan(val)
            if not hole.any():
                break
            val[hole] = _sample(d.heights, row[hole] + dr, col[hole] + dc)
        take = np.isnan(out) & ~np.isnan(val)
        out[take] = val[take]
        owner[take] = k
    region = np.zeros(out.shape, dtype=bool)
    for poly in polys.values():
        region |= _inside_polygon(gx, gy, poly)
    have = {d.src.cell.lower() for d in dec}
    sources = [
        MosaicSource(
            cell=d.src.cell.lower(),
            asset_id=d.src.asset_id,
            metadata_cid=d.src.metadata_cid,
            provider=d.src.provider,
            metres_per_pixel=d.mpp,
            survey_time=d.survey_time,
            pixels_used=int((owner == k).sum()),
        )
        for k, d in enumerate(dec)
    ]
    mosaic = Mosaic(
        heights=out.astype(np.float32),
        metres_per_pixel=mpp,
        origin_lat=org[0],
        origin_lon=org[1],
        x_left_m=round(float(x_min), 4),
        y_top_m=round(float(y_max), 4),
        rule=rule,
        cells=asked,
        sources=sorted(sources, key=lambda s: (s.cell, s.asset_id)),
        missing_cells=[c for c in asked if c not in have],
        gap_pixels=int((region & np.isnan(out)).sum()),
        region_pixels=int(region.sum()),
    )
    log.info(
        "mosaic of %d cells from %d maps: %dx%d px at %g m/px, %d gap pixels (%.1f %%)",
        len(asked),
        len(dec),
        nx,
        ny,
        mpp,
        mosaic.gap_pixels,
        100 * mosaic.gap_share,
    )
    return mosaic


_NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


def _sample(
    h: NDArray[np.float64], row: NDArray[np.int64], col: NDArray[np.int64]
) -> NDArray[np.float64]:
    """h[row, col] where inside the raster, NaN elsewhere."""
    rows, cols = h.shape
    ok = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    val = np.full(row.shape, np.nan)
    val[ok] = h[row[ok], col[ok]]
    return val


def _reframe(
    src: tuple[float, float],
    dst: tuple[float, float],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points (x, y) of the local tangent plane at `src` in the plane at `dst`, through
    selenographic coordinates (one frame: unchanged)."""
    from mob.goldberg import LocalTangentPlane

    if src == dst:
        return x, y
    ll = LocalTangentPlane(*src, radius_m=MOON_RADIUS_M).from_enu(x.ravel(), y.ravel())
    e = LocalTangentPlane(*dst, radius_m=MOON_RADIUS_M).to_enu(ll[:, 0], ll[:, 1])
    return e[:, 0].reshape(x.shape), e[:, 1].reshape(y.shape)


def _in_frame(
    d: _Decoded, org: tuple[float, float], pts: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Points (n, 2) of map `d`'s frame in the mosaic's frame (origin `org`)."""
    x, y = _reframe(d.origin, org, pts[:, 0], pts[:, 1])
    return np.column_stack([x, y])


def citation(m: Mosaic) -> str:
    return (
        f"Moon local tangent plane (x east, y north, m) at lat {m.origin_lat:.9f}, lon "
        f"{m.origin_lon:.9f}, sphere radius {MOON_RADIUS_M:.0f} m; {MOSAIC_FORMAT}"
    )


def geotiff_bytes(m: Mosaic) -> bytes:
    """The mosaic as a float32 GeoTIFF (NaN nodata), deterministic bytes."""
    import tifffile

    cit = citation(m)
    keys = [
        (_KEY_MODEL_TYPE, 0, 1, _MODEL_PROJECTED),
        (_KEY_RASTER_TYPE, 0, 1, _PIXEL_IS_AREA),
        (_KEY_CITATION, _TAG_ASCII, len(cit) + 1, 0),
        (_KEY_PROJECTED_CRS, 0, 1, _USER_DEFINED),
        (_KEY_LINEAR_UNITS, 0, 1, _LINEAR_METRE),
    ]
    geokeys = [1, 1, 0, len(keys)]
    for k in keys:
        geokeys += list(k)
    buf = io.BytesIO()
    tifffile.imwrite(
        buf,
        np.ascontiguousarray(m.heights, dtype=np.float32),
        photometric="minisblack",
        metadata=None,
        software=False,
        datetime=False,
        extratags=[
            (_TAG_PIXEL_SCALE, "d", 3, (m.metres_per_pixel, m.metres_per_pixel, 0.0), False),
            (_TAG_TIEPOINT, "d", 6, (0.0, 0.0, 0.0, m.x_left_m, m.y_top_m, 0.0), False),
            (_TAG_GEOKEYS, "H", len(geokeys), tuple(geokeys), False),
            (_TAG_ASCII, "s", 0, cit + "|", False),
            (_TAG_GDAL_NODATA, "s", 0, "nan", False),
        ],
    )
    return buf.getvalue()


def preview_png(m: Mosaic) -> bytes:
    """Hillshade preview (the cell maps' colours), at most 1024 px on a side."""
    h = np.asarray(m.heights, dtype=np.float64)
    valid = ~np.isnan(h)
    step = max(1, math.ceil(max(h.shape) / 1024))
    img = _hillshade(np.where(valid, h, 0.0), m.metres_per_pixel, valid)[::step, ::step]
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=9)
    return buf.getvalue()


def manifest(m: Mosaic, files: dict[str, bytes], cids: dict[str, str] | None = None) -> bytes:
    """The canonical JSON manifest: frame, rule, every cited cell NFT, gaps, file hashes (and
    the files' IPFS CIDs when given)."""
    doc = {
        "format": MOSAIC_FORMAT,
        "crs": {
            "body": "Moon",
            "sphere_radius_m": MOON_RADIUS_M,
            "frame": "local tangent plane, x east, y north, metres",
            "origin_lat": m.origin_lat,
            "origin_lon": m.origin_lon,
        },
        "transform": {
            "x_left_m": m.x_left_m,
            "y_top_m": m.y_top_m,
            "pixel_size_m": m.metres_per_pixel,
            "row_order": "north-up (row 0 is the northern edge)",
        },
        "width_px": m.shape[1],
        "height_px": m.shape[0],
        "layer": "elevation",
        "nodata": "NaN",
        "overlap_rule": m.rule,
        "cells": m.cells,
        "sources": [s.model_dump(mode="json") for s in m.sources],
        "missing_cells": m.missing_cells,
        "gap_pixels": m.gap_pixels,
        "region_pixels": m.region_pixels,
        "files": {
            name: {
                "bytes": len(data),
                "sha256": hashlib.sha256(data).hexdigest(),
                **({"cid": cids[name]} if cids and name in cids else {}),
            }
            for name, data in sorted(files.items())
        },
    }
    return canonical_json(doc)
