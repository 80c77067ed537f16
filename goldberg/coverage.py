"""Coverage of one cell: six triangles and their centroids as waypoints (thesis 4.5.2).

A hexagon is split into the six triangles (centre, v_i, v_i+1); the robot visits each
triangle's centre of gravity in turn. For a regular hexagon of edge a every centroid lies at
a / sqrt(3) from the centre and consecutive centroids are a / sqrt(3) apart, so the open path
is 5 a / sqrt(3) and the closed loop 6 a / sqrt(3). Pentagons give five triangles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from mob.goldberg.errors import CellError
from mob.goldberg.local_frame import LocalTangentPlane
from mob.goldberg.moon_grid import MoonGrid, check_cell

Point = tuple[float, float]


class CoveragePlan(BaseModel):
    """Waypoints covering one cell, in the frame they were computed in."""

    model_config = ConfigDict(frozen=True)

    triangles: list[tuple[Point, Point, Point]]
    waypoints: list[Point]
    path_length_m: float  # through the waypoints in order (open path)
    loop_length_m: float  # back to the first waypoint as well


def regular_hexagon(
    edge_m: float, centre: Point = (0.0, 0.0), rotation_rad: float = 0.0
) -> list[Point]:
    """Vertices of a flat regular hexagon (counter-clockwise)."""
    if not (edge_m > 0 and math.isfinite(edge_m)):
        raise CellError(f"edge_m must be a positive number (got {edge_m})")
    cx, cy = centre
    return [
        (
            cx + edge_m * math.cos(rotation_rad + k * math.pi / 3),
            cy + edge_m * math.sin(rotation_rad + k * math.pi / 3),
        )
        for k in range(6)
    ]


def _path_len(pts: NDArray[np.float64]) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def coverage_plan(polygon: Sequence[Point], centre: Point | None = None) -> CoveragePlan:
    """Fan-triangulate a convex cell from its centre and return the centroid waypoints."""
    if len(polygon) < 3:
        raise CellError(f"polygon needs >= 3 vertices (got {len(polygon)})")
    v = np.asarray(polygon, dtype=float)
    c = v.mean(axis=0) if centre is None else np.asarray(centre, dtype=float)
    tris: list[tuple[Point, Point, Point]] = []
    cents = []
    for i in range(len(v)):
        a, b = v[i], v[(i + 1) % len(v)]
        tris.append(
            ((float(c[0]), float(c[1])), (float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
        )
        cents.append((c + a + b) / 3)
    pts = np.array(cents)
    return CoveragePlan(
        triangles=tris,
        waypoints=[(float(x), float(y)) for x, y in pts],
        path_length_m=_path_len(pts),
        loop_length_m=_path_len(np.vstack([pts, pts[:1]])),
    )


def hexagon_coverage(edge_m: float, centre: Point = (0.0, 0.0)) -> CoveragePlan:
    """Coverage of a flat regular hexagon of edge `edge_m` (the thesis's 4 m cells)."""
    return coverage_plan(regular_hexagon(edge_m, centre), centre)


def cell_coverage(cell: str, grid: MoonGrid | None = None) -> CoveragePlan:
    """Coverage of an H3 cell, in ENU metres of the tangent plane at the cell centre.

    H3 may list extra distortion vertices on icosahedron edges; the fan is built on the true
    outline, so such a cell simply has more (thinner) triangles.
    """
    g = grid or MoonGrid()
    c = check_cell(cell)
    lat0, lon0 = g.centre(c)
    frame = LocalTangentPlane(lat0, lon0, radius_m=g.radius_m)
    b = g.boundary(c)
    enu = frame.to_enu([p[0] for p in b], [p[1] for p in b])
    return coverage_plan([(float(e), float(n)) for e, n, _ in enu], (0.0, 0.0))


def exec_distance_m(
    cell: str | None, edge_m: float | None = None, grid: MoonGrid | None = None
) -> float:
    """D_exec of a mapping task: the open coverage path of the cell (or of a flat hexagon)."""
    if edge_m is not None:
        return hexagon_coverage(edge_m).path_length_m
    if cell is None:
        raise CellError("need a cell or edge_m to plan coverage")
    return cell_coverage(cell, grid).path_length_m
