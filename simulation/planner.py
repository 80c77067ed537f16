"""Path planning over the DEM: a straight line when it is clear, else a minimum-cost path.

The cost raster charges each metre 1 + w (slope / limit)^2 and makes pixels steeper than the
robot's slope limit impassable (infinite cost, which `skimage.graph.MCP_Geometric` skips). The
raw pixel path is then shortened by string pulling: a vertex is dropped when the straight
segment that replaces it is itself clear.
"""

from __future__ import annotations

import logging
import math
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from skimage.graph import MCP_Geometric

from mob.simulation.errors import OutOfTerrainError, PlanningError, SimulationParameterError
from mob.simulation.terrain import Terrain

log = logging.getLogger(__name__)

SHORT_SEGMENT_SAMPLES = 48  # up to this many samples `segment_clear` runs in plain Python


class Planner:
    """Plans paths for robots with one slope limit on one terrain (cost raster cached)."""

    def __init__(self, terrain: Terrain, max_slope_deg: float, slope_weight: float = 2.0) -> None:
        if not 0.0 < max_slope_deg < 90.0:
            raise SimulationParameterError(f"max_slope_deg must be in (0, 90), got {max_slope_deg}")
        self.terrain = terrain
        self.max_slope_deg = float(max_slope_deg)
        slope = terrain.slope_deg
        cost = 1.0 + slope_weight * (slope / max_slope_deg) ** 2
        cost[slope > max_slope_deg] = np.inf
        self.cost = cost
        self._half_px = terrain.resolution_m / 2.0

    def segment_clear(self, a: ArrayLike, b: ArrayLike) -> bool:
        """True when every sample of the segment a-b is on the raster and within the slope limit."""
        pa = np.asarray(a, dtype=np.float64)
        pb = np.asarray(b, dtype=np.float64)
        n = max(int(np.ceil(np.hypot(*(pb - pa)) / (self.terrain.resolution_m / 2.0))), 1)
        if n <= SHORT_SEGMENT_SAMPLES:
            return self._short_segment_clear(pa, pb, n)
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        pts = pa + (pb - pa) * t
        if not bool(np.all(self.terrain.contains(pts))):
            return False
        return bool(np.all(self.terrain.slope_at(pts) <= self.max_slope_deg))

    def _short_segment_clear(
        self, pa: NDArray[np.float64], pb: NDArray[np.float64], n: int
    ) -> bool:
        """`segment_clear` for a few samples in plain Python (the relays' short re-plans every
        control period): the same arithmetic as the numpy path, operation for operation, so
        the same answer (np.linspace(0, 1, n + 1) is i * (1 / n), its last point exactly 1)."""
        ter = self.terrain
        x_min, y_min, x_max, y_max = ter.bounds
        ax, ay = float(pa[0]), float(pa[1])
        dx, dy = float(pb[0]) - ax, float(pb[1]) - ay
        res, x0, y0 = ter.resolution_m, ter.x0, ter.y0
        ny, nx = ter.shape
        slope = self._slope_rows
        lim = self.max_slope_deg
        step = 1.0 / n
        for i in range(n + 1):
            t = 1.0 if i == n else i * step + 0.0
            x = ax + dx * t
            y = ay + dy * t
            if not (x_min <= x <= x_max and y_min <= y <= y_max):
                return False
            # round() is round-half-even like np.rint in Terrain.slope_at.
            r = min(max(round((y - y0) / res), 0), ny - 1)
            c = min(max(round((x - x0) / res), 0), nx - 1)
            if not slope[r][c] <= lim:
                return False
        return True

    @cached_property
    def _slope_rows(self) -> list[list[float]]:
        return self.terrain.slope_deg.tolist()  # type: ignore[no-any-return]

    def reachable(self, start: ArrayLike, goals: ArrayLike) -> NDArray[np.bool_]:
        return self.terrain.reachable(start, goals, self.max_slope_deg)

    def plan(self, start: ArrayLike, goal: ArrayLike) -> NDArray[np.float64]:
        """Waypoints (K, 2) from start to goal, first row = start, last row = goal."""
        s = np.asarray(start, dtype=np.float64)
        g = np.asarray(goal, dtype=np.float64)
        if s.shape == (2,) and g.shape == (2,):
            # The relays re-plan every control period: the same tests on Python floats.
            x_min, y_min, x_max, y_max = self.terrain.bounds
            (sx, sy), (gx, gy) = s.tolist(), g.tolist()
            for name, x, y in (("start", sx, sy), ("goal", gx, gy)):
                if not (x_min <= x <= x_max and y_min <= y <= y_max):
                    raise OutOfTerrainError(f"{name} {[x, y]} is outside the terrain")
            n = max(math.ceil(float(np.hypot(gx - sx, gy - sy)) / (self._half_px)), 1)
            clear = (
                self._short_segment_clear(s, g, n)
                if n <= SHORT_SEGMENT_SAMPLES
                else self.segment_clear(s, g)
            )
            if clear:
                return np.array([[sx, sy], [gx, gy]])
        else:
            for name, p in (("start", s), ("goal", g)):
                if not bool(self.terrain.contains(p)):
                    raise OutOfTerrainError(f"{name} {p.tolist()} is outside the terrain")
            if self.segment_clear(s, g):
                return np.stack([s, g])
        sc = self.terrain.cell_of(s)
        gc = self.terrain.cell_of(g)
        cost = self.cost.copy()
        # A robot may stand on a steep pixel (e.g. pushed there); let it leave.
        cost[sc] = max(1.0, float(np.nan_to_num(cost[sc], posinf=1.0)))
        if not np.isfinite(cost[gc]):
            raise PlanningError(f"goal {g.tolist()} is steeper than {self.max_slope_deg} deg")
        mcp = MCP_Geometric(cost)
        costs, _ = mcp.find_costs([sc], [gc])
        if not np.isfinite(costs[gc]):
            raise PlanningError(f"no traversable path from {s.tolist()} to {g.tolist()}")
        cells = np.asarray(mcp.traceback(gc), dtype=np.float64)
        pts = self.terrain.to_world(cells)
        pts[0] = s
        pts[-1] = g
        return self._string_pull(pts)

    def _string_pull(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        out = [pts[0]]
        i = 0
        n = len(pts)
        while i < n - 1:
            # Farthest vertex visible by a clear straight segment (binary search would miss
            # non-monotone visibility; a linear scan from the far end is still cheap here).
            j = n - 1
            while j > i + 1 and not self.segment_clear(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return np.asarray(out)


def path_length(path: ArrayLike) -> float:
    p = np.asarray(path, dtype=np.float64)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0
