"""Radio-shadow density of a terrain, and the two calibrated procedural terrain levels.

What multiplies BackPropagation's disconnections is how much of the operating disc is out of
sight of the lander (issue 15: on a flat plane BP has none). `shadow_fraction` measures it
directly: the share of points within `radius_m` of L whose antenna tip has no line of sight
to L's. The two levels of `TERRAIN_LEVELS` differ only in crater density (surface age of the
production function) and roughness, and were calibrated with this measure on seed 0
(`mob sim connectivity` prints it per level; docs/simulation.md gives the numbers).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from mob.simulation.line_of_sight import line_of_sight
from mob.simulation.terrain import Terrain, TerrainParams

ShadowLevel = Literal["low", "high"]
SHADOW_LEVELS: tuple[ShadowLevel, ...] = ("low", "high")

# Calibrated on seed 0, scenarios 0-9 (antennas 0.3 m, grid 20 m, disc 400 m):
# - high: the project's default site (0.2 Ga mare-like surface, 0.25 m relief at 100 m),
#   ~30 % of the disc out of L's sight, every project figure before issue 15 used it;
# - low: a younger (0.05 Ga, fewer craters) and smoother (0.1 m) surface, ~9 % shadowed.
# A 0.5 Ga surface is already ~53 % shadowed, so the two levels bracket what 4 robots with
# 0.3 m antennas can still hold (see docs/simulation.md for the measured shadow fractions).
TERRAIN_LEVELS: dict[str, TerrainParams] = {
    "low": TerrainParams(age_ga=0.05, roughness_m=0.1),
    "high": TerrainParams(),
}


def shadow_fraction(
    terrain: Terrain,
    radius_m: float = 400.0,
    spacing_m: float = 20.0,
    antenna_m: float = 0.3,
    lander_antenna_m: float = 0.3,
) -> float:
    """Share of grid points (spacing_m apart) within radius_m of (0, 0) with no LOS to L."""
    if radius_m <= 0 or spacing_m <= 0:
        raise ValueError("radius_m and spacing_m must be > 0")
    n = math.floor(radius_m / spacing_m)
    g = np.arange(-n, n + 1) * spacing_m
    gx, gy = np.meshgrid(g, g)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    r = np.hypot(pts[:, 0], pts[:, 1])
    pts = pts[(r <= radius_m) & (r > 0) & terrain.contains(pts, terrain.resolution_m)]
    if len(pts) == 0:
        return 0.0
    seen = line_of_sight(terrain, np.zeros(2), pts, lander_antenna_m, antenna_m)
    return float(1.0 - seen.mean())
