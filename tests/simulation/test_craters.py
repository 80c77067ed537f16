"""Our evaluation of the crater functions equals craterstats' own, bit for bit.

`mob.simulation.craters` reads craterstats' definitions file and evaluates the polynomials
itself, so that a robot daemon drawing craters on its DEM does not import craterstats (and its
matplotlib). These tests import the package itself and compare every value exactly: a
difference would change every procedural terrain, and with it every published table.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation import craters
from mob.simulation.errors import SimulationParameterError


@pytest.fixture(scope="module")
def reference() -> tuple[Any, Any, Any]:
    """craterstats' own Productionfn / Chronologyfn / equilibrium Productionfn."""
    import scipy.integrate as integrate

    if not hasattr(integrate, "simps"):  # craterstats 3.2.1 imports the old name
        integrate.simps = integrate.simpson  # type: ignore[attr-defined]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import craterstats as cst

    path = os.path.join(os.path.dirname(cst.__file__), "config", "functions.txt")
    return (
        cst.Productionfn(path, craters.PRODUCTION_FUNCTION),
        cst.Chronologyfn(path, craters.CHRONOLOGY_FUNCTION),
        cst.Productionfn(path, craters.EQUILIBRIUM_FUNCTION, equilibrium=True),
    )


def diameters_km(lo: float, hi: float) -> st.SearchStrategy[list[float]]:
    """Diameters over a function's range of validity (sample_diameters refuses the rest)."""
    return st.lists(st.floats(min_value=lo, max_value=hi), min_size=1, max_size=64)


@settings(max_examples=200, deadline=None)
@given(age=st.floats(min_value=1e-6, max_value=4.5), d=diameters_km(0.01, 300.0))
def test_production_function_equals_craterstats(
    reference: tuple[Any, Any, Any], age: float, d: list[float]
) -> None:
    pf, cf, _ = reference
    ours, chron, _ = craters._functions()
    a0 = float(cf.a0(age))
    assert chron.a0(age) == a0
    x = np.asarray(d)
    assert np.array_equal(ours.cumulative(x, a0), pf.C(x, a0))


@settings(max_examples=100, deadline=None)
@given(d=diameters_km(1e-3, 1e3))
def test_equilibrium_function_equals_craterstats(
    reference: tuple[Any, Any, Any], d: list[float]
) -> None:
    _, _, eq = reference
    _, _, ours = craters._functions()
    x = np.asarray(d)
    assert ours.a == eq.a
    assert np.array_equal(ours.cumulative(x, ours.a[0]), eq.C(x, eq.a[0]))


def test_ranges_equal_craterstats_float32(reference: tuple[Any, Any, Any]) -> None:
    pf, _, eq = reference
    ours, _, ours_eq = craters._functions()
    for a, b in ((ours.range, pf.range), (ours_eq.range, eq.range)):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    sfd = craters.CraterSFD(3.5)
    assert sfd.d_range_m == (float(pf.range[0]) * 1e3, float(pf.range[1]) * 1e3)


def test_an_unknown_definition_is_named() -> None:
    with pytest.raises(SimulationParameterError, match="no production 'Moon, nobody'"):
        craters.PolynomialSFD("production", "Moon, nobody")
