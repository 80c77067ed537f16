from __future__ import annotations

import numpy as np
import pytest

from mob.simulation import two_ray
from mob.simulation.mesh import (
    RadioMesh,
    bottleneck_capacity_small,
    hops_from,
    reachable_from,
    widest_route,
)
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams

from .conftest import wall_terrain

RADIO = RadioParams()
ANT = Antenna()
TR = two_ray.link_range_m(RADIO, ANT, ANT)


def line_positions(spacing: float, n: int) -> np.ndarray:
    return np.column_stack([np.arange(n) * spacing, np.zeros(n)])


def test_chain_route_bottleneck_and_reachability() -> None:
    terrain = Terrain.flat(1000.0)
    pos = line_positions(100.0, 4)
    pos[3, 0] = 320.0  # last hop 120 m: the weakest link
    mesh = RadioMesh(terrain, RADIO, [ANT] * 4)
    t = mesh.links(pos)
    assert reachable_from(t, 0).all()
    assert hops_from(t, 0).tolist() == [0, 1, 2, 3]
    path, cap = widest_route(t, 0, 3)
    assert path == [0, 1, 2, 3]
    m = t.capacity_matrix()
    assert cap == pytest.approx(m[2, 3]) and m[2, 3] < m[0, 1]
    assert bottleneck_capacity_small(m, 0, 3) == pytest.approx(cap)
    g = t.graph()
    assert g.number_of_edges() == 3 and g[0][1]["capacity_bps"] == pytest.approx(m[0, 1])


def test_widest_route_prefers_two_short_hops_over_one_long() -> None:
    terrain = Terrain.flat(1000.0)
    pos = np.array([[0.0, 0.0], [140.0, 0.0], [70.0, 5.0]])
    t = RadioMesh(terrain, RADIO, [ANT] * 3).links(pos)
    path, cap = widest_route(t, 0, 1)
    assert path == [0, 2, 1]
    assert cap > t.capacity_matrix()[0, 1] > 0


def test_out_of_range_and_blocked_links_are_down() -> None:
    pos = np.array([[-60.0, 0.0], [60.0, 0.0], [60.0 + TR - 5.0, 0.0]])
    flat = RadioMesh(Terrain.flat(1000.0), RADIO, [ANT] * 3).links(pos)
    assert flat.up.tolist() == [True, False, True]  # (0,1) (0,2) (1,2)
    walled = RadioMesh(wall_terrain(height=2.0, x=0.0), RADIO, [ANT] * 2).links(pos[:2])
    assert not walled.up[0] and not walled.los[0]
    assert not reachable_from(walled, 0)[1]
    assert widest_route(walled, 0, 1) == ([], 0.0)


def test_kdtree_path_matches_dense_path() -> None:
    terrain = Terrain.flat(1200.0)
    rng = np.random.default_rng(2)
    pos = rng.uniform(-500, 500, (80, 2))
    big = RadioMesh(terrain, RADIO, [ANT] * 80).links(pos)
    up_big = {(int(a), int(b)) for a, b in zip(big.i[big.up], big.j[big.up], strict=True)}
    # Dense reference by brute force over all pairs.
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    ref = {(a, b) for a in range(80) for b in range(a + 1, 80) if d[a, b] <= TR}
    assert up_big == ref
    r = reachable_from(big, 0)
    assert r[0] and r.dtype == bool


def test_plain_python_path_matches_the_vectorised_one(monkeypatch, lunar) -> None:  # type: ignore[no-untyped-def]
    import mob.simulation.mesh as mesh_mod

    rng = np.random.default_rng(5)
    fast = RadioMesh(lunar, RADIO, [ANT] * 6)
    monkeypatch.setattr(mesh_mod, "SMALL_LIMIT", 0)
    slow = RadioMesh(lunar, RADIO, [ANT] * 6)
    for _ in range(20):
        pos = rng.uniform(-250, 250, (6, 2))
        monkeypatch.setattr(mesh_mod, "SMALL_LIMIT", 8)
        a = fast.links(pos)
        monkeypatch.setattr(mesh_mod, "SMALL_LIMIT", 0)
        b = slow.links(pos)
        assert np.array_equal(a.up, b.up) and np.array_equal(a.los, b.los)
        assert np.allclose(a.power_w, b.power_w, rtol=1e-12, atol=0)
        assert np.allclose(a.capacity_bps, b.capacity_bps, rtol=1e-12)


def test_widest_capacity_matches_the_max_min_closure(lunar) -> None:  # type: ignore[no-untyped-def]
    from mob.simulation.mesh import widest_capacity

    rng = np.random.default_rng(9)
    mesh = RadioMesh(lunar, RADIO, [ANT] * 7)
    for _ in range(20):
        t = mesh.links(rng.uniform(-200, 200, (7, 2)))
        ref = bottleneck_capacity_small(t.capacity_matrix(), 0, 3)
        assert widest_capacity(t, 0, 3) == pytest.approx(ref)
        assert widest_capacity(t, 0, 3) == pytest.approx(widest_route(t, 0, 3)[1])
