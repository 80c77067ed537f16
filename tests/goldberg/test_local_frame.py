"""Local tangent plane (ENU around a lander) and its flattening error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.goldberg.constants import MOON_RADIUS_M
from mob.goldberg.errors import CellError
from mob.goldberg.local_frame import LocalTangentPlane, flattening_error


def test_origin_and_axes() -> None:
    f = LocalTangentPlane(-89.5, 10.0)
    assert np.allclose(f.to_enu(-89.5, 10.0), 0.0)
    dlat = math.degrees(100.0 / MOON_RADIUS_M)  # 100 m of arc due north
    e, n, u = f.to_enu(-89.5 + dlat, 10.0)[0]
    assert abs(e) < 1e-6
    assert n == pytest.approx(100.0, abs=1e-3)
    assert u == pytest.approx(-(100.0**2) / (2 * MOON_RADIUS_M), rel=1e-3)  # sphere drops
    e, n, u = LocalTangentPlane(0.0, 0.0).to_enu(0.0, math.degrees(50 / MOON_RADIUS_M))[0]
    assert e == pytest.approx(50.0, abs=1e-4) and abs(n) < 1e-9


@settings(max_examples=50, deadline=None)
@given(st.floats(-89, 89), st.floats(-180, 180), st.floats(-500, 500), st.floats(-500, 500))
def test_roundtrip(lat0: float, lon0: float, e: float, n: float) -> None:
    f = LocalTangentPlane(lat0, lon0)
    lla = f.from_enu(e, n, 0.0)
    back = f.to_enu(lla[:, 0], lla[:, 1], lla[:, 2])[0]
    assert np.allclose(back, [e, n, 0.0], atol=1e-6)


def test_surface_projection_keeps_height() -> None:
    f = LocalTangentPlane(5.0, 5.0, h0=2.0)
    lla = f.from_enu([0.0, 300.0], [0.0, -200.0])
    assert np.allclose(lla[:, 2], 2.0)


def test_flattening_error() -> None:
    fe = flattening_error(1000.0)
    theta = 1000.0 / MOON_RADIUS_M
    assert fe.height_drop_m == pytest.approx(MOON_RADIUS_M * (1 - math.cos(theta)))
    assert fe.height_drop_m == pytest.approx(0.2878, abs=1e-4)  # ~d^2 / 2R
    assert fe.distance_error_m == pytest.approx(1000.0**3 / (6 * MOON_RADIUS_M**2), rel=1e-3)
    assert flattening_error(400.0).height_drop_m < fe.height_drop_m
    assert flattening_error(0.0).relative_distance_error == 0.0
    with pytest.raises(CellError, match="extent_m"):
        flattening_error(-1.0)
