"""`mob bench ...`: benchmarks printing tables with ratios against a same-run baseline."""

from __future__ import annotations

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
    seed: int = typer.Option(0, "--seed", help="Seed for notes and keys."),
    as_json: bool = typer.Option(False, "--json", help="Print rows as JSON."),
) -> None:
    """Localnet latency (p50/p95 submit->confirmed) and batching throughput vs the raw evaluator."""
    from rich.table import Table

    from localnet.bench import run_bench
    from scripts.common import console, print_json

    rows = run_bench(samples=samples, senders=senders, duration_s=duration, seed=seed)
    cmd = f"mob bench localnet --samples {samples} --senders {senders} --duration {duration} --seed {seed}"
    if as_json:
        print_json({"seed": seed, "command": cmd, "rows": [r.__dict__ for r in rows]})
        return
    table = Table(title=f"localnet benchmark (seed {seed})")
    for col in ("case", "n", "p50 ms", "p95 ms", "tx/s", "x raw p50", "goal"):
        table.add_column(col, justify="left" if col in ("case", "goal") else "right")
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
    console.print(f"reproduce: {cmd}")
