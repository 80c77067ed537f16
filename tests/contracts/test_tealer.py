"""tealer over the built TEAL: only the explained findings remain, each commented in source."""

from __future__ import annotations

from pathlib import Path

import pytest

from mob.contracts.tools import static_analysis

pytestmark = pytest.mark.integration  # runs the tealer toolchain

SOURCES = {"MobJob": "job", "MobTemplate": "template"}  # packages under contracts/programs/


def test_tealer_detect_only_explained_findings() -> None:
    found = static_analysis.findings()
    assert found - static_analysis.EXPLAINED == set()
    assert found == static_analysis.EXPLAINED  # an explanation for a vanished finding is stale


def test_every_explained_finding_is_commented_in_source() -> None:
    root = Path(static_analysis.__file__).resolve().parents[1] / "programs"
    for app, check, _method in static_analysis.EXPLAINED:
        texts = [p.read_text() for p in sorted((root / SOURCES[app]).glob("*.py"))]
        tealer_lines = [ln for t in texts for ln in t.splitlines() if "# tealer:" in ln]
        assert any(check in ln for ln in tealer_lines), (app, check)
