"""`mob contracts ...`: build the PyTeal/Beaker contracts into contracts/build/ (committed)."""

from __future__ import annotations

import typer

from scripts.common import JsonOpt, cli_errors, emit, fail

app = typer.Typer(
    help="Template and Job smart contracts (PyTeal + Beaker, AVM v8).", no_args_is_help=True
)


@app.command()
def build(
    check: bool = typer.Option(
        False, "--check", help="Write nothing; exit 1 when contracts/build/ is stale."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Write TEAL, bytecode, source maps and ARC-32 app specs to contracts/build/."""
    from contracts import build as builder

    with cli_errors():
        if check:
            stale = builder.stale()
            emit({"stale": stale, "ok": not stale}, as_json, title="contracts build --check")
            if stale:
                fail("contracts/build is stale: run `mob contracts build`", code=1)
            return
        written = builder.write()
    emit(
        {"written": [str(p.relative_to(builder.BUILD_DIR.parent.parent)) for p in written]},
        as_json,
        title="contracts build",
    )
