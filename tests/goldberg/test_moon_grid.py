"""H3 on the lunar sphere: golden cells, lunar lengths/areas, neighbours, rings, paths."""

from __future__ import annotations

import itertools
import math

import h3
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.goldberg.constants import MOON_RADIUS_M
from mob.goldberg.errors import CellError, GoldbergError
from mob.goldberg.moon_grid import MoonGrid

GRID = MoonGrid()


def test_golden_cells() -> None:
    # H3's documented example (the index depends only on angles, so it is the same on the Moon).
    assert GRID.cell(37.775938728915946, -122.41795063018799, 9) == "8928308280fffff"
    assert GRID.cell(-89.5, 0.0, 12) == "8cf2930f42903ff"
    assert GRID.resolution("8cf2930f42903ff") == 12


@pytest.mark.parametrize(("res", "edge"), [(11, 7.8), (12, 2.95), (13, 1.12)])
def test_average_edges_on_the_moon(res: int, edge: float) -> None:
    assert GRID.average_edge_m(res) == pytest.approx(edge, rel=0.01)


def test_resolution_for_edge() -> None:
    assert GRID.resolution_for_edge(4.0) == 12
    assert GRID.resolution_for_edge(2.95) == 12
    assert GRID.resolution_for_edge(8.0) == 11
    with pytest.raises(CellError, match="edge_m"):
        GRID.resolution_for_edge(0)


def test_areas_cover_the_moon() -> None:
    total = sum(GRID.area_m2(c) for c in h3.get_res0_cells())
    assert total == pytest.approx(4 * math.pi * MOON_RADIUS_M**2, rel=1e-9)


def test_lengths_use_the_moon_not_the_earth() -> None:
    c = GRID.cell(10.0, 20.0, 12)
    assert 2.0 < GRID.edge_m(c) < 4.0
    assert 20 < GRID.area_m2(c) < 30
    earth = h3.cell_area(c, unit="m^2")
    assert GRID.area_m2(c) == pytest.approx(earth * (MOON_RADIUS_M / 6_371_007.180918475) ** 2)


def test_distances() -> None:
    assert GRID.distance_m((0, 0), (90, 0)) == pytest.approx(math.pi / 2 * MOON_RADIUS_M)
    assert GRID.distance_m((0, 0), (0, 1)) == pytest.approx(MOON_RADIUS_M * math.radians(1))
    a, b = GRID.cell(0, 0, 12), GRID.cell(0, 0.001, 12)
    assert GRID.cell_distance_m(a, b) == pytest.approx(30.3, abs=3.0)


def test_neighbours_rings_and_pentagons() -> None:
    c = GRID.cell(10, 20, 12)
    assert len(GRID.neighbours(c)) == 6
    assert len(GRID.ring(c, 2)) == 12
    assert len(GRID.disk(c, 2)) == 19
    assert not GRID.is_pentagon(c)
    p = h3.get_pentagons(12)[0]
    assert GRID.is_pentagon(p)
    assert len(GRID.neighbours(p)) == 5
    assert len(GRID.ring(p, 1)) == 5
    assert len(GRID.ring(p, 2)) == 10
    assert GRID.info(p).is_pentagon and len(GRID.boundary(p)) == 5


def test_path_and_route() -> None:
    a = GRID.cell(0, 0, 12)
    b = GRID.cell(0, 0.002, 12)
    path = GRID.path(a, b)
    assert path[0] == a and path[-1] == b
    assert len(path) == GRID.grid_distance(a, b) + 1
    for x, y in itertools.pairwise(path):
        assert y in GRID.neighbours(x)
    route = GRID.cells_on_route([(0, 0), (0, 0.001), (0.001, 0.001)])
    assert route[0] == a and len(set(route)) == len(route)


def test_errors_name_the_field() -> None:
    with pytest.raises(CellError, match="lat"):
        GRID.cell(95, 0)
    with pytest.raises(CellError, match="res"):
        GRID.cell(0, 0, 16)
    with pytest.raises(GoldbergError, match="not a valid H3 cell"):
        GRID.centre("zzz")
    with pytest.raises(CellError, match="different resolutions"):
        GRID.path(GRID.cell(0, 0, 11), GRID.cell(0, 0, 12))


@settings(max_examples=50, deadline=None)
@given(st.floats(-89.9, 89.9), st.floats(-179.9, 179.9), st.integers(0, 15))
def test_cell_contains_point_and_centre_roundtrip(lat: float, lon: float, res: int) -> None:
    c = GRID.cell(lat, lon, res)
    assert GRID.cell(*GRID.centre(c), res) == c
    # The point is no farther from the centre than the cell's farthest vertex (+ slack).
    far = max(GRID.distance_m(GRID.centre(c), v) for v in GRID.boundary(c))
    assert GRID.distance_m((lat, lon), GRID.centre(c)) <= far * 1.001
