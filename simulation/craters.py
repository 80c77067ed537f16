"""Crater populations from a published lunar production function (via `craterstats`).

The cumulative size-frequency distribution N(>=D) per km^2 is the Neukum et al. (2001) lunar
production function at the surface age, capped by the Trask (1966) lunar equilibrium
function: small craters on old surfaces saturate, so the surface never holds more of them than
the equilibrium density. Both functions are the ones shipped with `craterstats`; we only sample
diameters from them and give each crater a simple bowl + raised rim + ejecta blanket profile.
"""

from __future__ import annotations

import logging
import os
import warnings
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mob.simulation.errors import SimulationParameterError

log = logging.getLogger(__name__)

PRODUCTION_FUNCTION = "Moon, Neukum et al. (2001)"
CHRONOLOGY_FUNCTION = "Moon, Neukum et al. (2001)"
EQUILIBRIUM_FUNCTION = "Lunar equilibrium (Trask, 1966)"

# Fresh simple lunar craters: depth ~0.2 D, rim ~0.04 D (Pike 1977); ejecta thins as r^-3.
FRESH_DEPTH_RATIO = 0.2
FRESH_RIM_RATIO = 0.04
EJECTA_EXTENT = 3.0  # in crater radii


@lru_cache(maxsize=1)
def _craterstats() -> tuple[Any, Any, Any]:
    """Load the functions once. craterstats 3.2.1 imports `scipy.integrate.simps`, which
    SciPy 1.14 removed under its new name `simpson`; alias it before importing."""
    import scipy.integrate as integrate

    if not hasattr(integrate, "simps"):
        integrate.simps = integrate.simpson  # type: ignore[attr-defined]
    with warnings.catch_warnings():
        # craterstats' own importlib_resources.path() deprecation, not ours to fix.
        warnings.simplefilter("ignore", DeprecationWarning)
        import craterstats as cst

    path = os.path.join(os.path.dirname(cst.__file__), "config", "functions.txt")
    pf = cst.Productionfn(path, PRODUCTION_FUNCTION)
    cf = cst.Chronologyfn(path, CHRONOLOGY_FUNCTION)
    eq = cst.Productionfn(path, EQUILIBRIUM_FUNCTION, equilibrium=True)
    return pf, cf, eq


class CraterSFD:
    """Cumulative crater density of a lunar surface of a given model age."""

    def __init__(self, age_ga: float = 3.5) -> None:
        if not 0.0 < age_ga <= 4.5:
            raise SimulationParameterError(f"age_ga must be in (0, 4.5], got {age_ga}")
        self.age_ga = age_ga
        pf, cf, eq = _craterstats()
        self._pf, self._eq = pf, eq
        self._a0 = float(cf.a0(age_ga))
        self.d_range_m = (float(pf.range[0]) * 1e3, float(pf.range[1]) * 1e3)

    def cumulative_per_km2(self, diameter_m: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """N(>=D) per km^2: min(production at age, equilibrium)."""
        d_km = np.asarray(diameter_m, dtype=np.float64) / 1e3
        prod = np.asarray(self._pf.C(d_km, self._a0), dtype=np.float64)
        equi = np.asarray(self._eq.C(d_km, self._eq.a[0]), dtype=np.float64)
        return np.minimum(prod, equi)

    def sample_diameters(
        self, rng: np.random.Generator, area_m2: float, d_min_m: float, d_max_m: float
    ) -> NDArray[np.float64]:
        """Diameters of the craters on `area_m2`: Poisson count, inverse-CDF sizes."""
        lo, hi = self.d_range_m
        if not lo <= d_min_m < d_max_m <= hi:
            raise SimulationParameterError(
                f"crater diameters must satisfy {lo:g} <= d_min_m < d_max_m <= {hi:g} m, "
                f"got {d_min_m:g}, {d_max_m:g}"
            )
        grid = np.geomspace(d_min_m, d_max_m, 256)
        cum = self.cumulative_per_km2(grid)  # decreasing in D
        expected = (cum[0] - cum[-1]) * area_m2 / 1e6
        n = int(rng.poisson(expected))
        u = rng.random(n)
        target = cum[-1] + u * (cum[0] - cum[-1])
        # np.interp needs increasing x: interpolate log D against increasing -cum.
        return np.exp(np.interp(-target, -cum, np.log(grid)))


def crater_relief(r_norm: NDArray[np.float64], depth_m: float, rim_m: float) -> NDArray[np.float64]:
    """Height change at radial distance r/R: parabolic bowl, rim at r=1, r^-3 ejecta."""
    inside = -depth_m + (depth_m + rim_m) * r_norm**2
    # Ejecta rim^-3 minus its value at the edge so the blanket ends at zero.
    edge = EJECTA_EXTENT**-3
    rr = np.maximum(r_norm, 1.0)
    outside = rim_m * (rr**-3 - edge) / (1.0 - edge)
    out = np.where(r_norm < 1.0, inside, outside)
    return np.where(r_norm < EJECTA_EXTENT, out, 0.0)
