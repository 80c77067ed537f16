"""`mob sim allocation`: make-or-buy vs random vs OR-Tools (thin layer over mob.simulation.allocation).

Registered on the `mob sim` group by scripts/cli_sim.py; rendering only, no experiment logic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from mob.scripts.common import JsonOpt, cli_errors, console, emit, err_console, fail
from mob.scripts.executor_opts import ExecutorOpt, SchedulerOpt, WorkersOpt, executor_spec
from mob.simulation.executor import ExecutorSpec

EXPERIMENTS = ("mapping", "heterogeneous", "optimality", "scaling")


@contextmanager
def _bar(label: str, seed: int, disable: bool) -> Iterator[Callable[[int, int], None]]:
    with Progress(
        TextColumn(f"[bold]{label}[/] seed {seed}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        disable=disable,
        transient=True,
    ) as progress:
        task = progress.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        yield update


def _clean(data: Any) -> Any:
    """NaN / inf -> None, so `--json` stays strict JSON (CIs are NaN when n < 3)."""
    if isinstance(data, float) and not math.isfinite(data):
        return None
    if isinstance(data, dict):
        return {k: _clean(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_clean(v) for v in data]
    return data


def _fmt(x: float | None, spec: str = "+.1f") -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return format(x, spec)


def _mapping(scenarios: int, runs: int, seed: int, full: bool, out: Path, as_json: bool,
             cmd: str, spec: ExecutorSpec | None = None) -> None:  # fmt: skip
    from mob.simulation.allocation.experiment_mapping import (
        THESIS_CONTRACTED_OVER_ACTUAL,
        THESIS_DISTANCE_REDUCTION_PCT,
        MappingConfig,
        run_mapping,
    )
    from mob.simulation.allocation.plots import mapping_outputs

    cfg = MappingConfig(scenarios=scenarios, runs=10 if full else runs, seed=seed, exhaustive=full)
    t0 = time.perf_counter()
    with _bar("mapping", seed, as_json) as update:
        result = run_mapping(cfg, progress=update, executor=spec)
    outputs = mapping_outputs(result, out)
    s = result.summary
    payload: dict[str, Any] = {
        "experiment": "mapping",
        "seed": seed,
        "command": cmd,
        "subsets": len({r.scenario for r in result.runs}),
        "runs": cfg.runs,
        "distance_reduction_pct": s.distance_reduction_pct,
        "thesis_distance_reduction_pct": THESIS_DISTANCE_REDUCTION_PCT,
        "makespan_reduction_pct": s.makespan_reduction_pct,
        "contracted_over_actual_mb": s.contracted_over_actual_mb,
        "contracted_over_actual_random": s.contracted_over_actual_random,
        "thesis_contracted_over_actual": THESIS_CONTRACTED_OVER_ACTUAL,
        "by_size": s.by_size,
        "outputs": [str(p) for p in outputs],
        "executor": (spec or ExecutorSpec()).describe(),
        "elapsed_s": round(time.perf_counter() - t0, 2),
    }

    def render(p: dict[str, Any]) -> None:
        t = Table(title=f"4.5.2 mapping, 2 robots: {p['subsets']} subsets x {p['runs']} runs, "
                        f"seed {p['seed']}")  # fmt: skip
        for col in ("hexagons", "MB distance m", "Random distance m", "reduction %",
                    "MB time s", "Random time s"):  # fmt: skip
            t.add_column(col, justify="right")
        for n, row in p["by_size"].items():
            red = 100 * (1 - row["MB_distance_m"] / row["Random_distance_m"])
            t.add_row(str(n), f"{row['MB_distance_m']:.1f}", f"{row['Random_distance_m']:.1f}",
                      f"{red:.1f}", f"{row['MB_time_s']:.0f}", f"{row['Random_time_s']:.0f}")  # fmt: skip
        console.print(t)
        console.print(
            f"distance reduction MB vs Random: {p['distance_reduction_pct']:.1f} % "
            f"(thesis {p['thesis_distance_reduction_pct']} %); contracted / actual cost: MB "
            f"{p['contracted_over_actual_mb']:.2f}, Random {p['contracted_over_actual_random']:.2f}"
            f" (thesis {p['thesis_contracted_over_actual']})"
        )
        console.print(f"outputs: {', '.join(p['outputs'])}  ({p['elapsed_s']} s)")
        console.print(f"reproduce: {p['command']}")

    emit(payload, as_json, render=render)


def _heterogeneous(scenarios: int, runs: int, seed: int, full: bool, out: Path, as_json: bool,
                   approaches: str, robots: int | None, cmd: str, chain: bool,
                   mb_queue: bool = False, protocol: str = "thesis", ct_unit: str = "s",
                   ort: str = "replan", spec: ExecutorSpec | None = None) -> None:  # fmt: skip
    from mob.simulation.allocation.approaches import approach_names
    from mob.simulation.allocation.experiment_heterogeneous import (
        HeterogeneousConfig,
        Protocol,
        concentration,
        run_heterogeneous,
    )
    from mob.simulation.allocation.metrics import approach_means, table_4_8
    from mob.simulation.allocation.plots import heterogeneous_outputs

    if full:
        scenarios, runs = 120, 10
    extra: dict[str, Any] = {} if robots is None else {"n_robots": robots}
    cfg = HeterogeneousConfig.for_protocol(
        cast("Protocol", protocol), scenarios=scenarios, runs=runs, seed=seed,
        approaches=approach_names(approaches), mb_queue_bids=mb_queue, ct_unit=ct_unit,
        ort_mode=ort, **extra,
    )  # fmt: skip
    if chain:
        from mob.robot_client.tools.allocation_chain import run_chain_check

        t0 = time.perf_counter()
        with _bar("on-chain auctions", seed, as_json) as update:
            report = run_chain_check(cfg, progress=update)
        payload_c = {
            "command": cmd,
            **report.model_dump(),
            "elapsed_s": round(time.perf_counter() - t0, 2),
        }

        def render_c(p: dict[str, Any]) -> None:
            t = Table(title=f"in-process vs on-chain Template auctions (seed {p['seed']})")
            for col in ("order", "kind", "bidders", "in-process winner", "µAlgo",
                        "on-chain winner", "µAlgo ", "bids on chain", "same"):  # fmt: skip
                t.add_column(col)
            for r in p["auctions"]:
                t.add_row(r["order_id"], r["kind"], str(r["bidders"]), str(r["local_winner"]),
                          str(r["local_price"]), str(r["chain_winner"]), str(r["chain_price"]),
                          str(r["chain_bids"]), "yes" if r["same"] else "NO")  # fmt: skip
            console.print(t)
            console.print(f"{p['agree']}/{len(p['auctions'])} auctions agree; "
                          f"app id {p['app_id']}, {p['transactions']} transactions "
                          f"({p['elapsed_s']} s)")  # fmt: skip
            console.print(f"reproduce: {p['command']}")

        emit(payload_c, as_json, render=render_c)
        if not report.all_agree:
            raise typer.Exit(1)
        return
    t0 = time.perf_counter()
    with _bar("heterogeneous", seed, as_json) as update:
        result = run_heterogeneous(cfg, progress=update, executor=spec)
    table = table_4_8(result.runs, seed)
    means = approach_means(result.runs, seed)
    outputs = heterogeneous_outputs(result, table, out)
    names = {r.approach for r in result.runs}
    conc = {a: concentration(result.robots, a) for a in sorted(names)}
    gaps = _gaps(result.runs, names, seed)
    payload = {
        "experiment": "heterogeneous",
        "seed": seed,
        "command": cmd,
        "protocol": cfg.protocol,
        "ct_unit": cfg.ct_unit,
        "ort_mode": cfg.ort_mode,
        "scenarios": cfg.scenarios,
        "runs": cfg.runs,
        "robots": cfg.n_robots,
        "kind_weights": cfg.kind_weights.model_dump(),
        "concentration": {a: {"robot": r, "share": sh} for a, (r, sh) in conc.items()},
        "gaps": gaps,
        "table_4_8": [r.model_dump() for r in table],
        "means": {a: {m: e.model_dump() for m, e in d.items()} for a, d in means.items()},
        "outputs": [str(p) for p in outputs],
        "executor": (spec or ExecutorSpec()).describe(),
        "elapsed_s": round(time.perf_counter() - t0, 2),
    }

    def render(p: dict[str, Any]) -> None:
        aps = sorted({r["approach"] for r in p["table_4_8"]})
        t = Table(title=(f"Table 4.8: MB relative to each approach, (MB - X) / X in % "
                         f"\\[thesis]; 95 % bootstrap CI over {p['scenarios']} scenarios x "
                         f"{p['runs']} runs, seed {p['seed']}"))  # fmt: skip
        t.add_column("metric", style="bold")
        for a in aps:
            t.add_column(a, justify="right")
        labels = dict.fromkeys(r["label"] for r in p["table_4_8"])
        for label in labels:
            cells = []
            for a in aps:
                r = next(x for x in p["table_4_8"] if x["label"] == label and x["approach"] == a)
                o = r["ours"]
                ci = (f" ({_fmt(o['low'], '.0f')}..{_fmt(o['high'], '.0f')})"
                      if math.isfinite(o["low"]) else "")  # fmt: skip
                cells.append(f"{_fmt(o['value'])}{ci} [{_fmt(r['thesis_dev_pct'])}]")
            t.add_row(label, *cells)
        console.print(t)
        m = Table(title="means per run (95 % CI)")
        m.add_column("approach", style="bold")
        cols = ("operational_cost", "cumulative_distance", "execution_time", "tasks_completed",
                "processing_reallocation", "fairness_jain", "decision_ms")  # fmt: skip
        for c in cols:
            m.add_column(c.replace("_", " ").replace("processing ", "proc. "), justify="right")
        for a, d in p["means"].items():
            m.add_row(a, *[_fmt(d[c]["value"], ".2f") for c in cols])
        console.print(m)
        kw = p["kind_weights"]
        console.print(
            f"protocol {p['protocol']}: {p['robots']} robots, orders exploration/imaging/"
            f"processing {kw['exploration']:.2f}/{kw['imaging']:.2f}/{kw['processing']:.2f};"
            f" C_T in $/{p['ct_unit']}; ORT {p['ort_mode']}"
        )
        console.print("robot holding the most tasks: " + "; ".join(
            f"{a} {c['robot']} ({c['share'] * 100:.0f} %)" for a, c in p["concentration"].items()
        ) + " (thesis ~1826: ORT_mb j100_0004, ORT_euc j100_0005)")  # fmt: skip
        g = p["gaps"]
        if "MB_vs_ORT_mb_pct" in g:
            console.print(f"optimality gap, operational cost (MB - ORT_mb) / ORT_mb: "
                          f"{_fmt(g['MB_vs_ORT_mb_pct'])} % (thesis -16.9 %)")  # fmt: skip
        if "MBplus_vs_ORT_mb_pct" in g:
            console.print(f"MB+ (busy robots bid with their committed schedule): "
                          f"(MB+ - ORT_mb) / ORT_mb {_fmt(g['MBplus_vs_ORT_mb_pct'])} %, "
                          f"(MB+ - MB) / MB {_fmt(g['MBplus_vs_MB_pct'])} %, share of the MB gap "
                          f"closed {_fmt(g['gap_closed_pct'], '.0f')} %")  # fmt: skip
        elif "MBplus_vs_MB_pct" in g:
            console.print(f"MB+ vs MB operational cost: {_fmt(g['MBplus_vs_MB_pct'])} %")
        console.print(f"outputs: {', '.join(p['outputs'])}  ({p['elapsed_s']} s)")
        console.print(f"reproduce: {p['command']}")

    emit(_clean(payload) if as_json else payload, as_json, render=render)


def _gaps(runs: list[Any], names: set[str], seed: int) -> dict[str, float]:
    """Operational-cost gaps between MB, MB+ and ORT_mb (ratio of scenario means, in %)."""
    from mob.simulation.allocation.metrics import deviation, scenario_means

    def dev(a: str, b: str) -> float:
        x, y = (
            scenario_means(runs, a, "operational_cost"),
            scenario_means(runs, b, "operational_cost"),
        )
        common = sorted(set(x) & set(y))
        return deviation([x[s] for s in common], [y[s] for s in common], seed).value

    out: dict[str, float] = {}
    if {"MB", "ORT_mb"} <= names:
        out["MB_vs_ORT_mb_pct"] = dev("MB", "ORT_mb")
    if {"MB", "MB+"} <= names:
        out["MBplus_vs_MB_pct"] = dev("MB+", "MB")
    if {"MB", "MB+", "ORT_mb"} <= names:
        out["MBplus_vs_ORT_mb_pct"] = dev("MB+", "ORT_mb")
        mb, plus = out["MB_vs_ORT_mb_pct"], out["MBplus_vs_ORT_mb_pct"]
        out["gap_closed_pct"] = (mb - plus) / mb * 100.0 if mb else math.nan
    return out


def _optimality(scenarios: int, seed: int, full: bool, as_json: bool, cmd: str) -> None:
    from mob.simulation.allocation.optimality import OptimalityConfig, run_optimality

    cfg = OptimalityConfig(instances=50 if full else scenarios, seed=seed,
                           n_tasks=8 if full else 6)  # fmt: skip
    with _bar("optimality", seed, as_json) as update:
        rows = run_optimality(cfg, progress=update)
    import numpy as np

    payload = {
        "experiment": "optimality", "seed": seed, "command": cmd, "config": cfg.model_dump(),
        "mean_gap_pct": {
            "MB": float(np.mean([r.mb_gap_pct for r in rows])),
            "ORT_mb greedy": float(np.mean([r.ort_greedy_gap_pct for r in rows])),
            "ORT_mb guided": float(np.mean([r.ort_guided_gap_pct for r in rows])),
        },
        "rows": [r.model_dump() for r in rows],
    }  # fmt: skip

    def render(p: dict[str, Any]) -> None:
        t = Table(title=(f"optimality gap vs exact optimum ({p['config']['n_robots']} robots, "
                         f"{p['config']['n_tasks']} tasks, seed {p['seed']})"))  # fmt: skip
        for col in ("instance", "optimum $", "MB gap %", "ORT greedy gap %", "ORT guided gap %"):
            t.add_column(col, justify="right")
        for r in p["rows"]:
            t.add_row(str(r["instance"]), f"{r['optimum']:.2f}", f"{r['mb_gap_pct']:.1f}",
                      f"{r['ort_greedy_gap_pct']:.1f}", f"{r['ort_guided_gap_pct']:.1f}")  # fmt: skip
        g = p["mean_gap_pct"]
        t.add_row("mean", "", f"{g['MB']:.1f}", f"{g['ORT_mb greedy']:.1f}",
                  f"{g['ORT_mb guided']:.1f}", style="bold")  # fmt: skip
        console.print(t)
        console.print(f"reproduce: {p['command']}")

    emit(payload, as_json, render=render)


def _scaling(seed: int, full: bool, as_json: bool, cmd: str) -> None:
    from mob.simulation.allocation.scaling import FULL_SIZES, ScalingConfig, run_scaling

    cfg = ScalingConfig(seed=seed, sizes=FULL_SIZES) if full else ScalingConfig(seed=seed)
    with _bar("scaling", seed, as_json) as update:
        rows = run_scaling(cfg, progress=update)
    payload = {"experiment": "scaling", "seed": seed, "command": cmd,
               "rows": [r.model_dump() for r in rows]}  # fmt: skip

    def render(p: dict[str, Any]) -> None:
        t = Table(title=f"scaling: MB sequential auctions vs ORT_mb batch (seed {p['seed']})")
        for col in ("robots", "tasks", "MB cost $", "ORT cost $", "MB / ORT", "MB ms/task",
                    "ORT ms/task", "max tasks/robot MB", "ORT"):  # fmt: skip
            t.add_column(col, justify="right")
        for r in p["rows"]:
            t.add_row(str(r["n_robots"]), str(r["n_tasks"]), f"{r['mb_cost']:.1f}",
                      f"{r['ort_cost']:.1f}", f"{r['mb_over_ort']:.3f}",
                      f"{r['mb_ms_per_task']:.2f}", f"{r['ort_ms_per_task']:.2f}",
                      str(r["max_tasks_per_robot_mb"]), str(r["max_tasks_per_robot_ort"]))  # fmt: skip
        console.print(t)
        console.print(f"reproduce: {p['command']}")

    emit(payload, as_json, render=render)


def allocation(
    experiment: str = typer.Option(
        "mapping",
        "--experiment",
        help="mapping (4.5.2) | heterogeneous (4.5.3) | optimality | scaling.",
    ),
    scenarios: int = typer.Option(
        0, "--scenarios", min=0, help="Scenarios (subsets / task files / instances); 0 = default."
    ),
    runs: int = typer.Option(
        0, "--runs", min=0, help="Runs per scenario and approach; 0 = default."
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of scenarios, noise and terrain."),
    full: bool = typer.Option(
        False, "--full", help="The thesis protocol at its size (heterogeneous: 120 x 10 runs)."
    ),
    approaches: str = typer.Option(
        "MB,ORT_euc,ORT_mb,Random,MB+",
        "--approaches",
        help="Heterogeneous: comma-separated approaches (MB+ = ours, see docs/allocation.md).",
    ),
    robots: int | None = typer.Option(
        None, "--robots", min=1, max=9, help="Heterogeneous: Table 4.7 robots (default: protocol)."
    ),
    protocol: str = typer.Option(
        "thesis",
        "--protocol",
        help="Heterogeneous: thesis (6 robots, exploration + imaging) | extended (9, + processing).",
    ),
    ct_unit: str = typer.Option(
        "s", "--ct-unit", help="Heterogeneous: unit of Table 4.7's C_T, s ($/s) or h ($/h)."
    ),
    ort: str = typer.Option(
        "replan", "--ort", help="Heterogeneous: ORT re-plans at every arrival | static plan."
    ),
    chain: bool = typer.Option(
        False, "--chain", help="Heterogeneous: run every auction through the Template contract too."
    ),
    mb_queue: bool = typer.Option(
        False, "--mb-queue", help="Heterogeneous variant: busy MB robots bid from their queue end."
    ),
    out: Path = typer.Option(
        Path("out/allocation"), "--out", file_okay=False, help="Directory for CSV/PNG."
    ),
    executor: str = ExecutorOpt,
    workers: int | None = WorkersOpt,
    scheduler: str | None = SchedulerOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Make-or-buy vs random vs centralised OR-Tools allocation (thesis 4.5.2, 4.5.3, Table 4.8)."""
    with cli_errors():
        spec = executor_spec(executor, workers, scheduler)
        if experiment not in EXPERIMENTS:
            fail(f"--experiment must be one of {', '.join(EXPERIMENTS)} (got {experiment!r})")
        if chain and experiment != "heterogeneous":
            fail("--chain applies to --experiment heterogeneous only")
        if chain and mb_queue:
            fail("--chain replays the thesis's MB (busy robots decline); drop --mb-queue")
        parts = [f"mob sim allocation --experiment {experiment} --seed {seed}"]
        if scenarios:
            parts.append(f"--scenarios {scenarios}")
        if runs:
            parts.append(f"--runs {runs}")
        if full:
            parts.append("--full")
        if chain:
            parts.append("--chain")
        if protocol not in ("thesis", "extended"):
            fail(f"--protocol must be thesis or extended (got {protocol!r})")
        if ct_unit not in ("s", "h"):
            fail(f"--ct-unit must be s or h (got {ct_unit!r})")
        if ort not in ("replan", "static"):
            fail(f"--ort must be replan or static (got {ort!r})")
        if chain:
            approaches = "MB"
        if mb_queue:
            parts.append("--mb-queue")
        if experiment == "heterogeneous":
            if protocol != "thesis":
                parts.append(f"--protocol {protocol}")
            if ct_unit != "s":
                parts.append(f"--ct-unit {ct_unit}")
            if ort != "replan":
                parts.append(f"--ort {ort}")
            if robots is not None:
                parts.append(f"--robots {robots}")
            if approaches != "MB,ORT_euc,ORT_mb,Random,MB+" and not chain:
                parts.append(f"--approaches {approaches}")
        cmd = " ".join(parts)
        if experiment == "mapping":
            _mapping(scenarios or 12, runs or 2, seed, full, out, as_json, cmd, spec)
        elif experiment == "heterogeneous":
            _heterogeneous(scenarios or (2 if chain else 3), runs or (1 if chain else 2), seed,
                           full, out, as_json, approaches, robots, cmd, chain,
                           mb_queue, protocol, ct_unit, ort, spec)  # fmt: skip
        elif experiment == "optimality":
            _optimality(scenarios or 6, seed, full, as_json, cmd)
        else:
            _scaling(seed, full, as_json, cmd)
