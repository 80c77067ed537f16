"""`mob contracts ...`: build the PyTeal/Beaker contracts into contracts/build/ (committed)."""

from __future__ import annotations

from pathlib import Path

import typer

from mob.scripts.common import JsonOpt, cli_errors, emit, fail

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
    from mob.contracts.tools import build as builder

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


@app.command()
def audit(
    build_dir: Path | None = typer.Option(
        None,
        "--build-dir",
        exists=True,
        file_okay=False,
        help="Audit this build directory instead of contracts/build/.",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Every ABI method argument of both apps (ARC-4 specs in contracts/build) with its type,
    the on-chain rule enforcing its encoded size (`<arg>_len`, read from the TEAL) and the
    rules bounding its value; exit 1 when an argument has no size check."""
    from rich.table import Table

    from mob.contracts.tools import arg_audit
    from mob.scripts.common import console

    where = build_dir or arg_audit.BUILD_DIR
    missing = [a for a in ("MobTemplate", "MobJob") if not (where / a / "contract.json").is_file()]
    if missing:
        fail(f"--build-dir: no {missing[0]}/contract.json in {where} (a build of both apps)")
    with cli_errors():
        checks = arg_audit.audit(where)
    rep = arg_audit.report(checks)

    def render(_: object) -> None:
        t = Table(title="ABI argument audit (size rule from the committed TEAL)")
        for col in ("app", "method", "argument", "type", "arg #", "size", "size rule", "range"):
            t.add_column(col)
        for c in checks:
            t.add_row(
                c.app,
                c.method,
                c.arg,
                c.type,
                "-" if c.app_arg_index is None else str(c.app_arg_index),
                c.expected_size,
                c.size_rule or "[bold red]UNCHECKED[/]",
                ", ".join(c.range_rules) or "-",
            )
        console.print(t)
        console.print(f"{len(checks)} arguments, {len(rep['unchecked'])} unchecked")  # type: ignore[arg-type]

    emit(rep, as_json, render=render)
    if rep["unchecked"]:
        fail(f"arguments without an on-chain size check: {rep['unchecked']}", code=1)
