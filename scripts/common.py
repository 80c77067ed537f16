"""Shared CLI plumbing: JSON/rich output and turning package errors into clean exits."""

from __future__ import annotations

import json
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

import typer
from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperGroup

# Piped or logged output (CI, `make demo | tee`) gets no terminal width; rich would then wrap
# every table at 80 columns and elide the H3 cells and addresses that matter. COLUMNS wins.
_WIDTH = None if os.environ.get("COLUMNS") else 160
console = Console(width=_WIDTH if not sys.stdout.isatty() else None)
# soft wrap: an error stays one line however long (a script reads it with `head -1`)
err_console = Console(
    stderr=True, width=_WIDTH if not sys.stderr.isatty() else None, soft_wrap=True
)

JsonOpt = typer.Option(False, "--json", help="Print machine-readable JSON instead of tables.")


def _jsonable(data: Any) -> Any:
    if isinstance(data, BaseModel):
        return _jsonable(data.model_dump(mode="json"))
    if isinstance(data, dict):
        return {str(k): _jsonable(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_jsonable(v) for v in data]
    if isinstance(data, float) and not math.isfinite(data):
        return None  # JSON has no NaN or Infinity (a never-reconnected robot's time: null)
    return data


def print_json(data: Any) -> None:
    """Print `data` as valid JSON on stdout (pydantic models dumped in JSON mode; NaN and
    infinities as null)."""
    text = json.dumps(_jsonable(data), indent=2, sort_keys=False, default=str, allow_nan=False)
    sys.stdout.write(text + "\n")


def print_kv(title: str, data: dict[str, Any]) -> None:
    """Print a two-column key/value table."""
    table = Table(title=title, show_header=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    for k, v in data.items():
        table.add_row(str(k), str(v))
    console.print(table)


def emit(
    data: Any, as_json: bool, title: str = "", render: Callable[[Any], None] | None = None
) -> None:
    """Print `data` as JSON when asked, else with `render` or as a key/value table."""
    if as_json:
        print_json(data)
    elif render is not None:
        render(data)
    else:
        plain = _jsonable(data)
        if isinstance(plain, dict):
            print_kv(title, plain)
        else:
            console.print(plain)


class OneLineErrors(TyperGroup):
    """The root command: a usage error (an unknown option, a value out of its range, a
    missing argument) is one line on stderr with exit code 2, like every other bad input,
    instead of the framework's boxed usage text."""

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        from typer._click.exceptions import ClickException

        run = partial(super().main, args, prog_name, complete_var, **extra)
        if not standalone_mode:
            return run(standalone_mode=False)
        try:
            rv = run(standalone_mode=False)
        except ClickException as exc:
            if not exc.format_message():  # bare `mob` / `mob grid`: the help was the answer
                sys.exit(exc.exit_code)
            ctx = getattr(exc, "ctx", None)
            where = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
            err_console.print(f"[bold red]error:[/] {escape(exc.format_message())}{where}")
            sys.exit(exc.exit_code)
        except typer.Abort:
            err_console.print("aborted")
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


def fail(message: str, code: int = 2) -> None:
    """Print an error on stderr and exit with `code` (2: bad input or refused action)."""
    err_console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def _flag_for(field: str) -> str | None:
    """The running command's flag that sets the model field `field` (`time_scale` ->
    `--time-scale`, `bid_window_s` -> `--bid-window`), so an error names what the user typed."""
    # typer vendors its own click (the `click` package is another copy): its context stack
    from typer._click.globals import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is None:
        return None
    params = {p.name: p for p in ctx.command.params}
    for name in (field, *(field.removesuffix(s) for s in ("_s", "_microalgo", "_algo", "_m"))):
        p = params.get(name)
        if p is None:
            continue
        opts = [o for o in getattr(p, "opts", []) if o.startswith("--")]
        if getattr(p, "param_type_name", "") == "option" and opts:
            return max(opts, key=len)  # the long form
        return str(getattr(p, "human_readable_name", name)).upper()
    return None


@contextmanager
def cli_errors() -> Iterator[None]:
    """Turn the project's errors and validation errors into one clear line and exit code 2;
    a service fault the command could not ride out (unreachable at start, disk full, corrupt
    journal: the failure policy) into one line and exit code 3."""
    from mob.core.errors import MobError  # every package's error tree hangs from it
    from mob.robot_client.health.failure_policy import EXIT_UNHEALABLE, Unhealable, classify

    try:
        yield
    except Unhealable as exc:
        fail(str(exc), EXIT_UNHEALABLE)
    except ValidationError as exc:
        parts = []
        for e in exc.errors():
            loc = ".".join(str(p) for p in e["loc"]) or "input"
            flag = _flag_for(str(e["loc"][0])) if e["loc"] else None
            parts.append(f"{flag or loc}: {e['msg']}")
        fail("invalid input: " + "; ".join(parts))
    except MobError as exc:
        fault = classify(exc)
        fail(str(exc), 2 if fault is None else EXIT_UNHEALABLE)
    except Exception as exc:
        fault = classify(exc)
        if fault is None:
            raise  # a bug: the traceback is the report
        where = f"{fault.service} unavailable: " if fault.service else ""
        fail(where + fault.reason, EXIT_UNHEALABLE)


def setup_logging(verbose: int) -> None:
    level = logging.WARNING - 10 * verbose
    logging.basicConfig(
        level=max(level, logging.DEBUG), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )


def make_table(
    title: str, columns: tuple[str, ...] | list[str], left: tuple[str, ...] = ()
) -> Table:
    """A rich table whose `left` columns are left-aligned and every other one right-aligned."""
    t = Table(title=title)
    for col in columns:
        t.add_column(col, justify="left" if col in left else "right")
    return t


# -- the market a command works on, and who signs -----------------------------------------
def client_signer(key: Path | None) -> Any:
    """--key FILE, else $MOB_KEY_FILE, else (embedded localnet only) its dispenser."""
    from mob.contracts.clients.deploy import signer_from_key
    from mob.contracts.errors import ConfigError
    from mob.core.keys import KEY_FILE_ENV

    try:
        signer = signer_from_key(key)
    except ConfigError as exc:
        fail(f"--key: {str(exc).removeprefix('key: ')}")
    if key is None and not os.environ.get(KEY_FILE_ENV):
        # never spend from an account the user did not name without saying so
        err_console.print(
            f"no --key: the embedded localnet's dispenser {signer.address} pays "
            f"(pass --key FILE or set {KEY_FILE_ENV} to pay from your own account)"
        )
    return signer


def deployed_market(app_id: int | None) -> tuple[Any, int]:
    """(algod client, Template app id): --app-id, else the deployment recorded for this chain."""
    from mob.localnet.settings import algod_client

    algod = algod_client()
    if app_id is None:
        from mob.contracts.clients.deploy import deployed_app_id

        app_id = deployed_app_id(algod)
    return algod, app_id
