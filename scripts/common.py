"""Shared CLI plumbing: JSON/rich output and turning package errors into clean exits."""

from __future__ import annotations

import difflib
import json
import logging
import math
import os
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import partial, wraps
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
    _printed["json"] = True


#: Whether this command already printed its JSON document: a verdict after it (a failed
#: check's exit 1) goes to stderr, so that stdout stays one document.
_printed = {"json": False}


def validation_message(error: Any) -> str:
    """One pydantic error's text, without the "Value error, " it puts before a validator's
    own message."""
    return str(error["msg"]).removeprefix("Value error, ")


def address_book() -> Any:
    """The names this machine knows for addresses: key files and robots under `$MOB_HOME`
    (`core.labels.AddressBook.local`), the deployed Template and the embedded localnet's
    dispenser. Best effort: a missing or odd record only means fewer names."""
    from mob.core.labels import AddressBook

    book = AddressBook.local()
    try:
        from mob.contracts.clients.deploy import load_deployment

        book.add_app(load_deployment().app_id, "Template")
    except Exception:  # no deployment here
        pass
    try:
        from algosdk import account

        from mob.localnet.funding import dispenser_key
        from mob.localnet.settings import AlgodSettings

        if not os.environ.get("ALGOD_SERVER"):
            sk = dispenser_key(AlgodSettings().localnet_dir)
            book.add(str(account.address_from_private_key(sk)), "dispenser")  # type: ignore[no-untyped-call]
    except Exception:  # no embedded localnet here
        pass
    return book


def print_kv(title: str, data: dict[str, Any]) -> None:
    """Print a two-column key/value table: addresses named when this machine knows them,
    epoch times in UTC beside their raw value (`core.labels`)."""
    from mob.core.labels import humanize, is_address

    book = address_book() if any(is_address(v) for v in data.values()) else None
    table = Table(title=title, show_header=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    for k, v in data.items():
        table.add_row(str(k), humanize(str(k), v, book))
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


#: The largest integer any option takes: every amount, round and id on Algorand is a uint64,
#: and nothing the CLI counts comes near 2^63 (the total Algo supply is 10^16 µAlgo).
INT_LIMIT = 2**63 - 1


def _check_number(param: Any, value: Any) -> None:
    """A float option is finite and an integer option within ±INT_LIMIT (click's FLOAT reads
    'nan' and 'inf', its INT any size): one rule for every command, before its body runs."""
    from typer._click.exceptions import BadParameter

    for v in value if isinstance(value, list | tuple) else (value,):
        if isinstance(v, float) and not math.isfinite(v):
            raise BadParameter(f"{v} is not a finite number", param=param)
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > INT_LIMIT:
            raise BadParameter(f"{v} is beyond the 64-bit range (±{INT_LIMIT})", param=param)


_NUMBER = re.compile(r"-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|-inf(inity)?|-nan", re.IGNORECASE)


def _refuse_unknown_options(cmd: Any) -> None:
    """With unknown options read as arguments (for the negative numbers), a typo such as
    `--jsn` would become a value: refuse every dash word that is neither a known option nor a
    number, before click parses."""
    from typer._click.exceptions import NoSuchOption

    parse = cmd.parse_args
    if getattr(parse, "_mob_options_checked", False):
        return

    def parse_args(ctx: Any, args: list[str]) -> Any:
        opts = [p for p in cmd.params if getattr(p, "param_type_name", "") == "option"]
        known = {o for p in opts for o in (*p.opts, *p.secondary_opts)}
        known |= set(ctx.help_option_names)
        valued = {o for p in opts if not (p.is_flag or getattr(p, "count", False)) for o in p.opts}
        skip = False
        for a in args:
            if skip:
                skip = False
                continue
            if a == "--":
                break
            name = a.split("=", 1)[0]
            if name in valued:
                skip = "=" not in a
                continue
            if a.startswith("-") and name not in known and not _NUMBER.fullmatch(a):
                close = difflib.get_close_matches(name, sorted(known))
                raise NoSuchOption(a, possibilities=close, ctx=ctx)
        return parse(ctx, args)

    parse_args._mob_options_checked = True  # type: ignore[attr-defined]
    cmd.parse_args = parse_args


def _guard_numbers(cmd: Any) -> None:
    """Wrap every leaf command's callback in the number rule (new commands included)."""
    subs = getattr(cmd, "commands", None)
    if subs:
        for sub in subs.values():
            _guard_numbers(sub)
        return
    if any(
        getattr(p, "param_type_name", "") == "argument"
        and getattr(getattr(p, "type_descriptor", None), "annotation", None) in (int, float)
        for p in cmd.params
    ):
        # a number argument may be negative (`fund ADDR -5`, `move r1 -5 3`): read `-5` as the
        # argument for the command's own check to refuse or take, not as an unknown option
        cmd.context_settings = {**cmd.context_settings, "ignore_unknown_options": True}
        _refuse_unknown_options(cmd)
    callback = getattr(cmd, "callback", None)
    if callback is None or getattr(callback, "_mob_numbers_checked", False):
        return
    params = {p.name: p for p in cmd.params}

    @wraps(callback)
    def checked(*args: Any, **kwargs: Any) -> Any:
        for name, value in kwargs.items():
            if name in params:
                _check_number(params[name], value)
        return callback(*args, **kwargs)

    checked._mob_numbers_checked = True  # type: ignore[attr-defined]
    cmd.callback = checked


def _json_error(message: str, code: int, field: str | None) -> None:
    """Under --json a failure is a JSON object on stdout, on one line (a script reads stdout)."""
    sys.stdout.write(
        json.dumps(
            {"ok": False, "error": message, "field": field, "exit_code": code},
            ensure_ascii=False,
        )
        + "\n"
    )


def _json_wanted(args: Sequence[str] | None) -> bool:
    from typer._click.globals import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is not None:  # inside a command: its own --json flag decides
        return any(
            c.params.get(p.name) is True
            for c in _chain(ctx)
            for p in c.command.params
            if "--json" in getattr(p, "opts", ())
        )
    argv = list(args) if args is not None else sys.argv[1:]
    return "--json" in argv[: argv.index("--")] if "--" in argv else "--json" in argv


def _chain(ctx: Any) -> Iterator[Any]:
    while ctx is not None:
        yield ctx
        ctx = ctx.parent


def _leading_flag(message: str) -> str | None:
    """The flag an error message starts with (`--reserve: ...`, `--auction must be ...`)."""
    words = message.split(None, 1)
    head = words[0].rstrip(":,") if words else ""
    return head if re.fullmatch(r"--[a-z][a-z0-9-]*", head) else None


class OneLineErrors(TyperGroup):
    """The root command: a usage error (an unknown option, a value out of its range, a
    missing argument) is one line on stderr with exit code 2, like every other bad input,
    instead of the framework's boxed usage text; under --json it is a JSON object on stdout.
    An error nobody foresaw (a bug) is one line and exit code 1 with the path of the file
    that holds its traceback; `-v` prints the traceback instead."""

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        from typer._click.exceptions import BadParameter, ClickException

        _guard_numbers(self)
        _printed["json"] = False
        run = partial(super().main, args, prog_name, complete_var, **extra)
        if not standalone_mode:
            return run(standalone_mode=False)
        argv = list(args) if args is not None else sys.argv[1:]
        try:
            rv = run(standalone_mode=False)
        except ClickException as exc:
            if not exc.format_message():  # bare `mob` / `mob grid`: the help was the answer
                sys.exit(exc.exit_code)
            ctx = getattr(exc, "ctx", None)
            where = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
            if _json_wanted(argv):
                param = getattr(exc, "param", None) if isinstance(exc, BadParameter) else None
                opts = [o for o in getattr(param, "opts", []) if o.startswith("--")]
                field = max(opts, key=len) if opts else None
                _json_error(exc.format_message() + where, exc.exit_code, field)
            else:
                err_console.print(f"[bold red]error:[/] {escape(exc.format_message())}{where}")
            sys.exit(exc.exit_code)
        except typer.Abort:
            err_console.print("aborted")
            sys.exit(1)
        except KeyboardInterrupt:
            err_console.print("interrupted")
            sys.exit(130)
        except Exception as exc:
            if any(a == "--verbose" or (a.startswith("-v") and set(a[1:]) == {"v"}) for a in argv):
                raise  # -v: the traceback itself
            report = _crash_report(exc)
            message = f"internal error (a bug): {type(exc).__name__}: {exc}".splitlines()[0]
            message += f"; the traceback is in {report}" if report else ""
            if _json_wanted(argv):
                _json_error(message, 1, None)
            else:
                err_console.print(f"[bold red]error:[/] {escape(message)} (-v prints it)")
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


def _crash_report(exc: BaseException) -> Path | None:
    """Write `exc`'s traceback to $MOB_HOME/logs/crash-<time>-<pid>.log (None if it cannot)."""
    import time
    import traceback

    from mob.core.settings import mob_home

    try:
        logs = mob_home() / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        path = logs / f"crash-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
        path.write_text("".join(traceback.format_exception(exc)))
        return path
    except OSError:
        return None


def fail(message: str, code: int = 2) -> None:
    """Print an error on stderr and exit with `code` (2: bad input or refused action); under
    --json, a JSON object on stdout instead."""
    if _json_wanted(None) and not _printed["json"]:
        _json_error(message, code, _leading_flag(message))
    else:
        err_console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


MICROALGO_PER_ALGO = 1_000_000


def algo_amount(algo: float, flag: str, *, zero_ok: bool = False) -> int:
    """An amount typed in Algo (decimals allowed; every amount the CLI takes is in Algo, as
    `--help` says) as µAlgo: finite, not negative (nor zero unless `zero_ok`), a whole number
    of µAlgo and within a uint64. One line naming `flag` otherwise."""
    if not math.isfinite(algo) or algo < 0 or (algo == 0 and not zero_ok):
        fail(f"{flag}: must be a {'' if zero_ok else 'positive '}number of Algo, got {algo}")
    micro = round(algo * MICROALGO_PER_ALGO)
    if abs(micro - algo * MICROALGO_PER_ALGO) > 1e-3 * max(1.0, algo):
        fail(f"{flag}: {algo} Algo is not a whole number of µAlgo (at most 6 decimals)")
    if micro > INT_LIMIT:
        fail(f"{flag}: {algo} Algo is more than a uint64 of µAlgo holds")
    return micro


def _flag_for(field: str) -> str | None:
    """The running command's flag that sets the model field `field` (`time_scale` ->
    `--time-scale`, `bid_window_s` -> `--bid-window`), so an error names what the user typed."""
    # typer vendors its own click (the `click` package is another copy): its context stack
    from typer._click.globals import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is None:
        return None
    params = {p.name: p for p in ctx.command.params}
    by_env = [p for p in ctx.command.params if getattr(p, "envvar", None) == field]
    if by_env:  # IPFS_API -> "--ipfs-api ($IPFS_API)": the flag, or the variable it reads
        flag = max((o for o in by_env[0].opts if o.startswith("--")), key=len, default=None)
        return f"{flag} (${field})" if flag else None
    for name in (field, *(field.removesuffix(s) for s in ("_s", "_microalgo", "_algo", "_m"))):
        p = params.get(name)
        if p is None:
            continue
        opts = [o for o in getattr(p, "opts", []) if o.startswith("--")]
        if getattr(p, "param_type_name", "") == "option" and opts:
            return max(opts, key=len)  # the long form
        return str(getattr(p, "human_readable_name", name)).upper()
    return None


def _with_flag(message: str) -> str:
    """A package error that starts with a field name (`edge_m must be ...`, `lat: ...`) says
    the flag the user typed instead (`--edge-m must be ...`)."""
    head, sep, rest = message.partition(" ")
    field = head.rstrip(":")
    flag = _flag_for(field) if field.isidentifier() else None
    if flag is None or not flag.startswith("--"):
        return message
    return flag + head[len(field) :] + sep + rest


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
            parts.append(f"{flag or loc}: {validation_message(e)}")
        fail("; ".join(parts))
    except MobError as exc:
        fault = classify(exc)
        fail(_with_flag(str(exc)), 2 if fault is None else EXIT_UNHEALABLE)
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
