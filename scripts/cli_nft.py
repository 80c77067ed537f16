"""`mob nft ...`: inspect and trustlessly verify map NFTs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from mob.scripts.common import (
    JsonOpt,
    algo_amount,
    cli_errors,
    console,
    emit,
    err_console,
    print_json,
)

if TYPE_CHECKING:
    from mob.contracts.clients.template_client import TemplateClient

app = typer.Typer(
    help="Map NFTs (ARC-3): show and verify; sell, buy and delist registered maps on the "
    "Template's resale market.",
    no_args_is_help=True,
)


@app.command()
def show(asset_id: int = typer.Argument(..., help="ASA id."), as_json: bool = JsonOpt) -> None:
    """The NFT's on-chain parameters and its ARC-3 metadata (fetched through IPFS_API)."""
    from mob.localnet.settings import algod_client
    from mob.robot_client.ipfs import IpfsClient
    from mob.robot_client.maps.verify import show_asset

    with cli_errors(), IpfsClient() as ipfs:
        data = show_asset(asset_id, algod=algod_client(), ipfs=ipfs)
    if as_json:
        print_json(data)
        return
    emit(data["params"], False, title=f"asset {asset_id}")
    if "metadata" in data:
        console.print_json(data=data["metadata"])
    else:
        err_console.print(f"metadata: {data.get('metadata_error')}")


@app.command()
def verify(
    asset_id: int = typer.Argument(..., help="ASA id of the delivered map NFT."),
    spec: Path | None = typer.Option(
        None, "--spec", exists=True, dir_okay=False, help="Job spec JSON (cell, kind, ...)."
    ),
    timeout: float = typer.Option(10.0, "--timeout", min=0.1, help="Bounded wait per fetch, s."),
    blocks: bool = typer.Option(
        False,
        "--blocks",
        help="Walk blocks (block/get + multihash per block) instead of "
        "rebuilding each DAG from the declared add parameters.",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Fetch everything by CID, recompute every CID and hash locally, check the spec.

    Exit code 0: all checks passed; 1: some check failed (the report names them).
    """
    from rich.table import Table

    from mob.localnet.settings import algod_client
    from mob.robot_client.ipfs import IpfsClient
    from mob.robot_client.maps.verify import MapJobSpec, verify_asset

    with cli_errors():
        job = MapJobSpec.model_validate_json(spec.read_bytes()) if spec else None
        with IpfsClient() as ipfs:
            report = verify_asset(
                asset_id,
                algod=algod_client(),
                ipfs=ipfs,
                spec=job,
                timeout=timeout,
                method="blocks" if blocks else "rebuild",
            )
    if as_json:
        print_json(report)
    else:
        table = Table(title=f"verify asset {asset_id}: {'OK' if report.ok else 'FAILED'}")
        for col in ("check", "status", "detail"):
            table.add_column(col)
        colour = {"pass": "green", "fail": "bold red", "skip": "yellow"}
        for c in report.checks:
            table.add_row(c.name, f"[{colour[c.status]}]{c.status}[/]", c.detail)
        console.print(table)
    if not report.ok:
        raise typer.Exit(1)


# -- resale market: buy an existing map instead of making one ----------------------------------
KeyOpt = typer.Option(
    None,
    "--key",
    dir_okay=False,
    help="Mnemonic file of the account (or $MOB_KEY_FILE; on the embedded localnet with neither, "
    "its dispenser).",
)
AppOpt = typer.Option(None, "--app-id", help="Template (default: deployed).")


def _tc(app_id: int | None) -> TemplateClient:
    from mob.contracts.clients.template_client import TemplateClient
    from mob.scripts.common import deployed_market

    algod, app = deployed_market(app_id)
    return TemplateClient(algod, app)


@app.command()
def sell(
    asset_id: int = typer.Argument(..., help="ASA id of a registered map you hold."),
    price: float = typer.Option(..., "--price", help="Asking price, Algo."),
    key: Path | None = KeyOpt,
    app_id: int | None = AppOpt,
    as_json: bool = JsonOpt,
) -> None:
    """List a cell's registered map for resale (the pioneer earns its commission on the sale)."""
    from mob.robot_client.maps import resale
    from mob.scripts.common import client_signer

    with cli_errors():
        out = resale.sell(_tc(app_id), client_signer(key), asset_id, algo_amount(price, "--price"))
    emit(out, as_json, title="listed")


@app.command()
def buy(
    asset_id: int = typer.Argument(..., help="ASA id of a listed map."),
    max_price: float | None = typer.Option(
        None, "--max-price", help="Refuse if it is listed above this many Algo."
    ),
    key: Path | None = KeyOpt,
    app_id: int | None = AppOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Buy a listed map at its price (opt-in, payment and transfer in one group)."""
    from mob.robot_client.maps import resale
    from mob.scripts.common import client_signer

    with cli_errors():
        limit = None if max_price is None else algo_amount(max_price, "--max-price")
        out = resale.buy(_tc(app_id), client_signer(key), asset_id, limit)
    emit(out, as_json, title="bought")


@app.command()
def delist(
    asset_id: int = typer.Argument(..., help="ASA id you listed."),
    key: Path | None = KeyOpt,
    app_id: int | None = AppOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Take your map off the market (NFT and listing deposit back)."""
    from mob.robot_client.maps import resale
    from mob.scripts.common import client_signer

    with cli_errors():
        out = resale.delist(_tc(app_id), client_signer(key), asset_id)
    emit(out, as_json, title="delisted")


@app.command()
def listings(app_id: int | None = AppOpt, as_json: bool = JsonOpt) -> None:
    """Maps for sale on the Template's resale market."""
    from mob.robot_client.maps import resale
    from mob.scripts.common import make_table

    with cli_errors():
        rows = resale.listings(_tc(app_id))
    if as_json:
        print_json(rows)
        return
    from mob.scripts.common import address_book

    book = address_book()
    cols = ["asset", "cell", "kind", "price Algo", "active", "seller", "pioneer"]
    t = make_table("resale listings", cols, left=("cell", "kind", "seller", "pioneer"))
    for r in rows:
        t.add_row(
            str(r["asset"]),
            r["cell"],
            r["kind"],
            f"{r['price_microalgo'] / 1e6:.3f}",
            str(r["active"]),
            book.label(r["seller"]),
            book.label(r["pioneer"]) if r["pioneer"] else "",
        )
    console.print(t)
