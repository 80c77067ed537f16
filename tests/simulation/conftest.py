"""Shared fixtures of the simulation tests (small terrains so the suite stays fast)."""

from __future__ import annotations

import numpy as np
import pytest

from mob.simulation.terrain import Terrain, TerrainParams, generate_terrain


@pytest.fixture(scope="session")
def lunar() -> Terrain:
    return generate_terrain(600.0, TerrainParams(seed=3))


@pytest.fixture()
def flat() -> Terrain:
    return Terrain.flat(1200.0, 5.0)


def wall_terrain(height: float = 5.0, x: float = 50.0, width_px: int = 2) -> Terrain:
    """Flat 400 m square with a north-south wall at `x` (tests of LOS and planning)."""
    t = Terrain.flat(400.0, 5.0)
    h = t.heights.copy()
    col = round((x - t.x0) / t.resolution_m)
    h[:, col : col + width_px] = height
    return Terrain(h, t.resolution_m, t.x0, t.y0)


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
