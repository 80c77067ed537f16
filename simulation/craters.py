"""Crater populations from a published lunar production function (craterstats' definitions).

The cumulative size-frequency distribution N(>=D) per km^2 is the Neukum et al. (2001) lunar
production function at the surface age, capped by the Trask (1966) lunar equilibrium
function: small craters on old surfaces saturate, so the surface never holds more of them than
the equilibrium density. Both functions are the ones shipped with `craterstats` (read from its
definitions file and evaluated as it does); we only sample diameters from them and give each
crater a simple bowl + raised rim + ejecta blanket profile.
"""

from __future__ import annotations

import importlib.util
import logging
import re
from functools import lru_cache
from pathlib import Path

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


# functions.txt: `section={` ... `}` blocks of `key=value` lines ('#' starts a comment)
_BLOCK = re.compile(r"^\s*(\w+)\s*=\s*\{(.*?)^\s*\}", re.M | re.S)
_FIELD = re.compile(r"(\w+)\s*=\s*(.+)")


@lru_cache(maxsize=1)
def _definitions() -> dict[str, dict[str, dict[str, str]]]:
    """The function definitions shipped with craterstats (its `config/functions.txt`), by
    section and name. Read as data, without importing the package: `import craterstats`
    loads its plotting stack (matplotlib, ~45 MB) and SciPy's optimiser, which a robot
    daemon that only draws craters on its DEM must not carry."""
    spec = importlib.util.find_spec("craterstats")
    if spec is None or not spec.submodule_search_locations:
        raise SimulationParameterError("craterstats is not installed (its functions.txt is)")
    path = Path(next(iter(spec.submodule_search_locations))) / "config" / "functions.txt"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SimulationParameterError(f"cannot read craterstats' {path}: {exc}") from exc
    out: dict[str, dict[str, dict[str, str]]] = {}
    for section, body in _BLOCK.findall(text):
        fields = {
            m.group(1): m.group(2).strip()
            for line in body.splitlines()
            if (m := _FIELD.match(line.split("#", 1)[0].strip()))
        }
        name = fields.get("name", "").strip("'\"")
        out.setdefault(section, {})[name] = fields
    return out


def _numbers(section: str, name: str, field: str) -> list[float]:
    try:
        raw = _definitions()[section][name][field]
    except KeyError as exc:
        raise SimulationParameterError(
            f"craterstats defines no {section} {name!r} {field}"
        ) from exc
    return [float(v) for v in raw.lstrip("*").strip("[]").split(",")]


class PolynomialSFD:
    """A craterstats polynomial size-frequency function: log10 N(>=D) = sum_i a_i log10(D)^i
    (D in km), with a_0 set by the surface's age; the same float operations as craterstats'
    `Productionfn.polynomial_C`, so the same values bit for bit (tests/simulation/
    test_craters.py checks them against the package itself)."""

    def __init__(self, section: str, name: str) -> None:
        self.a = _numbers(section, name, "coefficients")
        # craterstats keeps the range as float32; so do we (the bounds are the same numbers)
        self.range: NDArray[np.float32] = np.array(
            _numbers(section, name, "range"), dtype=np.float32
        )

    def cumulative(self, d_km: NDArray[np.float64], a0: float) -> NDArray[np.float64]:
        """N(>=D) per km^2 at diameters `d_km` for the age's `a0` = log10 N(1 km)."""
        coeff = [a0, *self.a[1:]]
        return np.asarray(10 ** np.polyval(coeff[::-1], np.log10(d_km)), dtype=np.float64)


class Chronology:
    """N(1 km) per km^2 after t Ga: a (exp(b t) - 1) + c t (Neukum et al. 2001's form)."""

    def __init__(self, name: str) -> None:
        self.p = _numbers("chronology", name, "coefficients")

    def a0(self, t: float) -> float:
        p = self.p
        return float(np.log10(p[0] * (np.exp(p[1] * t) - 1.0) + p[3] * t))


@lru_cache(maxsize=1)
def _functions() -> tuple[PolynomialSFD, Chronology, PolynomialSFD]:
    return (
        PolynomialSFD("production", PRODUCTION_FUNCTION),
        Chronology(CHRONOLOGY_FUNCTION),
        PolynomialSFD("equilibrium", EQUILIBRIUM_FUNCTION),
    )


class CraterSFD:
    """Cumulative crater density of a lunar surface of a given model age."""

    def __init__(self, age_ga: float = 3.5) -> None:
        if not 0.0 < age_ga <= 4.5:
            raise SimulationParameterError(f"age_ga must be in (0, 4.5], got {age_ga}")
        self.age_ga = age_ga
        pf, cf, eq = _functions()
        self._pf, self._eq = pf, eq
        self._a0 = cf.a0(age_ga)
        self.d_range_m = (float(pf.range[0]) * 1e3, float(pf.range[1]) * 1e3)

    def cumulative_per_km2(self, diameter_m: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """N(>=D) per km^2: min(production at age, equilibrium)."""
        d_km = np.asarray(diameter_m, dtype=np.float64) / 1e3
        prod = self._pf.cumulative(d_km, self._a0)
        equi = self._eq.cumulative(d_km, self._eq.a[0])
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
