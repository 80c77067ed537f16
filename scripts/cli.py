"""The `mob` console command: one typer app, one sub-module per command group."""

from __future__ import annotations

import typer

from scripts import (
    cli_bench,
    cli_cost,
    cli_grid,
    cli_localnet,
    cli_sim,
)
from scripts.common import setup_logging

app = typer.Typer(
    name="mob",
    help="mob: a decentralised make-or-buy market for lunar robot teams.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"mob {version('mob')}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More logging (-v, -vv)."),
) -> None:
    """mob: a decentralised make-or-buy market for lunar robot teams."""
    setup_logging(verbose)


app.add_typer(cli_localnet.app, name="localnet")
app.add_typer(cli_grid.app, name="grid")
app.add_typer(cli_sim.app, name="sim")
app.add_typer(cli_bench.app, name="bench")
cli_cost.register(app)

if __name__ == "__main__":
    app()
