"""The map artefact a robot delivers for a cell: raster PNG + JSON sidecar + preview PNG.

The raster samples the simulation terrain in the cell's local frame (ENU metres around the
lander, mob.goldberg.local_frame) at the job's metres per pixel, rows north-up, covering the cell's
bounding box; pixels outside the cell's polygon are nodata. Layers:

* `elevation`: 16-bit grey PNG, height = offset + (value - 1) * scale metres, 0 = nodata;
* `occupancy`: 8-bit grey PNG, 0 free, 254 blocked (slope > max_slope_deg), 255 = nodata.

The sidecar holds the georeferencing (frame origin, first pixel centre, pixel size, encoding),
and the preview is a small hillshade RGB PNG. Everything is a pure function of the request:
the same request gives the same bytes (Pillow with fixed compression and no timestamps).

A request made for a job also names the job (its Job app id), the robot that surveyed the cell
and the survey time (journalled by the robot, never the clock at build time); the sidecar's
`survey` object repeats them, so every job's artefact is its own (a cell can be mapped again,
each time as a new NFT) while a restart rebuilds the same job's artefact byte for byte.
"""

from __future__ import annotations

import io
import json
import logging
import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field

from mob.robot_client.errors import MapArtifactError
from mob.robot_client.maps.arc3 import MAX_FILE_BYTES, Bounds, canonical_json

log = logging.getLogger(__name__)

SIDECAR_FORMAT = "mob-map-raster/1"
MOON_RADIUS_M = 1_737_400.0
#: Largest raster side, px (also bounds the work a request can ask for).
MAX_SIDE_PX = 8192
PREVIEW_SIDE_PX = 256
DEFAULT_PX_ACROSS = 128
_PNG_LEVEL = 9


class MapRequest(BaseModel):
    """What to map: the cell, the layer and resolution, and where the terrain comes from."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cell: str = Field(min_length=15, max_length=15, description="H3 cell id")
    kind: Literal["map", "image", "process", "relay"] = "map"
    layer: Literal["elevation", "occupancy"] = "elevation"
    metres_per_pixel: float | None = Field(
        default=None,
        gt=0,
        le=1000,
        description="raster pixel size; default ~128 px across the cell",
    )
    lander: tuple[float, float] | None = Field(
        default=None, description="(lat, lon) origin of the local frame; default the cell centre"
    )
    terrain_seed: int = Field(default=0, ge=0)
    max_slope_deg: float = Field(default=15.0, gt=0, lt=90)
    sensors: tuple[str, ...] = ("stereo-camera", "imu", "wheel-odometry")
    algorithm: str = "mob-sim-dem-sampler/1 (bilinear terrain sampling in the local ENU frame)"
    job_app_id: int = Field(default=0, ge=0, description="the Job app the map is made for")
    provider: str = Field(default="", max_length=58, description="address of the surveying robot")
    survey_time: str = Field(
        default="", max_length=32, description="ISO-8601 UTC end of the survey (journalled)"
    )
    inputs: tuple[int, ...] = Field(
        default=(),
        max_length=16,
        description="asset ids of the NFTs this artefact was made from (a bought sub-job's)",
    )


class ArtifactFile(BaseModel):
    model_config = ConfigDict(frozen=True)

    name: str
    mimetype: str
    data: bytes


class MapArtifact(BaseModel):
    """The three files and the facts the metadata repeats about them."""

    model_config = ConfigDict(frozen=True)

    request: MapRequest
    raster: ArtifactFile
    sidecar: ArtifactFile
    preview: ArtifactFile
    metres_per_pixel: float
    width_px: int
    height_px: int
    bounds: Bounds
    frame_origin: tuple[float, float]
    h3_resolution: int

    def files(self) -> dict[str, ArtifactFile]:
        return {"map": self.raster, "sidecar": self.sidecar, "preview": self.preview}


def _nice(x: float) -> float:
    """Round down to 1, 2 or 5 times a power of ten (so default pixel sizes read well)."""
    p = 10 ** math.floor(math.log10(x))
    for m in (5, 2, 1):
        if x >= m * p:
            return float(f"{m * p:.12g}")
    return float(f"{p:.12g}")


def default_mpp(cell: str) -> float:
    from mob.goldberg import MoonGrid

    edge = MoonGrid().edge_m(cell)
    return _nice(2.0 * edge / DEFAULT_PX_ACROSS)


def terrain_heights(
    seed: int, x0: float, y0: float, nx: int, ny: int, mpp: float
) -> NDArray[np.float64]:
    """Heights (ny, nx), row 0 south, of the simulation terrain at pixel centres.

    The one place the terrain source is chosen: `mob.simulation.terrain` when importable, else a
    deterministic seeded placeholder surface (sums of sines) of the same signature.
    """
    try:
        from mob.simulation.terrain import ProceduralTerrain, TerrainParams
    except ImportError:  # pragma: no cover - simulation ships with mob
        return _placeholder(seed, x0, y0, nx, ny, mpp)
    params = TerrainParams(seed=seed, resolution_m=min(mpp, 100.0))
    if mpp > 100.0:  # pragma: no cover - guarded by callers' pixel sizes
        return _placeholder(seed, x0, y0, nx, ny, mpp)
    t = ProceduralTerrain(params).chunk(x0, y0, max(nx, 2), max(ny, 2))
    return np.asarray(t.heights[:ny, :nx], dtype=np.float64)


def _placeholder(
    seed: int, x0: float, y0: float, nx: int, ny: int, mpp: float
) -> NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    xs = x0 + np.arange(nx) * mpp
    ys = y0 + np.arange(ny) * mpp
    gx, gy = np.meshgrid(xs, ys)
    h = np.zeros_like(gx)
    for _ in range(6):
        kx, ky = rng.uniform(-0.5, 0.5, 2)
        a, ph = rng.uniform(0.05, 1.0), rng.uniform(0, 2 * math.pi)
        h += a * np.sin(kx * gx + ky * gy + ph)
    return h


def _png(arr: NDArray[np.generic], mode: str) -> bytes:
    buf = io.BytesIO()
    img = Image.fromarray(arr)
    if img.mode != mode:
        raise MapArtifactError(f"raster: expected PNG mode {mode}, got {img.mode}")
    img.save(buf, format="PNG", compress_level=_PNG_LEVEL)
    return buf.getvalue()


def _inside_polygon(
    x: NDArray[np.float64], y: NDArray[np.float64], poly: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Even-odd rule point-in-polygon for a grid of points (vectorised ray casting)."""
    inside = np.zeros(x.shape, dtype=bool)
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        cond = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = (x2 - x1) * (y - y1) / (y2 - y1) + x1
        inside ^= cond & (x < xi)
    return inside


def _hillshade(h: NDArray[np.float64], mpp: float, valid: NDArray[np.bool_]) -> NDArray[np.uint8]:
    filled = np.where(valid, h, np.nanmean(np.where(valid, h, np.nan)) if valid.any() else 0.0)
    gy, gx = np.gradient(filled, mpp)
    # Sun from the north-west at 45 degrees; rows run north to south here, hence -gy.
    az, alt = math.radians(315.0), math.radians(45.0)
    slope = np.arctan(np.hypot(gx, gy))
    aspect = np.arctan2(-gx, gy)
    shade = np.sin(alt) * np.cos(slope) + np.cos(alt) * np.sin(slope) * np.cos(az - aspect)
    grey = np.clip(shade, 0, 1)
    lo, hi = (float(filled[valid].min()), float(filled[valid].max())) if valid.any() else (0, 1)
    t = (filled - lo) / (hi - lo) if hi > lo else np.zeros_like(filled)
    rgb = np.stack([0.55 + 0.45 * t, 0.5 + 0.3 * t, 0.45 + 0.1 * (1 - t)], axis=-1)
    img = np.clip(rgb * grey[..., None] * 255.0, 0, 255)
    img[~valid] = (24, 24, 32)
    return np.asarray(np.rint(img), dtype=np.uint8)


def build_map(req: MapRequest) -> MapArtifact:
    """Build the artefact of `req` (deterministic)."""
    from mob.goldberg import LocalTangentPlane, MoonGrid
    from mob.goldberg.errors import GoldbergError

    grid = MoonGrid()
    try:
        cell = req.cell.lower()
        res = grid.resolution(cell)
        centre = grid.centre(cell)
        boundary = grid.boundary(cell)
    except GoldbergError as exc:
        raise MapArtifactError(f"cell: {exc}") from exc
    mpp = req.metres_per_pixel or default_mpp(cell)
    origin = req.lander or centre
    plane = LocalTangentPlane(origin[0], origin[1], radius_m=MOON_RADIUS_M)
    enu = plane.to_enu([b[0] for b in boundary], [b[1] for b in boundary])[:, :2]
    x_min, y_min = enu.min(axis=0)
    x_max, y_max = enu.max(axis=0)
    nx = max(2, math.ceil((x_max - x_min) / mpp))
    ny = max(2, math.ceil((y_max - y_min) / mpp))
    if nx > MAX_SIDE_PX or ny > MAX_SIDE_PX:
        raise MapArtifactError(
            f"metres_per_pixel: {mpp} m gives a {nx}x{ny} raster, over the {MAX_SIDE_PX} px limit"
        )
    # Pixel centres; row 0 of the PNG is the northern edge.
    xc0 = float(x_min) + mpp / 2
    yc0 = float(y_min) + mpp / 2
    h_south = terrain_heights(req.terrain_seed, xc0, yc0, nx, ny, mpp)
    heights = np.flipud(h_south)
    xs = xc0 + np.arange(nx) * mpp
    ys = (yc0 + (ny - 1) * mpp) - np.arange(ny) * mpp
    gx, gy = np.meshgrid(xs, ys)
    valid = _inside_polygon(gx, gy, enu)

    if req.layer == "elevation":
        hv = heights[valid] if valid.any() else np.zeros(1)
        offset = math.floor(float(hv.min()) * 100) / 100
        span = float(hv.max()) - offset
        scale = 0.001 if span < 65.0 else math.ceil(span / 65000 * 1e4) / 1e4
        q = np.clip(np.rint((heights - offset) / scale) + 1, 1, 65535)
        raster_arr = np.where(valid, q, 0).astype(np.uint16)
        raster = _png(raster_arr, "I;16")
        encoding = {
            "dtype": "uint16",
            "nodata": 0,
            "offset_m": offset,
            "scale_m": scale,
            "formula": "height_m = offset_m + (value - 1) * scale_m",
        }
    else:
        gyd, gxd = np.gradient(heights, mpp)
        slope = np.degrees(np.arctan(np.hypot(gxd, gyd)))
        occ = np.where(slope > req.max_slope_deg, 254, 0)
        raster_arr = np.where(valid, occ, 255).astype(np.uint8)
        raster = _png(raster_arr, "L")
        encoding = {
            "dtype": "uint8",
            "nodata": 255,
            "free": 0,
            "blocked": 254,
            "max_slope_deg": req.max_slope_deg,
        }

    lat_lon = plane.from_enu([x_min, x_max, x_min, x_max], [y_min, y_min, y_max, y_max])
    bounds = Bounds(
        x_min_m=_r(x_min),
        y_min_m=_r(y_min),
        x_max_m=_r(x_max),
        y_max_m=_r(y_max),
        lat_min=_r(lat_lon[:, 0].min(), 9),
        lat_max=_r(lat_lon[:, 0].max(), 9),
        lon_min=_r(lat_lon[:, 1].min(), 9),
        lon_max=_r(lat_lon[:, 1].max(), 9),
    )
    sidecar = {
        "format": SIDECAR_FORMAT,
        "cell": cell,
        "h3_resolution": res,
        "kind": req.kind,
        "layer": req.layer,
        "crs": {
            "body": "Moon",
            "sphere_radius_m": MOON_RADIUS_M,
            "frame": "local tangent plane, x east, y north, metres",
            "origin_lat": origin[0],
            "origin_lon": origin[1],
        },
        "transform": {
            "first_pixel_centre_x_m": _r(xc0),
            "first_pixel_centre_y_m": _r(yc0 + (ny - 1) * mpp),
            "pixel_size_m": mpp,
            "row_order": "north-up (row 0 is the northern edge)",
        },
        "width_px": nx,
        "height_px": ny,
        "metres_per_pixel": mpp,
        "encoding": encoding,
        "bounds": bounds.model_dump(mode="json"),
        "cell_polygon_enu_m": [[_r(a), _r(b)] for a, b in enu.tolist()],
        "terrain": {"source": "simulation.terrain.ProceduralTerrain", "seed": req.terrain_seed},
        "sensors": list(req.sensors),
        "algorithm": req.algorithm,
        "survey": {
            "job_app_id": req.job_app_id,
            "provider": req.provider,
            "time": req.survey_time,
        },
    }
    if req.inputs:  # lineage: only when there is one, so other artefacts keep their bytes
        sidecar["inputs"] = [{"asset_id": a} for a in req.inputs]
    sidecar_bytes = canonical_json(sidecar)
    # Preview: a stride-decimated hillshade (nearest sampling keeps it deterministic).
    step = max(1, math.ceil(max(nx, ny) / PREVIEW_SIDE_PX))
    preview = _png(_hillshade(heights, mpp, valid)[::step, ::step], "RGB")
    for name, blob in (("map", raster), ("sidecar", sidecar_bytes), ("preview", preview)):
        if len(blob) > MAX_FILE_BYTES:  # pragma: no cover - guarded by MAX_SIDE_PX
            raise MapArtifactError(f"{name}: {len(blob)} bytes over the {MAX_FILE_BYTES} limit")
    log.info("map %s %s: %dx%d px at %g m/px, %d bytes", cell, req.layer, nx, ny, mpp, len(raster))
    stem = f"{cell}-{req.layer}"
    return MapArtifact(
        request=req,
        raster=ArtifactFile(name=f"{stem}.png", mimetype="image/png", data=raster),
        sidecar=ArtifactFile(name=f"{stem}.json", mimetype="application/json", data=sidecar_bytes),
        preview=ArtifactFile(name=f"{stem}-preview.png", mimetype="image/png", data=preview),
        metres_per_pixel=mpp,
        width_px=nx,
        height_px=ny,
        bounds=bounds,
        frame_origin=(float(origin[0]), float(origin[1])),
        h3_resolution=res,
    )


def _r(v: float, nd: int = 4) -> float:
    return round(float(v), nd)


def synthetic_artifact(cell: str, target_bytes: int, seed: int = 0) -> MapArtifact:
    """A map artefact whose raster is ~`target_bytes` (benchmarks: 10 KB / 1 MB / 10 MB maps).

    Same structure as a real one (16-bit PNG + sidecar + preview) but the raster is seeded
    noise stored without compression, so its size follows the pixel count.
    """
    base = build_map(MapRequest(cell=cell, terrain_seed=seed))
    side = max(2, int(math.sqrt(max(target_bytes, 64) / 2)))
    rng = np.random.default_rng(seed)
    arr = rng.integers(1, 65535, size=(side, side), dtype=np.uint16)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=0)
    raster = ArtifactFile(name=base.raster.name, mimetype="image/png", data=buf.getvalue())
    sc = json.loads(base.sidecar.data)
    sc.update(width_px=side, height_px=side, synthetic={"seed": seed, "target_bytes": target_bytes})
    sidecar = base.sidecar.model_copy(update={"data": canonical_json(sc)})
    return base.model_copy(
        update={"raster": raster, "sidecar": sidecar, "width_px": side, "height_px": side}
    )


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG header, refusing anything that is not a PNG."""
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise MapArtifactError("map: not a PNG file")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
