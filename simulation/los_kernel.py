"""Line of sight for a batch of rays, compiled (numba), with numpy's floats.

`line_of_sight` calls it; `world_kernel` calls it from its compiled step. A ray stops at its
first blocked sample instead of building every profile, and gives the answer the numpy
profile (`line_of_sight_numpy`) gives: the same heights (`ndimage.map_coordinates(order=1,
mode="nearest")`'s arithmetic), the same samples (the spacing of the batch's longest ray).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mob.simulation.terrain import MOON_RADIUS_M


@njit(cache=True, nogil=True)
def _bilinear(h: NDArray[np.float64], r: float, c: float) -> float:
    """`map_coordinates(h, ([r], [c]), order=1, mode="nearest")[0]`, same float operations."""
    ny, nx = h.shape
    fr = math.floor(r)
    fc = math.floor(c)
    tr = r - fr
    tc = c - fc
    r0 = int(fr)
    c0 = int(fc)
    ra = min(max(r0, 0), ny - 1)
    rb = min(max(r0 + 1, 0), ny - 1)
    ca = min(max(c0, 0), nx - 1)
    cb = min(max(c0 + 1, 0), nx - 1)
    wr0 = 1.0 - tr
    wc0 = 1.0 - tc
    t = 0.0
    t += h[ra, ca] * wr0 * wc0
    t += h[ra, cb] * wr0 * tc
    t += h[rb, ca] * tr * wc0
    t += h[rb, cb] * tr * tc
    return t


@njit(cache=True, nogil=True)
def los_rays(
    h: NDArray[np.float64],
    x0: float,
    y0: float,
    inv: float,
    step: float,
    pa: NDArray[np.float64],
    pb: NDArray[np.float64],
    ha: NDArray[np.float64],
    hb: NDArray[np.float64],
    out: NDArray[np.bool_],
) -> None:
    """`line_of_sight`'s test for a batch of rays, sampled at the spacing the longest needs;
    a ray stops at its first blocked sample instead of building every profile."""
    m = pa.shape[0]
    d = np.empty(m)
    dmax = -math.inf
    for p in range(m):
        ax = pb[p, 0] - pa[p, 0]
        ay = pb[p, 1] - pa[p, 1]
        d[p] = math.sqrt(ax * ax + ay * ay)
        if d[p] > dmax:
            dmax = d[p]
    k = max(math.ceil(dmax / step), 1)
    if k < 2:
        for p in range(m):
            out[p] = True
        return
    two_r = 2.0 * MOON_RADIUS_M
    for p in range(m):
        ax = pb[p, 0] - pa[p, 0]
        ay = pb[p, 1] - pa[p, 1]
        # pa + ab * t with t = 0 and 1, as numpy forms the profile's end points.
        za = _bilinear(h, (pa[p, 1] + ay * 0.0 - y0) * inv, (pa[p, 0] + ax * 0.0 - x0) * inv)
        zb = _bilinear(h, (pa[p, 1] + ay * 1.0 - y0) * inv, (pa[p, 0] + ax * 1.0 - x0) * inv)
        za += ha[p]
        zb += hb[p]
        dd = d[p] * d[p]
        clear = True
        for s in range(1, k):
            ti = s / k
            z = _bilinear(h, (pa[p, 1] + ay * ti - y0) * inv, (pa[p, 0] + ax * ti - x0) * inv)
            bulge = dd * (ti * (1.0 - ti)) / two_r
            ray = za + (zb - za) * ti
            if not (z + bulge < ray):
                clear = False
                break
        out[p] = clear
