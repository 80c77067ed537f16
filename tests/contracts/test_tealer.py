"""tealer over the built TEAL: only the explained findings remain, each commented in source."""

from __future__ import annotations

from pathlib import Path

from mob.contracts.tools import static_analysis

SOURCES = {"MobJob": "job.py", "MobTemplate": "template.py"}


def test_tealer_detect_only_explained_findings() -> None:
    found = static_analysis.findings()
    assert found - static_analysis.EXPLAINED == set()
    assert found == static_analysis.EXPLAINED  # an explanation for a vanished finding is stale


def test_every_explained_finding_is_commented_in_source() -> None:
    root = Path(static_analysis.__file__).resolve().parents[1] / "programs"
    for app, check, _method in static_analysis.EXPLAINED:
        text = (root / SOURCES[app]).read_text()
        tealer_lines = [ln for ln in text.splitlines() if "# tealer:" in ln]
        assert any(check in ln for ln in tealer_lines), (app, check)
