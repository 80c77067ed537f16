"""Lunar digital elevation models: procedural (seeded, chunked) or loaded from a file.

Coordinates are local east/north metres (x east, y north) with the lander at (0, 0), the same
plane as `mob.goldberg.local_frame`. A `Terrain` holds a height raster whose pixel (row, col) centre
sits at (x0 + col * res, y0 + row * res).

The procedural DEM adds two seeded layers, both functions of world position only, so any chunk
of an arbitrarily large site is generated on its own and chunks join without seams:
- fractal roughness: value-noise octaves with amplitude ~ wavelength^H (self-affine relief);
- craters: per 512 m tile, diameters from `craters.CraterSFD` (lunar production function
  capped by equilibrium), random degradation (most old craters are shallow), bowl, rim, ejecta.
"""

from __future__ import annotations

import logging
import math
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mob.simulation.craters import (
    EJECTA_EXTENT,
    FRESH_DEPTH_RATIO,
    FRESH_RIM_RATIO,
    CraterSFD,
    crater_relief,
)
from mob.simulation.errors import OptionalDependencyError, OutOfTerrainError, TerrainError

log = logging.getLogger(__name__)

MOON_RADIUS_M = 1_737_400.0
CRATER_TILE_M = 512.0


def bilinear(
    h: NDArray[np.float64], rows: NDArray[np.float64], cols: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Heights of `h` at fractional (row, col): `scipy.ndimage.map_coordinates(h, (rows, cols),
    order=1, mode="nearest")` with the same float operations, so the same values bit for bit
    (tests/simulation/test_terrain.py), without importing SciPy into a robot daemon."""
    ny, nx = h.shape
    fr, fc = np.floor(rows), np.floor(cols)
    tr, tc = rows - fr, cols - fc
    r0, c0 = fr.astype(np.intp), fc.astype(np.intp)
    ra, rb = np.clip(r0, 0, ny - 1), np.clip(r0 + 1, 0, ny - 1)
    ca, cb = np.clip(c0, 0, nx - 1), np.clip(c0 + 1, 0, nx - 1)
    wr0, wc0 = 1.0 - tr, 1.0 - tc
    out = 0.0 + h[ra, ca] * wr0 * wc0
    out += h[ra, cb] * wr0 * tc
    out += h[rb, ca] * tr * wc0
    out += h[rb, cb] * tr * tc
    return np.asarray(out, dtype=np.float64)


class TerrainParams(BaseModel):
    """Procedural DEM parameters (defaults: an old mare-like landing site at 5 m/px)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(default=0, ge=0)
    resolution_m: float = Field(default=5.0, gt=0, le=100, description="DEM_resolution, m/px")
    age_ga: float = Field(default=0.2, gt=0, le=4.5, description="surface model age, Ga")
    crater_d_min_m: float = Field(default=20.0, ge=10.0, description="smallest crater, m")
    crater_d_max_m: float = Field(default=300.0, le=5000.0, description="largest crater, m")
    roughness_m: float = Field(default=0.25, ge=0, description="relief amplitude at 100 m, m")
    hurst: float = Field(default=0.9, gt=0, lt=1.5, description="self-affine exponent H")
    longest_wavelength_m: float = Field(default=2048.0, gt=0)

    @model_validator(mode="after")
    def _check(self) -> TerrainParams:
        if self.crater_d_max_m <= self.crater_d_min_m:
            raise ValueError("crater_d_max_m must be > crater_d_min_m")
        return self


class DemChunk(BaseModel):
    """Which part of a real DEM to use (thesis Table 6.1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dem_resolution: float = Field(default=5.0, gt=0, description="m/pixel")
    chunk_size_x: float = Field(default=1000.0, gt=0, description="chunk width, m")
    chunk_size_y: float = Field(default=1000.0, gt=0, description="chunk height, m")
    offset_x: float = Field(default=0.0, description="lander x from the DEM centre, m")
    offset_y: float = Field(default=0.0, description="lander y from the DEM centre, m")


class Terrain:
    """A height raster in local metres with bilinear queries, slope and traversability."""

    def __init__(self, heights: ArrayLike, resolution_m: float, x0: float, y0: float) -> None:
        h = np.asarray(heights, dtype=np.float64)
        if h.ndim != 2 or min(h.shape) < 2:
            raise TerrainError(f"heights must be a 2-D raster of at least 2x2, got {h.shape}")
        if not np.all(np.isfinite(h)):
            raise TerrainError("heights contain NaN or infinite values")
        if resolution_m <= 0:
            raise TerrainError(f"resolution_m must be > 0, got {resolution_m}")
        self.heights = h
        self.resolution_m = float(resolution_m)
        self.x0 = float(x0)
        self.y0 = float(y0)
        self._components: dict[float, NDArray[np.int32]] = {}
        # Single-pair LOS answers (mob.simulation.mesh.RadioMesh._los_one), shared by every run on
        # this terrain; bounded by the cells a run visits.
        self.los_memo: dict[tuple[float, ...], bool] = {}

    @classmethod
    def flat(cls, size_m: float = 1000.0, resolution_m: float = 5.0, z: float = 0.0) -> Terrain:
        """A flat square centred on the origin (tests, hand-built scenarios)."""
        n = round(size_m / resolution_m) + 1
        half = (n - 1) * resolution_m / 2.0
        return cls(np.full((n, n), z), resolution_m, -half, -half)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.heights.shape[0]), int(self.heights.shape[1]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the pixel centres."""
        ny, nx = self.shape
        r = self.resolution_m
        return (self.x0, self.y0, self.x0 + (nx - 1) * r, self.y0 + (ny - 1) * r)

    def contains(self, xy: ArrayLike, margin_m: float = 0.0) -> NDArray[np.bool_]:
        p = np.asarray(xy, dtype=np.float64)
        x_min, y_min, x_max, y_max = self.bounds
        return (
            (p[..., 0] >= x_min + margin_m)
            & (p[..., 0] <= x_max - margin_m)
            & (p[..., 1] >= y_min + margin_m)
            & (p[..., 1] <= y_max - margin_m)
        )

    def to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Fractional (row, col) of world points."""
        p = np.asarray(xy, dtype=np.float64)
        col = (p[..., 0] - self.x0) / self.resolution_m
        row = (p[..., 1] - self.y0) / self.resolution_m
        return np.stack([row, col], axis=-1)

    def to_world(self, rc: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(rc, dtype=np.float64)
        return np.stack(
            [self.x0 + q[..., 1] * self.resolution_m, self.y0 + q[..., 0] * self.resolution_m],
            axis=-1,
        )

    def cell_of(self, xy: ArrayLike) -> tuple[int, int]:
        """Nearest pixel (row, col) of one point; refuses points off the raster."""
        p = np.asarray(xy, dtype=np.float64)
        if not bool(self.contains(p)):
            raise OutOfTerrainError(f"position {p.tolist()} is outside the terrain {self.bounds}")
        rc = np.rint(self.to_pixel(p)).astype(int)
        return int(rc[0]), int(rc[1])

    def height_at(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Bilinear height at world points (..., 2); points off the raster are clamped."""
        p = np.asarray(xy, dtype=np.float64)
        inv = 1.0 / self.resolution_m
        rows = ((p[..., 1] - self.y0) * inv).ravel()
        cols = ((p[..., 0] - self.x0) * inv).ravel()
        if (
            rows.size == 1
            and math.isfinite(r := float(rows[0]))
            and math.isfinite(c := float(cols[0]))
        ):
            # a robot's own height every step: no numpy call overhead
            return np.asarray(self._bilinear_one(r, c)).reshape(p.shape[:-1])
        return bilinear(self.heights, rows, cols).reshape(p.shape[:-1])

    def _bilinear_one(self, r: float, c: float) -> float:
        """`bilinear` at one point on Python floats (the same IEEE operations)."""
        h = self._rows
        ny, nx = self.shape
        fr, fc = math.floor(r), math.floor(c)
        tr, tc = r - fr, c - fc
        ra, rb = min(max(fr, 0), ny - 1), min(max(fr + 1, 0), ny - 1)
        ca, cb = min(max(fc, 0), nx - 1), min(max(fc + 1, 0), nx - 1)
        wr0, wc0 = 1.0 - tr, 1.0 - tc
        out = 0.0 + h[ra][ca] * wr0 * wc0
        out += h[ra][cb] * wr0 * tc
        out += h[rb][ca] * tr * wc0
        out += h[rb][cb] * tr * tc
        return out

    def height_at_points(self, xs: list[float], ys: list[float]) -> list[float]:
        """`height_at` for a few points in plain Python (no numpy call overhead)."""
        h = self._rows
        ny, nx = self.shape
        rmax, cmax = ny - 1.000001, nx - 1.000001
        inv = 1.0 / self.resolution_m
        x0, y0 = self.x0, self.y0
        out = []
        for x, y in zip(xs, ys, strict=True):
            r = min(max((y - y0) * inv, 0.0), rmax)
            c = min(max((x - x0) * inv, 0.0), cmax)
            r0, c0 = int(r), int(c)
            fr, fc = r - r0, c - c0
            row0, row1 = h[r0], h[r0 + 1]
            top = row0[c0] * (1.0 - fc) + row0[c0 + 1] * fc
            bot = row1[c0] * (1.0 - fc) + row1[c0 + 1] * fc
            out.append(top * (1.0 - fr) + bot * fr)
        return out

    @cached_property
    def _rows(self) -> list[list[float]]:
        """The raster as nested Python floats: indexing them is several times cheaper than
        `ndarray.item` in the per-step loops (same values, so the same results)."""
        return self.heights.tolist()  # type: ignore[no-any-return]

    @cached_property
    def slope_deg(self) -> NDArray[np.float64]:
        """Slope of every pixel in degrees (central differences)."""
        gy, gx = np.gradient(self.heights, self.resolution_m)
        return np.degrees(np.arctan(np.hypot(gx, gy)))

    def slope_at(self, xy: ArrayLike) -> NDArray[np.float64]:
        rc = np.rint(self.to_pixel(xy)).astype(np.intp)
        ny, nx = self.shape
        return self.slope_deg[np.clip(rc[..., 0], 0, ny - 1), np.clip(rc[..., 1], 0, nx - 1)]

    def traversable(self, max_slope_deg: float) -> NDArray[np.bool_]:
        return self.slope_deg <= max_slope_deg

    def components(self, max_slope_deg: float) -> NDArray[np.int32]:
        """Label of the 8-connected traversable region of every pixel (0 = not traversable)."""
        key = float(max_slope_deg)
        if key not in self._components:
            from scipy import ndimage  # here, not at import: a robot daemon never labels

            labels, _ = ndimage.label(self.traversable(key), structure=np.ones((3, 3)))
            self._components[key] = labels.astype(np.int32)
        return self._components[key]

    def reachable(
        self, start: ArrayLike, goals: ArrayLike, max_slope_deg: float
    ) -> NDArray[np.bool_]:
        """Whether each goal lies on the raster in the same traversable region as `start`."""
        g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
        lab = self.components(max_slope_deg)
        ny, nx = self.shape
        s = np.rint(self.to_pixel(np.asarray(start, dtype=np.float64))).astype(np.intp)
        if not bool(self.contains(start)):
            return np.zeros(len(g), dtype=bool)
        s_lab = lab[s[0], s[1]]
        rc = np.rint(self.to_pixel(g)).astype(np.intp)
        inside = self.contains(g)
        rr = np.clip(rc[:, 0], 0, ny - 1)
        cc = np.clip(rc[:, 1], 0, nx - 1)
        return np.asarray(inside & (lab[rr, cc] == s_lab) & (s_lab > 0))


# --- procedural generation -------------------------------------------------------------------

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _hash_uniform(
    seed: int, octave: int, ix: NDArray[np.int64], iy: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Uniform [0, 1) value for every lattice point: splitmix64 finalizer of a mixed key."""
    with np.errstate(over="ignore"):
        k = (
            ix.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
            ^ iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
            ^ np.uint64((seed * 1_000_003 + octave * 7919) & 0xFFFFFFFFFFFFFFFF)
        )
        k = (k ^ (k >> np.uint64(30))) * _M1
        k = (k ^ (k >> np.uint64(27))) * _M2
        k = k ^ (k >> np.uint64(31))
    return (k >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def fractal_relief(
    params: TerrainParams, x: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Self-affine value-noise relief at world points (seamless across chunks)."""
    out = np.zeros(np.broadcast(x, y).shape)
    wavelength = params.longest_wavelength_m
    octave = 0
    while wavelength >= 2.0 * params.resolution_m:
        amp = params.roughness_m * (wavelength / 100.0) ** params.hurst
        gx = x / wavelength
        gy = y / wavelength
        ix = np.floor(gx).astype(np.int64)
        iy = np.floor(gy).astype(np.int64)
        fx = gx - ix
        fy = gy - iy
        # Quintic fade keeps slopes continuous across lattice cells.
        ux = fx * fx * fx * (fx * (fx * 6 - 15) + 10)
        uy = fy * fy * fy * (fy * (fy * 6 - 15) + 10)
        v00 = _hash_uniform(params.seed, octave, ix, iy)
        v10 = _hash_uniform(params.seed, octave, ix + 1, iy)
        v01 = _hash_uniform(params.seed, octave, ix, iy + 1)
        v11 = _hash_uniform(params.seed, octave, ix + 1, iy + 1)
        v = (v00 * (1 - ux) + v10 * ux) * (1 - uy) + (v01 * (1 - ux) + v11 * ux) * uy
        out += amp * 2.0 * (v - 0.5)
        wavelength /= 2.0
        octave += 1
    return out


def _zigzag(v: int) -> int:
    return 2 * v if v >= 0 else -2 * v - 1


def tile_craters(params: TerrainParams, sfd: CraterSFD, tx: int, ty: int) -> NDArray[np.float64]:
    """Craters of one tile as rows (x, y, diameter, depth, rim), seeded by (seed, tile)."""
    rng = np.random.default_rng([params.seed, 0xC4A7, _zigzag(tx), _zigzag(ty)])
    d = sfd.sample_diameters(rng, CRATER_TILE_M**2, params.crater_d_min_m, params.crater_d_max_m)
    n = len(d)
    x = (tx + rng.random(n)) * CRATER_TILE_M
    y = (ty + rng.random(n)) * CRATER_TILE_M
    # Most craters on an old surface are degraded: freshness skewed toward shallow bowls.
    fresh = 0.1 + 0.9 * rng.random(n) ** 3
    # Rims erode faster than bowls fill: a degraded crater is a subdued, nearly rimless dip.
    rim = FRESH_RIM_RATIO * d * fresh**2
    return np.column_stack([x, y, d, FRESH_DEPTH_RATIO * d * fresh, rim])


class ProceduralTerrain:
    """Seeded procedural lunar site of unbounded extent, generated chunk by chunk."""

    def __init__(self, params: TerrainParams | None = None) -> None:
        self.params = params or TerrainParams()
        self.sfd = CraterSFD(self.params.age_ga)

    def craters_in(
        self, x_min: float, y_min: float, x_max: float, y_max: float
    ) -> NDArray[np.float64]:
        """All craters whose ejecta can touch the box."""
        reach = EJECTA_EXTENT * self.params.crater_d_max_m / 2.0
        t0x = math.floor((x_min - reach) / CRATER_TILE_M)
        t1x = math.floor((x_max + reach) / CRATER_TILE_M)
        t0y = math.floor((y_min - reach) / CRATER_TILE_M)
        t1y = math.floor((y_max + reach) / CRATER_TILE_M)
        rows = [
            tile_craters(self.params, self.sfd, tx, ty)
            for ty in range(t0y, t1y + 1)
            for tx in range(t0x, t1x + 1)
        ]
        allc = np.concatenate(rows) if rows else np.zeros((0, 5))
        ext = EJECTA_EXTENT * allc[:, 2] / 2.0
        keep = (
            (allc[:, 0] + ext >= x_min)
            & (allc[:, 0] - ext <= x_max)
            & (allc[:, 1] + ext >= y_min)
            & (allc[:, 1] - ext <= y_max)
        )
        return allc[keep]

    def chunk(self, x0: float, y0: float, nx: int, ny: int) -> Terrain:
        """The raster of nx x ny pixels whose first pixel centre is at (x0, y0)."""
        if nx < 2 or ny < 2:
            raise TerrainError(f"a chunk needs at least 2x2 pixels, got {nx}x{ny}")
        r = self.params.resolution_m
        xs = x0 + np.arange(nx) * r
        ys = y0 + np.arange(ny) * r
        gx, gy = np.meshgrid(xs, ys)
        h = fractal_relief(self.params, gx, gy)
        for cx, cy, d, depth, rim in self.craters_in(xs[0], ys[0], xs[-1], ys[-1]):
            rad = d / 2.0
            ext = EJECTA_EXTENT * rad
            c0 = max(0, math.floor((cx - ext - x0) / r))
            c1 = min(nx, math.ceil((cx + ext - x0) / r) + 1)
            r0 = max(0, math.floor((cy - ext - y0) / r))
            r1 = min(ny, math.ceil((cy + ext - y0) / r) + 1)
            if c0 >= c1 or r0 >= r1:
                continue
            dist = np.hypot(gx[r0:r1, c0:c1] - cx, gy[r0:r1, c0:c1] - cy) / rad
            inside = dist < EJECTA_EXTENT
            h[r0:r1, c0:c1] += np.where(inside, crater_relief(dist, depth, rim), 0.0)
        return Terrain(h, r, x0, y0)

    def site(
        self, size_x_m: float, size_y_m: float, center: tuple[float, float] = (0.0, 0.0)
    ) -> Terrain:
        """A chunk of the given extent centred on `center` (the lander at (0, 0) by default)."""
        r = self.params.resolution_m
        nx = round(size_x_m / r) + 1
        ny = round(size_y_m / r) + 1
        return self.chunk(center[0] - (nx - 1) * r / 2, center[1] - (ny - 1) * r / 2, nx, ny)


def generate_terrain(size_m: float = 1000.0, params: TerrainParams | None = None) -> Terrain:
    """A square procedural site centred on the lander."""
    return ProceduralTerrain(params).site(size_m, size_m)


def load_dem(path: str | Path, chunk: DemChunk | None = None) -> Terrain:
    """Load a real DEM (.npy, PDS3 .img/.lbl, or GeoTIFF with the `geotiff` extra) and cut the
    Table 6.1 chunk.

    The lander sits at the DEM centre shifted by (offset_x, offset_y); it becomes (0, 0).
    Row 0 of a GeoTIFF is its northern edge, so the raster is flipped to our north-up rows.
    """
    c = chunk or DemChunk()
    p = Path(path)
    if not p.exists():
        raise TerrainError(f"dem_path {p} does not exist")
    suffix = p.suffix.lower()
    if suffix == ".npy":
        raw = np.load(p, allow_pickle=False)
    elif suffix in {".tif", ".tiff"}:
        try:
            import tifffile
        except ImportError as exc:
            raise OptionalDependencyError(
                "GeoTIFF DEMs need the optional extra: pip install 'mob[geotiff]'"
            ) from exc
        raw = np.asarray(tifffile.imread(p))[::-1]
    elif suffix in {".img", ".lbl"}:
        from mob.simulation.pds import read_pds3

        raw = read_pds3(p)[::-1]  # PDS line 1 is the northern edge, as in GeoTIFF
    else:
        raise TerrainError(
            f"dem_path {p}: unsupported format {suffix!r} (use .npy, .tif or PDS3 .img/.lbl)"
        )
    raw = np.asarray(raw, dtype=np.float64)
    if raw.ndim != 2:
        raise TerrainError(f"dem_path {p}: expected a 2-D raster, got shape {raw.shape}")
    res = c.dem_resolution
    ny, nx = raw.shape
    # Pixel of the lander, then the chunk window around it.
    lc = (nx - 1) / 2.0 + c.offset_x / res
    lr = (ny - 1) / 2.0 + c.offset_y / res
    hw = c.chunk_size_x / res / 2.0
    hh = c.chunk_size_y / res / 2.0
    c0, c1 = math.floor(lc - hw), math.ceil(lc + hw) + 1
    r0, r1 = math.floor(lr - hh), math.ceil(lr + hh) + 1
    if c0 < 0 or r0 < 0 or c1 > nx or r1 > ny:
        raise TerrainError(
            f"chunk_size_x/chunk_size_y with offset_x/offset_y ({c.offset_x}, {c.offset_y}) "
            f"fall outside the {nx}x{ny} DEM"
        )
    window = raw[r0:r1, c0:c1]
    if not np.all(np.isfinite(window)):
        raise TerrainError(f"dem_path {p}: the chunk contains no-data values")
    return Terrain(window, res, (c0 - lc) * res, (r0 - lr) * res)
