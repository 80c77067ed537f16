"""CSV outputs and figures in the style of thesis Figs 4.9 and 4.11-4.14 (Agg backend)."""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from pydantic import BaseModel

from mob.simulation.allocation.experiment_heterogeneous import HeterogeneousResult
from mob.simulation.allocation.experiment_mapping import MappingResult
from mob.simulation.allocation.metrics import TableRow

log = logging.getLogger(__name__)

COLOURS = {
    "MB": "tab:blue",
    "ORT_euc": "tab:orange",
    "ORT_mb": "tab:green",
    "Random": "tab:red",
    "MB+": "tab:purple",
}


def write_rows(path: Path, rows: Sequence[BaseModel]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        if not rows:
            return path
        data = [r.model_dump(mode="json") for r in rows]
        w = csv.DictWriter(fh, fieldnames=list(data[0]))
        w.writeheader()
        for d in data:
            w.writerow({k: v if not isinstance(v, list | dict) else str(v) for k, v in d.items()})
    return path


def mapping_outputs(result: MappingResult, out: Path) -> list[Path]:
    """runs CSV + Fig 4.9 (distance and time vs number of hexagons)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_rows(out / "mapping_runs.csv", result.runs)]
    sizes = sorted({r.n_tasks for r in result.runs})
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, attr, ylabel in ((axes[0], "total_distance_m", "total distance (m)"),
                             (axes[1], "makespan_s", "time to map all (s)")):  # fmt: skip
        for k, ap in enumerate(("MB", "Random")):
            data = [[getattr(r, attr) for r in result.runs if r.approach == ap and r.n_tasks == n]
                    for n in sizes]  # fmt: skip
            pos = np.array(sizes) + (k - 0.5) * 0.35
            bp = ax.boxplot(data, positions=pos, widths=0.3, patch_artist=True, showfliers=False)
            for patch in bp["boxes"]:
                patch.set_facecolor(COLOURS[ap])
                patch.set_alpha(0.6)
            ax.plot(
                [], [], color=COLOURS[ap], lw=6, alpha=0.6, label="MB (ours)" if ap == "MB" else ap
            )
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.set_xlabel("hexagons assigned")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"Mapping, 2 robots (seed {result.config.seed})")
    fig.tight_layout()
    p = out / "allocation_mapping.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return [*paths, p]


def _per_group(result: HeterogeneousResult, attr: str, key: str) -> dict[str, dict[str, float]]:
    """Mean of a per-job or per-robot attribute by approach and group (robot or task kind)."""
    out: dict[str, dict[str, list[float]]] = {}
    if key == "robot":
        for r in result.robots:
            out.setdefault(r.approach, {}).setdefault(r.robot, []).append(getattr(r, attr))
    else:
        for j in result.jobs:
            out.setdefault(j.approach, {}).setdefault(j.kind, []).append(getattr(j, attr))
    return {a: {g: float(np.mean(v)) for g, v in d.items()} for a, d in out.items()}


def _bars(ax, data: dict[str, dict[str, float]], title: str, ylabel: str) -> None:  # type: ignore[no-untyped-def]
    aps = [a for a in COLOURS if a in data]
    groups = sorted({g for d in data.values() for g in d})
    x = np.arange(len(groups))
    w = 0.8 / max(len(aps), 1)
    for k, ap in enumerate(aps):
        ax.bar(x + k * w - 0.4 + w / 2, [data[ap].get(g, 0.0) for g in groups], w,
               color=COLOURS[ap], label=ap)  # fmt: skip
    ax.set_xticks(x, groups, rotation=45, ha="right", fontsize=7)
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")


def heterogeneous_outputs(
    result: HeterogeneousResult, table: list[TableRow], out: Path
) -> list[Path]:
    """runs / robots / jobs / table CSVs and Figs 4.11-4.14."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        write_rows(out / "heterogeneous_runs.csv", result.runs),
        write_rows(out / "heterogeneous_robots.csv", result.robots),
        write_rows(out / "heterogeneous_jobs.csv", result.jobs),
    ]
    tp = out / "table_4_8.csv"
    with tp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["metric", "approach", "dev_pct", "ci_low", "ci_high", "n", "variance",
                    "thesis_dev_pct", "thesis_var"])  # fmt: skip
        for r in table:
            w.writerow([r.metric, r.approach, r.ours.value, r.ours.low, r.ours.high, r.ours.n,
                        r.ours.variance, r.thesis_dev_pct, r.thesis_var])  # fmt: skip
    paths.append(tp)
    seed = result.config.seed
    # Fig 4.11: MB ratio deviation per metric and approach, ours beside the thesis.
    metrics = list(dict.fromkeys(r.metric for r in table))
    aps = sorted({r.approach for r in table})
    fig, axes = plt.subplots(1, len(aps), figsize=(4 * len(aps), 3.6), sharey=True, squeeze=False)
    for ax, ap in zip(axes[0], aps, strict=True):
        rows = {r.metric: r for r in table if r.approach == ap}
        y = np.arange(len(metrics))
        ours = [rows[m].ours.value for m in metrics]
        err_lo = [max(rows[m].ours.value - rows[m].ours.low, 0) if np.isfinite(rows[m].ours.low) else 0
                  for m in metrics]  # fmt: skip
        err_hi = [max(rows[m].ours.high - rows[m].ours.value, 0) if np.isfinite(rows[m].ours.high) else 0
                  for m in metrics]  # fmt: skip
        ax.barh(y + 0.2, np.clip(ours, -200, 200), 0.4, xerr=[err_lo, err_hi], color=COLOURS.get(ap),
                label="ours")  # fmt: skip
        th = [rows[m].thesis_dev_pct or 0.0 for m in metrics]
        ax.barh(y - 0.2, np.clip(th, -200, 200), 0.4, color="grey", alpha=0.6, label="thesis")
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(y, [rows[m].label for m in metrics], fontsize=7)
        ax.set_title(f"MB vs {ap} (%)", fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"MB ratio deviation (seed {seed}); bars clipped at +-200 %", fontsize=9)
    fig.tight_layout()
    p = out / "allocation_ratios.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    # Fig 4.12: normalised allocation per robot.
    fig, ax = plt.subplots(figsize=(7, 3.2))
    _bars(ax, _per_group(result, "normalized_allocation", "robot"),
          "tasks assigned per minute of uptime", "tasks / min")  # fmt: skip
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = out / "allocation_normalized.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    # Figs 4.13 / 4.14: operational cost and execution time per robot and per task type.
    for attr_r, attr_j, name, ylabel in (
        ("operational_cost_usd", "operational_cost_usd", "allocation_opcost.png", "$"),
        ("execution_time_s", "drive_s", "allocation_exectime.png", "s"),
    ):
        fig, axes2 = plt.subplots(1, 2, figsize=(9, 3.2))
        _bars(axes2[0], _per_group(result, attr_r, "robot"), f"{attr_r} per robot", ylabel)
        if attr_j == "drive_s":
            per_kind: dict[str, dict[str, list[float]]] = {}
            for j in result.jobs:
                per_kind.setdefault(j.approach, {}).setdefault(j.kind, []).append(
                    j.drive_s + j.work_s
                )
            data = {a: {k: float(np.mean(v)) for k, v in d.items()} for a, d in per_kind.items()}
        else:
            data = _per_group(result, attr_j, "kind")
        _bars(axes2[1], data, "per task type (mean per job)", ylabel)
        axes2[0].legend(fontsize=7)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=80)
        plt.close(fig)
        paths.append(p)
    return paths
