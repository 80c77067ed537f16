"""The experiment end to end: seeded, reproducible, metrics, outputs and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mob.simulation.connectivity_experiment import (
    APPROACHES,
    ConnectivityConfig,
    make_scenario,
    run_experiment,
    write_csv,
)
from mob.simulation.metrics import (
    THESIS_TABLE_6_6,
    RunMetrics,
    count_disconnections,
    relative_to_fba,
    summarise,
    thesis_comparison,
)

QUICK = ConnectivityConfig(scenarios=1, runs=1, duration_s=40.0, seed=7)


def _strip_timing(r: RunMetrics) -> dict[str, object]:
    d = r.model_dump()
    d.pop("decision_ms_mean")
    d.pop("decision_ms_max")
    return d


def test_count_disconnections() -> None:
    assert count_disconnections([True, True, False, False, True, False]) == 2
    assert count_disconnections([False, True]) == 1
    assert count_disconnections([True] * 5) == 0
    assert count_disconnections([]) == 0


def test_scenario_follows_protocol_6_4_4() -> None:
    cfg = ConnectivityConfig(seed=3)
    sc = make_scenario(cfg, 2)
    assert sc.waypoints.shape == (10, 2)
    assert np.all(np.hypot(*sc.waypoints.T) < 400.0)
    steps = np.hypot(*np.diff(np.vstack([[0.0, -10.0], sc.waypoints]), axis=0).T)
    assert np.all(steps < 100.0)
    assert np.all(sc.terrain.reachable(np.array([0.0, -10.0]), sc.waypoints, 20.0))
    again = make_scenario(cfg, 2)
    assert np.array_equal(sc.waypoints, again.waypoints)
    assert np.array_equal(sc.terrain.heights, again.terrain.heights)


def test_small_experiment_end_to_end_is_bit_for_bit_reproducible(tmp_path) -> None:  # type: ignore[no-untyped-def]
    a = run_experiment(QUICK)
    b = run_experiment(QUICK)
    assert [_strip_timing(r) for r in a.runs] == [_strip_timing(r) for r in b.runs]
    for name in APPROACHES:
        sa, sb = a.series[name][0], b.series[name][0]
        assert np.array_equal(sa.capacity_mbps, sb.capacity_mbps)
        assert np.array_equal(sa.total_distance_m, sb.total_distance_m)
    assert set(a.summaries) == set(APPROACHES)
    c = run_experiment(QUICK.model_copy(update={"seed": 8}))
    assert [_strip_timing(r) for r in a.runs] != [_strip_timing(r) for r in c.runs]
    paths = write_csv(a, tmp_path)
    assert all(p.stat().st_size > 0 for p in paths)
    header = paths[0].read_text().splitlines()[0]
    assert header.startswith("approach,scenario,run,seed,disconnections")
    from mob.simulation.plots import plot_all

    pngs = plot_all(a, tmp_path)
    assert [p.name for p in pngs][-1] == "connectivity.png"
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_summary_and_thesis_comparison() -> None:
    def run(approach: str, dist: float, tasks: int, disc: int) -> RunMetrics:
        return RunMetrics(
            approach=approach,
            scenario=0,
            run=0,
            seed=0,
            disconnections=disc,
            total_distance_m=dist,
            science_distance_m=dist / 2,
            tasks=tasks,
            reachability=1.0,
            mean_capacity_mbps=200.0,
            min_capacity_mbps=150.0,
            energy_j=1.0,
            decisions=1,
            decision_ms_mean=1.0,
            decision_ms_max=1.0,
        )

    runs = [
        run("BP", 700, 2, 0),
        run("BP", 900, 1, 1),
        run("FBA1", 1500, 3, 2),
        run("FBA1", 1500, 3, 0),
    ]
    s = summarise(runs)
    # Ratio of the means, as Table 6.6 does: 800 m / 1.5 tasks.
    assert s["BP"].distance_per_task_m == pytest.approx(800 / 1.5)
    assert s["BP"].disconnections == 0.5
    rel = relative_to_fba(s)
    assert rel["disconnections_pct"] == pytest.approx(-50.0)
    rows = thesis_comparison(s)
    bp_disc = next(r for r in rows if r["approach"] == "BP" and r["metric"] == "disconnections")
    assert bp_disc["thesis"] == THESIS_TABLE_6_6["BP"]["disconnections"]
    assert bp_disc["diff_pct"] == pytest.approx((0.5 - 0.51) / 0.51 * 100)


def test_cli_connectivity_json(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mob.scripts.cli import app

    res = CliRunner().invoke(
        app,
        [
            "sim",
            "connectivity",
            "--scenarios",
            "1",
            "--runs",
            "1",
            "--duration",
            "20",
            "--seed",
            "4",
            "--approaches",
            "BP,FBA2",
            "--shadows",
            "high",
            "--out",
            str(tmp_path),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["seed"] == 4 and "--seed 4" in data["command"]
    assert [lv["level"] for lv in data["levels"]] == ["high"]
    level = data["levels"][0]
    assert set(level["approaches"]) == {"BP", "FBA2"}
    assert level["approaches"]["FBA2"]["thesis"]["disconnections"] == 1.49
    fba2 = level["approaches"]["FBA2"]
    expect = (fba2["tasks"] - 2.67) / 2.67 * 100
    assert fba2["diff_pct"]["tasks"] == pytest.approx(expect)
    assert level["robust"]["BP/disconnections"]["per_scenario"] == [
        level["approaches"]["BP"]["disconnections"]
    ]
    assert 0.0 <= level["shadow_fraction"] <= 1.0
    assert (tmp_path / "high" / "connectivity.png").exists()


def test_cli_rejects_unknown_approach(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mob.scripts.cli import app

    res = CliRunner().invoke(
        app, ["sim", "connectivity", "--approaches", "XYZ", "--out", str(tmp_path), "--json"]
    )
    assert res.exit_code == 2
    assert "approaches" in res.output
