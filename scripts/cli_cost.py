"""`mob cost`: price one task for one robot, printing every term of the cost model."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Attach the `cost` command to the main app."""
