"""`mob mesh ...`: Zenoh infrastructure for setups that need a router."""

from __future__ import annotations

import signal
import threading

import typer

from mob.scripts.common import cli_errors, console, fail

app = typer.Typer(
    help="Zenoh mesh: a router session for setups that need one.", no_args_is_help=True
)


@app.command()
def router(
    listen: list[str] = typer.Option(
        ["tcp/127.0.0.1:7447"], "--listen", help="Endpoint to listen on (repeatable)."
    ),
) -> None:
    """Run a Zenoh router (a Python session in router mode) until interrupted."""
    from pydantic import ValidationError

    from mob.robot_client.mesh.transport import MeshConfig, run_router

    try:
        MeshConfig(mode="router", listen=listen)
    except ValidationError as exc:
        fail(f"--listen: {exc.errors()[0]['msg']}")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    console.print(f"zenoh router listening on {', '.join(listen)} (Ctrl-C to stop)")
    with cli_errors():
        run_router(listen, stop)
