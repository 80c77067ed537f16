"""`mob order ...`: a client's procurement on chain (logic in robot_client.client_order)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import typer

from scripts.common import JsonOpt, cli_errors, emit, err_console, fail

app = typer.Typer(help="Order a task from the robots (thesis Algorithm 2).", no_args_is_help=True)


def client_signer(key: Path | None) -> Any:
    """--key FILE, else $MOB_KEY_FILE, else (embedded localnet only) its dispenser."""
    from contracts.client_base import Signer
    from localnet.keys import KEY_FILE_ENV, load_key
    from localnet.settings import AlgodSettings

    if key is not None or os.environ.get(KEY_FILE_ENV):
        k = load_key(key)
        return Signer(k.address, k.private_key)
    settings = AlgodSettings()
    if settings.algod_server:
        fail(f"--key: pass --key FILE (or set {KEY_FILE_ENV}) for ALGOD_SERVER")
    from algosdk import account

    from localnet.funding import dispenser_key

    sk = dispenser_key(settings.localnet_dir)
    return Signer(str(account.address_from_private_key(sk)), sk)


def _market(app_id: int | None) -> tuple[Any, int]:
    from localnet.settings import algod_client

    algod = algod_client()
    if app_id is None:
        from contracts.deploy import load_deployment

        app_id = load_deployment(str(algod.suggested_params().gh)).app_id
    return algod, app_id


def bids_table(res: Any) -> Any:
    from rich.table import Table

    t = Table(
        title=f"job {res.job_id}: {res.kind} on {res.cell} (reserve {res.reserve_microalgo:,})"
    )
    for col in ("#", "bidder", "µAlgo", "round", "seen on"):
        t.add_column(col)
    for i, b in enumerate([b for b in res.bids if b.source == "chain"], 1):
        t.add_row(
            str(i), b.bidder[:12] + "…", f"{b.price_microalgo:,}", str(b.round or ""), b.source
        )
    t.caption = " → ".join(res.timeline_s)
    return t


@app.command("run")
def run_order(
    kind: str = typer.Option("map", "--kind", help="map | image | process."),
    cell: str | None = typer.Option(None, "--cell", help="H3 cell id of the task."),
    at: str | None = typer.Option(None, "--at", help="LAT,LON of the task (res-12 cell)."),
    reserve: float = typer.Option(..., "--reserve", help="Reserve price, Algo."),
    bid_window: int = typer.Option(20, "--bid-window", help="Auction length, s."),
    exec_window: int = typer.Option(300, "--exec-window", help="Time to deliver after it, s."),
    review_window: int = typer.Option(60, "--review-window", help="Review window, s."),
    resolution: float | None = typer.Option(None, "--resolution", help="Coarsest m/pixel."),
    key: Path | None = typer.Option(None, "--key", help="Client's mnemonic file."),
    app_id: int | None = typer.Option(None, "--app-id", help="Template (default: deployed)."),
    ipfs_api: str | None = typer.Option(None, "--ipfs-api", envvar="IPFS_API", help="IPFS RPC."),
    connect: list[str] = typer.Option([], "--connect", help="Zenoh endpoint (repeatable)."),
    auto: bool = typer.Option(False, "--auto", help="Decide with --policy, do not ask."),
    policy: str = typer.Option("verify", "--policy", help="verify | accept | reject (--auto)."),
    as_json: bool = JsonOpt,
) -> None:
    """Request a task, watch the auction, award, fund by rekey, verify the NFT, pay or reject."""
    from robot_client.client_order import Buyer, OrderRequest, Policy, cell_at
    from robot_client.daemon.config import parse_latlon
    from robot_client.ipfs.client import IpfsClient
    from robot_client.task import TaskKind

    if (cell is None) == (at is None):
        fail("give exactly one of --cell H3 or --at LAT,LON")
    with cli_errors():
        pol = Policy(policy) if auto else None
        target = cell if cell is not None else cell_at(*parse_latlon(str(at), "--at"))
        order = OrderRequest(
            kind=TaskKind.parse(kind),
            cell=target,
            reserve_microalgo=round(reserve * 1_000_000),
            bid_window_s=bid_window,
            exec_window_s=exec_window,
            review_window_s=review_window,
            metres_per_pixel=resolution,
        )
        algod, app = _market(app_id)
        signer = client_signer(key)
        mesh = None
        if connect:
            from robot_client.transport import MeshConfig, MeshTransport

            mesh = MeshTransport(MeshConfig(connect=connect), signer.private_key)
        ipfs = IpfsClient(ipfs_api)
        buyer = Buyer(algod, app, signer, ipfs=ipfs, mesh=mesh)

        def decide(res: Any, report: Any) -> tuple[bool, str]:
            err_console.print(
                f"asset {res.asset_id}: verification {'passed' if report.ok else 'FAILED'}"
                f" {', '.join(report.failed)}"
            )
            if typer.confirm("confirm and pay?", default=bool(report.ok), err=True):
                return True, ""
            return False, typer.prompt("reason for rejecting", err=True)

        if as_json:
            res = buyer.run(order, policy=pol, decide=decide)
        else:
            from rich.live import Live

            with Live(console=err_console, refresh_per_second=4, transient=False) as live:

                def progress(step: str, r: Any) -> None:
                    live.update(bids_table(r))

                res = buyer.run(order, policy=pol, decide=decide, progress=progress)
        if mesh is not None:
            mesh.close()
        ipfs.close()
    emit(res, as_json, render=_render_result)


def _render_result(res: Any) -> None:
    from scripts.common import print_kv

    chain = [b for b in res.bids if b.source == "chain"]
    print_kv(
        f"order {res.job_id}",
        {
            "outcome": res.outcome,
            "task": f"{res.kind} on cell {res.cell}",
            "bids (chain / mesh notices)": f"{len(chain)} / {len(res.bids) - len(chain)}",
            "winner": res.winner or "-",
            "price µAlgo": f"{res.price_microalgo:,} (reserve {res.reserve_microalgo:,})",
            "collateral µAlgo": f"{res.collateral_microalgo:,}",
            "Job app / escrow": f"{res.job_app} / {res.escrow}",
            "NFT": res.asset_id or "-",
            "verified": res.verify_ok if not res.failed_checks else res.failed_checks,
            "reason": res.reason or "-",
            "timeline s": ", ".join(f"{k} {v}" for k, v in res.timeline_s.items()),
        },
    )


@app.command("show")
def show(
    job_id: int = typer.Argument(..., help="Job id on the Template."),
    app_id: int | None = typer.Option(None, "--app-id", help="Template (default: deployed)."),
    as_json: bool = JsonOpt,
) -> None:
    """The job's box on the Template and, once awarded, its Job app state."""
    from contracts.job_client import JobClient
    from contracts.template_client import TemplateClient

    with cli_errors():
        algod, app = _market(app_id)
        tc = TemplateClient(algod, app)
        job = tc.job(job_id)
        # spec hashes are raw bytes: show them as hex
        out: dict[str, Any] = {
            "job": {
                **job.model_dump(mode="json", exclude={"spec_hash"}),
                "status": job.status.name,
                "spec_hash": job.spec_hash.hex(),
            }
        }
        if job.job_app:
            st = JobClient(algod, job.job_app).state()
            out["job_app"] = {
                **st.model_dump(mode="json", exclude={"spec_hash"}),
                "status": st.status.name,
                "spec_hash": st.spec_hash.hex(),
            }
    emit(out, as_json, title=f"job {job_id}")
