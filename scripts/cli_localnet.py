"""`mob localnet ...`: run the embedded Algorand localnet (thin layer over `mob.localnet.process`)."""

from __future__ import annotations

from pathlib import Path

import typer

from mob.localnet import process
from mob.localnet.server import DEFAULT_INDEXER_PORT, DEFAULT_KMD_PORT
from mob.localnet.settings import DEFAULT_PORT, default_localnet_dir
from mob.scripts.common import JsonOpt, algo_amount, cli_errors, emit, fail

app = typer.Typer(
    help="Embedded Algorand localnet: algod v2 REST over the real go-algorand evaluator.",
    no_args_is_help=True,
)

DataDirOpt = typer.Option(
    None,
    "--data-dir",
    envvar="MOB_LOCALNET_DIR",
    file_okay=False,
    help="Ledger directory (default: ~/.local/share/mob/localnet, or $MOB_HOME/localnet).",
)


def _dir(data_dir: Path | None) -> Path:
    return data_dir or default_localnet_dir()


@app.command()
def start(
    data_dir: Path | None = DataDirOpt,
    port: int = typer.Option(
        DEFAULT_PORT, "--port", help="algod's TCP port on 127.0.0.1 (0: any free)."
    ),
    kmd_port: int | None = typer.Option(
        None,
        "--kmd-port",
        help=f"KMD's TCP port (default {DEFAULT_KMD_PORT}, any free one with --port 0; "
        "0: any free, -1: no KMD).",
    ),
    indexer_port: int | None = typer.Option(
        None,
        "--indexer-port",
        help=f"The indexer's TCP port (default {DEFAULT_INDEXER_PORT}, any free one with "
        "--port 0; 0: any free, -1: no indexer).",
    ),
    seed: str | None = typer.Option(
        None, "--seed", help="Genesis seed for a new ledger (default 'mob-localnet')."
    ),
    block_interval: float = typer.Option(
        0.0,
        "--block-interval",
        help="Batching mode: seconds to collect groups per block (0: dev mode, a block per group).",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Start the localnet in the background (no-op if it already runs)."""
    if not 0 <= port < 65536:
        fail(f"--port: {port} is not a TCP port")
    for name, value in (("--kmd-port", kmd_port), ("--indexer-port", indexer_port)):
        if value is not None and not -1 <= value < 65536:
            fail(f"{name}: {value} is not a TCP port (or -1)")
    if block_interval < 0:
        fail("--block-interval: must be >= 0")
    with cli_errors():
        st = process.start(
            _dir(data_dir),
            port,
            kmd_port=_port(kmd_port),
            indexer_port=_port(indexer_port),
            seed=seed,
            block_interval_s=block_interval,
        )
    emit(st.as_dict(), as_json, title="localnet started")


def _port(value: int | None) -> int | None:
    """CLI port option -> `process.start` argument: unset is AUTO_PORT, -1 is "don't serve"."""
    if value is None:
        return process.AUTO_PORT
    return None if value < 0 else value


@app.command()
def env(data_dir: Path | None = DataDirOpt, as_json: bool = JsonOpt) -> None:
    """Print AlgoKit's environment variables (ALGOD_*, KMD_*, INDEXER_*) for the running node,
    as `export` lines for a shell: `eval "$(mob localnet env)"`."""
    with cli_errors():
        st = process.read_status(_dir(data_dir))
        if not st.running:
            fail(f"no localnet runs in {_dir(data_dir)} (start one with `mob localnet start`)")
    if as_json:
        emit(st.env(), as_json, title="localnet env")
        return
    for key, value in st.env().items():
        typer.echo(f"export {key}={value}")


@app.command()
def stop(data_dir: Path | None = DataDirOpt, as_json: bool = JsonOpt) -> None:
    """Stop the localnet (its ledger stays on disk)."""
    with cli_errors():
        was = process.stop(_dir(data_dir))
    emit({"stopped": was, "data_dir": str(_dir(data_dir))}, as_json, title="localnet")


@app.command()
def status(data_dir: Path | None = DataDirOpt, as_json: bool = JsonOpt) -> None:
    """Show whether the localnet runs, where, its token and latest round."""
    with cli_errors():
        st = process.read_status(_dir(data_dir))
    emit(st.as_dict(), as_json, title="localnet status")


@app.command()
def reset(
    data_dir: Path | None = DataDirOpt,
    yes: bool = typer.Option(False, "--yes", help="Do not ask for confirmation."),
    as_json: bool = JsonOpt,
) -> None:
    """Delete the ledger (all accounts, apps, blocks); restarts the node if it was running."""
    d = _dir(data_dir)
    if not yes and not as_json:
        typer.confirm(f"Delete the whole ledger in {d}?", abort=True)
    with cli_errors():
        before = process.read_status(d)
        process.reset(d)
        after = (
            process.start(
                d,
                before.port or DEFAULT_PORT,
                kmd_port=before.kmd_port,
                indexer_port=before.indexer_port,
            )
            if before.running
            else process.read_status(d)
        )
    emit(after.as_dict(), as_json, title="localnet reset")


@app.command()
def fund(
    address: str = typer.Argument(..., help="Algorand address to pay."),
    amount: float = typer.Argument(..., help="Amount in Algo (decimals: 0.25 = 250000 µAlgo)."),
    data_dir: Path | None = DataDirOpt,
    key: Path | None = typer.Option(
        None,
        "--key",
        envvar="MOB_KEY_FILE",
        dir_okay=False,
        help="Pay from this account (mnemonic file) instead of the localnet's dispenser.",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Pay AMOUNT Algo to ADDRESS from the localnet dispenser and wait for confirmation."""
    from mob.localnet.funding import fund_address

    micro = algo_amount(amount, "AMOUNT")
    with cli_errors():
        result = fund_address(_dir(data_dir), address, micro, key)
    emit(result, as_json, title="funded")


@app.command()
def account(
    key_file: Path = typer.Argument(
        ..., dir_okay=False, help="Where to write the account's 25-word mnemonic."
    ),
    fund_amount: float = typer.Option(
        0,
        "--fund",
        min=0,
        help="Top it up from the dispenser to hold at least this many Algo (0: don't).",
    ),
    data_dir: Path | None = DataDirOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Create an account key file (mode 0600) for a robot owner or a client; an existing file
    is kept, never overwritten, and --fund only tops up, so scripts can run this again."""
    from algosdk import account as sdk_account

    from mob.core.keys import load_key, write_key
    from mob.localnet.funding import check_can_fund, top_up

    fund_micro = algo_amount(fund_amount, "--fund", zero_ok=True)
    with cli_errors():
        if fund_micro:
            check_can_fund(_dir(data_dir), fund_micro)  # before the key file is written
        created = not key_file.exists()
        if created:
            sk, _ = sdk_account.generate_account()  # type: ignore[no-untyped-call]
            write_key(key_file, str(sk))
        address = load_key(key_file).address
        out: dict[str, object] = {"key_file": str(key_file), "address": address, "created": created}
        if fund_micro:
            paid = top_up(_dir(data_dir), address, fund_micro)
            out["funded"], out["balance"] = paid["amount"], paid["balance"]
    emit(out, as_json, title="account")
