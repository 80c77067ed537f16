"""Coverage inside a cell: six triangles, centroid waypoints, path length (thesis 4.5.2)."""

from __future__ import annotations

import math

import h3
import numpy as np
import pytest

from mob.goldberg.coverage import cell_coverage, coverage_plan, exec_distance_m, hexagon_coverage
from mob.goldberg.errors import CellError
from mob.goldberg.moon_grid import MoonGrid


def test_thesis_hexagon_of_4_m() -> None:
    plan = hexagon_coverage(4.0)
    assert len(plan.triangles) == 6
    assert len(plan.waypoints) == 6
    r = np.hypot(*np.array(plan.waypoints).T)
    assert np.allclose(r, 4.0 / math.sqrt(3))  # centroid at 2/3 of the apothem
    # 5 hops of a / sqrt(3) = 11.547 m; the loop adds a sixth.
    assert plan.path_length_m == pytest.approx(5 * 4.0 / math.sqrt(3))
    assert plan.loop_length_m == pytest.approx(6 * 4.0 / math.sqrt(3))
    assert exec_distance_m(None, edge_m=4.0) == pytest.approx(11.547005, abs=1e-6)


def test_centroids_are_triangle_centres() -> None:
    plan = coverage_plan([(0, 0), (2, 0), (2, 2), (0, 2)], centre=(1, 1))
    assert plan.waypoints[0] == pytest.approx(((1 + 0 + 2) / 3, (1 + 0 + 0) / 3))
    with pytest.raises(CellError, match="polygon"):
        coverage_plan([(0, 0), (1, 1)])


def test_h3_cells_on_the_moon() -> None:
    g = MoonGrid()
    c = g.cell(10, 20, 12)
    plan = cell_coverage(c, g)
    assert len(plan.waypoints) == len(g.boundary(c))
    # For a near-regular hexagon the open path is ~5 edge / sqrt(3).
    assert plan.path_length_m == pytest.approx(5 * g.edge_m(c) / math.sqrt(3), rel=0.05)
    p = h3.get_pentagons(12)[0]
    assert len(cell_coverage(p, g).triangles) == 5
