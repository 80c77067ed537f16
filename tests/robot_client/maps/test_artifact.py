"""The map artefact: deterministic bytes, standard formats, georeferencing, nodata."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from mob.goldberg import MoonGrid
from mob.robot_client.errors import MapArtifactError
from mob.robot_client.maps.artifact import MapRequest, build_map, png_size, synthetic_artifact

CELL = "8c754e649929dff"


@pytest.fixture(scope="module")
def art():  # type: ignore[no-untyped-def]
    return build_map(MapRequest(cell=CELL, metres_per_pixel=0.05))


def test_same_input_same_bytes(art) -> None:  # type: ignore[no-untyped-def]
    again = build_map(MapRequest(cell=CELL, metres_per_pixel=0.05))
    for key, f in art.files().items():
        assert again.files()[key].data == f.data, key
    other = build_map(MapRequest(cell=CELL, metres_per_pixel=0.05, terrain_seed=1))
    assert other.raster.data != art.raster.data


def test_raster_is_16bit_png_with_nodata_outside_the_cell(art) -> None:  # type: ignore[no-untyped-def]
    img = Image.open(io.BytesIO(art.raster.data))
    assert img.format == "PNG" and img.mode == "I;16"
    assert img.size == (art.width_px, art.height_px) == png_size(art.raster.data)
    arr = np.asarray(img)
    assert arr[0, 0] == 0  # the bounding box corner lies outside a hexagon
    assert arr[art.height_px // 2, art.width_px // 2] > 0
    valid = (arr > 0).mean()
    assert 0.6 < valid < 0.85  # a hexagon fills 3/4 of its bounding box


def test_sidecar_georeferences_the_raster(art) -> None:  # type: ignore[no-untyped-def]
    sc = json.loads(art.sidecar.data)
    assert sc["cell"] == CELL and sc["metres_per_pixel"] == 0.05
    assert (sc["width_px"], sc["height_px"]) == (art.width_px, art.height_px)
    lat, lon = MoonGrid().centre(CELL)
    assert sc["crs"]["origin_lat"] == pytest.approx(lat)
    assert sc["crs"]["origin_lon"] == pytest.approx(lon)
    t = sc["transform"]
    b = art.bounds
    assert t["first_pixel_centre_x_m"] == pytest.approx(b.x_min_m + 0.025, abs=1e-3)
    assert t["first_pixel_centre_y_m"] > 0 > b.y_min_m  # row 0 is the northern edge
    enc = sc["encoding"]
    arr = np.asarray(Image.open(io.BytesIO(art.raster.data))).astype(float)
    h = enc["offset_m"] + (arr[arr > 0] - 1) * enc["scale_m"]
    assert np.all(np.isfinite(h)) and h.min() >= enc["offset_m"]
    assert b.lat_min < lat < b.lat_max


def test_preview_is_small_rgb_png(art) -> None:  # type: ignore[no-untyped-def]
    img = Image.open(io.BytesIO(art.preview.data))
    assert img.mode == "RGB" and max(img.size) <= 256


def test_occupancy_layer() -> None:
    occ = build_map(MapRequest(cell=CELL, layer="occupancy", metres_per_pixel=0.1))
    arr = np.asarray(Image.open(io.BytesIO(occ.raster.data)))
    assert arr.dtype == np.uint8 and set(np.unique(arr)) <= {0, 254, 255}
    assert json.loads(occ.sidecar.data)["encoding"]["nodata"] == 255


def test_bad_inputs_name_the_field() -> None:
    with pytest.raises(MapArtifactError, match="cell"):
        build_map(MapRequest(cell="8c754e649929dfz"))
    with pytest.raises(MapArtifactError, match="metres_per_pixel"):
        build_map(MapRequest(cell="89754e64993ffff", metres_per_pixel=0.001))
    with pytest.raises(ValueError):
        MapRequest(cell=CELL, metres_per_pixel=-1)
    with pytest.raises(MapArtifactError, match="PNG"):
        png_size(b"GIF89a" + bytes(30))


def test_synthetic_artifact_hits_the_size() -> None:
    s = synthetic_artifact(CELL, 100_000, seed=3)
    assert 90_000 < len(s.raster.data) < 110_000
    assert png_size(s.raster.data) == (s.width_px, s.height_px)


def test_each_job_gets_its_own_artefact_and_the_same_job_rebuilds_it() -> None:
    """Issue 20: a cell mapped again is a new artefact naming the job, robot and survey time;
    the same (job, robot, survey time) rebuilds identical bytes."""
    robot = "A" * 58
    job = lambda app, t: MapRequest(  # noqa: E731
        cell=CELL, metres_per_pixel=0.2, job_app_id=app, provider=robot, survey_time=t
    )
    first = build_map(job(1001, "2026-12-18T12:00:00.000000Z"))
    second = build_map(job(1002, "2026-12-18T12:05:00.000000Z"))
    assert first.sidecar.data != second.sidecar.data
    sc1, sc2 = json.loads(first.sidecar.data), json.loads(second.sidecar.data)
    assert sc1["survey"] == {
        "job_app_id": 1001,
        "provider": robot,
        "time": "2026-12-18T12:00:00.000000Z",
    }
    assert sc2["survey"]["job_app_id"] == 1002
    again = build_map(job(1001, "2026-12-18T12:00:00.000000Z"))
    for key, f in first.files().items():
        assert again.files()[key].data == f.data, key
    # only the survey record differs: the terrain of the cell is the same
    assert first.raster.data == second.raster.data
