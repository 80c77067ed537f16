"""The pricing benchmark runs end to end on a tiny matrix and checks its own agreement."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from mob.robot_client.tools.pricing_bench import run_pricing_bench
from mob.scripts.cli import app


def test_tiny_bench_report() -> None:
    steps: list[str] = []
    r = run_pricing_bench(robots=13, tasks=60, seed=3, repeats=1, progress=steps.append)
    assert r.exact_equals_scalar
    assert r.fast_max_price_diff_microalgo <= 1
    assert [row.name for row in r.rows][:2] == [
        "scalar CostModel loop (extrapolated)",
        "naive numpy (full matrices)",
    ]
    assert len(r.rows) == 7 and all(row.best_ms > 0 for row in r.rows)
    assert "--seed 3" in r.command and len(steps) == 9


def test_bench_cli_json() -> None:
    res = CliRunner().invoke(
        app, ["bench", "pricing", "--robots", "5", "--tasks", "20", "--repeats", "1", "--json"]
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["seed"] == 0 and d["robots"] == 5 and d["exact_equals_scalar"] is True
