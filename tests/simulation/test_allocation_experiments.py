"""Small seeded instances of both experiments, the metrics, the outputs and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mob.engine.datasheet import get_datasheet
from mob.scripts.cli import app
from mob.simulation.allocation.experiment_heterogeneous import (
    HeterogeneousConfig,
    HeterogeneousResult,
    run_heterogeneous,
)
from mob.simulation.allocation.experiment_mapping import MappingConfig, run_mapping
from mob.simulation.allocation.metrics import TABLE_4_8_ROWS, bootstrap_mean, deviation, table_4_8
from mob.simulation.allocation.plots import heterogeneous_outputs, mapping_outputs


@pytest.fixture(scope="module")
def hetero() -> HeterogeneousResult:
    return run_heterogeneous(HeterogeneousConfig(scenarios=3, runs=1, seed=5))


def test_mapping_mb_beats_random_and_prices_above_cost(tmp_path: Path) -> None:
    res = run_mapping(MappingConfig(scenarios=8, runs=1, seed=0))
    s = res.summary
    assert len(res.runs) == 16
    assert s.distance_reduction_pct > 0  # MB drives less than random on this seeded set
    # Contracted = price (margin 20 %, P_u 1.5) on planned distance; actual has P_u = 1.
    assert 1.3 < s.contracted_over_actual_mb < 2.5
    for mb, rnd in zip(res.runs[::2], res.runs[1::2], strict=True):
        assert mb.approach == "MB" and rnd.approach == "Random" and mb.subset == rnd.subset
        assert len(mb.winners) == mb.n_tasks
    again = run_mapping(MappingConfig(scenarios=8, runs=1, seed=0))
    assert again.runs == res.runs  # seeded and reproducible
    outs = mapping_outputs(res, tmp_path)
    assert all(p.exists() and p.stat().st_size > 0 for p in outs)


def test_heterogeneous_protocol_invariants(hetero: HeterogeneousResult) -> None:
    cfg = hetero.config
    assert len(hetero.runs) == cfg.scenarios * cfg.runs * len(cfg.approaches)
    spawn = {n: get_datasheet(n).spawn_s for n in {r.robot for r in hetero.robots}}
    for j in hetero.jobs:
        if j.started_s is not None:
            assert j.started_s >= spawn[j.robot] - 1e-9
        if j.kind == "image":
            assert get_datasheet(j.robot).hyperspectral
        if j.started_s is not None and j.finished_s is not None:
            assert j.finished_s >= j.started_s
    # A processing part starts only after its image is done.
    done = {(j.approach, j.scenario, j.run, j.job_id): j.finished_s for j in hetero.jobs}
    for j in hetero.jobs:
        if j.is_part and j.started_s is not None:
            img = done[(j.approach, j.scenario, j.run, j.order_id)]
            assert img is not None and j.started_s >= img - 1e-9
    for r in hetero.runs:
        mine = [x for x in hetero.robots if (x.approach, x.scenario, x.run) ==
                (r.approach, r.scenario, r.run)]  # fmt: skip
        assert sum(x.tasks_assigned for x in mine) == r.tasks_assigned
        assert r.operational_cost == pytest.approx(sum(x.operational_cost_usd for x in mine))
        assert r.tasks_assigned >= r.tasks_completed > 0


def test_heterogeneous_is_reproducible_and_seed_sensitive() -> None:
    cfg = HeterogeneousConfig(scenarios=1, runs=1, seed=2, approaches=("MB", "Random"))
    a, b = run_heterogeneous(cfg), run_heterogeneous(cfg)
    strip = [r.model_dump(exclude={"decision_ms"}) for r in a.runs]
    assert strip == [r.model_dump(exclude={"decision_ms"}) for r in b.runs]
    c = run_heterogeneous(cfg.model_copy(update={"seed": 3}))
    assert [r.operational_cost for r in c.runs] != [r.operational_cost for r in a.runs]


def test_metrics_bootstrap_and_deviation() -> None:
    x = np.random.default_rng(0).normal(10, 1, 50)
    e = bootstrap_mean(x.tolist())
    assert e.low < e.value < e.high and e.value == pytest.approx(float(x.mean()))
    assert math.isnan(bootstrap_mean([1.0, 2.0]).low)  # too few for a CI
    d = deviation([8.0, 9.0, 7.0, 8.0], [10.0, 10.0, 10.0, 10.0])
    assert d.value == pytest.approx(-20.0) and d.low <= -20.0 <= d.high


def test_table_4_8_rows_and_outputs(hetero: HeterogeneousResult, tmp_path: Path) -> None:
    table = table_4_8(hetero.runs)
    assert {(r.metric, r.approach) for r in table} == {
        (m, a) for m in TABLE_4_8_ROWS for a in ("ORT_euc", "ORT_mb", "Random", "MB+")
    }
    tasks = next(r for r in table if r.metric == "tasks_assigned" and r.approach == "Random")
    assert tasks.thesis_dev_pct == 166.4
    outs = heterogeneous_outputs(hetero, table, tmp_path)
    pngs = [p for p in outs if p.suffix == ".png"]
    assert len(pngs) == 4 and all(0 < p.stat().st_size < 300_000 for p in pngs)


def test_cli_allocation_json_and_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["sim", "allocation", "--experiment", "mapping", "--scenarios",
                              "3", "--runs", "1", "--seed", "4", "--out", str(tmp_path),
                              "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["seed"] == 4 and data["thesis_distance_reduction_pct"] == 17.5
    assert "--seed 4" in data["command"]
    res = runner.invoke(app, ["sim", "allocation", "--experiment", "auction"])
    assert res.exit_code == 2 and "--experiment must be one of" in res.output
    res = runner.invoke(app, ["sim", "allocation", "--experiment", "heterogeneous",
                              "--approaches", "MB,GA"])  # fmt: skip
    assert res.exit_code == 2 and "unknown approach 'GA'" in res.output
    res = runner.invoke(app, ["sim", "allocation", "--experiment", "mapping", "--chain"])
    assert res.exit_code == 2 and "--chain applies" in res.output
