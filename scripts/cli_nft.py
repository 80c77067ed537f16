"""`mob nft ...`: inspect and trustlessly verify map NFTs."""

from __future__ import annotations

from pathlib import Path

import typer

from scripts.common import JsonOpt, cli_errors, console, emit, err_console, print_json

app = typer.Typer(help="Map NFTs (ARC-3): show and verify.", no_args_is_help=True)


@app.command()
def show(asset_id: int = typer.Argument(..., help="ASA id."), as_json: bool = JsonOpt) -> None:
    """The NFT's on-chain parameters and its ARC-3 metadata (fetched through IPFS_API)."""
    from localnet.settings import algod_client
    from robot_client.ipfs import IpfsClient
    from robot_client.nft_verify import show_asset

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

    from localnet.settings import algod_client
    from robot_client.ipfs import IpfsClient
    from robot_client.nft_verify import MapJobSpec, verify_asset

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
