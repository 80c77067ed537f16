"""Figures in the style of thesis Figs 6.5-6.7: capacity, reachability and distance over time.

Each curve is the mean over every run of one approach (1 Hz log). Matplotlib's Agg backend is
selected so the plots render headless.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from mob.simulation.connectivity_experiment import ExperimentResult, RunSeries

COLOURS = {
    "BP": "tab:blue",
    "BP+": "tab:cyan",
    "FBA1": "tab:red",
    "FBA2": "tab:orange",
    "FBA3": "tab:green",
}


def mean_series(
    series: list[RunSeries], attr: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = min(len(s.t) for s in series)
    t = series[0].t[:n]
    data = np.vstack([np.asarray(getattr(s, attr)[:n], dtype=np.float64) for s in series])
    return t, data.mean(axis=0)


def _panel(ax, result: ExperimentResult, attr: str, ylabel: str) -> None:  # type: ignore[no-untyped-def]
    for name, series in result.series.items():
        if not series:
            continue
        t, y = mean_series(series, attr)
        ax.plot(t, y, label=name, color=COLOURS.get(name), lw=1.4)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def plot_all(result: ExperimentResult, out_dir: str | Path, dpi: int = 90) -> list[Path]:
    """Write fig_6_5_capacity.png, fig_6_6_reachability.png, fig_6_7_distance.png and the
    three-panel connectivity.png; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    thr = result.config.radio.desired_rate_mbps
    specs = [
        ("fig_6_5_capacity.png", "capacity_mbps", "L-R_o capacity (Mb/s)"),
        ("fig_6_6_reachability.png", "reachable", "reachability (mean)"),
        ("fig_6_7_distance.png", "total_distance_m", "total distance, all robots (m)"),
    ]
    paths: list[Path] = []
    for fname, attr, label in specs:
        fig, ax = plt.subplots(figsize=(6, 3.6))
        _panel(ax, result, attr, label)
        if attr == "capacity_mbps":
            ax.axhline(thr, color="red", lw=2, alpha=0.6, label="required rate")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=dpi)
        plt.close(fig)
        paths.append(out / fname)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (_f, attr, label) in zip(axes, specs, strict=True):
        _panel(ax, result, attr, label)
        if attr == "capacity_mbps":
            ax.axhline(thr, color="red", lw=2, alpha=0.6, label="required rate")
    axes[0].legend(fontsize=7)
    cfg = result.config
    fig.suptitle(
        f"{cfg.scenarios} scenarios x {cfg.runs} runs, seed {cfg.seed} (mean over runs)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out / "connectivity.png", dpi=dpi)
    plt.close(fig)
    paths.append(out / "connectivity.png")
    return paths
