"""`mob demo`: the main job, end to end on the embedded defaults."""

from __future__ import annotations

from pathlib import Path

import typer

from scripts.common import JsonOpt, cli_errors, console, emit, err_console


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(
        data_dir: Path | None = typer.Option(
            None, "--data-dir", help="Where the demo's localnet lives (default $MOB_HOME/demo)."
        ),
        as_json: bool = JsonOpt,
    ) -> None:
        """Run the end-to-end demo: localnet up, accounts funded, a payment, an app, node down."""
        from localnet.demo import run_foundation_demo
        from localnet.settings import mob_home

        out = err_console if as_json else console
        with cli_errors():
            result = run_foundation_demo(
                data_dir or mob_home() / "demo" / "localnet", lambda m: out.print(f"[cyan]•[/] {m}")
            )
        if as_json:
            emit(result, True)
            return
        from rich.table import Table

        t = Table(title="confirmed rounds")
        t.add_column("step")
        t.add_column("round", justify="right")
        for k, v in result["rounds"].items():
            t.add_row(k, str(v))
        console.print(t)
        b = Table(title="balances (µAlgo)")
        b.add_column("account")
        b.add_column("µAlgo", justify="right")
        for k, v in result["balances_microalgo"].items():
            b.add_row(k, f"{v:,}")
        console.print(b)
        s = Table(title=f"app {result['app_id']} global state")
        s.add_column("key")
        s.add_column("value")
        for k, v in result["app_global_state"].items():
            s.add_row(k, str(v))
        console.print(s)
