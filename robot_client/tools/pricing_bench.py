"""Benchmark of the vectorised price matrix (R robots x T tasks) against same-run baselines.

Baselines, measured in the same run on the same inputs:
* scalar: `CostModel.breakdown` in a Python loop over a sample of pairs, per pair, scaled up;
* naive numpy: the formula written once over whole (R, T) matrices with (R, 1) robot columns
  and (T,) task rows gathered by kind (the obvious vectorisation).
The distance matrix (planner output) is built before timing; its own time is reported.
"""

from __future__ import annotations

import logging
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
from pydantic import BaseModel

from mob.engine.cost_model import CostModel, CostParams
from mob.engine.datasheet import load_datasheets
from mob.engine.pricing_matrix import KINDS, TaskArrays, distance_matrix, price_matrix
from mob.engine.task import Task, TaskKind

log = logging.getLogger(__name__)

TARGET_MS = 50.0


class BenchRow(BaseModel):
    name: str
    best_ms: float
    median_ms: float
    speedup_vs_naive: float
    note: str = ""


class PricingBenchReport(BaseModel):
    seed: int
    robots: int
    tasks: int
    repeats: int
    command: str
    rows: list[BenchRow]
    distance_matrix_ms: float
    exact_equals_scalar: bool
    fast_max_price_diff_microalgo: int
    target_ms: float = TARGET_MS
    target_row: str = "fast, sorted, price only (reused buffers)"
    target_met: bool
    load_avg_1min: tuple[float, float]  # machine load before / after (2 shared cores here)


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    fn()  # warm-up (page faults, caches)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return min(ts), statistics.median(ts)


def naive_numpy(
    sheets: list, ta: TaskArrays, d: np.ndarray, params: CostParams
) -> tuple[np.ndarray, np.ndarray]:
    """The obvious full-matrix vectorisation (v2, plus-one, datasheet rates only)."""
    col = np.array
    v = col([s.speed_m_s for s in sheets])[:, None]
    e_d = col([s.energy_per_m for s in sheets])[:, None]
    life = col([s.lifetime_s for s in sheets])[:, None]
    f_e = col([s.f_e for s in sheets])[:, None]
    f_t = col([s.f_t for s in sheets])[:, None]
    p_u = col([s.p_u for s in sheets])[:, None]
    pw = np.zeros((len(sheets), len(KINDS)))
    td = np.zeros((len(sheets), len(KINDS)))
    for i, s in enumerate(sheets):
        pw[i] = [0.0, s.picture_power_w, s.processing_power_w, s.relay_power_w]
        td[i] = [0.0, s.picture_time_s, s.processing_time_s, 0.0]
    cm = CostModel(params)
    fees = np.array([cm.fees_usd(k)[1] for k in KINDS])[ta.kind]
    t = td[:, ta.kind]
    dist = d + ta.d_exec_m
    dt = dist / v + t
    e = dist * e_d + pw[:, ta.kind] * t
    lu = dt / life + 1.0
    cost = (e * f_e + dt * f_t) * lu * p_u + fees
    price = np.ceil(cost * (1.0 + params.pricing.margin) * params.pricing.microalgo_per_usd)
    return cost, price.astype(np.int64)


def run_pricing_bench(
    robots: int = 1000,
    tasks: int = 10_000,
    seed: int = 0,
    repeats: int = 7,
    progress: Callable[[str], None] | None = None,
) -> PricingBenchReport:
    """Time every variant on the same seeded inputs and check they agree."""
    step = progress or (lambda _msg: None)
    load_before = os.getloadavg()[0]
    rng = np.random.default_rng(seed)
    shipped = list(load_datasheets().values())
    sheets = [shipped[i % len(shipped)] for i in range(robots)]
    kinds = list(TaskKind)
    task_list = [
        Task(task_id=f"t{j}", kind=kinds[int(k)])
        for j, k in enumerate(rng.integers(0, len(kinds), tasks))
    ]
    robots_xy = rng.uniform(-2000, 2000, (robots, 2))
    tasks_xy = rng.uniform(-2000, 2000, (tasks, 2))
    d_exec = np.array([11.547 if t.kind is TaskKind.MAP else 0.0 for t in task_list])
    ta = TaskArrays.from_tasks(task_list, d_exec)
    params = CostParams()

    step("distance matrix")
    dist_ms, _ = _time(lambda: distance_matrix(robots_xy, tasks_xy), max(1, repeats // 2))
    d = distance_matrix(robots_xy, tasks_xy)
    ts, perm = ta.sorted()
    d_sorted = np.ascontiguousarray(d[:, perm])
    cost_buf = np.empty((robots, tasks))
    price_buf = np.empty((robots, tasks), dtype=np.int64)

    # Scalar baseline on a sample of pairs, scaled to the full matrix.
    step("scalar baseline")
    cm = CostModel(params)
    n_r, n_t = min(robots, 20), min(tasks, 250)
    t0 = time.perf_counter()
    for i in range(n_r):
        for j in range(n_t):
            cm.breakdown(sheets[i], task_list[j], float(d[i, j]), float(d_exec[j]))
    per_pair = (time.perf_counter() - t0) / (n_r * n_t)
    scalar_ms = per_pair * robots * tasks * 1e3

    step("naive numpy")
    naive_best, naive_med = _time(lambda: naive_numpy(sheets, ta, d, params), repeats)

    variants: list[tuple[str, Callable[[], object], str]] = [
        ("exact, unsorted (fresh arrays)", lambda: price_matrix(sheets, ta, d, params),
         "bit-identical to scalar"),
        ("exact, sorted (reused buffers)",
         lambda: price_matrix(sheets, ts, d_sorted, params, out=(cost_buf, price_buf)),
         "bit-identical to scalar"),
        ("fast, sorted, cost + price (reused buffers)",
         lambda: price_matrix(sheets, ts, d_sorted, params, method="fast",
                              out=(cost_buf, price_buf)), "Horner form"),
        ("fast, sorted, price only (reused buffers)",
         lambda: price_matrix(sheets, ts, d_sorted, params, method="fast", with_cost=False,
                              out=(None, price_buf)), "Horner form"),
        ("fast, unsorted, price only (reused buffers)",
         lambda: price_matrix(sheets, ta, d, params, method="fast", with_cost=False,
                              out=(None, price_buf)), "row blocks gathered in sorted order"),
    ]  # fmt: skip
    rows = [
        BenchRow(name="scalar CostModel loop (extrapolated)", best_ms=scalar_ms,
                 median_ms=scalar_ms, speedup_vs_naive=naive_best / scalar_ms,
                 note=f"{per_pair * 1e6:.1f} µs/pair on {n_r}x{n_t}"),
        BenchRow(name="naive numpy (full matrices)", best_ms=naive_best, median_ms=naive_med,
                 speedup_vs_naive=1.0, note="baseline"),
    ]  # fmt: skip
    for name, fn, note in variants:
        step(name)
        best, med = _time(fn, repeats)
        rows.append(
            BenchRow(
                name=name,
                best_ms=best,
                median_ms=med,
                speedup_vs_naive=naive_best / best,
                note=note,
            )
        )

    step("agreement checks")
    exact = price_matrix(sheets, ta, d, params)
    n_r2, n_t2 = min(robots, 13), min(tasks, 200)
    ok = True
    for i in range(n_r2):
        for j in range(n_t2):
            if exact.price_microalgo[i, j] < 0:
                continue
            b = cm.breakdown(sheets[i], task_list[j], float(d[i, j]), float(d_exec[j]))
            ok &= b.cost_usd == exact.cost_usd[i, j]  # type: ignore[index]
            ok &= b.price_microalgo == int(exact.price_microalgo[i, j])
    fast = price_matrix(sheets, ta, d, params, method="fast", with_cost=False)
    diff = int(np.abs(fast.price_microalgo - exact.price_microalgo).max())
    target = next(r for r in rows if r.name.startswith("fast, sorted, price only"))
    return PricingBenchReport(
        seed=seed,
        robots=robots,
        tasks=tasks,
        repeats=repeats,
        command=f"mob bench pricing --robots {robots} --tasks {tasks} --seed {seed} "
        f"--repeats {repeats}",
        rows=rows,
        distance_matrix_ms=dist_ms,
        exact_equals_scalar=bool(ok),
        fast_max_price_diff_microalgo=diff,
        target_met=target.best_ms < TARGET_MS,
        load_avg_1min=(load_before, os.getloadavg()[0]),
    )
