"""`mob map ...`: build a cell's map artefact and publish it (IPFS + ARC-3 NFT)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import typer

from mob.scripts.common import JsonOpt, algo_amount, cli_errors, emit, err_console, fail

app = typer.Typer(
    help="Map artefacts of Moon cells: build, publish (pin + mint).", no_args_is_help=True
)

CellOpt = typer.Option(..., "--cell", help="H3 cell id of the mapped cell.")
KindOpt = typer.Option("map", "--kind", help="Task kind: map, image, process or relay.")
LayerOpt = typer.Option("elevation", "--layer", help="elevation (16-bit) or occupancy (8-bit).")
MppOpt = typer.Option(None, "--mpp", help="Metres per pixel (default: ~128+ px across the cell).")
LanderOpt = typer.Option(
    None, "--from-sim", "--lander", help="Simulation frame origin 'LAT,LON' (default: cell centre)."
)
SeedOpt = typer.Option(0, "--terrain-seed", "--seed", min=0, help="Simulation terrain seed.")
SensorsOpt = typer.Option(
    "stereo-camera,imu,wheel-odometry", "--sensors", help="Comma-separated sensor list."
)


def _request(
    cell: str, kind: str, layer: str, mpp: float | None, lander: str | None, seed: int, sensors: str
) -> Any:
    from mob.robot_client.maps.artifact import MapRequest

    origin = None
    if lander:
        try:
            lat_s, lon_s = lander.split(",", 1)
            origin = (float(lat_s), float(lon_s))
        except ValueError:
            fail(f"--from-sim: {lander!r} must be 'LAT,LON' in degrees")
    return MapRequest.model_validate(
        dict(
            cell=cell,
            kind=kind,
            layer=layer,
            metres_per_pixel=mpp,
            lander=origin,
            terrain_seed=seed,
            sensors=tuple(s.strip() for s in sensors.split(",") if s.strip()),
        )
    )


@app.command()
def build(
    cell: str = CellOpt,
    kind: str = KindOpt,
    layer: str = LayerOpt,
    mpp: float | None = MppOpt,
    lander: str | None = LanderOpt,
    seed: int = SeedOpt,
    sensors: str = SensorsOpt,
    out: Path = typer.Option(
        Path("."), "--out", "-o", file_okay=False, help="Directory for the three files."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Build the map artefact (raster PNG, JSON sidecar, preview PNG) and write it to --out."""
    from mob.robot_client.ipfs import compute_cid
    from mob.robot_client.maps.artifact import build_map

    with cli_errors():
        art = build_map(_request(cell, kind, layer, mpp, lander, seed, sensors))
        out.mkdir(parents=True, exist_ok=True)
        files = {}
        for key, f in art.files().items():
            (out / f.name).write_bytes(f.data)
            files[key] = {
                "path": str(out / f.name),
                "bytes": len(f.data),
                "cid": compute_cid(f.data),
            }
    emit(
        {
            "cell": art.request.cell,
            "width_px": art.width_px,
            "height_px": art.height_px,
            "metres_per_pixel": art.metres_per_pixel,
            "files": files,
        },
        as_json,
        title=f"map of {cell}",
    )


def signing_key(key: Path | None) -> tuple[str, str]:
    """(private key, address) from --key / MOB_KEY_FILE; on the embedded localnet with neither,
    a per-user robot key under $MOB_HOME/keys, created and funded from the dispenser."""
    from mob.core.keys import load_key, write_key

    if key is not None or os.environ.get("MOB_KEY_FILE"):
        s = load_key(key)
        return s.private_key, s.address
    if os.environ.get("ALGOD_SERVER"):
        from mob.robot_client.errors import SigningKeyError

        raise SigningKeyError("no key given: pass --key FILE or set MOB_KEY_FILE")
    from algosdk import account

    from mob.core.settings import mob_home
    from mob.localnet.funding import fund_address
    from mob.localnet.settings import AlgodSettings, algod_client

    path = mob_home() / "keys" / "robot.mnemonic"
    if not path.exists():
        sk, _ = account.generate_account()  # type: ignore[no-untyped-call]
        write_key(path, str(sk))
        err_console.print(f"created robot key {path}")
    s = load_key(path)
    balance = int(algod_client().account_info(s.address)["amount"])
    if balance < 1_000_000:
        fund_address(AlgodSettings().localnet_dir, s.address, 10_000_000)
    return s.private_key, s.address


@app.command()
def publish(
    cell: str = CellOpt,
    kind: str = KindOpt,
    layer: str = LayerOpt,
    mpp: float | None = MppOpt,
    lander: str | None = LanderOpt,
    seed: int = SeedOpt,
    sensors: str = SensorsOpt,
    key: Path | None = typer.Option(
        None,
        "--key",
        dir_okay=False,
        help="25-word mnemonic file (else $MOB_KEY_FILE; never a secret here).",
    ),
    job_app_id: int = typer.Option(0, "--job-app-id", min=0, help="Job contract app id."),
    price: float = typer.Option(0, "--price", min=0, help="Price paid for the map, Algo."),
    pioneer: bool = typer.Option(False, "--pioneer", help="First map of this cell by anyone."),
    journal: Path | None = typer.Option(
        None,
        "--journal",
        dir_okay=False,
        help="Publishing journal (default $MOB_HOME/publish-journal.jsonl).",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Build, pin (artefact + preview + metadata) and mint the map NFT; idempotent per map."""
    from rich.progress import Progress

    from mob.localnet.settings import algod_client
    from mob.robot_client.ipfs import IpfsClient
    from mob.robot_client.maps.artifact import build_map
    from mob.robot_client.maps.publish import publish_map
    from mob.robot_client.maps.publish_journal import PublishJournal

    price_micro = algo_amount(price, "--price", zero_ok=True)
    with cli_errors(), Progress(console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("building map", total=3)
        art = build_map(_request(cell, kind, layer, mpp, lander, seed, sensors))
        bar.update(task, advance=1, description="loading key")
        sk, _addr = signing_key(key)
        bar.update(task, advance=1, description="pinning + minting")
        with IpfsClient() as ipfs:
            res = publish_map(
                art,
                ipfs=ipfs,
                algod=algod_client(),
                private_key=sk,
                journal=PublishJournal(journal),
                job_app_id=job_app_id,
                price_microalgos=price_micro,
                pioneer=pioneer,
            )
        bar.update(task, advance=1)
    emit(
        res, as_json, title=f"map NFT {res.asset_id}" + (" (already minted)" if res.reused else "")
    )


@app.command()
def mosaic(
    cells: list[str] | None = typer.Argument(None, help="H3 cells to merge (or --region)."),
    region: str | None = typer.Option(
        None, "--region", help="LAT,LON,RADIUS_M: every task cell whose centre is inside."
    ),
    out: Path = typer.Option(
        Path("mosaic.tif"),
        "--out",
        dir_okay=False,
        help="GeoTIFF to write; the preview (.png) and the manifest (.json) go beside it.",
    ),
    rule: str = typer.Option(
        "finest",
        "--rule",
        help="Where maps overlap: finest (smallest pixel, then newest survey) or newest.",
    ),
    mpp: float | None = typer.Option(
        None, "--mpp", min=0.001, max=1000.0, help="Mosaic pixel size, m (default: finest map)."
    ),
    publish: bool = typer.Option(
        False, "--publish", help="Pin the GeoTIFF, preview and manifest on IPFS too."
    ),
    index: Path | None = typer.Option(
        None,
        "--index",
        dir_okay=False,
        help="Audit index file (default $MOB_HOME/audit/<network>.sqlite).",
    ),
    app_id: int | None = typer.Option(None, "--app-id", help="Template (default: deployed)."),
    no_sync: bool = typer.Option(
        False, "--no-sync", help="Use the audit index as it is, without following new blocks."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Merge the verified maps delivered for some cells into one georeferenced elevation
    raster (GeoTIFF + PNG preview + manifest citing every cell NFT); gaps are reported.

    The maps are found on chain (every NFT delivered to a Job of the Template for one of the
    cells), each one is verified end to end before it is used, and overlaps follow --rule.
    """
    from mob.goldberg.errors import GoldbergError
    from mob.goldberg.moon_grid import check_cell
    from mob.robot_client.customer.region import parse_region, region_cells, region_mosaic
    from mob.robot_client.errors import OrderError
    from mob.robot_client.ipfs import IpfsClient
    from mob.scripts.cli_audit import _open_market

    if bool(cells) == (region is not None):
        fail("give CELL... or --region LAT,LON,RADIUS_M (exactly one)")
    if rule not in ("finest", "newest"):
        fail(f"--rule: {rule!r} must be finest or newest")
    try:
        if region is not None:
            wanted = region_cells(*parse_region(region, "--region"))
        else:
            wanted = sorted({check_cell(c) for c in cells or []})
    except OrderError as exc:
        fail(str(exc))
    except GoldbergError as exc:
        fail(f"{'--region' if region else 'CELL'}: {exc}")
    if out.suffix.lower() not in (".tif", ".tiff"):
        fail(f"--out: {out} must end in .tif or .tiff (a GeoTIFF)")
    with cli_errors():
        algod, idx, template = _open_market(index, app_id, no_sync, as_json)
        with IpfsClient() as ipfs:
            res = region_mosaic(
                algod,
                ipfs,
                idx,
                template,
                wanted,
                out,
                rule="newest" if rule == "newest" else "finest",
                metres_per_pixel=mpp,
                publish=publish,
            )
    if as_json:
        emit(res, True)
        return
    from mob.scripts.common import print_kv

    print_kv(
        f"mosaic of {len(res.cells)} cells",
        {
            "maps merged": ", ".join(f"{s['cell']} asset {s['asset_id']}" for s in res.sources),
            "failed verification (skipped)": ", ".join(
                f"asset {s.asset_id} ({s.why})" for s in res.skipped
            )
            or "-",
            "cells without a map": ", ".join(res.missing_cells) or "-",
            "gap": f"{res.gap_pixels:,} of {res.region_pixels:,} px ({100 * res.gap_share:.1f} %)",
            "raster": f"{res.width_px} x {res.height_px} px at {res.metres_per_pixel:g} m/px, "
            f"overlaps: {res.rule}",
            **{f"{k} file": v for k, v in res.files.items()},
            **{f"{k} CID": v for k, v in res.cids.items()},
        },
    )
