"""`mob sim` commands (thin layer; logic lives in the packages)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from mob.scripts.cli_allocation import allocation as _allocation
from mob.scripts.common import JsonOpt, cli_errors, console, emit, err_console, fail
from mob.scripts.executor_opts import ExecutorOpt, SchedulerOpt, WorkersOpt, executor_spec

app = typer.Typer(
    help="Kinematic lunar simulation: terrain, radio mesh, experiments.", no_args_is_help=True
)


def _table_6_4_fleet() -> tuple[Any, ...]:
    """R_o and the relays of Table 6.4 from the shipped robot datasheets."""
    from mob.engine.datasheet import table_6_4
    from mob.simulation.kinematics import RobotSpec

    sheets = sorted(table_6_4(), key=lambda d: (not d.name.startswith("husky"), d.name))
    return tuple(RobotSpec.from_datasheet(d) for d in sheets)


def _level_payload(result: Any, level: str, shadow: float, outputs: list[Path]) -> dict[str, Any]:
    from mob.simulation.metrics import (
        THESIS_TABLE_6_6,
        beyond_thesis,
        relative_to_fba,
        robust_table,
        thesis_comparison,
    )

    cfg = result.config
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
    robust = {
        f"{r.approach}/{r.metric}": r.model_dump() for r in robust_table(result.runs, cfg.seed)
    }
    bt = beyond_thesis(result.runs, cfg.seed)
    return {
        "level": level,
        "terrain": cfg.terrain.model_dump() if cfg.dem_path is None else str(cfg.dem_path),
        "shadow_fraction": shadow,
        "approaches": approaches,
        "robust": robust,
        "bp_vs_fba_pct": relative_to_fba(result.summaries),
        "bp_plus_vs_fba_pct": relative_to_fba(result.summaries, "BP+"),
        "beyond_thesis": None if bt is None else {**bt.model_dump(), "met": bt.met},
        "outputs": [str(p) for p in outputs],
    }


def _ci(iv: dict[str, Any], fmt: str = ".2f") -> str:
    return f"{format(iv['value'], fmt)} ({format(iv['low'], fmt)}..{format(iv['high'], fmt)})"


def _render_level(payload: dict[str, Any], lv: dict[str, Any]) -> None:
    from mob.simulation.metrics import THESIS_DERIVED

    table = Table(
        title=(
            f"Table 6.6, terrain {lv['level']} ({lv['shadow_fraction'] * 100:.0f} % of the 400 m"
            f" disc out of L's sight): {payload['scenarios']} scenarios x {payload['runs']} runs,"
            f" {payload['duration_s']:.0f} s, seed {payload['seed']}; mean \\[thesis], median and"
            " 95 % bootstrap CI over scenarios"
        )
    )
    table.add_column("approach", style="bold")
    for col in (
        "disconnections",
        "median (CI)",
        "total distance m",
        "tasks",
        "median (CI)",
        "distance/task m",
        "reachability",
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

    rob = lv["robust"]
    for name, a in lv["approaches"].items():
        ref = a["thesis"]
        key_name = "BP" if name.startswith("BP") else name
        table.add_row(
            name,
            cell(a["disconnections"], ref, "disconnections", ".2f", key_name),
            _ci(rob[f"{name}/disconnections"]["median"]),
            cell(a["total_distance_m"], ref, "total_distance_m", ".0f", key_name),
            cell(a["tasks"], ref, "tasks", ".2f", key_name),
            _ci(rob[f"{name}/tasks"]["median"]),
            cell(a["distance_per_task_m"], ref, "distance_per_task_m", ".0f", key_name),
            f"{a['reachability']:.2f}",
            f"{a['failsafes']:.1f}",
            f"{a['decision_ms_mean']:.2f} / {a['decision_ms_max']:.1f}",
        )
    console.print(table)
    console.print("disconnections per scenario (mean over runs; worst scenario's share of all):")
    for name in lv["approaches"]:
        r = rob[f"{name}/disconnections"]
        vals = " ".join(f"{v:.3g}" for v in r["per_scenario"])
        console.print(
            f"  {name:5s} mean {_ci(r['mean'])}  worst share {r['worst_share'] * 100:.0f} %: {vals}"
        )
    for key, label in (("bp_vs_fba_pct", "BP"), ("bp_plus_vs_fba_pct", "BP+")):
        r = lv.get(key) or {}
        if r:
            console.print(
                f"{label} vs mean of FBA sets: disconnections {r['disconnections_pct']:+.0f} %"
                f" (thesis -61 %), distance per task {r['distance_per_task_pct']:+.0f} %"
                f" (thesis -27 %), tasks {r['tasks_pct']:+.0f} % (thesis -30 %)"
            )
    bt = lv.get("beyond_thesis")
    if bt:
        fba = ", ".join(f"{k} {_ci(v)}" for k, v in bt["disconnections_vs_fba"].items())
        console.print(
            f"BP+ - BP tasks per run {_ci(bt['tasks_vs_bp'])}; BP+ - FBA disconnections: {fba};"
            f" BP+ - BP disconnections {_ci(bt['disconnections_vs_bp'])}"
            f"  -> target {'met' if bt['met'] else 'NOT met'}"
        )


def _render_connectivity(payload: dict[str, Any]) -> None:
    for lv in payload["levels"]:
        _render_level(payload, lv)
    console.print("* thesis value derived as distance-per-task x tasks (missing in the text)")
    console.print(f"BP decision latency: {payload['decision_latency']}")
    console.print(
        f"reproduce: {payload['command']}  ({payload['elapsed_s']} s on {payload['executor']})"
    )


@app.command("connectivity")
def connectivity(
    scenarios: int = typer.Option(3, "--scenarios", min=1, help="Scenarios (waypoint sets)."),
    runs: int = typer.Option(1, "--runs", min=1, help="Runs per scenario and approach."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of terrain, waypoints and runs."),
    full: bool = typer.Option(
        False,
        "--full",
        help="The thesis protocol 6.4.4: 94 scenarios x 10 runs (about 5 min on 2 cores).",
    ),
    duration: float = typer.Option(600.0, "--duration", min=1.0, help="Seconds per run."),
    approaches: str = typer.Option(
        "BP,BP+,FBA1,FBA2,FBA3", "--approaches", help="Comma-separated approaches."
    ),
    shadows: str = typer.Option(
        "low,high",
        "--shadows",
        help="Procedural terrain levels (radio-shadow density), comma-separated: low, high.",
    ),
    dem: Path | None = typer.Option(
        None,
        "--dem",
        dir_okay=False,
        help="Real DEM (.npy, GeoTIFF .tif, PDS3 .img/.lbl) instead of --shadows.",
    ),
    dem_resolution: float = typer.Option(
        5.0, "--dem-resolution", min=0.01, help="DEM metres per pixel (Table 6.1)."
    ),
    latency: float = typer.Option(
        0.5, "--decision-latency", min=0.0, help="Sim seconds one BackPropagation call takes."
    ),
    measured: bool = typer.Option(
        False,
        "--measured-latency",
        help="Delay BP messages by each call's real wall time (not bit-reproducible).",
    ),
    out: Path = typer.Option(
        Path("out/connectivity"), "--out", file_okay=False, help="Directory for CSV/PNG."
    ),
    cache: Path | None = typer.Option(
        None,
        "--cache",
        file_okay=False,
        help="Keep every finished run here and reuse it: an interrupted experiment continues "
        "where it stopped, with the same results (default with --full: OUT/tasks).",
    ),
    no_cache: bool = typer.Option(False, "--no-cache", help="Never read or write a cache."),
    executor: str = ExecutorOpt,
    workers: int | None = WorkersOpt,
    scheduler: str | None = SchedulerOpt,
    as_json: bool = JsonOpt,
) -> None:
    """BackPropagation vs force-based connectivity maintenance (thesis chapter 6, Table 6.6).

    Runs are cached by task and by the simulation's code (--cache, on by default for --full),
    so a long run that is interrupted resumes with the same results when run again."""
    with cli_errors():
        spec = executor_spec(executor, workers, scheduler)
        from mob.simulation.backpropagation import BPConfig
        from mob.simulation.connectivity_experiment import (
            ConnectivityConfig,
            run_experiments,
            write_csv,
        )
        from mob.simulation.plots import plot_all
        from mob.simulation.shadow import SHADOW_LEVELS, TERRAIN_LEVELS

        if full:
            scenarios, runs = 94, 10
        if cache is not None and no_cache:
            fail("--cache: give --cache DIR or --no-cache, not both")
        cache_dir = None if no_cache else (cache or (out / "tasks" if full else None))
        if cache_dir is not None and measured:
            fail("--cache: --measured-latency runs differ from run to run; add --no-cache")
        levels = [x.strip() for x in shadows.split(",") if x.strip()]
        bad = [x for x in levels if x not in SHADOW_LEVELS]
        if bad or not levels:
            fail(f"--shadows: unknown {bad}; choose from {', '.join(SHADOW_LEVELS)}")
        if dem is not None:
            levels = ["dem"]
        parts = [f"mob sim connectivity --seed {seed}"]
        parts += ["--full"] if full else [f"--scenarios {scenarios} --runs {runs}"]
        if dem is not None:
            parts.append(f"--dem {dem} --dem-resolution {dem_resolution:g}")
        elif shadows != "low,high":
            parts.append(f"--shadows {shadows}")
        if approaches != "BP,BP+,FBA1,FBA2,FBA3":
            parts.append(f"--approaches {approaches}")
        if duration != 600.0:
            parts.append(f"--duration {duration:g}")
        if measured:
            parts.append("--measured-latency")
        elif latency != 0.5:
            parts.append(f"--decision-latency {latency:g}")
        bp = BPConfig(decision_latency_s=latency, measured_latency=measured)
        fleet = _table_6_4_fleet()
        t0 = time.perf_counter()
        aps = tuple(a.strip() for a in approaches.split(",") if a.strip())
        per_level = scenarios * runs * len(aps)
        total = per_level * len(levels)
        payload_levels = []
        cfgs = [
            ConnectivityConfig(
                scenarios=scenarios,
                runs=runs,
                seed=seed,
                duration_s=duration,
                approaches=aps,
                bp=bp,
                terrain_label=level,
                terrain=TERRAIN_LEVELS.get(level, TERRAIN_LEVELS["high"]),
                dem_path=dem,
                dem_resolution_m=dem_resolution,
            )
            for level in levels
        ]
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

            def advance(done: int, _total: int) -> None:
                progress.update(task, completed=done)

            if cache_dir is not None:
                err_console.print(f"runs cached in {cache_dir} (run again to resume)")
            results = run_experiments(
                cfgs, fleet, progress=advance, executor=spec, cache_dir=cache_dir
            )
        for level, result in zip(levels, results, strict=True):
            lvl_out = out / level
            outputs = write_csv(result, lvl_out) + plot_all(result, lvl_out)
            payload_levels.append(_level_payload(result, level, result.shadow_fraction, outputs))
        elapsed = round(time.perf_counter() - t0, 2)
        payload = {
            "command": " ".join(parts),
            "seed": seed,
            "scenarios": scenarios,
            "runs": runs,
            "duration_s": duration,
            "dt_s": 0.1,
            "decision_latency": "measured wall time" if measured else f"{latency:g} s per call",
            "levels": payload_levels,
            "executor": spec.describe(),
            "elapsed_s": elapsed,
        }
        emit(payload, as_json, render=_render_connectivity)


# Allocation experiments (thesis 4.5.2 / 4.5.3); the command lives in scripts/cli_allocation.py.
app.command("allocation")(_allocation)
