"""`mob localnet ...`: run the embedded Algorand localnet."""

from __future__ import annotations

import typer

app = typer.Typer(help="Embedded Algorand localnet (algod v2 REST over go-algorand).", no_args_is_help=True)
