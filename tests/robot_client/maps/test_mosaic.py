"""The region mosaic (issue 17 item 2): cell maps merged on one grid without seams, the
overlap rule, gaps, maps in other frames, the GeoTIFF's georeferencing, and the region's
cells (properties)."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.goldberg import LocalTangentPlane, MoonGrid
from mob.robot_client.errors import MapArtifactError
from mob.robot_client.maps.artifact import MOON_RADIUS_M, MapRequest, build_map
from mob.robot_client.maps.mosaic import CellMap, build_mosaic, geotiff_bytes, manifest

GRID = MoonGrid()
LANDER = (-43.3, -11.2)
CELLS = GRID.region(-43.3001, -11.2003, 6.0)  # the cell of the point and its 3 nearest


def _map(cell: str, asset: int, **req: object) -> CellMap:
    a = build_map(MapRequest(cell=cell, **{"lander": LANDER, "metres_per_pixel": 0.05, **req}))  # type: ignore[arg-type]
    return CellMap(cell=cell, asset_id=asset, raster=a.raster.data, sidecar=a.sidecar.data)


def _at(m, lat: float, lon: float) -> float:  # type: ignore[no-untyped-def]
    """The mosaic's value at a point (nearest pixel)."""
    e = LocalTangentPlane(m.origin_lat, m.origin_lon, radius_m=MOON_RADIUS_M).to_enu([lat], [lon])
    col = math.floor((e[0, 0] - m.x_left_m) / m.metres_per_pixel)
    row = math.floor((m.y_top_m - e[0, 1]) / m.metres_per_pixel)
    return float(m.heights[row, col])


def _cell_value(cm: CellMap, lat: float, lon: float) -> float:
    """A cell map's own decoded height at a point (nearest pixel of its raster)."""
    from PIL import Image

    sc = json.loads(cm.sidecar)
    raw = np.asarray(Image.open(io.BytesIO(cm.raster)), dtype=np.float64)
    tr, enc = sc["transform"], sc["encoding"]
    o = sc["crs"]
    e = LocalTangentPlane(o["origin_lat"], o["origin_lon"], radius_m=MOON_RADIUS_M).to_enu(
        [lat], [lon]
    )
    col = round((e[0, 0] - tr["first_pixel_centre_x_m"]) / tr["pixel_size_m"])
    row = round((tr["first_pixel_centre_y_m"] - e[0, 1]) / tr["pixel_size_m"])
    return float(enc["offset_m"] + (raw[row, col] - 1) * enc["scale_m"])


def test_mosaic_keeps_every_cell_map_and_leaves_no_seam() -> None:
    assert len(CELLS) == 4
    maps = [_map(c, i) for i, c in enumerate(CELLS)]
    m = build_mosaic(maps, CELLS)
    assert m.missing_cells == [] and m.gap_pixels == 0 and m.region_pixels > 0
    for cm in maps:  # at the centre and near each corner, the mosaic is the cell's map
        lat, lon = GRID.centre(cm.cell)
        pts = [(lat, lon)] + [
            (lat + 0.8 * (b[0] - lat), lon + 0.8 * (b[1] - lon)) for b in GRID.boundary(cm.cell)
        ]
        for p in pts:
            assert _at(m, *p) == pytest.approx(_cell_value(cm, *p), abs=1e-3)
    assert {s.cell for s in m.sources} == set(CELLS)
    assert all(s.pixels_used > 0 for s in m.sources)


def test_missing_cell_is_a_reported_gap() -> None:
    maps = [_map(c, i) for i, c in enumerate(CELLS[1:])]
    m = build_mosaic(maps, CELLS)
    assert m.missing_cells == [CELLS[0]]
    # one of four equal hexagons is missing
    assert m.gap_share == pytest.approx(0.25, abs=0.02)
    assert math.isnan(_at(m, *GRID.centre(CELLS[0])))


def test_overlap_rule_finest_then_newest() -> None:
    cell = CELLS[0]
    coarse_new = _map(
        cell, 1, metres_per_pixel=0.1, terrain_seed=1, survey_time="2026-12-24T10:00:00Z"
    )
    fine_old = _map(
        cell, 2, metres_per_pixel=0.05, terrain_seed=2, survey_time="2026-12-24T09:00:00Z"
    )
    centre = GRID.centre(cell)
    finest = build_mosaic([coarse_new, fine_old], [cell])
    assert _at(finest, *centre) == pytest.approx(_cell_value(fine_old, *centre), abs=1e-3)
    assert _at(finest, *centre) != pytest.approx(_cell_value(coarse_new, *centre), abs=1e-3)
    newest = build_mosaic([fine_old, coarse_new], [cell], rule="newest")
    assert _at(newest, *centre) == pytest.approx(_cell_value(coarse_new, *centre), abs=1e-3)
    used = {s.asset_id: s.pixels_used for s in newest.sources}
    assert used[1] > 0 and used[2] >= 0 and finest.metres_per_pixel == 0.05


def test_maps_in_another_frame_are_placed_by_their_coordinates() -> None:
    """A map made in a frame around its own cell centre lands where its cell is."""
    cell = CELLS[1]
    own = _map(cell, 2, lander=None)  # origin: its own cell centre
    ref = _map(CELLS[0], 1)  # the lander's frame: the best map's frame is the mosaic's
    m = build_mosaic([ref, own], [CELLS[0], cell])
    lat, lon = GRID.centre(cell)
    assert m.origin_lat == LANDER[0]
    assert _at(m, lat, lon) == pytest.approx(_cell_value(own, lat, lon), abs=1e-3)


def test_geotiff_is_georeferenced_and_deterministic() -> None:
    tifffile = pytest.importorskip("tifffile")
    m = build_mosaic([_map(c, i) for i, c in enumerate(CELLS)], CELLS)
    raw = geotiff_bytes(m)
    assert raw == geotiff_bytes(build_mosaic([_map(c, i) for i, c in enumerate(CELLS)], CELLS))
    with tifffile.TiffFile(io.BytesIO(raw)) as tf:
        page = tf.pages[0]
        tags = {t.code: t.value for t in page.tags.values()}
        arr = page.asarray()
    assert tags[33550] == (0.05, 0.05, 0.0)
    assert tags[33922] == (0.0, 0.0, 0.0, m.x_left_m, m.y_top_m, 0.0)
    keys = tags[34735]
    assert keys[:4] == (1, 1, 0, 5) and 32767 in keys  # user-defined projected CRS
    assert "Moon local tangent plane" in tags[34737] and tags[42113] == "nan"
    assert arr.dtype == np.float32 and np.array_equal(arr, m.heights, equal_nan=True)
    doc = json.loads(manifest(m, {"geotiff": raw}, {"geotiff": "bafyexample"}))
    assert doc["files"]["geotiff"]["cid"] == "bafyexample" and doc["missing_cells"] == []
    assert [s["asset_id"] for s in doc["sources"]] == sorted(s.asset_id for s in m.sources)


def test_not_an_elevation_map_is_refused() -> None:
    occ = build_map(MapRequest(cell=CELLS[0], lander=LANDER, layer="occupancy"))
    with pytest.raises(MapArtifactError, match="not an elevation map"):
        build_mosaic([CellMap(cell=CELLS[0], asset_id=1, raster=occ.raster.data,
                              sidecar=occ.sidecar.data)])  # fmt: skip
    with pytest.raises(MapArtifactError, match="no verified cell map"):
        build_mosaic([])


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-60, 60),
    st.floats(-170, 170),
    st.floats(0, 30),
    st.floats(0, 30),
)
def test_region_cells_are_the_cells_within_the_radius(
    lat: float, lon: float, r1: float, r2: float
) -> None:
    small, big = sorted((r1, r2))
    a, b = GRID.region(lat, lon, small), GRID.region(lat, lon, big)
    assert GRID.cell(lat, lon) in a and set(a) <= set(b)  # the point's cell; monotone
    for c in b:
        assert c == GRID.cell(lat, lon) or GRID.distance_m((lat, lon), GRID.centre(c)) <= big
    # nothing within the radius is left out: every neighbour of the kept cells that is
    # within the radius is kept too
    for c in b:
        for n in GRID.neighbours(c):
            if GRID.distance_m((lat, lon), GRID.centre(n)) <= big:
                assert n in b
