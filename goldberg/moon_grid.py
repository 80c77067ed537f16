"""H3 cells on the lunar sphere.

H3 is a hierarchical hexagon grid built, like a Goldberg polyhedron, on an icosahedron: each
resolution is (up to the aperture-7 rotation) a Goldberg-like tiling with 12 pentagons. H3's
own km/m units assume the Earth's radius, so here every length or area comes from H3's radian
units multiplied by the Moon's radius. Selenographic latitude/longitude (degrees) are used as
H3's spherical coordinates directly.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence

import h3
from pydantic import BaseModel, ConfigDict

from mob.goldberg.constants import H3_EARTH_RADIUS_M, MOON_RADIUS_M
from mob.goldberg.errors import CellError, GridNavigationError

log = logging.getLogger(__name__)

MAX_RES = 15
MAX_REGION_CELLS = 500  # cells of one region order (one job each)

LatLon = tuple[float, float]


class CellInfo(BaseModel):
    """Everything `mob grid cell` prints about one cell."""

    model_config = ConfigDict(frozen=True)

    cell: str
    resolution: int
    centre: tuple[float, float]
    edge_m: float
    area_m2: float
    is_pentagon: bool
    neighbours: list[str]


def _check_latlon(lat: float, lon: float) -> None:
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise CellError(f"lat must be within [-90, 90] degrees (got {lat})")
    if not (math.isfinite(lon) and -180.0 <= lon <= 360.0):
        raise CellError(f"lon must be within [-180, 360] degrees (got {lon})")


def _check_res(res: int) -> None:
    if not isinstance(res, int) or not 0 <= res <= MAX_RES:
        raise CellError(f"res must be an integer 0..{MAX_RES} (got {res!r})")


def check_cell(cell: str) -> str:
    """Return the cell id normalised (lower case) or raise CellError naming it."""
    if not isinstance(cell, str) or not h3.is_valid_cell(cell.lower()):
        raise CellError(f"cell {cell!r} is not a valid H3 cell id")
    return cell.lower()


class MoonGrid:
    """H3 grid on a sphere of `radius_m` (the Moon's mean radius by default)."""

    def __init__(self, radius_m: float = MOON_RADIUS_M, default_res: int = 12) -> None:
        if not (radius_m > 0 and math.isfinite(radius_m)):
            raise CellError(f"radius_m must be a positive number (got {radius_m})")
        _check_res(default_res)
        self.radius_m = float(radius_m)
        self.default_res = default_res

    # --- cells and coordinates -------------------------------------------------------------
    def cell(self, lat: float, lon: float, res: int | None = None) -> str:
        """The cell holding selenographic (lat, lon) in degrees."""
        r = self.default_res if res is None else res
        _check_latlon(lat, lon)
        _check_res(r)
        lon = ((lon + 180.0) % 360.0) - 180.0
        return str(h3.latlng_to_cell(lat, lon, r))

    def centre(self, cell: str) -> LatLon:
        lat, lon = h3.cell_to_latlng(check_cell(cell))
        return float(lat), float(lon)

    def boundary(self, cell: str) -> list[LatLon]:
        """Vertices (lat, lon) in counter-clockwise order (5 for a pentagon, 6 otherwise).

        H3 adds distortion vertices on icosahedron edges for class-III resolutions, so a
        hexagon may print up to 10 points; those are kept because they are the true outline.
        """
        return [(float(a), float(b)) for a, b in h3.cell_to_boundary(check_cell(cell))]

    def resolution(self, cell: str) -> int:
        return int(h3.get_resolution(check_cell(cell)))

    def is_pentagon(self, cell: str) -> bool:
        return bool(h3.is_pentagon(check_cell(cell)))

    # --- sizes -----------------------------------------------------------------------------
    def area_m2(self, cell: str) -> float:
        return float(h3.cell_area(check_cell(cell), unit="rads^2")) * self.radius_m**2

    def edge_m(self, cell: str) -> float:
        """Mean length of the cell's own edges on this sphere, m."""
        edges = h3.origin_to_directed_edges(check_cell(cell))
        lengths = [h3.edge_length(e, unit="rads") for e in edges]
        return float(sum(lengths) / len(lengths)) * self.radius_m

    def average_edge_m(self, res: int) -> float:
        """H3's average hexagon edge at `res`, rescaled from the Earth to this sphere."""
        _check_res(res)
        earth_m = float(h3.average_hexagon_edge_length(res, unit="m"))
        return earth_m / H3_EARTH_RADIUS_M * self.radius_m

    def resolution_for_edge(self, edge_m: float) -> int:
        """The resolution whose average edge on this sphere is closest to `edge_m` (log scale)."""
        if not (edge_m > 0 and math.isfinite(edge_m)):
            raise CellError(f"edge_m must be a positive number (got {edge_m})")
        return min(
            range(MAX_RES + 1),
            key=lambda r: abs(math.log(self.average_edge_m(r) / edge_m)),
        )

    # --- distances -------------------------------------------------------------------------
    def distance_m(self, a: LatLon, b: LatLon) -> float:
        """Great-circle distance between two (lat, lon) points on this sphere, m."""
        for p in (a, b):
            _check_latlon(*p)
        return float(h3.great_circle_distance(a, b, unit="rads")) * self.radius_m

    def cell_distance_m(self, a: str, b: str) -> float:
        """Great-circle distance between two cell centres, m."""
        return self.distance_m(self.centre(a), self.centre(b))

    # --- neighbourhoods --------------------------------------------------------------------
    def neighbours(self, cell: str) -> list[str]:
        """Adjacent cells (5 around a pentagon, 6 otherwise), sorted."""
        c = check_cell(cell)
        return sorted(str(x) for x in h3.grid_disk(c, 1) if x != c)

    def disk(self, cell: str, k: int) -> list[str]:
        """All cells within k steps (sorted)."""
        if k < 0:
            raise CellError(f"k must be >= 0 (got {k})")
        return sorted(str(x) for x in h3.grid_disk(check_cell(cell), k))

    def region(self, lat: float, lon: float, radius_m: float, res: int | None = None) -> list[str]:
        """The cells of a circular region (Algorithm 2's decomposition of an area into tasks):
        every cell whose centre lies within `radius_m` of (lat, lon), and always the cell
        holding the point; sorted. Bounded at MAX_REGION_CELLS (a region order is one job
        per cell)."""
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise CellError(f"radius_m must be a finite number >= 0 (got {radius_m})")
        centre = self.cell(lat, lon, res)
        edge = self.edge_m(centre)
        # hexagon centres of ring k are >= k * 1.5 * edge away: one ring more covers the rest
        k = math.ceil(radius_m / (1.5 * edge)) + 1
        n = 3 * k * (k + 1) + 1
        if n > 4 * MAX_REGION_CELLS:
            raise CellError(
                f"radius_m: {radius_m:g} m spans ~{n} cells of {edge:.2f} m edge; a region "
                f"holds at most {MAX_REGION_CELLS}"
            )
        cells = [
            c
            for c in self.disk(centre, k)
            if c == centre or self.distance_m((lat, lon), self.centre(c)) <= radius_m
        ]
        if len(cells) > MAX_REGION_CELLS:
            raise CellError(
                f"radius_m: {radius_m:g} m holds {len(cells)} cells; a region holds at most "
                f"{MAX_REGION_CELLS}"
            )
        return sorted(cells)

    def ring(self, cell: str, k: int) -> list[str]:
        """Cells exactly k steps away. Works across pentagons (grid distance on a disk)."""
        if k < 0:
            raise CellError(f"k must be >= 0 (got {k})")
        c = check_cell(cell)
        try:
            return sorted(str(x) for x in h3.grid_ring(c, k))
        except h3.H3BaseException:
            # Near a pentagon H3's fast ring fails; fall back to the difference of two disks.
            inner = set(h3.grid_disk(c, k - 1)) if k > 0 else set()
            return sorted(str(x) for x in set(h3.grid_disk(c, k)) - inner)

    def grid_distance(self, a: str, b: str) -> int:
        try:
            return int(h3.grid_distance(check_cell(a), check_cell(b)))
        except h3.H3BaseException as exc:
            raise GridNavigationError(f"no grid distance between {a} and {b}: {exc}") from exc

    def path(self, a: str, b: str) -> list[str]:
        """Cells on a grid line from a to b (both included)."""
        ca, cb = check_cell(a), check_cell(b)
        if h3.get_resolution(ca) != h3.get_resolution(cb):
            raise CellError(f"cells {a} and {b} have different resolutions")
        try:
            return [str(x) for x in h3.grid_path_cells(ca, cb)]
        except h3.H3BaseException as exc:
            raise GridNavigationError(
                f"H3 cannot draw a path from {a} to {b} (pentagon distortion or too far): {exc}"
            ) from exc

    def cells_on_route(self, points: Sequence[LatLon], res: int | None = None) -> list[str]:
        """Cells a route through `points` crosses, in order and without repeats."""
        if not points:
            raise CellError("points must not be empty")
        out: list[str] = []
        cells = [self.cell(lat, lon, res) for lat, lon in points]
        for a, b in itertools.pairwise(cells):
            for c in self.path(a, b):
                if not out or out[-1] != c:
                    out.append(c)
        if not out:
            out.append(cells[0])
        return out

    def info(self, cell: str) -> CellInfo:
        c = check_cell(cell)
        return CellInfo(
            cell=c,
            resolution=self.resolution(c),
            centre=self.centre(c),
            edge_m=self.edge_m(c),
            area_m2=self.area_m2(c),
            is_pentagon=self.is_pentagon(c),
            neighbours=self.neighbours(c),
        )
