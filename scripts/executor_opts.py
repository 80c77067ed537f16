"""The `--executor / --workers / --scheduler` options shared by the experiment commands."""

from __future__ import annotations

import typer

from mob.scripts.common import fail
from mob.simulation.executor import EXECUTORS, ExecutorSpec

ExecutorOpt = typer.Option(
    "pool",
    "--executor",
    help=(
        "Where the independent runs execute: pool (local worker processes, default), serial "
        "(this process, in order) or dask (a Dask distributed cluster, needs --scheduler and "
        "the cluster extra). Results are identical per seed on every executor."
    ),
)
WorkersOpt = typer.Option(
    None,
    "--workers",
    help="--executor pool only: number of worker processes, >= 1 (default: every core).",
)
SchedulerOpt = typer.Option(
    None,
    "--scheduler",
    help=(
        "--executor dask only: address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 "
        "(its workers need the same mob installed)."
    ),
)


def executor_spec(kind: str, workers: int | None, scheduler: str | None) -> ExecutorSpec:
    """Validate the three options together; one error line and exit 2 before any work."""
    if kind not in EXECUTORS:
        fail(f"--executor must be one of {', '.join(EXECUTORS)} (got {kind!r})")
    if workers is not None and workers < 1:
        fail(f"--workers must be >= 1 (got {workers})")
    if workers is not None and kind != "pool":
        fail(f"--workers applies to --executor pool only (got --executor {kind})")
    if kind == "dask" and not scheduler:
        fail("--executor dask needs --scheduler ADDRESS (a running Dask scheduler)")
    if scheduler is not None and kind != "dask":
        fail(f"--scheduler applies to --executor dask only (got --executor {kind})")
    if kind == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            fail("--executor dask needs the cluster extra: pip install 'mob[cluster]'")
    return ExecutorSpec(kind=kind, workers=workers, scheduler=scheduler)  # type: ignore[arg-type]
