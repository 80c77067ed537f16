"""The `mob` console command: one typer app, one sub-module per command group."""

from __future__ import annotations

import typer

from mob.scripts import (
    cli_audit,
    cli_bench,
    cli_contracts,
    cli_cost,
    cli_demo,
    cli_deploy,
    cli_grid,
    cli_ipfs,
    cli_localnet,
    cli_map,
    cli_mesh,
    cli_nft,
    cli_order,
    cli_robot,
    cli_sim,
)
from mob.scripts.common import OneLineErrors, setup_logging

app = typer.Typer(
    cls=OneLineErrors,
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
    verbose: int = typer.Option(
        0,
        "--verbose",
        "-v",
        count=True,
        help="More logging (-v, -vv); -v also prints a bug's traceback.",
    ),
) -> None:
    """mob: a decentralised make-or-buy market for lunar robot teams."""
    setup_logging(verbose)


app.add_typer(cli_localnet.app, name="localnet")
app.add_typer(cli_audit.app, name="audit")
app.add_typer(cli_mesh.app, name="mesh")
app.add_typer(cli_ipfs.app, name="ipfs")
app.add_typer(cli_map.app, name="map")
app.add_typer(cli_nft.app, name="nft")
app.add_typer(cli_grid.app, name="grid")
app.add_typer(cli_sim.app, name="sim")
app.add_typer(cli_bench.app, name="bench")
app.add_typer(cli_contracts.app, name="contracts")
app.add_typer(cli_robot.app, name="robot")
app.add_typer(cli_order.app, name="order")
cli_cost.register(app)
cli_demo.register(app)
cli_deploy.register(app)

if __name__ == "__main__":
    app()
