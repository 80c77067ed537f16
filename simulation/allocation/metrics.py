"""Aggregation of the 4.5.3 metrics: means with bootstrapped 95 % CIs and Table 4.8.

Table 4.8's deviation reads as MB relative to the other approach: (MB - X) / X x 100 (its
operational cost row is -29.7 % for ORT_euc while the text says MB cut operational cost by
~28.5 % against ORT_euc; its execution-time row +36.8 % matches "MB slower than ORT_euc
(+35 %)"). We compute it per scenario pair as the ratio of the run means, and bootstrap the
scenarios (paired resampling, `scipy.stats.bootstrap`, percentile method).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict
from scipy import stats

from mob.simulation.allocation.experiment_heterogeneous import RunRecord

log = logging.getLogger(__name__)

# Row key -> (label, RunRecord attribute)
TABLE_4_8_ROWS: dict[str, str] = {
    "operational_cost": "Operational Cost",
    "cumulative_distance": "Cumulative Distance",
    "distance_to_task": "Distance to Task",
    "normalized_allocation": "Normalized Allocation",
    "tasks_distance_ratio": "Tasks/Distance Ratio",
    "tasks_assigned": "Tasks Assigned",
    "execution_time": "Execution Time",
    "processing_reallocation": "Processing Reallocation",
}
# Thesis Table 4.8: (deviation %, variance) of MB relative to each approach.
THESIS_TABLE_4_8: dict[str, dict[str, tuple[float, float]]] = {
    "ORT_euc": {
        "operational_cost": (-29.7, 0.88), "cumulative_distance": (-16.0, 45.10),
        "distance_to_task": (1.4, 0.27), "normalized_allocation": (16.8, 1.41),
        "tasks_distance_ratio": (19.8, 2.02), "tasks_assigned": (15.9, 1.48),
        "execution_time": (36.8, 1.10), "processing_reallocation": (32.4, 20.87),
    },
    "ORT_mb": {
        "operational_cost": (-16.9, 1.36), "cumulative_distance": (-29.1, 0.35),
        "distance_to_task": (1.7, 0.27), "normalized_allocation": (15.1, 1.38),
        "tasks_distance_ratio": (20.2, 1.94), "tasks_assigned": (15.9, 1.46),
        "execution_time": (7.7, 0.84), "processing_reallocation": (44.9, 22.53),
    },
    "Random": {
        "operational_cost": (-24.7, 0.62), "cumulative_distance": (189.5, 8190.34),
        "distance_to_task": (9.4, 0.44), "normalized_allocation": (181.4, 8.70),
        "tasks_distance_ratio": (139.4, 9.53), "tasks_assigned": (166.4, 8.19),
        "execution_time": (29.9, 1.02), "processing_reallocation": (-49.8, 4.36),
    },
}  # fmt: skip


class Estimate(BaseModel):
    """A statistic with its bootstrapped 95 % confidence interval (nan when n < 3)."""

    model_config = ConfigDict(frozen=True)

    value: float
    low: float
    high: float
    n: int
    variance: float = math.nan


def bootstrap_mean(values: Sequence[float], seed: int = 0, n_resamples: int = 2000) -> Estimate:
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return Estimate(value=math.nan, low=math.nan, high=math.nan, n=0)
    var = float(x.var(ddof=1)) if len(x) > 1 else math.nan
    if len(x) < 3 or np.all(x == x[0]):
        return Estimate(value=float(x.mean()), low=math.nan, high=math.nan, n=len(x), variance=var)
    with warnings.catch_warnings():
        # A sample with few distinct values warns; its (narrow) percentile CI is still valid.
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        res = stats.bootstrap(
            (x,),
            np.mean,
            n_resamples=n_resamples,
            method="percentile",
            random_state=np.random.default_rng(seed),
        )
    ci = res.confidence_interval
    return Estimate(value=float(x.mean()), low=float(ci.low), high=float(ci.high), n=len(x),
                    variance=var)  # fmt: skip


def _dev(mb: np.ndarray, other: np.ndarray, axis: int = -1) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.mean(mb, axis=axis) / np.mean(other, axis=axis) - 1.0) * 100.0


def deviation(
    mb: Sequence[float], other: Sequence[float], seed: int = 0, n_resamples: int = 2000
) -> Estimate:
    """(mean MB / mean X - 1) x 100 over paired scenario means, with a paired bootstrap CI."""
    a = np.asarray(mb, dtype=float)
    b = np.asarray(other, dtype=float)
    n = len(a)
    value = float(_dev(a, b)) if n and np.mean(b) != 0 else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        per = (a / b - 1) * 100 if n else a
    per = per[np.isfinite(per)]
    var = float(per.var(ddof=1)) if len(per) > 1 else math.nan
    if n < 3 or not math.isfinite(value) or (np.all(a == a[0]) and np.all(b == b[0])):
        return Estimate(value=value, low=math.nan, high=math.nan, n=n, variance=var)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        # A resample whose X mean is 0 gives an infinite ratio: the CI bound is then inf.
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.bootstrap(
            (a, b),
            _dev,
            paired=True,
            vectorized=True,
            n_resamples=n_resamples,
            method="percentile",
            random_state=np.random.default_rng(seed),
        )
    ci = res.confidence_interval
    return Estimate(value=value, low=float(ci.low), high=float(ci.high), n=n, variance=var)


def scenario_means(runs: list[RunRecord], approach: str, metric: str) -> dict[int, float]:
    by: dict[int, list[float]] = {}
    for r in runs:
        if r.approach == approach:
            by.setdefault(r.scenario, []).append(float(getattr(r, metric)))
    return {s: float(np.mean(v)) for s, v in sorted(by.items())}


class TableRow(BaseModel):
    model_config = ConfigDict(frozen=True)

    metric: str
    label: str
    approach: str
    ours: Estimate
    thesis_dev_pct: float | None
    thesis_var: float | None


def table_4_8(runs: list[RunRecord], seed: int = 0, baseline: str = "MB") -> list[TableRow]:
    """MB's deviation from every other approach, per Table 4.8 metric."""
    approaches = sorted({r.approach for r in runs} - {baseline})
    out = []
    for metric, label in TABLE_4_8_ROWS.items():
        mb = scenario_means(runs, baseline, metric)
        for ap in approaches:
            other = scenario_means(runs, ap, metric)
            common = sorted(set(mb) & set(other))
            est = deviation([mb[s] for s in common], [other[s] for s in common], seed)
            ref = THESIS_TABLE_4_8.get(ap, {}).get(metric)
            out.append(TableRow(metric=metric, label=label, approach=ap, ours=est,
                                thesis_dev_pct=None if ref is None else ref[0],
                                thesis_var=None if ref is None else ref[1]))  # fmt: skip
    return out


def approach_means(runs: list[RunRecord], seed: int = 0) -> dict[str, dict[str, Estimate]]:
    """Mean of every metric per approach over all runs, with bootstrap CIs."""
    metrics = [
        *TABLE_4_8_ROWS,
        "computed_cost",
        "tasks_completed",
        "decision_ms",
        "fairness_jain",
    ]
    out: dict[str, dict[str, Estimate]] = {}
    for ap in sorted({r.approach for r in runs}):
        rs = [r for r in runs if r.approach == ap]
        out[ap] = {m: bootstrap_mean([float(getattr(r, m)) for r in rs], seed) for m in metrics}
    return out
