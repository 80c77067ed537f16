"""`mob grid` commands (thin layer; logic lives in the packages)."""

from __future__ import annotations

import typer

app = typer.Typer(help="grid commands.", no_args_is_help=True)
