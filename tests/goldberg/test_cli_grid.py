"""`mob grid` commands end to end through typer (JSON output parsed)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from mob.scripts.cli import app

runner = CliRunner()


def test_grid_cell_json() -> None:
    r = runner.invoke(app, ["grid", "cell", "--lat", "-89.5", "--lon", "0", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["cell"] == "8cf2930f42903ff"
    assert d["resolution"] == 12
    assert 2.5 < d["edge_m"] < 3.5 and 20 < d["area_m2"] < 30
    assert d["is_pentagon"] is False and len(d["neighbours"]) == 6


def test_grid_distance_json() -> None:
    r = runner.invoke(app, ["grid", "distance", "0,0", "0,1", "--json"])
    assert r.exit_code == 0, r.output
    assert abs(json.loads(r.stdout)["distance_m"] - 30323.35) < 0.01
    r = runner.invoke(app, ["grid", "distance", "8cf2930f42903ff", "8cf2930f42901ff", "--json"])
    assert r.exit_code == 0 and 4 < json.loads(r.stdout)["distance_m"] < 7


def test_grid_goldberg_json() -> None:
    r = runner.invoke(app, ["grid", "goldberg", "--edge-m", "4", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["faces"] == 10 * d["T"] + 2 and d["pentagons"] == 12
    assert abs(d["mean_edge_m"] - 4.0) < 1e-6


def test_grid_errors_exit_2() -> None:
    r = runner.invoke(app, ["grid", "cell", "--lat", "95", "--lon", "0"])
    assert r.exit_code == 2
    r = runner.invoke(app, ["grid", "distance", "nope", "0,0"])
    assert r.exit_code == 2
