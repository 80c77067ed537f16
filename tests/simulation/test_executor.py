"""One executor interface: serial, local process pool and Dask give identical results per seed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mob.scripts.cli import app
from mob.simulation import executor as executor_mod
from mob.simulation.allocation.experiment_heterogeneous import (
    HeterogeneousConfig,
    run_heterogeneous,
)
from mob.simulation.allocation.experiment_mapping import MappingConfig, run_mapping
from mob.simulation.connectivity_experiment import (
    ConnectivityConfig,
    ExperimentResult,
    run_experiments,
)
from mob.simulation.errors import SimulationParameterError
from mob.simulation.executor import ExecutorSpec, run_tasks

# Two scenarios x two runs, short runs: enough to mix scenarios across workers, still fast.
SMALL = ConnectivityConfig(
    scenarios=2, runs=2, duration_s=30.0, seed=5, approaches=("BP", "BP+", "FBA1")
)
SMALL_ALLOC = HeterogeneousConfig.for_protocol(
    "thesis", scenarios=2, runs=1, seed=3, approaches=("MB", "Random", "ORT_mb")
)
SMALL_MAP = MappingConfig(scenarios=3, runs=1, seed=2)


def _fingerprint(results: list[ExperimentResult]) -> list[object]:
    """Everything a connectivity result holds except wall-clock decision times."""
    out: list[object] = []
    for res in results:
        for r in res.runs:
            d = r.model_dump()
            d.pop("decision_ms_mean")
            d.pop("decision_ms_max")
            out.append(d)
        for name, series in res.series.items():
            for s in series:
                out.append((name, s.reachable.tolist(), s.capacity_mbps.tolist(),
                            s.total_distance_m.tolist(), s.tasks.tolist()))  # fmt: skip
        out.append(sorted(res.shadow_fractions.items()))
    return out


def _alloc_fingerprint(cfg: HeterogeneousConfig, spec: ExecutorSpec | None) -> list[object]:
    res = run_heterogeneous(cfg, executor=spec)
    runs = [r.model_dump(exclude={"decision_ms"}) for r in res.runs]
    return [runs, [r.model_dump() for r in res.robots], [j.model_dump() for j in res.jobs]]


def _map_fingerprint(cfg: MappingConfig, spec: ExecutorSpec | None) -> list[object]:
    res = run_mapping(cfg, executor=spec)
    return [[r.model_dump_json() for r in res.runs], res.summary.model_dump_json()]


@pytest.fixture(scope="module")
def serial() -> list[object]:
    cfgs = [SMALL, SMALL.model_copy(update={"terrain_label": "other", "seed": 6})]
    return _fingerprint(run_experiments(cfgs))


def test_spec_validation() -> None:
    with pytest.raises(SimulationParameterError):
        ExecutorSpec(kind="dask")  # no scheduler
    with pytest.raises(SimulationParameterError):
        ExecutorSpec(kind="pool", workers=0)
    with pytest.raises(SimulationParameterError):
        ExecutorSpec(kind="threads")  # type: ignore[arg-type]
    assert ExecutorSpec(kind="pool", workers=3).describe() == "pool of 3 processes"


def test_results_come_back_in_task_order_with_progress_for_each() -> None:
    seen: list[int] = []
    tasks = list(range(12))
    out = run_tasks(math.factorial, tasks, ExecutorSpec(kind="pool", workers=2), seen.append)
    assert out == [math.factorial(t) for t in tasks]
    assert sorted(seen) == tasks


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("task 3 failed")
    return x


def test_a_failing_task_raises_its_error_on_every_local_executor() -> None:
    for spec in (ExecutorSpec(), ExecutorSpec(kind="pool", workers=2)):
        with pytest.raises(ValueError, match="task 3 failed"):
            run_tasks(_fail_on_three, list(range(8)), spec)


def test_pool_equals_serial(serial: list[object]) -> None:
    cfgs = [SMALL, SMALL.model_copy(update={"terrain_label": "other", "seed": 6})]
    done: list[int] = []
    pool = run_experiments(
        cfgs, progress=lambda d, _t: done.append(d), executor=ExecutorSpec(kind="pool", workers=2)
    )
    assert _fingerprint(pool) == serial
    assert done[-1] == 2 * 2 * 2 * 3 and done == sorted(done)


@pytest.mark.integration  # a Dask cluster on loopback ports
def test_dask_local_cluster_equals_serial(serial: list[object]) -> None:
    distributed = pytest.importorskip("distributed")
    # In-process workers: two threads run tasks concurrently against the per-process caches
    # (scenario, terrain, path lengths), which is what a many-threaded cluster worker does.
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        spec = ExecutorSpec(kind="dask", scheduler=cluster.scheduler_address)
        cfgs = [SMALL, SMALL.model_copy(update={"terrain_label": "other", "seed": 6})]
        assert _fingerprint(run_experiments(cfgs, executor=spec)) == serial
        assert _alloc_fingerprint(SMALL_ALLOC, spec) == _alloc_fingerprint(SMALL_ALLOC, None)
        assert _map_fingerprint(SMALL_MAP, spec) == _map_fingerprint(SMALL_MAP, None)


def test_dask_unreachable_scheduler_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(executor_mod, "CONNECT_TIMEOUT_S", 0.5)
    spec = ExecutorSpec(kind="dask", scheduler="tcp://127.0.0.1:9")
    with pytest.raises(SimulationParameterError, match="cannot reach the dask scheduler"):
        run_tasks(math.factorial, [1, 2], spec)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--workers", "0"], "--workers must be >= 1 (got 0)"),
        (["--executor", "threads"], "--executor must be one of serial, pool, dask"),
        (["--executor", "dask"], "--executor dask needs --scheduler"),
        (["--executor", "serial", "--workers", "2"], "--workers applies to --executor pool"),
        (["--scheduler", "tcp://x:1"], "--scheduler applies to --executor dask"),
    ],
)
@pytest.mark.parametrize("command", [["sim", "connectivity"], ["sim", "allocation"]])
def test_cli_rejects_bad_executor_options(
    command: list[str], args: list[str], message: str, tmp_path: Path
) -> None:
    res = CliRunner().invoke(app, [*command, *args, "--out", str(tmp_path)])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.output
    assert not any(p.is_file() for p in tmp_path.rglob("*"))


def test_allocation_pool_equals_serial() -> None:
    pool = ExecutorSpec(kind="pool", workers=2)
    assert _alloc_fingerprint(SMALL_ALLOC, pool) == _alloc_fingerprint(SMALL_ALLOC, None)


def test_run_series_are_arrays() -> None:
    res = run_experiments([SMALL.model_copy(update={"scenarios": 1, "runs": 1})])[0]
    assert isinstance(res.series["BP"][0].capacity_mbps, np.ndarray)
    assert 0.0 <= res.shadow_fraction <= 1.0


def test_bench_experiment_rows_and_full_run_estimate() -> None:
    from mob.simulation.bench import bench_experiment

    rows, full = bench_experiment(seed=1, scenarios=1, workers=2, duration_s=20.0)
    assert [r.executor for r in rows] == ["serial", "pool of 2 processes"]
    assert all(r.identical_to_serial and r.runs == 20 for r in rows)
    assert all(r.cpu_seconds > 0 for r in rows)  # the pool row counts its joined workers
    assert full.extrapolated and full.runs == 9400 and full.seconds > 0 and full.cores == 2
    per_run_cpu = rows[-1].cpu_seconds / rows[-1].runs
    assert full.seconds_idle == pytest.approx(per_run_cpu * 9400 * 600.0 / 20.0 / 2)
    assert "--full" in full.command
