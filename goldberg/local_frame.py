"""A local tangent plane: east-north-up metres around a lander on the lunar sphere.

The simulation works in flat metres around a lander; this module converts selenographic
(lat, lon, height) to ENU and back exactly on the sphere, and reports how much the flat
approximation costs for a given extent.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict

from mob.goldberg.constants import MOON_RADIUS_M
from mob.goldberg.errors import CellError


class FlatteningError(BaseModel):
    """What treating a disc of radius `extent_m` as flat costs."""

    model_config = ConfigDict(frozen=True)

    extent_m: float
    height_drop_m: float  # the sphere falls this far below the tangent plane at the rim
    distance_error_m: float  # arc length minus its projection on the plane, at the rim
    relative_distance_error: float


def flattening_error(extent_m: float, radius_m: float = MOON_RADIUS_M) -> FlatteningError:
    """Errors of the tangent-plane approximation at `extent_m` (arc distance) from the origin."""
    if not (extent_m >= 0 and math.isfinite(extent_m)):
        raise CellError(f"extent_m must be a number >= 0 (got {extent_m})")
    theta = extent_m / radius_m
    if theta > math.pi / 2:
        raise CellError(f"extent_m {extent_m} is beyond a quarter of the body's circumference")
    drop = radius_m * (1 - math.cos(theta))
    dist_err = extent_m - radius_m * math.sin(theta)
    return FlatteningError(
        extent_m=extent_m,
        height_drop_m=drop,
        distance_error_m=dist_err,
        relative_distance_error=dist_err / extent_m if extent_m > 0 else 0.0,
    )


class LocalTangentPlane:
    """ENU frame whose origin is (lat0, lon0, h0) on a sphere of `radius_m`."""

    def __init__(
        self, lat0: float, lon0: float, h0: float = 0.0, radius_m: float = MOON_RADIUS_M
    ) -> None:
        if not (-90 <= lat0 <= 90) or not math.isfinite(lon0):
            raise CellError(f"origin lat/lon out of range (lat0={lat0}, lon0={lon0})")
        if not radius_m > 0:
            raise CellError(f"radius_m must be > 0 (got {radius_m})")
        self.lat0, self.lon0, self.h0, self.radius_m = lat0, lon0, h0, radius_m
        la, lo = math.radians(lat0), math.radians(lon0)
        # Rows: east, north, up unit vectors in body-fixed Cartesian coordinates.
        self._rot = np.array(
            [
                [-math.sin(lo), math.cos(lo), 0.0],
                [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
                [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
            ]
        )
        self._origin = self._xyz(np.array([lat0]), np.array([lon0]), np.array([h0]))[0]

    def _xyz(
        self, lat: NDArray[np.float64], lon: NDArray[np.float64], h: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        la, lo = np.radians(lat), np.radians(lon)
        r = self.radius_m + h
        return np.column_stack(
            [r * np.cos(la) * np.cos(lo), r * np.cos(la) * np.sin(lo), r * np.sin(la)]
        )

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, h: ArrayLike = 0.0) -> NDArray[np.float64]:
        """(N, 3) east, north, up metres of the given points (scalars give shape (1, 3))."""
        la, lo, hh = np.broadcast_arrays(
            np.atleast_1d(np.asarray(lat, dtype=float)),
            np.atleast_1d(np.asarray(lon, dtype=float)),
            np.atleast_1d(np.asarray(h, dtype=float)),
        )
        xyz = self._xyz(la, lo, hh) - self._origin
        return np.asarray(xyz @ self._rot.T)

    def from_enu(
        self, e: ArrayLike, n: ArrayLike, u: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """(N, 3) lat, lon (degrees) and height (m) of ENU points.

        With `u` omitted the points are dropped onto the surface (h = h0), which is what a
        rover driving in the flat plane means.
        """
        ee, nn = np.broadcast_arrays(
            np.atleast_1d(np.asarray(e, dtype=float)), np.atleast_1d(np.asarray(n, dtype=float))
        )
        uu = np.zeros_like(ee) if u is None else np.broadcast_to(np.asarray(u, float), ee.shape)
        xyz = np.column_stack([ee, nn, uu]) @ self._rot + self._origin
        r = np.linalg.norm(xyz, axis=1)
        lat = np.degrees(np.arcsin(np.clip(xyz[:, 2] / r, -1, 1)))
        lon = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
        h = np.full_like(r, self.h0) if u is None else r - self.radius_m
        return np.column_stack([lat, lon, h])

    def flattening_error(self, extent_m: float) -> FlatteningError:
        return flattening_error(extent_m, self.radius_m + self.h0)
