"""`mob audit ...`: rebuild auctions, payments and NFT lineage from chain data (thin layer)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from mob.scripts.common import JsonOpt, cli_errors, console, emit, err_console

log = logging.getLogger(__name__)

app = typer.Typer(
    help="Audit the market from blocks alone (any algod: ALGOD_SERVER/ALGOD_TOKEN or the localnet).",
    no_args_is_help=True,
)

IndexOpt = typer.Option(
    None,
    "--index",
    dir_okay=False,
    help="Audit index file (default $MOB_HOME/audit/<network>.sqlite).",
)
AppOpt = typer.Option(
    None, "--app-id", "--app", help="Template app id (default: the recorded `mob deploy`)."
)
NoSyncOpt = typer.Option(
    False, "--no-sync", help="Answer from the index as it is, without following new blocks."
)


def _open(index: Path | None, no_sync: bool, as_json: bool) -> tuple[Any, Any]:
    from rich.progress import Progress

    from mob.localnet.settings import algod_client
    from mob.robot_client.audit.service import open_synced

    algod = algod_client()
    if no_sync or as_json:
        idx, _ = open_synced(algod, index, not no_sync)
        return algod, idx
    with Progress(console=err_console, transient=True) as bar:
        task = bar.add_task("following blocks", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        idx, _ = open_synced(algod, index, True, progress)
    return algod, idx


def _open_market(
    index: Path | None, app_id: int | None, no_sync: bool, as_json: bool
) -> tuple[Any, Any, int]:
    """(algod, synced index, Template app id) - call inside `cli_errors()`."""
    from mob.robot_client.audit.service import resolve_template

    algod, idx = _open(index, no_sync, as_json)
    return algod, idx, resolve_template(algod, app_id)


def _market_report(
    report: Any,
    arg: Any,
    index: Path | None,
    app_id: int | None,
    no_sync: bool,
    as_json: bool,
    title: str,
    render: Callable[[Any, Any], None] | None = None,
) -> None:
    """Open (and sync) the index, run `report(index, template, arg)`, print it (`render`
    takes the report and the address book)."""
    with cli_errors():
        _, idx, template = _open_market(index, app_id, no_sync, as_json)
        rep = report(idx, template, arg)
        # the renderer names addresses from the same index (built only if it renders)
        shown = None if render is None else (lambda r: render(r, _book(idx, template)))
        emit(rep, as_json, title=title, render=shown)


def _book(idx: Any = None, template: int | None = None) -> Any:
    """Names for the tables' addresses: this machine's keys and robots (`core.labels`), the
    Template, and from the index every Job app and escrow of its jobs (`Job app 1124`,
    `escrow of job 2`)."""
    import json

    from mob.scripts.common import address_book

    book = address_book()
    if template:
        book.add_app(template, "Template")
    if idx is None:
        return book
    try:
        for r in idx.rows(
            "SELECT app_id, name, args FROM events WHERE name IN ('JobAwarded', 'Funded')"
        ):
            args = json.loads(r["args"])
            if r["name"] == "JobAwarded" and (template is None or r["app_id"] == template):
                book.add_app(int(args["job_app"]), "Job app")
            elif r["name"] == "Funded" and "escrow" in args:
                book.add(str(args["escrow"]), f"escrow of job {args.get('job_id')}")
    except Exception as exc:  # labels are a courtesy: an odd row never fails the report
        log.debug("address labels from the index: %s", exc)
    return book


def _render_cell(rep: dict[str, Any], book: Any) -> None:
    """Pioneer line, then one lineage table per NFT of the cell: mint, every transfer, sale
    and delivery in round order."""
    from rich.table import Table

    p = rep["pioneer"]
    _short = book.label
    console.print(
        f"cell {rep['cell']:x}: jobs {rep['jobs']}; pioneer "
        + (
            f"{_short(p['provider'])} with asset {p['asset']} (round {p['round']})"
            if p
            else "none yet"
        )
    )
    for nft in rep["nfts"]:
        t = Table(title=f"asset {nft['asset']}: commissions {nft['commissions_microalgo']:,} µAlgo")
        for col in ("round", "event", "from", "to", "details"):
            t.add_column(col)
        rows: list[tuple[int, str, str, str, str]] = []
        if nft["minted"]:
            m = nft["minted"]
            rows.append((m["round"], "minted", _short(m["sender"]), "", ""))
        for x in nft["transfers"]:
            rows.append(
                (x["round"], "transfer", _short(x["sender"]), _short(x["asset_receiver"]), "")
            )
        for x in nft["sales"]:
            rows.append(
                (x["round"], "sold", _short(x["seller"]), _short(x["buyer"]),
                 f"{x['price']:,} µAlgo, pioneer commission {x['commission']:,}")
            )  # fmt: skip
        for x in nft["deliveries"]:
            rows.append(
                (x["round"], f"delivered ({x['origin']})", _short(x["provider"]), "",
                 f"job {x['job_id']}")
            )  # fmt: skip
        order = {"minted": 0, "sold": 1, "transfer": 2}
        for r in sorted(rows, key=lambda r: (r[0], order.get(r[1], 3))):
            t.add_row(str(r[0]), r[1], r[2], r[3], r[4])
        console.print(t)
    for chain in rep.get("reauctions", []):
        console.print(_attempts_table(chain, book, "re-auction:"))


@app.command()
def sync(index: Path | None = IndexOpt, as_json: bool = JsonOpt) -> None:
    """Follow blocks into the local index (resumable; safe to interrupt)."""
    from mob.localnet.settings import algod_client
    from mob.robot_client.audit.service import open_synced

    with cli_errors():
        idx, rep = open_synced(algod_client(), index, True)
        emit(
            {
                "index": str(idx.path),
                "last_round": idx.last_round,
                "new_blocks": rep.blocks if rep else 0,
                "new_txns": rep.txns if rep else 0,
            },
            as_json,
            title="audit index",
        )


@app.command()
def job(
    job_id: int = typer.Argument(..., min=0, help="Job id in the Template."),
    index: Path | None = IndexOpt,
    app_id: int | None = AppOpt,
    no_sync: bool = NoSyncOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Timeline of one job: request, every bid, award, funding (rekey proof), delivery, settlement."""
    from mob.robot_client.audit.reports import job_timeline

    with cli_errors():
        _, idx, template = _open_market(index, app_id, no_sync, as_json)
        tl = job_timeline(idx, template, job_id)
    if as_json:
        emit(tl.as_dict(), True)
        return
    from rich.table import Table

    from mob.core.labels import is_epoch, utc

    book = _book(idx, tl.template)

    def shown(k: str, v: Any) -> str:
        if isinstance(v, dict):  # the rekey proof: its txid, round and both accounts
            return "(" + ", ".join(f"{k2} {shown(k2, v2)}" for k2, v2 in v.items()) + ")"
        if isinstance(v, str):
            return f"{v[:8]}…" if k == "txid" else book.label(v)
        return utc(v) if is_epoch(k, v) else str(v)

    t = Table(title=f"job {job_id} (Template {tl.template}, Job app {tl.job_app}): {tl.status}")
    for col in ("round", "time", "event", "details"):
        t.add_column(col)
    for s in tl.steps:
        details = ", ".join(
            f"{k}={shown(k, v)}"
            for k, v in s.items()
            if k not in ("round", "ts", "event", "txid", "job_id")
        )
        t.add_row(str(s["round"]), utc(s.get("ts")), s["event"], details)
    console.print(t)
    if tl.payments:
        p = Table(title="money and NFT moves by the Job contract")
        for col in ("round", "type", "from", "to", "amount"):
            p.add_column(col)
        for m in tl.payments:
            to = m.get("receiver") or m.get("asset_receiver") or m.get("close_to") or ""
            amount = (
                m.get("amount")
                or m.get("close_amount")
                or f"{m.get('asset_amount', 0)} x asset {m.get('asset_id')}"
            )
            p.add_row(
                str(m["round"]), m["type"], book.label(m["sender"]), book.label(to), str(amount)
            )
        console.print(p)
    if len(tl.attempts) > 1:
        console.print(_attempts_table(tl.attempts, book, f"re-auction of job {job_id}:"))
    if tl.invited:
        part_of = f", a part of job {tl.parent}" if tl.parent else ""
        console.print(f"sub-job: only {book.label(tl.invited)} could bid{part_of}")
    if tl.sub_jobs:
        console.print(_sub_jobs_table(tl.sub_jobs, book, job_id))


def _sub_jobs_table(subs: list[dict[str, Any]], book: Any, job_id: int) -> Any:
    """The parts the winner of `job_id` bought as sub-jobs (Algorithm 1 hybrid mode)."""
    from mob.contracts.constants import TaskKind as ChainKind
    from mob.scripts.common import make_table

    t = make_table(
        f"sub-jobs of job {job_id}: the parts its winner bought from another robot",
        ("job", "round", "kind", "client", "invited", "reserve µAlgo", "price µAlgo", "end"),
        left=("client", "invited", "end"),
    )
    for s in subs:
        t.add_row(
            str(s["job_id"]),
            str(s["round"]),
            ChainKind(int(s["kind"])).name.lower(),
            book.label(s["client"]),
            book.label(s["invited"]),
            f"{s['reserve']:,}",
            f"{s['price']:,}" if s["price"] is not None else "-",
            s["status"],
        )
    return t


def _attempts_table(chain: list[dict[str, Any]], book: Any, what: str) -> Any:
    """A re-auction's chain: every request of one task by one client, oldest first."""
    from mob.scripts.common import make_table

    first = chain[0]
    t = make_table(
        f"{what} {len(chain)} requests of one task by {book.label(first.get('client'))}",
        ("attempt", "job", "round", "reserve µAlgo", "excluded", "winner", "price µAlgo", "end"),
        left=("excluded", "winner", "end"),
    )
    for a in chain:
        t.add_row(
            str(a["attempt"]),
            str(a["job_id"]),
            str(a["round"]),
            f"{a['reserve']:,}",
            ", ".join(book.label(x) for x in a["excluded"]) or "-",
            book.label(a["winner"]),
            f"{a['price']:,}" if a["price"] is not None else "-",
            a["status"],
        )
    return t


@app.command()
def cell(
    cell: str = typer.Argument(..., help="H3 cell (hex string or integer)."),
    index: Path | None = IndexOpt,
    app_id: int | None = AppOpt,
    no_sync: bool = NoSyncOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Pioneer of a cell, every NFT minted for it, its transfers, resales and commissions."""
    from mob.robot_client.audit.reports import cell_report
    from mob.scripts.common import fail

    try:
        cell_int = int(cell) if cell.isdigit() else int(cell, 16)
    except ValueError:
        fail(f"CELL: {cell!r} is neither an H3 hex index nor an integer")
    _market_report(
        cell_report, cell_int, index, app_id, no_sync, as_json, f"cell {cell}", _render_cell
    )


@app.command()
def robot(
    address: str = typer.Argument(..., help="The robot's Algorand address."),
    index: Path | None = IndexOpt,
    app_id: int | None = AppOpt,
    no_sync: bool = NoSyncOpt,
    as_json: bool = JsonOpt,
) -> None:
    """A provider's record: bids, jobs won and lost, outcomes, earnings, collateral returned."""
    from algosdk import encoding

    from mob.robot_client.audit.reports import robot_report
    from mob.scripts.common import fail

    if not encoding.is_valid_address(address):
        fail(f"ADDRESS: {address!r} is not a valid Algorand address")
    _market_report(robot_report, address, index, app_id, no_sync, as_json, f"robot {address[:10]}…")


@app.command()
def balance(
    index: Path | None = IndexOpt, no_sync: bool = NoSyncOpt, as_json: bool = JsonOpt
) -> None:
    """Money flows per party over the indexed rounds; checks they add up to zero, fees included."""
    from mob.robot_client.audit.flows import balance_report

    with cli_errors():
        _, idx = _open(index, no_sync, as_json)
        rep = balance_report(idx)
    if as_json:
        emit(rep.as_dict(), True)
        return
    from rich.table import Table

    t = Table(
        title=f"money flows, rounds {rep.first_round}-{rep.last_round}: "
        + ("balanced" if rep.balanced else f"NOT balanced ({rep.total} µAlgo)")
    )
    for col in ("party", "received", "sent", "fees", "net"):
        t.add_column(col, justify="left" if col == "party" else "right")
    book = _book(idx)
    for a, p in sorted(rep.parties.items(), key=lambda kv: -abs(kv[1].net))[:25]:
        t.add_row(book.label(a), f"{p.received:,}", f"{p.sent:,}", f"{p.fees:,}", f"{p.net:,}")
    console.print(t)
    if not rep.balanced:
        raise typer.Exit(1)


@app.command()
def verify(
    index: Path | None = IndexOpt,
    app_id: int | None = AppOpt,
    no_sync: bool = NoSyncOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Re-verify every NFT delivered in the market (CIDs recomputed locally from IPFS content)."""
    from mob.robot_client.audit.reports import delivered_assets
    from mob.robot_client.ipfs.client import connect
    from mob.robot_client.maps.verify import verify_asset

    with cli_errors():
        algod, idx, template = _open_market(index, app_id, no_sync, as_json)
        items = delivered_assets(idx, template)
        results = []
        with connect() as ipfs:
            for d in items:
                rep = verify_asset(d["asset"], algod=algod, ipfs=ipfs)
                results.append({**d, "ok": rep.ok, "failed": rep.failed})
    ok = all(r["ok"] for r in results)
    emit(
        {"verified": len(results), "all_ok": ok, "assets": results}, as_json, title="delivered NFTs"
    )
    if not ok:
        raise typer.Exit(1)
