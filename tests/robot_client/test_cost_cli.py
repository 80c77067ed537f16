"""`mob cost` through typer."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from mob.scripts.cli import app

runner = CliRunner()


def test_cost_json_prints_every_term() -> None:
    r = runner.invoke(app, ["cost", "--datasheet", "a200_0001", "--task", "map",
                            "--distance-m", "30", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("energy_ws", "dt_s", "lu", "p_u", "fees_usd", "cost_usd", "price_microalgo"):
        assert key in d
    assert d["cost_usd"] == pytest.approx(31.5245720, abs=1e-6)
    assert d["capable"] is True and d["model"] == "v2" and d["lifetime_form"] == "plus-one"


def test_cost_options() -> None:
    r = runner.invoke(app, ["cost", "--datasheet", "j100_0004", "--task", "image",
                            "--distance-m", "0", "--t-task-s", "60", "--json"])  # fmt: skip
    d = json.loads(r.stdout)
    assert d["capable"] is False and d["decline_reason"] == "no_hyperspectral_camera"
    r = runner.invoke(app, ["cost", "--datasheet", "a200_0001", "--task", "map", "--distance-m",
                            "30", "--model", "v1", "--lifetime-form", "fraction", "--fe", "0.001",
                            "--ft", "0", "--exec-distance-m", "10", "--json"])  # fmt: skip
    d = json.loads(r.stdout)
    assert d["f_e"] == 0.001 and d["distance_m"] == 40 and d["fees_usd"] == 0
    assert d["cost_usd"] == pytest.approx(40 * 2.4 * 0.001 * (40 / 0.3 / (95 * 86400)) * 1.5)


def test_cost_errors_exit_2() -> None:
    r = runner.invoke(app, ["cost", "--datasheet", "nope", "--task", "map", "--distance-m", "1"])
    assert r.exit_code == 2
    r = runner.invoke(app, ["cost", "--datasheet", "a200_0001", "--task", "map",
                            "--distance-m", "1", "--model", "v9"])  # fmt: skip
    assert r.exit_code == 2
