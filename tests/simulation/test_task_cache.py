"""Resumable experiments (issue 15/19: `--full` takes hours): finished runs are cached per task
and per simulation code, reused bit for bit, and a torn file or changed code runs again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mob.simulation.connectivity_experiment as ce
from mob.simulation.connectivity_experiment import ConnectivityConfig, run_experiments

CFG = ConnectivityConfig(scenarios=1, runs=2, seed=3, duration_s=20.0, approaches=("BP", "FBA1"))


def _same(a: ce.ExperimentResult, b: ce.ExperimentResult) -> None:
    assert [r.model_dump(exclude={"decision_ms_mean", "decision_ms_max"}) for r in a.runs] == [
        r.model_dump(exclude={"decision_ms_mean", "decision_ms_max"}) for r in b.runs
    ]
    for name in a.series:
        for x, y in zip(a.series[name], b.series[name], strict=True):
            for f in ("t", "reachable", "capacity_mbps", "total_distance_m", "tasks"):
                assert np.array_equal(getattr(x, f), getattr(y, f))
    assert a.shadow_fractions == b.shadow_fractions


def test_cached_runs_are_reused_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plain = run_experiments([CFG])[0]
    first = run_experiments([CFG], cache_dir=tmp_path)[0]
    _same(plain, first)
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 4  # one per (run, approach)

    def boom(task: object) -> object:
        raise AssertionError("a cached run was computed again")

    monkeypatch.setattr(ce, "run_task", boom)
    again = run_experiments([CFG], cache_dir=tmp_path)[0]
    _same(first, again)


def test_a_torn_file_or_other_code_runs_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = run_experiments([CFG], cache_dir=tmp_path)[0]
    victim = sorted(tmp_path.glob("*.npz"))[0]
    victim.write_bytes(victim.read_bytes()[:100])  # torn by a crash mid-write
    _same(first, run_experiments([CFG], cache_dir=tmp_path)[0])
    assert len(list(tmp_path.glob("*.npz"))) == 4 and victim.stat().st_size > 100  # rewritten
    # the same task computed by other code has another key: nothing is reused
    monkeypatch.setattr(ce, "code_fingerprint", lambda: "other code")
    other = tmp_path / "other"
    run_experiments([CFG], cache_dir=other)
    assert not {p.name for p in other.glob("*.npz")} & {p.name for p in tmp_path.glob("*.npz")}


def test_the_cli_refuses_a_cache_for_measured_latency(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from mob.scripts.cli import app

    out = CliRunner().invoke(
        app,
        ["sim", "connectivity", "--measured-latency", "--cache", str(tmp_path / "c"), "--json"],
    )
    assert out.exit_code == 2 and "--cache" in out.output
    assert not (tmp_path / "c").exists()
