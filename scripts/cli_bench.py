"""`mob bench ...`: benchmarks printing tables with ratios against a same-run baseline."""

from __future__ import annotations

import typer

app = typer.Typer(help="Benchmarks (tables with ratios against a baseline measured in the same run).", no_args_is_help=True)
