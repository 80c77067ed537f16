from __future__ import annotations

import numpy as np

from mob.simulation.line_of_sight import line_of_sight
from mob.simulation.terrain import Terrain

from .conftest import wall_terrain


def test_flat_ground_is_clear_and_a_wall_blocks() -> None:
    flat = Terrain.flat(400.0)
    a, b = np.array([-100.0, 0.0]), np.array([100.0, 0.0])
    assert bool(line_of_sight(flat, a, b, 0.3, 0.3)[0])
    wall = wall_terrain(height=1.0, x=0.0)
    assert not bool(line_of_sight(wall, a, b, 0.3, 0.3)[0])
    # Antennas higher than the wall see over it.
    assert bool(line_of_sight(wall, a, b, 1.5, 1.5)[0])
    # A path that does not cross the wall stays clear.
    assert bool(line_of_sight(wall, np.array([-150.0, 0.0]), np.array([-20.0, 50.0]), 0.3, 0.3)[0])


def test_vectorised_pairs_match_single_calls() -> None:
    wall = wall_terrain(height=2.0, x=20.0)
    rng = np.random.default_rng(1)
    a = rng.uniform(-150, 150, (30, 2))
    b = rng.uniform(-150, 150, (30, 2))
    many = line_of_sight(wall, a, b, 0.3, 0.3)
    one = np.array([bool(line_of_sight(wall, a[k], b[k], 0.3, 0.3)[0]) for k in range(30)])
    assert np.array_equal(many, one)
    assert many.any() and not many.all()


def test_lunar_curvature_hides_low_antennas_far_away() -> None:
    # 0.3 m antennas over a perfect sphere lose sight at 2 * sqrt(2 R h) ~ 2 km.
    flat = Terrain.flat(5000.0, 10.0)
    a = np.array([-2000.0, 0.0])
    assert bool(line_of_sight(flat, a, np.array([-1000.0, 0.0]), 0.3, 0.3)[0])
    assert not bool(line_of_sight(flat, a, np.array([2000.0, 0.0]), 0.3, 0.3)[0])
