from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation.craters import CraterSFD, crater_relief
from mob.simulation.errors import OutOfTerrainError, SimulationParameterError, TerrainError
from mob.simulation.terrain import DemChunk, ProceduralTerrain, Terrain, TerrainParams, load_dem


def test_procedural_terrain_is_seeded_and_reproducible() -> None:
    a = ProceduralTerrain(TerrainParams(seed=5)).site(300, 300)
    b = ProceduralTerrain(TerrainParams(seed=5)).site(300, 300)
    c = ProceduralTerrain(TerrainParams(seed=6)).site(300, 300)
    assert np.array_equal(a.heights, b.heights)
    assert not np.allclose(a.heights, c.heights)


def test_chunks_join_without_seams() -> None:
    # Two adjacent chunks equal the matching halves of one big chunk: large sites can be
    # generated piece by piece.
    site = ProceduralTerrain(TerrainParams(seed=1))
    whole = site.chunk(-500.0, -200.0, 200, 80)
    left = site.chunk(-500.0, -200.0, 100, 80)
    right = site.chunk(-500.0 + 100 * 5.0, -200.0, 100, 80)
    assert np.allclose(whole.heights[:, :100], left.heights)
    assert np.allclose(whole.heights[:, 100:], right.heights)


def test_crater_counts_follow_the_production_function() -> None:
    sfd = CraterSFD(age_ga=0.2)
    rng = np.random.default_rng(0)
    area = 4e6
    d = np.concatenate([sfd.sample_diameters(rng, area, 20.0, 300.0) for _ in range(20)])
    expected = 20 * (sfd.cumulative_per_km2(20.0) - sfd.cumulative_per_km2(300.0)) * area / 1e6
    assert abs(len(d) - expected) < 5 * math.sqrt(expected)
    # Cumulative shape: the share of craters >= 40 m matches N(>=40)/N(>=20).
    share = np.mean(d >= 40.0)
    ref = (sfd.cumulative_per_km2(40.0) - sfd.cumulative_per_km2(300.0)) / (
        sfd.cumulative_per_km2(20.0) - sfd.cumulative_per_km2(300.0)
    )
    assert share == pytest.approx(float(ref), abs=0.03)
    assert d.min() >= 20.0 and d.max() <= 300.0


def test_old_surfaces_saturate_at_equilibrium() -> None:
    young, old = CraterSFD(0.1), CraterSFD(3.8)
    assert old.cumulative_per_km2(10.0) > young.cumulative_per_km2(10.0)
    # Trask (1966) equilibrium caps 10 m craters at 10^-1.1 * 0.01^-2 per km^2.
    assert float(old.cumulative_per_km2(10.0)) == pytest.approx(10**-1.1 * 0.01**-2, rel=1e-6)


def test_crater_profile_has_bowl_rim_and_ejecta() -> None:
    r = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    h = crater_relief(r, depth_m=4.0, rim_m=1.0)
    assert h[0] == pytest.approx(-4.0)
    assert h[1] == pytest.approx(1.0)
    assert 0 < h[2] < h[1]
    assert h[3] == pytest.approx(0.0) and h[4] == 0.0


def test_slope_of_a_tilted_plane() -> None:
    x = np.arange(50) * 5.0
    h = np.tile(x * math.tan(math.radians(10.0)), (40, 1))
    t = Terrain(h, 5.0, 0.0, 0.0)
    assert np.allclose(t.slope_deg, 10.0)
    assert float(t.height_at(np.array([12.5, 30.0]))) == pytest.approx(
        12.5 * math.tan(math.radians(10.0))
    )


def test_bad_parameters_name_the_field() -> None:
    with pytest.raises(SimulationParameterError, match="age_ga"):
        CraterSFD(age_ga=9.0)
    with pytest.raises(ValueError, match="crater_d_max_m"):
        TerrainParams(crater_d_min_m=50.0, crater_d_max_m=40.0)
    with pytest.raises(TerrainError, match="2-D"):
        Terrain(np.zeros(5), 5.0, 0, 0)
    with pytest.raises(OutOfTerrainError):
        Terrain.flat(100.0).cell_of(np.array([500.0, 0.0]))


def test_load_npy_dem_with_table_6_1_chunk_and_offsets(tmp_path) -> None:  # type: ignore[no-untyped-def]
    raw = np.arange(101 * 101, dtype=float).reshape(101, 101)
    path = tmp_path / "dem.npy"
    np.save(path, raw)
    chunk = DemChunk(
        dem_resolution=5.0, chunk_size_x=100.0, chunk_size_y=50.0, offset_x=50.0, offset_y=-25.0
    )
    t = load_dem(path, chunk)
    # The lander (0, 0) sits at DEM pixel (row 50 - 5, col 50 + 10).
    assert float(t.height_at(np.array([0.0, 0.0]))) == pytest.approx(raw[45, 60])
    assert t.shape == (11, 21)
    with pytest.raises(TerrainError, match="offset_x"):
        load_dem(path, DemChunk(chunk_size_x=1000.0, offset_x=400.0))
    with pytest.raises(TerrainError, match="does not exist"):
        load_dem(tmp_path / "missing.npy")


def test_geotiff_dem_through_tifffile(tmp_path) -> None:  # type: ignore[no-untyped-def]
    tifffile = pytest.importorskip("tifffile")
    raw = np.random.default_rng(0).normal(size=(41, 41)).astype(np.float32)
    tifffile.imwrite(tmp_path / "dem.tif", raw)
    t = load_dem(tmp_path / "dem.tif", DemChunk(chunk_size_x=100.0, chunk_size_y=100.0))
    # Row 0 of a GeoTIFF is north: after the flip the top row is the last one.
    assert float(t.height_at(np.array([0.0, 0.0]))) == pytest.approx(float(raw[20, 20]), abs=1e-5)
    assert float(t.heights[-1, 10]) == pytest.approx(float(raw[10, 20]), abs=1e-5)


def test_scalar_height_lookup_matches_the_vectorised_one(lunar) -> None:  # type: ignore[no-untyped-def]
    pts = np.random.default_rng(3).uniform(-320, 320, (50, 2))  # some off the raster: clamped
    fast = lunar.height_at_points(pts[:, 0].tolist(), pts[:, 1].tolist())
    # Equal on the raster; off it both clamp to the edge (within the 1e-6 px clamp margin).
    assert np.allclose(fast, lunar.height_at(pts), rtol=0, atol=1e-6)


@settings(max_examples=150, deadline=None)
@given(
    ny=st.integers(2, 40),
    nx=st.integers(2, 40),
    seed=st.integers(0, 2**32 - 1),
    pts=st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)), min_size=1, max_size=40),
)
def test_height_at_equals_map_coordinates_bit_for_bit(
    ny: int, nx: int, seed: int, pts: list[tuple[float, float]]
) -> None:
    # height_at is our numpy bilinear (no SciPy in a robot daemon); every terrain, track and
    # LOS result depends on it giving exactly what ndimage.map_coordinates gave
    from scipy import ndimage

    h = np.random.default_rng(seed).normal(0.0, 50.0, (ny, nx))
    ter = Terrain(h, 2.0, -30.0, -20.0)
    xy = np.asarray(pts, dtype=np.float64)
    rows = (xy[:, 1] - ter.y0) * (1.0 / ter.resolution_m)
    cols = (xy[:, 0] - ter.x0) * (1.0 / ter.resolution_m)
    want = ndimage.map_coordinates(h, (rows, cols), order=1, mode="nearest")
    assert np.array_equal(ter.height_at(xy), want)
    # one point at a time: the plain-Python path of a robot's own height every step
    one = [float(ter.height_at(p)) for p in xy]
    assert one == want.tolist()
    assert ter.height_at(xy[0]).shape == ()
