"""One executor interface for the independent runs of an experiment.

An experiment is a list of independent tasks (a scenario and a run, say) and one module-level
function that turns a task into its result. `run_tasks` executes them

- `serial`: in this process, in order (tests, debugging, profiling);
- `pool`: on a local process pool (`workers` processes, default: every core);
- `dask`: on a Dask distributed cluster whose scheduler listens at `scheduler`.

and returns the results **in task order**, whatever order they completed in. Tasks carry
everything that seeds them (master seed, scenario, run): no randomness may come from worker
state or completion order, so every executor gives bit-identical results for a seed
(tests/simulation/test_executor.py checks serial == pool == a `distributed.LocalCluster`).
Dask is an optional extra (`pip install '.[cluster]'`); the workers of a cluster need the
same `mob` installed (they import the task function by name).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Literal, TypeVar

from mob.simulation.errors import OptionalDependencyError, SimulationParameterError

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

CONNECT_TIMEOUT_S = 15.0
"""How long the dask executor waits for its scheduler before giving up (before any task)."""

ExecutorKind = Literal["serial", "pool", "dask"]
EXECUTORS: tuple[ExecutorKind, ...] = ("serial", "pool", "dask")


@dataclass(frozen=True, kw_only=True)
class ExecutorSpec:
    """Where the independent runs of an experiment execute."""

    kind: ExecutorKind = "serial"
    """serial (this process), pool (local processes) or dask (a distributed cluster)."""
    workers: int | None = None
    """pool: number of worker processes (default: `os.cpu_count()`)."""
    scheduler: str | None = None
    """dask: scheduler address, e.g. tcp://10.0.0.5:8786 (required for kind="dask")."""

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise SimulationParameterError(
                f"executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}"
            )
        if self.workers is not None and self.workers < 1:
            raise SimulationParameterError(f"workers must be >= 1, got {self.workers}")
        if self.kind == "dask" and not self.scheduler:
            raise SimulationParameterError("the dask executor needs a scheduler address")

    @property
    def n_workers(self) -> int:
        return self.workers or os.cpu_count() or 1

    def describe(self) -> str:
        if self.kind == "pool":
            return f"pool of {self.n_workers} processes"
        if self.kind == "dask":
            return f"dask cluster at {self.scheduler}"
        return "serial"


Progress = Callable[[int], None]
"""Called with the index of each task as it completes (any order)."""


def counted(
    progress: Callable[[int, int], None] | None, n_tasks: int, per_task: int = 1
) -> Progress:
    """A `run_tasks` progress hook that reports `progress(done, total)` in units of work,
    `per_task` units a finished task (e.g. the approaches one task runs)."""
    done = 0
    total = n_tasks * per_task

    def advance(_i: int) -> None:
        nonlocal done
        done += per_task
        if progress is not None:
            progress(done, total)

    return advance


def run_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    spec: ExecutorSpec | None = None,
    progress: Progress | None = None,
) -> list[R]:
    """`[fn(t) for t in tasks]` on the executor of `spec`; results in task order."""
    spec = spec or ExecutorSpec()
    if spec.kind == "pool" and (spec.n_workers == 1 or len(tasks) <= 1):
        spec = ExecutorSpec()  # one process: no point paying for a pool
    if spec.kind == "serial":
        out = []
        for i, t in enumerate(tasks):
            out.append(fn(t))
            if progress is not None:
                progress(i)
        return out
    if spec.kind == "pool":
        return _run_pool(fn, tasks, spec.n_workers, progress)
    return _run_dask(fn, tasks, str(spec.scheduler), progress)


def _run_pool(
    fn: Callable[[T], R], tasks: Sequence[T], workers: int, progress: Progress | None
) -> list[R]:
    # spawn, not fork: the parent runs rich's refresh thread (and maybe BLAS threads), whose
    # locks a forked child would inherit held. Workers import the task function by name.
    ctx = multiprocessing.get_context("spawn")
    results: list[R | None] = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx) as pool:
        futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if progress is not None:
                    progress(i)
        except BaseException:
            # A failed task (or Ctrl-C) stops the batch: drop the queued tasks instead of
            # running them all before the pool closes.
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return results  # type: ignore[return-value]


def _run_dask(
    fn: Callable[[T], R], tasks: Sequence[T], scheduler: str, progress: Progress | None
) -> list[R]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise OptionalDependencyError(
            "the dask executor needs the cluster extra: pip install 'mob[cluster]'"
        ) from exc
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SimulationParameterError(
            f"cannot reach the dask scheduler at {scheduler!r}: {exc}"
        ) from exc
    with client:  # the default client while open: as_completed needs it
        # pure=False: two equal tasks are still two runs (never deduplicated by Dask's hash).
        futures = client.map(fn, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in dask_completed(futures):
            if fut.status == "error":
                fut.result()  # re-raises the worker's exception here
            if progress is not None:
                progress(index[fut.key])
        return list(client.gather(futures))
