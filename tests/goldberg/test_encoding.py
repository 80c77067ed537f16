"""Cell <-> ASA unit name (<= 8 bytes) and asset name (<= 32 bytes), stable and reversible."""

from __future__ import annotations

import h3
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.goldberg.encoding import (
    asset_name_to_cell,
    cell_asset_name,
    cell_unit_name,
    unit_name_to_cell,
)
from mob.goldberg.errors import EncodingError

# Golden values: changing the encoding would orphan minted NFTs, so these must never change.
GOLDEN = [
    ("8cf2930f42903ff", "0YWO1A2R"),
    ("8001fffffffffff", "00000000"),
    ("8e4c00000000007", "BEWnYvmo"),
]


@pytest.mark.parametrize(("cell", "unit"), GOLDEN)
def test_golden_unit_names(cell: str, unit: str) -> None:
    assert cell_unit_name(cell) == unit
    assert unit_name_to_cell(unit) == cell


def test_asset_names() -> None:
    name = cell_asset_name("8cf2930f42903ff", "map")
    assert name == "mob-map-8cf2930f42903ff"
    assert asset_name_to_cell(name) == ("8cf2930f42903ff", "map")
    assert len(cell_asset_name("8cf2930f42903ff", "process").encode()) <= 32
    with pytest.raises(EncodingError, match="kind"):
        cell_asset_name("8cf2930f42903ff", "video")
    with pytest.raises(EncodingError, match="asset_name"):
        asset_name_to_cell("mob-map-nothex")


@settings(max_examples=200, deadline=None)
@given(st.floats(-90, 90), st.floats(-180, 180), st.integers(0, 14))
def test_roundtrip_every_resolution(lat: float, lon: float, res: int) -> None:
    cell = h3.latlng_to_cell(lat, lon, res)
    unit = cell_unit_name(cell)
    assert len(unit.encode()) == 8 and unit.isalnum()
    assert unit_name_to_cell(unit) == cell
    for kind in ("map", "image", "process", "relay"):
        name = cell_asset_name(cell, kind)
        assert len(name.encode()) <= 32
        assert asset_name_to_cell(name) == (cell, kind)


def test_pentagons_and_neighbours_are_distinct() -> None:
    for res in (0, 7, 14):
        for p in h3.get_pentagons(res):
            assert unit_name_to_cell(cell_unit_name(p)) == p
    c = h3.latlng_to_cell(1.0, 2.0, 13)
    names = {cell_unit_name(x) for x in h3.grid_disk(c, 3)}
    assert len(names) == 37


def test_refusals() -> None:
    with pytest.raises(EncodingError, match="resolution 15"):
        cell_unit_name(h3.latlng_to_cell(0, 0, 15))
    with pytest.raises(EncodingError, match="unit_name"):
        unit_name_to_cell("short")
    with pytest.raises(EncodingError, match="unit_name"):
        unit_name_to_cell("zzzzzzzz")  # beyond the last res-14 cell
