"""Goldberg polyhedra: counts, Euler's formula and real geometry for classes I, II and III."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.goldberg.errors import GoldbergError, GoldbergParameterError
from mob.goldberg.polyhedron import (
    GoldbergPolyhedron,
    face_counts,
    mean_edge_from_area,
    polyhedron_class,
    solve_for_edge,
)

# Golden counts: GP(1,0) dodecahedron, GP(1,1) truncated icosahedron (football), GP(2,0)
# 42 faces, GP(2,1) 72 faces, and the two polyhedra of thesis Fig. 4.4.
GOLDEN = [
    ((1, 0), 1, 12, "I"),
    ((1, 1), 3, 32, "II"),
    ((2, 0), 4, 42, "I"),
    ((2, 1), 7, 72, "III"),
    ((1, 4), 21, 212, "III"),
    ((3, 5), 49, 492, "III"),
    ((4, 4), 48, 482, "II"),
]


@pytest.mark.parametrize(("lm", "t", "faces", "cls"), GOLDEN)
def test_golden_counts_and_geometry(lm: tuple[int, int], t: int, faces: int, cls: str) -> None:
    g = GoldbergPolyhedron(*lm, radius_m=1.0)
    assert t == g.T
    assert g.n_faces == faces
    assert 10 * t + 2 == faces
    assert face_counts(*lm) == (faces, 10 * (t - 1), 12)
    assert polyhedron_class(*lm) == cls == g.polyhedron_class
    # Real geometry agrees with the counts.
    assert len(g.centres) == faces
    assert len(g.vertices) == 20 * t
    assert len(g.edges()) == 30 * t
    assert g.euler_characteristic() == 2
    sizes = [len(r) for r in g.cell_vertex_indices()]
    assert sizes.count(5) == 12
    assert sizes.count(6) == faces - 12
    # Everything sits on the sphere.
    assert np.allclose(np.linalg.norm(g.centres, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(g.vertices, axis=1), 1.0)


def test_radius_scales_geometry() -> None:
    a = GoldbergPolyhedron(2, 1, radius_m=1.0)
    b = GoldbergPolyhedron(2, 1, radius_m=1737.4)
    assert np.allclose(b.edge_lengths_m(), a.edge_lengths_m() * 1737.4)


def test_dodecahedron_edge_is_exact() -> None:
    # A regular dodecahedron inscribed in the unit sphere: the central angle of an edge is
    # arccos(sqrt(5)/3).
    g = GoldbergPolyhedron(1, 0, radius_m=1.0)
    assert np.allclose(g.edge_lengths_m(), math.acos(math.sqrt(5) / 3))


@pytest.mark.parametrize("lm", [(3, 5), (10, 3), (7, 7)])
def test_area_estimate_matches_measured_mean_edge(lm: tuple[int, int]) -> None:
    g = GoldbergPolyhedron(*lm, radius_m=1.0)
    measured = float(g.edge_lengths_m().mean())
    assert measured == pytest.approx(mean_edge_from_area(g.T, 1.0), rel=0.01)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 7), st.integers(0, 7))
def test_counts_property(l: int, m: int) -> None:  # noqa: E741
    if l + m == 0:
        with pytest.raises(GoldbergParameterError):
            GoldbergPolyhedron(l, m)
        return
    g = GoldbergPolyhedron(l, m, radius_m=2.0)
    assert len(g.centres) == 10 * g.T + 2
    assert g.euler_characteristic() == 2
    assert int(g.is_pentagon().sum()) == 12


def test_bad_parameters() -> None:
    with pytest.raises(GoldbergError, match="l and m"):
        GoldbergPolyhedron(-1, 2)
    with pytest.raises(GoldbergParameterError, match="radius_m"):
        GoldbergPolyhedron(1, 0, radius_m=0)
    with pytest.raises(ValueError, match="edge_m"):
        solve_for_edge(-4)
    with pytest.raises(GoldbergParameterError, match="too big"):
        _ = GoldbergPolyhedron(1000, 0).centres


def test_solver_for_thesis_cells_on_the_moon() -> None:
    s = solve_for_edge(4.0)  # thesis: 4 m hexagons on the Moon
    assert s.radius_m == 1_737_400.0
    assert s.faces == 10 * s.T + 2 and s.pentagons == 12 and s.hexagons == s.faces - 12
    assert s.l**2 + s.l * s.m + s.m**2 == s.T
    assert s.mean_edge_m == pytest.approx(4.0, rel=1e-6)
    # ~9.1e11 cells of ~41.6 m^2 cover the Moon.
    assert s.faces * s.mean_cell_area_m2 == pytest.approx(4 * math.pi * 1_737_400.0**2)


def test_solver_small_body_uses_measured_edge_and_classes() -> None:
    s = solve_for_edge(0.1, radius_m=1.0)
    assert s.edge_method.startswith("measured")
    assert s.mean_edge_m == pytest.approx(0.1, rel=0.05)
    s1 = solve_for_edge(0.1, radius_m=1.0, polyhedron="I")
    assert s1.m == 0
    s2 = solve_for_edge(0.1, radius_m=1.0, polyhedron="II")
    assert s2.l == s2.m
    # The unrestricted solver is at least as close as either class.
    assert abs(s.mean_edge_m - 0.1) <= abs(s1.mean_edge_m - 0.1) + 0.002
