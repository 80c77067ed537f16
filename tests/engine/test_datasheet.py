"""Datasheets of thesis Tables 4.7 and 6.4."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from mob.engine.datasheet import (
    Datasheet,
    get_datasheet,
    load_datasheets,
    parse_datasheets,
    table_4_7,
    table_6_4,
)
from mob.engine.errors import DatasheetError, EngineError, UnknownDatasheetError


def test_table_4_7_rows() -> None:
    rows = table_4_7()
    assert [d.name for d in rows] == ["a200_0001"] + [f"j100_000{i}" for i in range(2, 10)]
    a = get_datasheet("a200_0001")
    assert (a.size, a.energy_per_m, a.f_e, a.speed_m_s, a.c_t) == (
        "large",
        2.4,
        0.000211,
        0.3,
        0.21,
    )
    assert (a.picture_power_w, a.picture_time_s, a.processing_power_w, a.processing_time_s) == (
        20,
        30,
        20,
        20,
    )
    j4 = get_datasheet("j100_0004")
    assert not j4.hyperspectral and not j4.can_image and j4.processing_time_s == 80
    assert get_datasheet("j100_0006").spawn_s == 80
    for d in rows:
        assert d.lifetime_days == 95 and d.p_u == 1.5
        assert d.c_t == pytest.approx(0.7 * d.speed_m_s)  # the rule every row follows
        assert d.lifetime_s == 95 * 86_400
        assert d.f_t == d.c_t


def test_reconstructed_values_are_documented() -> None:
    j5 = get_datasheet("j100_0005")
    assert {"energy_per_m", "speed_m_s", "picture_power_w"} <= set(j5.reconstructed)
    assert get_datasheet("a200_0001").reconstructed == {}


def test_table_6_4() -> None:
    rows = {d.name: d for d in table_6_4()}
    assert rows["husky_ro"].speed_m_s == 1.0
    assert rows["husky_ro"].sensors == ("rgbd_camera",)
    for n in ("jackal_r1", "jackal_r2", "jackal_r3"):
        assert rows[n].speed_m_s == 2.0
        antenna = rows[n].antenna
        assert antenna is not None and antenna.transmit_power_w == 0.063
        assert "energy_per_m" in rows[n].reconstructed


def test_unknown_name() -> None:
    with pytest.raises(UnknownDatasheetError, match="unknown datasheet 'x'") as e:
        get_datasheet("x")
    assert isinstance(e.value, EngineError) and isinstance(e.value, KeyError)


def test_load_file_and_validation_errors(tmp_path: Path) -> None:
    good = get_datasheet("j100_0002").model_dump(mode="json")
    p = tmp_path / "ds.json"
    p.write_text(json.dumps([good]))
    assert list(load_datasheets(p)) == ["j100_0002"]
    with pytest.raises(DatasheetError, match="duplicate"):
        parse_datasheets(json.dumps([good, good]))
    bad = dict(good, speed_m_s=0)
    with pytest.raises(DatasheetError, match=r"\[0\]\.speed_m_s"):
        parse_datasheets(json.dumps([bad]))
    with pytest.raises(ValidationError, match="picture_time_s"):
        Datasheet.model_validate(dict(good, picture_time_s=0))
    with pytest.raises(DatasheetError, match="not JSON"):
        parse_datasheets("{")
    with pytest.raises(DatasheetError, match=r"missing\.json"):
        load_datasheets(tmp_path / "missing.json")
