"""Metrics of the connectivity experiment (thesis 6.4.3, Table 6.6) and their aggregation.

Per run, from the 1 Hz log (the thesis logged at 1 Hz): disconnection events (falling edges of
"R_o reachable from L", plus one if a run starts disconnected), total distance of every robot,
tasks (waypoints) achieved, reachability (mean of the boolean), L-R_o bottleneck capacity, and
the wall-clock computation time per decision. Across runs, "distance per task" is the ratio of
the means (Table 6.6's 1548 m / 2.67 = 579 m for FBA2 shows the thesis computed it that way).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict

# Table 6.6 of the thesis. The FBA1/FBA3 total distances are missing from the extracted text;
# they are derived as distance-per-task x tasks (marked in `THESIS_DERIVED`).
THESIS_TABLE_6_6: dict[str, dict[str, float]] = {
    "BP": {
        "disconnections": 0.51,
        "total_distance_m": 750.0,
        "tasks": 1.86,
        "distance_per_task_m": 403.0,
    },
    "FBA1": {
        "disconnections": 1.21,
        "total_distance_m": 544.0 * 2.65,
        "tasks": 2.65,
        "distance_per_task_m": 544.0,
    },
    "FBA2": {
        "disconnections": 1.49,
        "total_distance_m": 1548.0,
        "tasks": 2.67,
        "distance_per_task_m": 579.0,
    },
    "FBA3": {
        "disconnections": 1.26,
        "total_distance_m": 535.0 * 2.65,
        "tasks": 2.65,
        "distance_per_task_m": 535.0,
    },
}
THESIS_DERIVED = {("FBA1", "total_distance_m"), ("FBA3", "total_distance_m")}
TABLE_METRICS = ("disconnections", "total_distance_m", "tasks", "distance_per_task_m")


class RunMetrics(BaseModel):
    model_config = ConfigDict(frozen=True)

    approach: str
    scenario: int
    run: int
    seed: int
    disconnections: int
    total_distance_m: float
    science_distance_m: float
    tasks: int
    reachability: float
    mean_capacity_mbps: float
    min_capacity_mbps: float
    energy_j: float
    decisions: int
    decision_ms_mean: float
    decision_ms_max: float
    science_idle_s: float = 0.0
    failsafes: int = 0


class ApproachSummary(BaseModel):
    model_config = ConfigDict(frozen=True)

    approach: str
    runs: int
    disconnections: float
    total_distance_m: float
    tasks: float
    distance_per_task_m: float
    reachability: float
    mean_capacity_mbps: float
    min_capacity_mbps: float
    energy_j: float
    decision_ms_mean: float
    decision_ms_max: float
    science_idle_s: float = 0.0
    failsafes: float = 0.0


def count_disconnections(reachable: ArrayLike) -> int:
    """Number of connected -> disconnected transitions (a run starting cut off counts once)."""
    r = np.asarray(reachable, dtype=bool)
    if r.size == 0:
        return 0
    falls = int(np.count_nonzero(r[:-1] & ~r[1:]))
    return falls + (0 if r[0] else 1)


def capacity_stats(capacity_mbps: ArrayLike, reachable: ArrayLike) -> tuple[float, float]:
    """(mean, min) capacity over the connected samples; (0, 0) if never connected."""
    c = np.asarray(capacity_mbps, dtype=np.float64)
    r = np.asarray(reachable, dtype=bool)
    if not r.any():
        return 0.0, 0.0
    return float(c[r].mean()), float(c[r].min())


def summarise(runs: list[RunMetrics]) -> dict[str, ApproachSummary]:
    out: dict[str, ApproachSummary] = {}
    for name in dict.fromkeys(r.approach for r in runs):
        rs = [r for r in runs if r.approach == name]

        def mean(attr: str, rs: list[RunMetrics] = rs) -> float:
            return float(np.mean([getattr(r, attr) for r in rs]))

        tasks = mean("tasks")
        dist = mean("total_distance_m")
        out[name] = ApproachSummary(
            approach=name,
            runs=len(rs),
            disconnections=mean("disconnections"),
            total_distance_m=dist,
            tasks=tasks,
            distance_per_task_m=dist / tasks if tasks > 0 else math.inf,
            reachability=mean("reachability"),
            mean_capacity_mbps=mean("mean_capacity_mbps"),
            min_capacity_mbps=float(min(r.min_capacity_mbps for r in rs)),
            energy_j=mean("energy_j"),
            decision_ms_mean=mean("decision_ms_mean"),
            decision_ms_max=float(max(r.decision_ms_max for r in rs)),
            science_idle_s=mean("science_idle_s"),
            failsafes=mean("failsafes"),
        )
    return out


def thesis_comparison(summaries: dict[str, ApproachSummary]) -> list[dict[str, object]]:
    """Rows (approach, metric, ours, thesis, difference %) for Table 6.6's four metrics."""
    rows: list[dict[str, object]] = []
    for name, s in summaries.items():
        ref = THESIS_TABLE_6_6.get("BP" if name.startswith("BP") else name)
        for m in TABLE_METRICS:
            ours = float(getattr(s, m))
            theirs = ref[m] if ref else None
            diff = (ours - theirs) / theirs * 100.0 if theirs else None
            rows.append(
                {
                    "approach": name,
                    "metric": m,
                    "ours": ours,
                    "thesis": theirs,
                    "thesis_derived": (("BP" if name.startswith("BP") else name), m)
                    in THESIS_DERIVED,
                    "diff_pct": diff,
                }
            )
    return rows


def relative_to_fba(summaries: dict[str, ApproachSummary], bp: str = "BP") -> dict[str, float]:
    """The thesis's headline ratios of BP vs the mean of the FBA sets (in %)."""
    fba = [s for n, s in summaries.items() if n.startswith("FBA")]
    if bp not in summaries or not fba:
        return {}
    b = summaries[bp]

    def rel(attr: str) -> float:
        ref = float(np.mean([getattr(s, attr) for s in fba]))
        return (getattr(b, attr) - ref) / ref * 100.0 if ref else math.nan

    return {
        "disconnections_pct": rel("disconnections"),
        "distance_per_task_pct": rel("distance_per_task_m"),
        "tasks_pct": rel("tasks"),
    }


# --- robust summaries (issue 15): medians, bootstrap CIs, per-scenario spread ---------------
class Interval(BaseModel):
    """A statistic over scenarios with its 95 % percentile-bootstrap interval."""

    model_config = ConfigDict(frozen=True)

    value: float
    low: float
    high: float
    n: int


def bootstrap_interval(
    values: ArrayLike,
    statistic: str = "mean",
    seed: int = 0,
    n_resamples: int = 2000,
) -> Interval:
    """Percentile bootstrap (resampling the values, seeded) of their mean or median.

    The values are per-scenario figures: runs of one scenario share terrain and waypoints, so
    the scenario is the independent unit. Deterministic for a given seed.
    """
    x = np.asarray(values, dtype=np.float64)
    if statistic not in ("mean", "median"):
        raise ValueError(f"statistic must be mean or median (got {statistic!r})")
    fn = np.mean if statistic == "mean" else np.median
    if x.size == 0:
        return Interval(value=math.nan, low=math.nan, high=math.nan, n=0)
    value = float(fn(x))
    if x.size < 2:
        return Interval(value=value, low=value, high=value, n=1)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    stats = fn(x[idx], axis=1)
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return Interval(value=value, low=float(lo), high=float(hi), n=int(x.size))


def per_scenario(runs: list[RunMetrics], approach: str, metric: str) -> dict[int, float]:
    """Mean of `metric` over the runs of each scenario, for one approach."""
    by: dict[int, list[float]] = {}
    for r in runs:
        if r.approach == approach:
            by.setdefault(r.scenario, []).append(float(getattr(r, metric)))
    return {s: float(np.mean(v)) for s, v in sorted(by.items())}


class RobustRow(BaseModel):
    """One approach x metric of Table 6.6 with its spread over scenarios."""

    model_config = ConfigDict(frozen=True)

    approach: str
    metric: str
    mean: Interval  # mean over scenarios (the thesis reports means), bootstrap CI
    median: Interval  # median over scenarios, bootstrap CI
    per_scenario: list[float]
    worst_share: float  # share of the total carried by the worst scenario (1 = one scenario)


def robust_table(
    runs: list[RunMetrics], seed: int = 0, metrics: tuple[str, ...] = ("disconnections", "tasks",
                                                                       "total_distance_m")
) -> list[RobustRow]:  # fmt: skip
    out: list[RobustRow] = []
    for name in dict.fromkeys(r.approach for r in runs):
        for m in metrics:
            vals = list(per_scenario(runs, name, m).values())
            tot = float(np.sum(vals))
            out.append(
                RobustRow(
                    approach=name,
                    metric=m,
                    mean=bootstrap_interval(vals, "mean", seed),
                    median=bootstrap_interval(vals, "median", seed),
                    per_scenario=vals,
                    worst_share=float(max(vals) / tot) if tot > 0 else 0.0,
                )
            )
    return out


def paired_difference(
    runs: list[RunMetrics], a: str, b: str, metric: str, seed: int = 0
) -> Interval:
    """Mean over scenarios of (a - b) in `metric`, paired by scenario, with a bootstrap CI."""
    pa, pb = per_scenario(runs, a, metric), per_scenario(runs, b, metric)
    common = sorted(set(pa) & set(pb))
    return bootstrap_interval([pa[s] - pb[s] for s in common], "mean", seed)


class BeyondThesis(BaseModel):
    """Issue 15's targets for BP+: no task lost against BP, fewer disconnections than each FBA."""

    model_config = ConfigDict(frozen=True)

    tasks_vs_bp: Interval  # BP+ - BP, paired by scenario (>= 0: no task lost)
    disconnections_vs_fba: dict[str, Interval]  # BP+ - FBAk (< 0: fewer)
    disconnections_vs_bp: Interval

    @property
    def met(self) -> bool:
        return self.tasks_vs_bp.value >= 0 and all(
            d.value < 0 for d in self.disconnections_vs_fba.values()
        )


def beyond_thesis(runs: list[RunMetrics], seed: int = 0) -> BeyondThesis | None:
    names = {r.approach for r in runs}
    if not {"BP", "BP+"} <= names:
        return None
    fba = sorted(n for n in names if n.startswith("FBA"))
    return BeyondThesis(
        tasks_vs_bp=paired_difference(runs, "BP+", "BP", "tasks", seed),
        disconnections_vs_fba={
            f: paired_difference(runs, "BP+", f, "disconnections", seed) for f in fba
        },
        disconnections_vs_bp=paired_difference(runs, "BP+", "BP", "disconnections", seed),
    )
