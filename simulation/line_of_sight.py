"""Line of sight between antennas over the DEM, by sampling the terrain profile.

The ray joins the two antenna tips (ground height + antenna height). It is blocked when the
terrain, raised by the Moon's curvature bulge d^2 t (1 - t) / (2 R), reaches the ray at any
interior sample. Many pairs are checked in one vectorised call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mob.simulation.terrain import MOON_RADIUS_M, Terrain


def _rays(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both ends as (N, 2), one side broadcast to the other's length."""
    pa = np.atleast_2d(np.asarray(a, dtype=np.float64))
    pb = np.atleast_2d(np.asarray(b, dtype=np.float64))
    n = max(len(pa), len(pb))
    if n and len(pa) != n:
        pa = np.broadcast_to(pa, (n, 2))
    if n and len(pb) != n:
        pb = np.broadcast_to(pb, (n, 2))
    return pa, pb


def line_of_sight(
    terrain: Terrain,
    a: ArrayLike,
    b: ArrayLike,
    h_a: ArrayLike,
    h_b: ArrayLike,
    step_m: float | None = None,
) -> NDArray[np.bool_]:
    """True where the ray from a (antenna h_a) to b (antenna h_b) clears the terrain.

    a, b: (N, 2) or (2,) positions; h_a, h_b: antenna heights (scalars or (N,)).
    step_m: sampling step along the ray (default: half a DEM pixel).
    """
    pa, pb = _rays(a, b)
    n = len(pa)
    if n == 0:
        return np.zeros(0, dtype=bool)
    ha = np.ascontiguousarray(np.broadcast_to(np.asarray(h_a, dtype=np.float64), (n,)))
    hb = np.ascontiguousarray(np.broadcast_to(np.asarray(h_b, dtype=np.float64), (n,)))
    step = step_m or terrain.resolution_m / 2.0
    # The compiled test (los_kernel.los_rays) makes the same float operations as the numpy
    # profile below would: tests/simulation/test_line_of_sight.py compares the two.
    from mob.simulation.los_kernel import los_rays

    out = np.empty(n, dtype=bool)
    los_rays(
        terrain.heights, terrain.x0, terrain.y0, 1.0 / terrain.resolution_m, step,
        np.ascontiguousarray(pa), np.ascontiguousarray(pb), ha, hb, out,
    )  # fmt: skip
    return out


def line_of_sight_numpy(
    terrain: Terrain,
    a: ArrayLike,
    b: ArrayLike,
    h_a: ArrayLike,
    h_b: ArrayLike,
    step_m: float | None = None,
) -> NDArray[np.bool_]:
    """`line_of_sight` as whole profiles in numpy (the reference of the compiled test)."""
    pa, pb = _rays(a, b)
    n = len(pa)
    if n == 0:
        return np.zeros(0, dtype=bool)
    ha = np.asarray(h_a, dtype=np.float64)
    hb = np.asarray(h_b, dtype=np.float64)
    step = step_m or terrain.resolution_m / 2.0
    ab = pb - pa
    d = np.sqrt(np.einsum("ij,ij->i", ab, ab))
    k = max(int(np.ceil(float(d.max()) / step)), 1)
    if k < 2:
        return np.ones(n, dtype=bool)
    # Fractions 0 and 1 are the antenna feet; the interior samples are the profile. One height
    # lookup for all of them keeps the per-call overhead low (this is the hot path).
    t = np.arange(0, k + 1, dtype=np.float64) / k
    pts = pa[:, None, :] + ab[:, None, :] * t[None, :, None]
    z = terrain.height_at(pts)
    za = z[:, 0] + ha
    zb = z[:, -1] + hb
    ti = t[1:-1]
    bulge = (d[:, None] ** 2) * (ti * (1.0 - ti)) / (2.0 * MOON_RADIUS_M)
    ray = za[:, None] + (zb - za)[:, None] * ti[None, :]
    return np.asarray(np.all(z[:, 1:-1] + bulge < ray, axis=1))
