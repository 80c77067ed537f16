"""`mob sim` commands (thin layer; logic lives in the packages)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from scripts.cli_allocation import allocation as _allocation
from scripts.common import JsonOpt, cli_errors, console, emit, err_console

app = typer.Typer(
    help="Kinematic lunar simulation: terrain, radio mesh, experiments.", no_args_is_help=True
)


def _table_6_4_fleet() -> tuple[Any, ...]:
    """R_o and the relays of Table 6.4 from the shipped robot datasheets."""
    from robot_client.datasheet import table_6_4
    from simulation.kinematics import RobotSpec

    sheets = sorted(table_6_4(), key=lambda d: (not d.name.startswith("husky"), d.name))
    return tuple(RobotSpec.from_datasheet(d) for d in sheets)


def _connectivity_payload(result: Any, outputs: list[Path], elapsed: float) -> dict[str, Any]:
    from simulation.metrics import THESIS_TABLE_6_6, relative_to_fba, thesis_comparison

    approaches: dict[str, Any] = {}
    for name, s in result.summaries.items():
        ref = THESIS_TABLE_6_6.get("BP" if name.startswith("BP") else name)
        entry = s.model_dump()
        entry["thesis"] = ref
        entry["diff_pct"] = {
            r["metric"]: r["diff_pct"]
            for r in thesis_comparison({name: s})
            if r["diff_pct"] is not None
        }
        approaches[name] = entry
    cfg = result.config
    return {
        "approaches": approaches,
        "seed": cfg.seed,
        "scenarios": cfg.scenarios,
        "runs": cfg.runs,
        "duration_s": cfg.duration_s,
        "dt_s": cfg.dt,
        "bp_vs_fba_pct": relative_to_fba(result.summaries),
        "bp_plus_vs_fba_pct": relative_to_fba(result.summaries, "BP+"),
        "outputs": [str(p) for p in outputs],
        "elapsed_s": round(elapsed, 2),
    }


def _render_connectivity(payload: dict[str, Any]) -> None:
    from simulation.metrics import THESIS_DERIVED

    table = Table(
        title=(
            f"Connectivity maintenance: {payload['scenarios']} scenarios x {payload['runs']} runs,"
            f" {payload['duration_s']:.0f} s, seed {payload['seed']} (thesis Table 6.6 in brackets)"
        )
    )
    table.add_column("approach", style="bold")
    for col in (
        "disconnections",
        "total distance m",
        "tasks",
        "distance/task m",
        "reachability",
        "capacity Mb/s mean/min",
        "R_o idle s",
        "fail-safes",
        "decision ms mean/max",
    ):
        table.add_column(col, justify="right")

    def cell(ours: float, ref: dict[str, float] | None, key: str, fmt: str, name: str) -> str:
        s = format(ours, fmt)
        if ref is not None:
            mark = "*" if (name, key) in THESIS_DERIVED else ""
            s += f" [{format(ref[key], fmt)}{mark}]"
        return s

    for name, a in payload["approaches"].items():
        ref = a["thesis"]
        key_name = "BP" if name.startswith("BP") else name
        table.add_row(
            name,
            cell(a["disconnections"], ref, "disconnections", ".2f", key_name),
            cell(a["total_distance_m"], ref, "total_distance_m", ".0f", key_name),
            cell(a["tasks"], ref, "tasks", ".2f", key_name),
            cell(a["distance_per_task_m"], ref, "distance_per_task_m", ".0f", key_name),
            f"{a['reachability']:.2f}",
            f"{a['mean_capacity_mbps']:.0f} / {a['min_capacity_mbps']:.0f}",
            f"{a['science_idle_s']:.0f}",
            f"{a['failsafes']:.1f}",
            f"{a['decision_ms_mean']:.2f} / {a['decision_ms_max']:.1f}",
        )
    console.print(table)
    for key, label in (("bp_vs_fba_pct", "BP"), ("bp_plus_vs_fba_pct", "BP+")):
        r = payload.get(key) or {}
        if r:
            console.print(
                f"{label} vs mean of FBA sets: disconnections {r['disconnections_pct']:+.0f} %"
                f" (thesis -61 %), distance per task {r['distance_per_task_pct']:+.0f} %"
                f" (thesis -27 %), tasks {r['tasks_pct']:+.0f} % (thesis -30 %)"
            )
    console.print("* thesis value derived as distance-per-task x tasks (missing in the text)")
    console.print(f"outputs: {', '.join(payload['outputs'])}  ({payload['elapsed_s']} s)")


@app.command("connectivity")
def connectivity(
    scenarios: int = typer.Option(3, "--scenarios", min=1, help="Scenarios (waypoint sets)."),
    runs: int = typer.Option(1, "--runs", min=1, help="Runs per scenario and approach."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of terrain, waypoints and runs."),
    full: bool = typer.Option(False, "--full", help="The thesis's 94 scenarios x 10 runs."),
    duration: float = typer.Option(600.0, "--duration", min=1.0, help="Seconds per run."),
    approaches: str = typer.Option(
        "BP,BP+,FBA1,FBA2,FBA3", "--approaches", help="Comma-separated approaches."
    ),
    latency: float = typer.Option(
        1.0, "--decision-latency", min=0.0, help="Sim seconds one BackPropagation call takes."
    ),
    out: Path = typer.Option(Path("out/connectivity"), "--out", help="Directory for CSV/PNG."),
    as_json: bool = JsonOpt,
) -> None:
    """BackPropagation vs force-based connectivity maintenance (thesis chapter 6, Table 6.6)."""
    with cli_errors():
        from simulation.backpropagation import BPConfig
        from simulation.connectivity_experiment import (
            ConnectivityConfig,
            run_experiment,
            write_csv,
        )
        from simulation.plots import plot_all

        if full:
            scenarios, runs = 94, 10
        cfg = ConnectivityConfig(
            scenarios=scenarios,
            runs=runs,
            seed=seed,
            duration_s=duration,
            approaches=tuple(a.strip() for a in approaches.split(",") if a.strip()),
            bp=BPConfig(decision_latency_s=latency),
        )
        fleet = _table_6_4_fleet()
        t0 = time.perf_counter()
        total = cfg.scenarios * cfg.runs * len(cfg.approaches)
        with Progress(
            TextColumn("[bold]connectivity[/] seed " + str(seed)),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} runs"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=err_console,
            disable=as_json,
            transient=True,
        ) as progress:
            task = progress.add_task("runs", total=total)
            result = run_experiment(
                cfg, fleet, progress=lambda done, _t: progress.update(task, completed=done)
            )
        outputs = write_csv(result, out) + plot_all(result, out)
        payload = _connectivity_payload(result, outputs, time.perf_counter() - t0)
        emit(payload, as_json, render=_render_connectivity)


# Allocation experiments (thesis 4.5.2 / 4.5.3); the command lives in scripts/cli_allocation.py.
app.command("allocation")(_allocation)
