"""`mob order ...`: a client's procurement on chain (logic in mob.robot_client.customer).

Every order is journalled in its state directory (`$MOB_HOME/orders/<name>` unless
`--state-dir`): a killed `mob order run` is continued by `mob order resume <name>`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from pydantic import ValidationError

from mob.scripts.common import (
    JsonOpt,
    algo_amount,
    cli_errors,
    client_signer,
    deployed_market,
    emit,
    err_console,
    fail,
    validation_message,
)

if TYPE_CHECKING:
    from mob.robot_client.customer import Buyer

app = typer.Typer(
    help=(
        "Order a task from the robots (thesis Algorithm 2). Every step of an order is "
        "journalled in its state directory ($MOB_HOME/orders/NAME) before it is sent, so an "
        "order whose process died is continued with `mob order resume NAME`."
    ),
    no_args_is_help=True,
)

# OrderRequest field -> the flag that sets it (validation errors name the flag)
FLAGS = {
    "kind": "--kind",
    "cell": "--cell",
    "reserve_microalgo": "--reserve",
    "min_price_microalgo": "--min-price",
    "bid_window_s": "--bid-window",
    "exec_window_s": "--exec-window",
    "review_window_s": "--review-window",
    "metres_per_pixel": "--resolution",
    "hold_s": "--hold",
    "parts": "--part",
}
RESUME_HINT = "mob order resume"


def _flagged(message: str) -> str:
    """An `OrderError` naming a field, with the field's flag instead (`--bid-window: ...`)."""
    field, sep, rest = message.partition(": ")
    flag = {**FLAGS, "app_id": "--app-id"}.get(field)
    return f"{flag}: {rest}" if sep and flag else message


def orders_root() -> Path:
    from mob.core.settings import mob_home

    return mob_home() / "orders"


def _policy(text: str) -> Any:
    from mob.robot_client.customer import Policy

    try:
        return Policy(text.lower())
    except ValueError:
        fail(f"--policy: must be one of {', '.join(p.value for p in Policy)} (got {text!r})")


def bids_table(res: Any, book: Any = None) -> Any:
    from rich.table import Table

    from mob.core.labels import AddressBook, duration

    book = book or AddressBook()

    t = Table(
        title=f"job {res.job_id}: {res.kind} on {res.cell} (reserve {res.reserve_microalgo:,})"
    )
    for col in ("#", "bidder", "µAlgo", "round", "mesh notice"):
        t.add_column(col)
    for i, b in enumerate(res.bids, 1):  # on chain only: notices just confirm them
        t.add_row(
            str(i),
            book.label(b.bidder),
            f"{b.price_microalgo:,}",
            str(b.round or ""),
            "heard" if b.notice else "",
        )
    t.caption = " → ".join(f"{k} {duration(v)}" for k, v in res.timeline_s.items())
    return t


def _decide(res: Any, report: Any) -> tuple[bool, str]:
    err_console.print(
        f"asset {res.asset_id}: verification {'passed' if report.ok else 'FAILED'}"
        f" {', '.join(report.failed)}"
    )
    if typer.confirm("confirm and pay?", default=bool(report.ok), err=True):
        return True, ""
    return False, str(typer.prompt("reason for rejecting", err=True))


def _open_buyer(
    app: int,
    algod: Any,
    key: Path | None,
    ipfs_api: str | None,
    connect: list[str],
    request_window: int = 6,
) -> Buyer:
    from mob.robot_client.customer import Buyer
    from mob.robot_client.ipfs.client import IpfsClient

    signer = client_signer(key)
    mesh = None
    if connect:
        from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

        mesh = MeshTransport(MeshConfig(connect=connect), signer.private_key)
    return Buyer(
        algod, app, signer, ipfs=IpfsClient(ipfs_api), mesh=mesh, request_window=request_window
    )


def _drive(buyer: Buyer, call: Callable[[Any], Any], as_json: bool, name: str, sdir: Path) -> Any:
    """Run `call(progress)` with the live bids table (unless --json); on Ctrl-C say how to
    continue; always close the buyer's mesh session and IPFS client."""
    err_console.print(f"order {name}: journal in {sdir} (continue it with `{RESUME_HINT} {name}`)")
    try:
        if as_json:
            return call(None)
        from rich.live import Live

        from mob.scripts.common import address_book

        book = address_book()  # once: the table is redrawn on every bid
        with Live(console=err_console, refresh_per_second=4, transient=False) as live:
            return call(lambda step, r: live.update(bids_table(r, book)))
    except KeyboardInterrupt:
        err_console.print(
            f"interrupted: order {name} is journalled in {sdir}; continue it with "
            f"`{RESUME_HINT} {name}`"
        )
        raise typer.Exit(130) from None
    finally:
        _close(buyer)


def _close(buyer: Buyer) -> None:
    """The buyer's mesh session and IPFS client, always closed."""
    if buyer.mesh is not None:
        buyer.mesh.close()
    if buyer.ipfs is not None:
        buyer.ipfs.close()


@app.command("run")
def run_order(
    kind: str = typer.Option("map", "--kind", help="map | image | process | relay."),
    cell: str | None = typer.Option(None, "--cell", help="H3 cell id of the task."),
    at: str | None = typer.Option(None, "--at", help="LAT,LON of the task (res-12 cell)."),
    region: str | None = typer.Option(
        None,
        "--region",
        help="LAT,LON,RADIUS_M: map every task cell whose centre is inside - listed maps that "
        "verify are bought, the other cells ordered - then merge them into one mosaic.",
    ),
    parallel: int = typer.Option(
        2, "--parallel", min=1, max=32, help="--region: cell orders running at once."
    ),
    reserve: float = typer.Option(..., "--reserve", help="Reserve price, Algo."),
    min_price: float = typer.Option(
        0.0,
        "--min-price",
        help="Lowest bid the market accepts, Algo (default: reserve / 20; a floor under the "
        "auction, so a dust bid cannot lock it).",
    ),
    bid_window: int = typer.Option(20, "--bid-window", help="Auction length, s."),
    exec_window: int = typer.Option(300, "--exec-window", help="Time to deliver after it, s."),
    review_window: int = typer.Option(60, "--review-window", help="Review window, s."),
    resolution: float | None = typer.Option(None, "--resolution", help="Coarsest m/pixel."),
    hold: float | None = typer.Option(
        None, "--hold", help="relay / image / process: how long to stay there, simulated s."
    ),
    part: list[str] = typer.Option(
        [],
        "--part",
        help="A part of the task a robot may buy from another robot as a sub-job (Algorithm 1 "
        "hybrid mode), repeatable: image, for a --kind process job (a robot without a camera "
        "can then win it, buying the image from one that has).",
    ),
    key: Path | None = typer.Option(None, "--key", dir_okay=False, help="Client's mnemonic file."),
    app_id: int | None = typer.Option(None, "--app-id", help="Template (default: deployed)."),
    ipfs_api: str | None = typer.Option(None, "--ipfs-api", envvar="IPFS_API", help="IPFS RPC."),
    request_window: int = typer.Option(
        6,
        "--request-window",
        min=6,
        max=34,
        help="Job ids the request references (the next free one must be among them when it "
        "lands). Above 6, the extra ids go on calls to your box-reference carrier app (made "
        "once, 0.1 Algo held; one fee per 7 ids): for many clients ordering at once.",
    ),
    connect: list[str] = typer.Option([], "--connect", help="Zenoh endpoint (repeatable)."),
    auto: bool = typer.Option(False, "--auto", help="Decide with --policy, do not ask."),
    policy: str | None = typer.Option(
        None, "--policy", help="verify | accept | reject, with --auto (default verify)."
    ),
    name: str | None = typer.Option(
        None,
        "--name",
        help="Name of the order (default KIND-CELL-YYYYmmdd-HHMMSS); its journal lives in "
        "$MOB_HOME/orders/NAME.",
    ),
    state_dir: Path | None = typer.Option(
        None,
        "--state-dir",
        file_okay=False,
        help="Journal directory of this order (default $MOB_HOME/orders/NAME); must not hold "
        "another order.",
    ),
    retries: int = typer.Option(
        0,
        "--retries",
        min=0,
        max=10,
        help="Re-auction a job that ends liquidated or rejected up to N times, refusing the "
        "robots that failed it (on chain: their bids are rejected).",
    ),
    retry_reserve: str = typer.Option(
        "same",
        "--retry-reserve",
        help="Reserve of a re-auction: same, or raise (plus the collateral the failed robot "
        "paid you).",
    ),
    retry_deadline: float | None = typer.Option(
        None,
        "--retry-deadline",
        min=1.0,
        help="No re-auction starts later than this many s after the order was placed "
        "(default: no limit).",
    ),
    retry_no_bids: bool = typer.Option(
        False,
        "--retry-no-bids",
        help="With --retries: also request again a job that drew no bid (ours, not the "
        "thesis's: robots busy or a congested node); same task and reserve.",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Request a task, watch the auction, award, fund by rekey, verify the NFT, pay or reject.

    Every step is journalled before it is sent: if this process dies (kill -9, power loss),
    `mob order resume NAME` continues the same order without posting a second job, funding
    twice or paying twice. With --retries a failed job is requested again (same task, the
    failed robots excluded) until one settles.
    """
    from mob.engine.task import TaskKind
    from mob.robot_client.customer import (
        OrderRequest,
        RetryPolicy,
        cell_at,
        check_order_name,
        default_order_name,
        read_order,
    )
    from mob.robot_client.errors import OrderError
    from mob.robot_client.robot.config import parse_latlon

    if sum(x is not None for x in (cell, at, region)) != 1:
        fail("give exactly one of --cell H3, --at LAT,LON or --region LAT,LON,RADIUS_M")
    with cli_errors():
        if policy is not None and not auto:
            fail("--policy: only applies with --auto (without it you are asked)")
        pol = _policy(policy or "verify") if auto else None
        if retry_reserve not in ("same", "raise"):
            fail(f"--retry-reserve: {retry_reserve!r} must be same or raise")
        if retry_no_bids and not retries:
            fail("--retry-no-bids: only applies with --retries N (N >= 1)")
        retry = RetryPolicy(
            retries=retries,
            reserve="raise" if retry_reserve == "raise" else "same",
            deadline_s=retry_deadline,
            no_bids=retry_no_bids,
        )
        area = None
        if region is not None:
            from mob.robot_client.customer.region import parse_region, region_cells

            area = parse_region(region, "--region")
            if TaskKind.parse(kind) is not TaskKind.MAP:
                fail("--kind: a --region order maps its cells (--kind map)")
            try:
                target = region_cells(*area)[0]  # each cell's order gets its own cell
            except ValueError as exc:
                fail(f"--region: {exc}")
        elif cell is not None:
            target = cell
        else:
            target = cell_at(*parse_latlon(str(at), "--at"))
        try:
            order = OrderRequest(
                kind=TaskKind.parse(kind),
                cell=target,
                reserve_microalgo=algo_amount(reserve, "--reserve"),
                min_price_microalgo=algo_amount(min_price, "--min-price", zero_ok=True),
                bid_window_s=bid_window,
                exec_window_s=exec_window,
                review_window_s=review_window,
                metres_per_pixel=resolution,
                hold_s=hold,
                parts=tuple(part),  # type: ignore[arg-type]  # names, parsed by Kind
            )
        except ValidationError as exc:
            fail(
                "; ".join(
                    f"{FLAGS.get(str(e['loc'][0]), str(e['loc'][0]))}: {validation_message(e)}"
                    if e["loc"]
                    else _flagged(validation_message(e))
                    for e in exc.errors()
                )
            )
        try:
            default = (
                f"region-{time.strftime('%Y%m%d-%H%M%S')}"
                if area is not None
                else default_order_name(order)
            )
            order_name = check_order_name(name or default)
        except OrderError as exc:
            fail(f"--{exc}")
        sdir = (state_dir or orders_root() / order_name).expanduser()
        if sdir.exists() and not sdir.is_dir():
            fail(f"--state-dir: {sdir} is not a directory")
        if area is not None:
            _region(order, area, order_name, sdir, app_id, key, ipfs_api, connect, pol, retry,
                    parallel, as_json)  # fmt: skip
            return
        held = read_order(sdir)
        if held is not None and held.done:
            fail(
                f"--state-dir: {sdir} holds the finished order {held.name!r} (job "
                f"{held.job_id}, {held.outcome}); choose another --name or --state-dir"
            )
        if held is not None:
            fail(
                f"--state-dir: {sdir} already holds order {held.name!r} (job {held.job_id}, "
                f"step {held.step}); continue it with `{RESUME_HINT} --state-dir {sdir}` or "
                "choose another --name"
            )
        algod, app = deployed_market(app_id)
        buyer = _open_buyer(app, algod, key, ipfs_api, connect, request_window)
        try:
            buyer.preflight(order)  # nothing is created for an order the chain would refuse
        except OrderError as exc:
            fail(_flagged(str(exc)))
        res = _drive(
            buyer,
            lambda progress: buyer.run(
                order,
                policy=pol,
                decide=_decide,
                progress=progress,
                state_dir=sdir,
                name=order_name,
                retry=retry,
            ),
            as_json,
            order_name,
            sdir,
        )
    emit(res, as_json, render=_render_result)


@app.command("resume")
def resume_order(
    name: str | None = typer.Argument(
        None, help="Order name: its journal is in $MOB_HOME/orders/NAME (`mob order list`)."
    ),
    state_dir: Path | None = typer.Option(
        None,
        "--state-dir",
        file_okay=False,
        help="Journal directory of the order (instead of NAME).",
    ),
    key: Path | None = typer.Option(
        None, "--key", dir_okay=False, help="Client's mnemonic file (the same)."
    ),
    ipfs_api: str | None = typer.Option(None, "--ipfs-api", envvar="IPFS_API", help="IPFS RPC."),
    connect: list[str] = typer.Option([], "--connect", help="Zenoh endpoint (repeatable)."),
    auto: bool = typer.Option(
        False, "--auto", help="Decide with --policy (default: as the order was run)."
    ),
    policy: str | None = typer.Option(
        None, "--policy", help="verify | accept | reject (default: the recorded one)."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Continue an order whose `mob order run` (or resume) process died.

    Settles the groups the journal holds as pending (resending their identical bytes), then
    continues from the chain's state: the same job, the same escrow key, the recorded accept /
    reject decision. The Template and the order's parameters come from the journal; the key
    must be the one that placed the order. A finished order just prints its result.
    """
    from mob.robot_client.customer import Policy, check_order_name, read_order

    if (name is None) == (state_dir is None):
        fail("give the order NAME or --state-dir DIR (exactly one)")
    with cli_errors():
        if name is not None:
            name = check_order_name(name)  # a name, never a path out of $MOB_HOME/orders
        sdir = (state_dir or orders_root() / str(name)).expanduser()
        from mob.robot_client.customer.region import REGION_FILE

        if (sdir / REGION_FILE).is_file():
            _region_resume(sdir, key, ipfs_api, connect, as_json)
            return
        info = read_order(sdir)
        if info is None:
            what = "--state-dir" if state_dir is not None else "NAME"
            fail(f"{what}: no order journal in {sdir} (`mob order list` shows the orders)")
        assert info is not None
        if info.done and info.result is not None:
            emit(info.result, as_json, render=_render_result)
            return
        pol = None
        if policy is not None:
            pol = _policy(policy)
        elif auto and info.record.policy is None:
            pol = Policy.VERIFY
        algod, app = deployed_market(info.record.app_id)
        buyer = _open_buyer(app, algod, key, ipfs_api, connect)
        res = _drive(
            buyer,
            lambda progress: buyer.resume(sdir, policy=pol, decide=_decide, progress=progress),
            as_json,
            info.name,
            sdir,
        )
    emit(res, as_json, render=_render_result)


@app.command("list")
def list_cmd(
    root: Path | None = typer.Option(
        None,
        "--root",
        file_okay=False,
        help="Directory of the order journals (default $MOB_HOME/orders).",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """The journalled orders: job, step reached, outcome, whether anything is pending."""
    from mob.robot_client.customer import list_orders

    with cli_errors():
        orders = list_orders((root or orders_root()).expanduser())
    if as_json:
        emit([o.model_dump(mode="json", exclude={"result"}) for o in orders], True)
        return
    from mob.scripts.common import console, make_table

    t = make_table(
        "orders",
        ("name", "job", "step", "outcome", "pending", "process", "state dir"),
        left=("name", "step", "outcome", "process", "state dir"),
    )
    for o in orders:
        proc = f"running (pid {o.pid})" if o.pid else ("-" if o.done else "stopped: resume it")
        if o.pid and o.waiting:
            proc += "; " + "; ".join(w.describe() for w in o.waiting)
        t.add_row(
            o.name,
            str(o.job_id or "-"),
            o.step,
            o.outcome
            + (f" (attempt {o.result.attempt + 1})" if o.result and o.result.attempt else ""),
            str(o.pending_intents),
            proc,
            o.state_dir,
        )
    console.print(t)


def _render_result(res: Any) -> None:
    from mob.core.labels import duration
    from mob.scripts.common import print_kv

    heard = sum(1 for b in res.bids if b.notice)
    print_kv(
        f"order {res.job_id}",
        {
            "outcome": res.outcome,
            "task": f"{res.kind} on cell {res.cell}",
            "bids on chain (mesh notice heard)": f"{len(res.bids)} ({heard})",
            "winner": res.winner or "-",  # print_kv names it
            "price µAlgo": f"{res.price_microalgo:,} (reserve {res.reserve_microalgo:,})",
            "collateral µAlgo": f"{res.collateral_microalgo:,}",
            "Job app / escrow": f"{res.job_app} / {res.escrow}",
            "NFT": res.asset_id or "-",
            "verified": res.verify_ok if not res.failed_checks else res.failed_checks,
            "reason": res.reason or "-",
            "timeline (since placed)": ", ".join(
                f"{k} {duration(v)}" for k, v in res.timeline_s.items()
            ),
            "journal (resumes)": f"{res.state_dir or '-'} ({res.resumes})",
            **_attempt_rows(res),
        },
    )


def _attempt_rows(res: Any) -> dict[str, Any]:
    """The re-auction's chain of attempts, oldest first (nothing for a first attempt)."""
    if not res.attempt:
        return {}
    from mob.scripts.common import address_book

    book = address_book()
    rows = {
        f"attempt {a.attempt + 1}": f"job {a.job_id} {a.outcome}, won by "
        f"{book.label(a.winner) if a.winner else '-'} at {a.price_microalgo:,} µAlgo"
        f" (collateral to you {a.collateral_received_microalgo:,})"
        for a in res.attempts
    }
    rows[f"attempt {res.attempt + 1}"] = (
        f"job {res.job_id} {res.outcome}, reserve {res.reserve_microalgo:,} µAlgo, excluding "
        + (", ".join(book.label(x) for x in res.excluded) or "nobody")
    )
    return rows


@app.command("show")
def show(
    job_id: int = typer.Argument(..., help="Job id on the Template."),
    app_id: int | None = typer.Option(None, "--app-id", help="Template (default: deployed)."),
    as_json: bool = JsonOpt,
) -> None:
    """The job's box on the Template and, once awarded, its Job app state."""
    from mob.contracts.clients.job_client import JobClient
    from mob.contracts.clients.template_client import TemplateClient

    with cli_errors():
        algod, app = deployed_market(app_id)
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


def _region(
    order: Any,
    area: tuple[float, float, float],
    name: str,
    sdir: Path,
    app_id: int | None,
    key: Path | None,
    ipfs_api: str | None,
    connect: list[str],
    policy: Any,
    retry: Any,
    parallel: int,
    as_json: bool,
) -> None:
    """`mob order run --region`: buy, order, merge (`RegionOrder`)."""
    from mob.robot_client.customer.region import REGION_FILE, RegionOrder
    from mob.robot_client.customer.review import Policy
    from mob.robot_client.errors import OrderError

    if sdir.exists() and any(sdir.iterdir()) and not (sdir / REGION_FILE).is_file():
        fail(f"--state-dir: {sdir} holds something else than a region order; choose another")
    algod, app = deployed_market(app_id)
    buyer = _open_buyer(app, algod, key, ipfs_api, connect)
    try:
        buyer.preflight(order)
    except OrderError as exc:
        fail(_flagged(str(exc)))
    ro = RegionOrder.open(
        buyer,
        sdir,
        name=name,
        lat=area[0],
        lon=area[1],
        radius_m=area[2],
        order=order,
        parallel=parallel,
        policy=policy or Policy.VERIFY,
        retry=retry,
    )
    err_console.print(
        f"region {name}: {len(ro.rec.cells)} cells; journal in {sdir} (continue it with "
        f"`{RESUME_HINT} {name}`)"
    )
    _region_drive(ro, buyer, as_json)


def _region_resume(
    sdir: Path, key: Path | None, ipfs_api: str | None, connect: list[str], as_json: bool
) -> None:
    from mob.robot_client.customer.region import REGION_FILE, RegionOrder, RegionRecord

    rec = RegionRecord.model_validate_json((sdir / REGION_FILE).read_text())
    algod, app = deployed_market(rec.app_id)
    buyer = _open_buyer(app, algod, key, ipfs_api, connect)
    _region_drive(RegionOrder.reopen(buyer, sdir), buyer, as_json)


def _region_drive(ro: Any, buyer: Any, as_json: bool) -> None:
    def say(cell: str, what: str) -> None:
        if not as_json:
            err_console.print(f"  {cell}: {what}")

    try:
        res = ro.run(progress=say)
    except KeyboardInterrupt:
        err_console.print(f"interrupted: continue it with `{RESUME_HINT} {ro.rec.name}`")
        raise typer.Exit(130) from None
    finally:
        _close(buyer)
    emit(res, as_json, render=_render_region)
    if res.mosaic is None:
        raise typer.Exit(1)


def _render_region(res: Any) -> None:
    from mob.scripts.common import console, make_table, print_kv

    t = make_table(
        f"region {res.name}: {len(res.cells)} cells",
        ("cell", "how", "asset", "job", "price µAlgo"),
        left=("cell", "how"),
    )
    for c in res.cells:
        t.add_row(
            c.cell, c.fate, str(c.asset_id or "-"), str(c.job_id or "-"), f"{c.price_microalgo:,}"
        )
    console.print(t)
    m = res.mosaic
    print_kv(
        "mosaic" if m else "no mosaic yet",
        {
            "spent µAlgo": f"{res.spent_microalgo:,}",
            "cells without a map": ", ".join(res.missing_cells) or "-",
            **(
                {
                    "raster": f"{m.width_px} x {m.height_px} px at {m.metres_per_pixel:g} m/px",
                    "gap": f"{m.gap_pixels:,} of {m.region_pixels:,} px",
                    **{f"{k} file": v for k, v in m.files.items()},
                    **{f"{k} CID": v for k, v in m.cids.items()},
                }
                if m
                else {}
            ),
        },
    )
