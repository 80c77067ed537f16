"""`mob bench ...`: benchmarks printing tables with ratios against a same-run baseline."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

app = typer.Typer(
    help="Benchmarks (tables with ratios against a baseline measured in the same run).",
    no_args_is_help=True,
)


@app.command("localnet")
def bench_localnet(
    samples: int = typer.Option(30, "--samples", min=3, help="Latency samples per row."),
    senders: int = typer.Option(
        16, "--senders", min=1, help="Concurrent senders in batching mode."
    ),
    duration: float = typer.Option(8.0, "--duration", min=1.0, help="Seconds per throughput run."),
    in_flight: int = typer.Option(
        2048,
        "--in-flight",
        min=0,
        max=4096,
        help="Async rows: pre-signed groups posted at once (0: skip the async rows).",
    ),
    async_txns: int = typer.Option(
        16384, "--async-txns", min=16, max=1_000_000, help="Async rows: transactions per row."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed for notes and keys."),
    as_json: bool = typer.Option(False, "--json", help="Print rows as JSON."),
) -> None:
    """Localnet latency (p50/p95 submit->confirmed) and batching throughput vs the raw evaluator;
    the node's own ceiling with pre-signed groups posted asynchronously, and where its time
    goes (the node's phase sums from /metrics)."""

    from mob.localnet.bench import block_cost_by_txn_counter, run_bench
    from mob.localnet.bench_async import AsyncRun
    from mob.scripts.common import console, make_table, print_json

    counters = block_cost_by_txn_counter()
    runs: list[AsyncRun] = []
    rows = run_bench(
        samples=samples,
        senders=senders,
        duration_s=duration,
        seed=seed,
        in_flight=in_flight,
        async_txns=async_txns,
        async_runs=runs,
    )
    cmd = (
        f"mob bench localnet --samples {samples} --senders {senders} --duration {duration} "
        f"--in-flight {in_flight} --async-txns {async_txns} --seed {seed}"
    )
    if as_json:
        print_json(
            {
                "seed": seed,
                "command": cmd,
                "rows": [r.__dict__ for r in rows],
                "block_cost_by_txn_counter": [{**r.__dict__, "ratio": r.ratio} for r in counters],
                "async": [{**r.__dict__, "phases": [p.__dict__ for p in r.phases]} for r in runs],
            }
        )
        return
    table = make_table(
        f"localnet benchmark (seed {seed})",
        ("case", "n", "p50 ms", "p95 ms", "tx/s", "x raw p50", "goal"),
        left=("case", "goal"),
    )
    for r in rows:
        table.add_row(
            r.name,
            str(r.n),
            f"{r.p50_ms:.1f}",
            f"{r.p95_ms:.1f}",
            f"{r.tx_per_s:.0f}",
            f"{r.ratio_to_raw:.2f}",
            r.goal,
        )
    console.print(table)
    t = make_table(
        "an empty block vs the txn counter: the wheel's binary (creator scan) vs the node's",
        ("txn counter", "wheel ms", "node's ms", "x node's"),
    )
    for c in counters:
        t.add_row(f"{c.txn_counter:,}", f"{c.wheel_ms:.0f}", f"{c.ours_ms:.0f}", f"{c.ratio:.1f}")
    console.print(t)
    for run in runs:
        t = make_table(
            f"where the node's time goes: {run.name} ({run.blocks} blocks, "
            f"{run.txns_per_block:.0f} txns/block, client CPU {run.client_cpu_s:.1f} s of "
            f"{run.wall_s:.1f} s)",
            ("phase", "calls", "total s", "ms per call", "ms per txn"),
            left=("phase",),
        )
        for p in run.phases:
            t.add_row(
                p.phase,
                str(p.count),
                f"{p.seconds:.2f}",
                f"{p.ms_per_call:.2f}",
                f"{p.ms_per_txn:.3f}",
            )
        console.print(t)
    console.print(f"reproduce: {cmd}")


@app.command("sim")
def bench_sim(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of terrain, scenario and fleet."),
    max_robots: int = typer.Option(1000, "--max-robots", min=4, help="Largest fleet to time."),
    experiment: bool = typer.Option(
        True,
        "--experiment/--no-experiment",
        help="Also time a Table 6.6 subset serially and on the pool, and extrapolate --full.",
    ),
    workers: int | None = typer.Option(
        None, "--workers", help="Pool size of the experiment timing, >= 1 (default: every core)."
    ),
    full_run: bool = typer.Option(
        False,
        "--full-run",
        help="Time the whole of Table 6.6 (mob sim connectivity --full, no cache; about 5 min "
        "on 2 cores) instead of extrapolating it from the subset.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print rows as JSON."),
) -> None:
    """Simulation core steps/s vs a naive baseline and vs the plain-Python step, every
    approach's run compiled vs plain Python, scaling to 1000 robots, where a run's time goes,
    the executor speed-up and the full Table 6.6 time (extrapolated, or timed: --full-run)."""
    import os

    from mob.scripts.common import console, fail, make_table, print_json
    from mob.simulation.bench import run_bench

    if workers is not None and workers < 1:
        fail(f"--workers must be >= 1 (got {workers})")

    report = run_bench(
        seed=seed, max_robots=max_robots, experiment=experiment, workers=workers,
        full_run=full_run,
    )  # fmt: skip
    cmd = f"mob bench sim --seed {seed} --max-robots {max_robots}"
    if not experiment:
        cmd += " --no-experiment"
    if full_run:
        cmd += " --full-run"
    if workers is not None:
        cmd += f" --workers {workers}"
    if as_json:
        print_json({"command": cmd, **report.model_dump()})
        return
    table = make_table(
        f"simulation core, 600 s at 10 Hz (seed {seed}; target >= 1000x real time)",
        (
            "case",
            "steps",
            "wall s",
            "cpu s",
            "us/step",
            "steps/s",
            "x real time",
            "x real (cpu)",
            "x baseline",
            "x Python",
        ),
        left=("case",),
    )
    for r in report.core:
        ratio = "" if r.ratio_vs_baseline is None else f"{r.ratio_vs_baseline:.1f}"
        vs_py = "" if r.ratio_vs_python is None else f"{r.ratio_vs_python:.1f}"
        table.add_row(
            r.case,
            str(r.steps),
            f"{r.seconds:.2f}",
            f"{r.cpu_seconds:.2f}",
            f"{r.us_per_step:.0f}",
            f"{r.steps / r.seconds:.0f}",
            f"{r.realtime_factor:.0f}",
            f"{r.realtime_factor_cpu:.0f}",
            ratio,
            vs_py,
        )
    console.print(table)
    scale = make_table(
        "time per step vs fleet size (10 Hz; k-d tree above 48 nodes)",
        ("robots", "pairs checked", "links up", "ms/step", "x real time"),
        left=(),
    )
    for s in report.scaling:
        scale.add_row(
            str(s.robots),
            f"{s.pairs_checked:.0f}",
            f"{s.links_up:.0f}",
            f"{s.ms_per_step:.2f}",
            f"{s.realtime_factor_10hz:.1f}",
        )
    console.print(scale)
    if report.split:
        split = make_table(
            "where one experiment run goes (cProfile, one scenario x 5 approaches; nested)",
            ("part", "s per run (profiled)", "share", "note"),
            left=("part", "note"),
        )
        for p in report.split:
            split.add_row(p.part, f"{p.seconds_per_run:.3f}", f"{p.share * 100:.0f} %", p.note)
        console.print(split)
    if report.experiment:
        ex = make_table(
            "Table 6.6 subset (2 scenarios x 2 runs x 5 approaches x 2 terrain levels), same run",
            ("executor", "runs", "wall s", "s per run", "cpu s", "cpu s per run", "x serial",
             "identical to serial"),
            left=("executor",),
        )  # fmt: skip
        for e in report.experiment:
            ex.add_row(e.executor, str(e.runs), f"{e.seconds:.1f}", f"{e.seconds_per_run:.3f}",
                       f"{e.cpu_seconds:.1f}", f"{e.cpu_seconds / e.runs:.3f}",
                       f"{e.speedup_vs_serial:.2f}", "yes" if e.identical_to_serial else "NO")  # fmt: skip
        console.print(ex)
    if report.full_run is not None:
        f = report.full_run
        label = (
            f"extrapolated from {f.measured_runs} measured runs"
            if f.extrapolated
            else "timed: the whole run"
        )
        console.print(
            f"full Table 6.6 ({f.runs} runs) on the pool: {f.seconds / 60:.1f} min at this run's"
            f" wall-clock pace, {f.seconds_idle / 60:.1f} min on {f.cores} idle cores (CPU per"
            f" run / cores) ({label}); target < 10 min; reproduce: {f.command}"
        )
    console.print(
        f"load average (1 min) at start: {report.load_average_1m:.2f} on {os.cpu_count()} cores"
    )
    console.print(f"reproduce: {cmd}")


@app.command("pricing")
def bench_pricing(
    robots: int = typer.Option(1000, "--robots", min=1, help="Robots (rows)."),
    tasks: int = typer.Option(10_000, "--tasks", min=1, help="Tasks (columns)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of positions and task kinds."),
    repeats: int = typer.Option(7, "--repeats", min=1, help="Timed repeats per row (best kept)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Vectorised price matrix (target: 1000 x 10 000 under 50 ms) vs scalar and naive numpy."""
    from rich.progress import Progress

    from mob.robot_client.tools.pricing_bench import run_pricing_bench
    from mob.scripts.common import console, err_console, make_table, print_json

    with Progress(console=err_console, transient=True, disable=as_json) as progress:
        bar = progress.add_task("pricing", total=9)

        def step(msg: str) -> None:
            progress.update(bar, advance=1, description=msg)

        report = run_pricing_bench(robots, tasks, seed, repeats, progress=step)
    if as_json:
        print_json(report)
        return
    table = make_table(
        f"price matrix {robots} robots x {tasks} tasks (seed {seed})",
        ("variant", "best ms", "median ms", "x naive numpy", "note"),
        left=("variant", "note"),
    )
    for r in report.rows:
        table.add_row(
            r.name, f"{r.best_ms:.1f}", f"{r.median_ms:.1f}", f"{r.speedup_vs_naive:.2f}", r.note
        )
    console.print(table)
    console.print(
        f"distance matrix (not in the rows): {report.distance_matrix_ms:.1f} ms; "
        f"exact == scalar: {report.exact_equals_scalar}; fast vs exact max price diff: "
        f"{report.fast_max_price_diff_microalgo} µAlgo; target < {report.target_ms:.0f} ms "
        f"({report.target_row}): {'met' if report.target_met else 'NOT met'}"
    )
    lb, la = report.load_avg_1min
    console.print(f"machine load average (1 min) before/after: {lb:.2f}/{la:.2f}")
    console.print(f"reproduce: {report.command}")


@app.command("ipfs")
def bench_ipfs(
    samples: int = typer.Option(10, "--samples", min=2, help="Maps per size."),
    sizes: str = typer.Option("10 KB,1 MB,10 MB", "--sizes", help="Comma-separated subset."),
    seed: int = typer.Option(0, "--seed", help="Seed of the synthetic maps."),
    with_engines: bool = typer.Option(
        False, "--engines", help="Also compare the two IPFS engines (start-up, add/cat, RSS)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print rows as JSON."),
) -> None:
    """Map NFT publish + mint and fetch + verify p50/p95 vs the thesis's 8.7 s (Pinata+PureStake)."""
    from rich.progress import Progress

    from mob.robot_client.tools.ipfs_bench import SIZES, THESIS_PUBLISH_MINT_S, engines, run_bench
    from mob.scripts.common import console, err_console, fail, make_table, print_json

    chosen = [s.strip() for s in sizes.split(",") if s.strip()]
    for s in chosen:
        if s not in SIZES:
            fail(f"--sizes: {s!r} is not one of {', '.join(SIZES)}")
    cmd = f"mob bench ipfs --samples {samples} --sizes '{sizes}' --seed {seed}" + (
        " --engines" if with_engines else ""
    )
    with Progress(console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("starting nodes", total=None)
        rows = run_bench(
            samples=samples,
            seed=seed,
            sizes=chosen,
            progress=lambda m: bar.update(task, description=m),
        )
        eng = engines() if with_engines else []
    if as_json:
        print_json(
            {"seed": seed, "command": cmd, "rows": [r.__dict__ for r in rows], "engines": eng}
        )
        return
    table = make_table(
        f"map NFT publish + mint / fetch + verify (seed {seed})",
        (
            "map",
            "n",
            "publish+mint p50 s",
            "p95 s",
            "fetch+verify p50 s",
            "p95 s",
            "bare add p50 s",
            "x thesis 8.7 s",
            "x bare add",
            "goal",
        ),
        left=("map", "goal"),
    )
    for r in rows:
        table.add_row(
            r.size,
            str(r.n),
            f"{r.publish_p50_s:.3f}",
            f"{r.publish_p95_s:.3f}",
            f"{r.verify_p50_s:.3f}",
            f"{r.verify_p95_s:.3f}",
            f"{r.add_baseline_p50_s:.3f}",
            f"{r.x_thesis:.1f}",
            f"{r.x_baseline:.1f}",
            r.goal,
        )
    console.print(table)
    if eng:
        et = make_table(
            "IPFS engines (add / cat seconds, CIDv0 defaults)",
            ("engine", "start s", "1 KB", "1 MB", "10 MB", "RSS MB"),
            left=("engine", "start s", "1 KB", "1 MB", "10 MB", "RSS MB"),
        )
        for e in eng:
            cells = [
                f"{e[k][0]:.3f} / {e[k][1]:.3f}" if k in e else "-"  # type: ignore[index]
                for k in ("1 KB", "1 MB", "10 MB")
            ]
            et.add_row(
                str(e["engine"]), f"{e.get('start_s', 0):.2f}", *cells, f"{e.get('rss_mb', 0):.0f}"
            )
        console.print(et)
    console.print(
        f"reference: thesis median {THESIS_PUBLISH_MINT_S} s (Pinata upload + PureStake mint)"
    )
    console.print(f"reproduce: {cmd}")


@app.command("contracts")
def bench_contracts(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of prices and cells."),
    bids: int = typer.Option(
        10, "--bids", min=2, max=200, help="Bids in the full lifecycle (2+: one is outbid)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Per market flow: txns, fees, MBR locked, wall time (goal: lifecycle with 10 bids < 5 s)."""
    from rich.progress import Progress

    from mob.contracts.tools.bench import bench_embedded
    from mob.scripts.common import console, err_console, make_table, print_json

    with Progress(console=err_console, transient=True, disable=as_json) as progress:
        progress.add_task(f"contract flows on a fresh localnet (seed {seed})", total=None)
        report = bench_embedded(seed=seed, bids=bids)
    cmd = f"mob bench contracts --seed {seed} --bids {bids}"
    if as_json:
        print_json({"command": cmd, **report.model_dump()})
        return
    table = make_table(
        f"contract flows on the embedded localnet (seed {seed})",
        (
            "flow",
            "groups",
            "txns",
            "fees µAlgo",
            "MBR locked µAlgo",
            "opcodes",
            "wall s",
            "x baseline",
        ),
        left=("flow",),
    )
    for f in report.flows:
        table.add_row(
            f.flow,
            str(f.groups),
            str(f.txns),
            str(f.fees),
            str(f.mbr_locked),
            "n/a" if f.opcode_budget is None else str(f.opcode_budget),
            f"{f.wall_s:.3f}",
            f"{f.ratio:.1f}",
        )
    console.print(table)
    met = "met" if report.lifecycle_s < report.lifecycle_goal_s else "NOT met"
    console.print(
        f"baseline: one payment round trip {report.baseline_s * 1000:.0f} ms; full lifecycle "
        f"{report.lifecycle_s:.2f} s (goal < {report.lifecycle_goal_s:.0f} s: {met})"
    )
    console.print(f"reproduce: {cmd}")


@app.command("allocation")
def bench_allocation(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of scenarios and instances."),
    scenarios: int = typer.Option(3, "--scenarios", min=1, help="4.5.3 task files to time."),
    full: bool = typer.Option(False, "--full", help="Scaling up to 200 robots x 400 tasks."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Allocation decision time per approach (vs Random) and per task up to hundreds of robots."""
    from rich.progress import Progress

    from mob.scripts.common import console, err_console, make_table, print_json
    from mob.simulation.allocation.bench import FULL_SIZES, QUICK_SIZES, run_bench

    sizes = FULL_SIZES if full else QUICK_SIZES
    with Progress(console=err_console, transient=True, disable=as_json) as bar:
        bar.add_task(f"allocation bench (seed {seed})", total=None)
        report = run_bench(seed=seed, scenarios=scenarios, sizes=sizes)
    if full:
        report = report.model_copy(update={"command": report.command + " --full"})
    if as_json:
        print_json(report)
        return
    t = make_table(
        f"decision time per allocation call, 4.5.3 size (seed {seed})",
        ("approach", "calls", "p50 ms", "p95 ms", "x Random p50", "run x real time"),
        left=("approach",),
    )
    for r in report.decision:
        t.add_row(r.approach, str(r.calls), f"{r.ms_p50:.2f}", f"{r.ms_p95:.2f}",
                  f"{r.x_random:.1f}", f"{r.realtime_factor:.0f}")  # fmt: skip
    console.print(t)
    s = make_table(
        "decision time per task vs market size (baseline: greedy cost argmin)",
        ("robots", "tasks", "greedy ms", "MB ms", "ORT_mb ms", "MB x greedy", "ORT x greedy",
         "MB cost / ORT cost"),
    )  # fmt: skip
    for sr in report.scaling:
        s.add_row(str(sr.n_robots), str(sr.n_tasks), f"{sr.greedy_ms_per_task:.2f}",
                  f"{sr.mb_ms_per_task:.2f}", f"{sr.ort_ms_per_task:.2f}",
                  f"{sr.mb_x_greedy:.1f}", f"{sr.ort_x_greedy:.1f}",
                  f"{sr.mb_cost_over_ort:.3f}")  # fmt: skip
    console.print(s)
    console.print(f"reproduce: {report.command}")


@app.command("market")
def bench_market(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of message contents and notes."),
    messages: int = typer.Option(300, "--messages", min=10, help="Messages per mesh row."),
    payments: int = typer.Option(30, "--payments", min=3, help="Payments per journal row."),
    robots: int | None = typer.Option(
        None,
        "--robots",
        min=1,
        max=1000,
        help="The market at scale instead: N robot agents (one `mob robot fleet` process), "
        "--jobs M concurrent orders from --clients K clients, after a 10/10/2 baseline row.",
    ),
    jobs: int = typer.Option(10, "--jobs", min=1, max=1000, help="With --robots: orders."),
    clients: int = typer.Option(2, "--clients", min=1, max=100, help="With --robots: clients."),
    baseline: bool = typer.Option(
        True, "--baseline/--no-baseline", help="With --robots: the 10/10/2 row first."
    ),
    shared_reads: bool = typer.Option(
        True,
        "--shared-reads/--no-shared-reads",
        help="With --robots: the fleet's agents share each round's reads (one cached client), "
        "and so do each client's orders (one per client); --no-shared-reads sends every read "
        "to the node, for comparison.",
    ),
    shared_mesh: bool = typer.Option(
        True,
        "--shared-mesh/--no-shared-mesh",
        help="With --robots: the fleet's agents share one Zenoh session to the router (each "
        "keeps its own key and subscriptions); --no-shared-mesh opens one per agent.",
    ),
    poll_s: float = typer.Option(
        1.0, "--poll-s", min=0.05, max=30.0, help="With --robots: each agent's poll period, s."
    ),
    bid_window_s: int = typer.Option(
        20, "--bid-window-s", min=3, max=3600, help="With --robots: each order's bid window, s."
    ),
    request_window: int = typer.Option(
        34,
        "--request-window",
        min=6,
        max=34,
        help="With --robots: job ids each request references (above 6, on calls to the "
        "client's box-reference carrier app); each client keeps at most this / --clients "
        "requests in flight, so that together they stay within it.",
    ),
    stagger_s: float = typer.Option(
        0.2,
        "--stagger-s",
        min=0.0,
        max=60.0,
        help="With --robots: s between one order and the next.",
    ),
    service_radius_m: float | None = typer.Option(
        None,
        "--service-radius-m",
        min=0.1,
        max=100_000.0,
        help="With --robots: every robot's operating area, m (robots decline, unpriced, the "
        "jobs beyond it); default the smallest radius that leaves each job --min-in-range "
        "robots able to do it.",
    ),
    min_in_range: int = typer.Option(
        3,
        "--min-in-range",
        min=1,
        max=1000,
        help="With --robots and the automatic radius: robots able to do each job within it "
        "(3: about 7 on average at 100 robots, near the thesis's 6-robot auctions).",
    ),
    capacity: int = typer.Option(
        2,
        "--capacity",
        min=1,
        max=100,
        help="With --robots: each robot's auctions led + jobs won at once (`mob robot run "
        "--capacity`; a thesis robot does one task).",
    ),
    bidding: str = typer.Option(
        "once",
        "--bidding",
        help="With --robots: once (Algorithm 1: each robot one bid at its price, as `mob "
        "demo`) or descending (thesis 4.3: re-bid one step under the best rival down to the "
        "floor, a price war per job).",
    ),
    contention: str = typer.Option(
        "listen",
        "--contention",
        help="With --robots: listen (each robot announces its bid on the mesh and holds one an "
        "announced rival would make the chain refuse; our variant) or none (the thesis: every "
        "robot bids at once, most of those bids refused).",
    ),
    listen_s: float = typer.Option(
        0.0,
        "--listen-s",
        min=0.0,
        max=30.0,
        help="With --robots and --contention listen: the longest a robot waits between "
        "announcing a bid and sending it (this x price / reserve: cheaper bids go first), so "
        "that a rival's lower bid announced at the same time holds ours (`intent_listen_s`; "
        "0: send right after the announcement).",
    ),
    retry_no_bids: int = typer.Option(
        0,
        "--retry-no-bids",
        min=0,
        max=10,
        help="With --robots: each order requests a job that drew no bid again, up to N times "
        "(`mob order run --retries N --retry-no-bids`; ours). 0: an empty auction ends the "
        "order, as in the thesis.",
    ),
    daemons: int = typer.Option(
        1,
        "--daemons",
        min=0,
        max=100,
        help="With --robots: how many of the robots run as daemon processes of their own "
        "(what `mob robot run` runs) rather than agents of the fleet, so each row reports a "
        "daemon process's CPU and peak RSS (the baseline row: at most its 10).",
    ),
    keep: bool = typer.Option(
        False,
        "--keep",
        help="With --robots: keep every row's directory (ledger, journals, fleet.log), "
        "not only a failing row's.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print rows as JSON."),
) -> None:
    """Cost of the market's safety layers: signed Zenoh messages vs raw puts, journalled vs
    direct payments (each against its baseline measured in the same run). With --robots: the
    whole market at scale (wall time, auctions/s, txns/s, settlement p50/p95, CPU and RSS)."""
    from rich.progress import Progress, SpinnerColumn, TextColumn

    if robots is not None:
        from mob.scripts.common import fail

        if contention not in ("none", "listen"):
            fail(f"--contention: {contention!r} is not one of none, listen")
        tuning = {
            "shared_reads": shared_reads,
            "shared_mesh": shared_mesh,
            "poll_s": poll_s,
            "bid_window_s": bid_window_s,
            "contention": contention,
            "bidding": bidding,
            "stagger_s": stagger_s,
            "request_window": request_window,
            "service_radius_m": service_radius_m,
            "min_in_range": min_in_range,
            "capacity": capacity,
            "listen_s": listen_s,
            "retry_no_bids": retry_no_bids,
            "daemons": daemons,
        }
        _bench_market_scale(robots, jobs, clients, seed, baseline, as_json, tuning, keep)
        return

    from mob.robot_client.tools.market_bench import run_market_bench
    from mob.scripts.common import console, err_console, make_table, print_json

    cmd = f"mob bench market --seed {seed} --messages {messages} --payments {payments}"
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), console=err_console) as bar:
        task = bar.add_task(f"market bench (seed {seed})")
        report = run_market_bench(
            seed, messages, payments, progress=lambda m: bar.update(task, description=m)
        )
    if as_json:
        print_json({"command": cmd, **report.model_dump()})
        return
    table = make_table(
        f"market safety layers (seed {seed})",
        ("case", "n", "p50 ms", "p95 ms", "per s", "x baseline p50", "baseline"),
        left=("case", "baseline"),
    )
    for r in report.rows:
        table.add_row(
            r.case,
            str(r.n),
            f"{r.p50_ms:.3f}",
            f"{r.p95_ms:.3f}",
            f"{r.per_s:.0f}",
            f"{r.ratio:.2f}",
            r.baseline,
        )
    console.print(table)
    console.print(f"reproduce: {cmd}")


def _bench_market_scale(
    robots: int,
    jobs: int,
    clients: int,
    seed: int,
    baseline: bool,
    as_json: bool,
    tuning: dict[str, Any],
    keep: bool = False,
) -> None:
    import shutil
    import tempfile
    from pathlib import Path

    from pydantic import ValidationError

    from mob.robot_client.tools.market_demo import sigterm_as_ctrl_c
    from mob.robot_client.tools.market_scale import ScaleOptions, run_scale_row
    from mob.scripts.common import (
        cli_errors,
        console,
        err_console,
        fail,
        make_table,
        print_json,
        validation_message,
    )

    try:
        rows_opts = [ScaleOptions(robots=robots, jobs=jobs, clients=clients, seed=seed, **tuning)]
    except ValidationError as exc:
        e = exc.errors()[0]
        msg = validation_message(e)
        field = next((f for f in ("clients", "daemons") if msg.startswith(f + ":")), None)
        field = field or ".".join(map(str, e["loc"]))
        fail(f"--{field}: {msg.removeprefix(field + ': ')}")
    if baseline and (robots, jobs, clients) != (10, 10, 2):
        small = {**tuning, "daemons": min(int(tuning.get("daemons", 1)), 10)}
        rows_opts.insert(0, ScaleOptions(robots=10, jobs=10, clients=2, seed=seed, **small))
    cmd = f"mob bench market --robots {robots} --jobs {jobs} --clients {clients} --seed {seed}"
    for k, v in tuning.items():
        if v != ScaleOptions.model_fields[k].default:  # only what differs from the defaults
            flag = k.replace("_", "-")
            cmd += f" --{flag} {v}" if not isinstance(v, bool) else f" --{'' if v else 'no-'}{flag}"
    rows = []
    with cli_errors(), sigterm_as_ctrl_c():  # a SIGTERM stops the row's processes too
        for o in rows_opts:
            root = Path(tempfile.mkdtemp(prefix=f"mob-market-{o.robots}-"))
            label = f"{o.robots} robots / {o.jobs} jobs / {o.clients} clients"

            def say(m: str, lb: str = label) -> None:
                err_console.print(f"[{lb}] {m}", markup=False)

            row = run_scale_row(o, root, say)
            rows.append(row)
            if row.passed and not keep:
                shutil.rmtree(root, ignore_errors=True)  # ledger, journals, logs: ~60 MB a row
            else:
                say(f"kept {root} (ledger, journals, fleet.log)")
    failed = [r for r in rows if not r.passed]
    if as_json:
        print_json(
            {
                "command": cmd,
                "seed": seed,
                "rows": [r.model_dump() for r in rows],
                "marginal_rss_per_agent_mb": _marginal_rss(rows),
            }
        )
        if failed:  # stdout stays one document; the verdict goes to stderr
            err_console.print(f"{len(failed)} row(s) failed: not every job final, the audit "
                              "unbalanced or the fleet exited non-zero")  # fmt: skip
            raise typer.Exit(1)
        return
    cols = ("robots", "jobs", "clients", "settled", "wall s", "auctions/s", "txns", "txns/s",
            "blocks", "p50 s", "p95 s", "audit", "fleet CPU s", "fleet RSS MB", "MB/agent",
            "daemon RSS MB", "localnet CPU s", "reads shared", "eval runs", "refused runs",
            "in range")  # fmt: skip
    t = make_table(f"the market at scale (seed {seed})", cols)
    for r in rows:
        use = {u.role: u for u in r.processes}
        fl, ln = use.get("fleet"), use.get("localnet")
        t.add_row(str(r.robots), str(r.jobs), str(r.clients), _settled(r),
                  f"{r.wall_s:.1f}", f"{r.auctions_per_s:.3f}", str(r.txns), f"{r.txns_per_s:.1f}",
                  str(r.blocks), str(r.p50_settle_s), str(r.p95_settle_s),
                  "balanced" if r.audit_balanced else str(r.audit_balanced),
                  f"{fl.cpu_s:.0f}" if fl else "-", f"{fl.peak_rss_mb:.0f}" if fl else "-",
                  str(r.rss_per_agent_mb), _daemon_rss(r), f"{ln.cpu_s:.0f}" if ln else "-",
                  _shared(r.node_requests, r.read_hits), f"{r.eval_runs} ({r.eval_s:.0f} s)",
                  f"{r.rejected_runs} ({r.rejected_s:.0f} s)", _in_range(r))  # fmt: skip
    console.print(t)
    for r in rows:
        if not r.all_final or r.audit_balanced is False:
            console.print(f"[red]{r.robots} robots: outcomes {r.outcomes}[/]")
        if r.fleet_exit:
            console.print(f"[red]{r.robots} robots: the fleet exited {r.fleet_exit}[/]")
        if any(r.daemon_exits):
            console.print(f"[red]{r.robots} robots: daemon exit codes {r.daemon_exits}[/]")
        if r.rejected_s > 0.5 * r.wall_s:
            console.print(
                f"{r.robots} robots: the localnet's evaluator spent {r.rejected_s:.0f} s of the "
                f"{r.wall_s:.0f} s on {r.rejected_runs} refused blocks (each refused group, a "
                "losing bid mostly, costs one whole evaluator run): that saturates first"
            )
    marginal = _marginal_rss(rows)
    if marginal is not None:
        console.print(
            f"each robot agent beyond the baseline's adds {marginal:.1f} MB to the fleet's peak "
            "RSS (the rows' difference over their difference in agents; goal <= 20 MB)"
        )
    console.print(f"reproduce: {cmd}")
    if failed:
        raise typer.Exit(1)


def _marginal_rss(rows: list[Any]) -> float | None:
    """MB of fleet peak RSS per agent beyond the first row's (the baseline's): what one more
    agent costs, without the interpreter and libraries every fleet pays once."""
    if len(rows) < 2:
        return None

    def peak(r: Any) -> float | None:
        return next((float(u.peak_rss_mb) for u in r.processes if u.role == "fleet"), None)

    m0, m1 = peak(rows[0]), peak(rows[-1])
    n0, n1 = int(rows[0].fleet_agents), int(rows[-1].fleet_agents)
    if m0 is None or m1 is None or n1 <= n0:
        return None
    return round((m1 - m0) / (n1 - n0), 1)


def _daemon_rss(r: Any) -> str:
    """The largest peak RSS of the row's daemon processes (goal <= 100 MB each)."""
    return "-" if r.daemon_peak_rss_mb is None else f"{r.daemon_peak_rss_mb:.0f}"


def _settled(r: Any) -> str:
    """Settled of all jobs; with --retry-no-bids also how many the first request settled and
    how many requests the orders made."""
    if not r.retry_no_bids:
        return f"{r.settled}/{r.jobs}"
    return f"{r.settled}/{r.jobs} ({r.first_attempt_settled} first; {r.requests} requests)"


def _in_range(r: Any) -> str:
    """The robots' service radius and how many able robots each job had within it."""
    if r.service_radius_m is None:
        return "all"
    return f"{r.service_radius_m:.0f} m: {r.in_range_min}+ ({r.in_range_mean:.1f})"


def _shared(requests: int | None, hits: int | None) -> str:
    """Share of the fleet's reads answered without a request to the node."""
    if requests is None or hits is None or requests + hits == 0:
        return "off" if requests is None else "-"
    return f"{100 * hits / (requests + hits):.0f} %"


def _subset(option: str, text: str | None, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """A comma-separated subset of `allowed`, in `allowed`'s order (None: all of them)."""
    from mob.scripts.common import fail

    if text is None:
        return allowed
    chosen = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in chosen if s not in allowed]
    if bad or not chosen:
        fail(f"{option}: {', '.join(bad) or repr(text)} not in {','.join(allowed)}")
    return tuple(a for a in allowed if a in chosen)


@app.command("faults")
def bench_faults(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the cells and placements."),
    components: str | None = typer.Option(
        None, "--components", help="Comma-separated subset of robot,client,localnet,ipfs,router."
    ),
    phases: str | None = typer.Option(
        None,
        "--phases",
        help="Comma-separated subset of bidding,awarded,funded,driving,publishing,delivered,review.",
    ),
    outage_s: float = typer.Option(
        3.0, "--outage-s", min=0.0, max=120.0, help="How long a component is away, s."
    ),
    workers: int = typer.Option(
        3, "--workers", min=1, max=8, help="Cells run side by side (localnet cells run alone)."
    ),
    quick: bool = typer.Option(
        False, "--quick", help="Only the bidding, funded and publishing phases."
    ),
    keep: Path | None = typer.Option(
        None,
        "--keep",
        file_okay=False,
        help="Run in this directory and keep its logs (default: a temp dir).",
    ),
    extras: bool = typer.Option(
        True, "--extras/--no-extras", help="Also a repeat order on a mapped cell, a full disk."
    ),
    markdown: bool = typer.Option(
        False, "--markdown", help="Also print the matrix as a Markdown table (the README's)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Fault-injection matrix: kill each component in each phase of a job, bring it back,
    check the job settles with nothing duplicated and the audit balanced; time to recover."""
    from rich.markup import escape
    from rich.progress import Progress, SpinnerColumn, TextColumn

    from mob.robot_client.tools.fault_matrix import (
        COMPONENTS,
        PHASES,
        MatrixOptions,
        run_fault_matrix,
    )
    from mob.scripts.common import console, err_console, make_table, print_json

    comps = _subset("--components", components, COMPONENTS)
    if quick and phases is not None:
        from mob.scripts.common import fail

        fail("--quick: picks the phases itself; give --phases or --quick")
    chosen = ("bidding", "funded", "publishing") if quick else _subset("--phases", phases, PHASES)
    opts = MatrixOptions(
        seed=seed,
        components=comps,  # type: ignore[arg-type]
        phases=chosen,  # type: ignore[arg-type]
        outage_s=outage_s,
        workers=workers,
        extras=extras,
        root=keep,
        keep=keep is not None,
    )
    err_console.print(f"fault matrix, seed {seed}")
    with Progress(
        SpinnerColumn(), TextColumn("{task.description}"), console=err_console, disable=as_json
    ) as bar:
        task = bar.add_task(f"fault matrix (seed {seed})")

        def say(msg: str) -> None:
            bar.update(task, description=msg)
            if not as_json:
                bar.console.print(msg, markup=False, highlight=False)

        report = run_fault_matrix(opts, progress=say)
    if as_json:
        print_json(report)
    else:
        console.print(fault_table(report))
        beside = [c for c in report.cells if c.component == "extra"]
        if beside:
            et = make_table(
                "beside the matrix", ("cell", "outcome", "job s"), left=("cell", "outcome")
            )
            for c in beside:
                label = escape(c.label)
                et.add_row(c.phase, label if c.ok else f"[red]{label}[/]", f"{c.final_s or 0:.1f}")
            console.print(et)
        for c in report.cells:
            if not c.ok:
                console.print(f"[bold]{c.component} x {c.phase}[/]: {escape(c.label)}")
                if c.excerpt:
                    console.print(c.excerpt, markup=False, highlight=False)
        base = f"{report.baseline_s:.1f} s" if report.baseline_s is not None else "n/a"
        green = sum(c.ok for c in report.cells if c.component != "none")
        total = sum(1 for c in report.cells if c.component != "none")
        console.print(
            f"baseline job (no fault) {base}; {green}/{total} cells green; wall "
            f"{report.wall_s:.0f} s; load average (1 min) at start {report.load_average_1m:.2f}"
        )
        if report.root:
            console.print(f"logs: {report.root}")
        if markdown:
            print(fault_markdown(report))
        console.print(f"reproduce: {report.command}")
    if not report.green:
        raise typer.Exit(1)


def fault_table(report: Any) -> Any:
    """component x phase -> outcome and time to recover (x the baseline job)."""
    from rich.markup import escape

    from mob.scripts.common import make_table

    cells = [c for c in report.cells if c.component not in ("none", "extra")]
    comps = list(dict.fromkeys(c.component for c in cells))
    phases = list(dict.fromkeys(c.phase for c in cells))
    table = make_table(
        f"fault matrix: outcome, time to recover (outage {report.outage_s:g} s, seed "
        f"{report.seed})",
        ("component", *phases),
        left=("component", *phases),
    )
    by = {(c.component, c.phase): c for c in cells}
    for comp in comps:
        row = []
        for p in phases:
            c = by.get((comp, p))
            if c is None:
                row.append("")
            elif c.ok and report.baseline_s:
                row.append(f"{escape(c.label)} (x{c.final_s / report.baseline_s:.1f})")
            else:
                row.append(escape(c.label) if c.ok else f"[red]{escape(c.label)}[/]")
        table.add_row(comp, *row)
    return table


def fault_markdown(report: Any) -> str:
    """The matrix as a Markdown table (what the README shows), then the extra cells."""
    cells = [c for c in report.cells if c.component not in ("none", "extra")]
    phases = list(dict.fromkeys(c.phase for c in cells))
    by = {(c.component, c.phase): c for c in cells}
    out = ["| component | " + " | ".join(phases) + " |", "|---" * (len(phases) + 1) + "|"]
    for comp in dict.fromkeys(c.component for c in cells):
        row = []
        for p in phases:
            c = by.get((comp, p))
            if c is None:
                row.append("")
            elif c.ok:
                ratio = f" (x{c.final_s / report.baseline_s:.1f})" if report.baseline_s else ""
                row.append(f"{c.label}{ratio}")
            else:
                row.append(f"**FAIL** {c.short[5:]}".replace("|", "/"))
        out.append(f"| {comp} | " + " | ".join(row) + " |")
    extras = [c for c in report.cells if c.component == "extra"]
    if extras:
        out += ["", "| extra cell | outcome |", "|---|---|"]
        for c in extras:
            what = c.label if c.ok else f"**FAIL** {c.short[5:]}".replace("|", "/")
            out.append(f"| {c.phase} | {what} |")
    return "\n".join(out)


@app.command("mesh")
def bench_mesh(
    sizes: str = typer.Option(
        "4,8,16", "--sizes", help="Mesh sizes (hosts on a line), comma-separated."
    ),
    load_s: float = typer.Option(
        10.0, "--load-s", min=1.0, max=600.0, help="Seconds of load per size."
    ),
    pings: int = typer.Option(40, "--pings", min=3, max=10000, help="UDP round trips per path."),
    tcp_s: float = typer.Option(
        5.0, "--tcp-s", min=1.0, max=600.0, help="Seconds of TCP per path."
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="ns-3's random seed."),
    ridge: bool = typer.Option(
        True,
        "--ridge/--no-ridge",
        help="Also thesis Table 5.1's rows on the demo's topology: 1 hop in line of sight, "
        "and behind the ridge via a relay.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the rows as JSON."),
) -> None:
    """Emulated mesh: set-up time, ns-3 CPU and real-time lag for 4/8/16 hosts; delay, jitter,
    throughput and Zenoh message delay of one and three hops (and of the demo's relay path)
    against loopback measured in the same run (as root)."""
    from mob.scripts.common import (
        cli_errors,
        console,
        err_console,
        fail,
        make_table,
        print_json,
    )
    from mob.simulation.emulation.bench import run_mesh_bench

    try:
        ns = tuple(int(x) for x in sizes.split(",") if x.strip())
    except ValueError:
        fail("--sizes: comma-separated integers, e.g. 4,8,16")
    if not ns or any(not 2 <= n <= 200 for n in ns):
        fail("--sizes: each size must be between 2 and 200")
    err_console.print(f"mesh bench, seed {seed}")
    with cli_errors():
        res = run_mesh_bench(
            ns, load_s, pings, tcp_s, seed, say=lambda s: err_console.print(s), ridge=ridge
        )
    if as_json:
        print_json(res)
        return
    t = make_table(
        f"emulator cost (seed {seed}; every host pings its neighbour at 10 Hz for {load_s:g} s)",
        ("hosts", "set-up s", "ns-3 CPU %", "lag max ms", "ping delivery"),
    )
    for r in res["sizes"]:
        t.add_row(
            str(r["hosts"]),
            f"{r['setup_s']:.1f}",
            f"{r['ns3_cpu_pct']:.1f}",
            f"{r['lag_max_ms']:.1f}",
            f"{r['ping_delivery']:.3f}",
        )
    console.print(t)
    p = make_table(
        "paths vs loopback (same run)",
        (
            "path",
            "UDP RTT p50 ms",
            "x loopback",
            "jitter ms",
            "TCP Mbit/s",
            "vs loopback",
            "Zenoh ms p50",
            "Zenoh delivery",
        ),
        left=("path",),
    )

    def ms(v: float | None, fmt: str = ".3f") -> str:
        return "-" if v is None else format(v, fmt)

    for r in res["paths"]:
        p.add_row(
            r["path"],
            ms(r["rtt_ms_p50"]),
            ms(r["rtt_x_loopback"], ".1f"),
            ms(r.get("jitter_ms")),
            f"{r['tcp_mbit_s']:.2f}",
            f"{r['tcp_vs_loopback']:.4f}",
            ms(r.get("zenoh_ms_p50")),
            ms(r.get("zenoh_delivery"), ".3f"),
        )
    console.print(p)
    console.print(
        f"reproduce: mob bench mesh --sizes {sizes} --load-s {load_s:g} --pings {pings} "
        f"--tcp-s {tcp_s:g} --seed {seed}" + ("" if ridge else " --no-ridge")
    )
