"""`mob sim` commands (thin layer; logic lives in the packages)."""

from __future__ import annotations

import typer

app = typer.Typer(help="sim commands.", no_args_is_help=True)
