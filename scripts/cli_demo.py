"""`mob demo`: the market demo (default) or the foundation demo (`--foundation`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import typer

from mob.scripts.common import JsonOpt, cli_errors, console, emit, err_console, fail

if TYPE_CHECKING:
    from mob.robot_client.robot.config import Bidding
    from mob.robot_client.tools.market_demo import Orders


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(
        data_dir: Path | None = typer.Option(
            None,
            "--data-dir",
            file_okay=False,
            help="Where the demo's state lives (default $MOB_HOME/demo).",
        ),
        foundation: bool = typer.Option(
            False, "--foundation", help="Run the foundation demo (localnet, payment, app) only."
        ),
        seed: int = typer.Option(7, "--seed", help="Seed of robot positions and task cells."),
        robots: int = typer.Option(6, "--robots", help="Table 4.7 robots to start (1-9)."),
        tasks: int = typer.Option(5, "--tasks", help="Tasks the client orders."),
        time_scale: float = typer.Option(40.0, "--time-scale", help="Simulated s per wall s."),
        resale: bool = typer.Option(
            True,
            "--resale/--no-resale",
            help="Then resell one map: a second client orders the same cell and a robot buys "
            "the existing map instead of making one (make or buy).",
        ),
        mesh: bool = typer.Option(
            False,
            "--mesh",
            help="Run the market over the emulated lunar mesh (ns-3, as root): a robot cut off "
            "behind a ridge, a relay hired on the market, an Earth blackout during an auction.",
        ),
        earth_delay: float = typer.Option(
            2.5, "--earth-delay", min=0.0, max=10.0, help="--mesh: Earth link one way, s."
        ),
        auction: str = typer.Option(
            "once",
            "--auction",
            help="How the robots bid. once: one bid each at its price (Algorithm 1), so a seed "
            "gives the same tables every run; descending: re-bid one step under the best rival "
            "down to the floor (thesis 4.3, the daemons' default), whose final prices and bid "
            "counts depend on which bid reaches the chain first.",
        ),
        orders: str = typer.Option(
            "sequential",
            "--orders",
            help="sequential: each order waits for the previous job to settle (repeatable); "
            "concurrent: orders 1.5 s apart while earlier jobs run (robots price from "
            "mid-drive, ids follow the interleaving).",
        ),
        moves: bool = typer.Option(
            False,
            "--moves",
            help="Then the market's other moves (about 2 more minutes): a seventh robot wins a "
            "job and dies once it is funded, the job is liquidated and re-auctioned without it; "
            "and a region order of two cells is merged into one GeoTIFF mosaic on IPFS.",
        ),
        as_json: bool = JsonOpt,
    ) -> None:
        """Run the end-to-end market: localnet, IPFS, Zenoh, six robot daemons, five orders,
        then one resale (a robot buys an existing map instead of making one); with --moves,
        a re-auction of a failed job and a region order's mosaic."""
        from mob.core.settings import mob_home

        out = err_console if as_json else console
        base = data_dir or mob_home() / "demo"
        if (mesh or foundation) and ((auction, orders) != ("once", "sequential") or moves):
            fail(
                "--auction, --orders and --moves apply to the market demo, not to --mesh or "
                "--foundation"
            )
        if mesh:
            _mesh_demo(base / "mesh", seed, robots, tasks, resale, time_scale, earth_delay, as_json)
            return
        if foundation:
            _foundation(base / "localnet", as_json)
            return
        from mob.robot_client.tools.market_demo import DemoOptions, run_market_demo

        with cli_errors():
            if auction not in ("once", "descending"):
                fail(f"--auction must be once or descending (got {auction!r})")
            if orders not in ("sequential", "concurrent"):
                fail(f"--orders must be sequential or concurrent (got {orders!r})")
            opts = DemoOptions(
                seed=seed,
                robots=robots,
                tasks=tasks,
                time_scale=time_scale,
                resale=resale,
                auction=cast("Bidding", auction),
                orders=cast("Orders", orders),
                moves=moves,
            )
            out.print(
                f"[bold]mob market demo[/] (seed {seed}, time scale {time_scale:g}x, auction "
                f"{auction}, orders {orders}"
                + (", repeatable per seed)" if opts.repeatable else ")")
            )
            result = run_market_demo(base / "market", lambda m: out.print(f"[cyan]•[/] {m}"), opts)
        emit(result, as_json, render=_render_market)


def _mesh_demo(
    run_dir: Path,
    seed: int,
    robots: int,
    tasks: int,
    resale: bool,
    time_scale: float,
    earth_delay: float,
    as_json: bool,
) -> None:
    from mob.robot_client.tools.mesh_demo import MeshDemoOptions, run_mesh_demo
    from mob.simulation.emulation.emulator import check_machine

    out = err_console if as_json else console
    with cli_errors():
        check_machine()
        opts = MeshDemoOptions(
            seed=seed,
            robots=robots,
            tasks=tasks,
            resale=resale,
            time_scale=time_scale,
            earth_delay_s=earth_delay,
        )
        out.print(
            f"[bold]mob mesh demo[/] (seed {seed}, time scale {time_scale:g}x, Earth link "
            f"{earth_delay:g} s each way)"
        )
        from rich.markup import escape

        # the lines name their source in brackets ([ground], [mesh], [r2]): not rich markup
        result = run_mesh_demo(run_dir, opts, lambda m: out.print(f"[cyan]•[/] {escape(m)}"))
    emit(result, as_json, render=_render_mesh)


def _render_mesh(result: Any) -> None:
    from rich.table import Table

    names = result.get("names", {})
    t = Table(title=f"jobs on Template {result['app_id']} over the emulated mesh")
    for col in (
        "ordered by",
        "job",
        "kind",
        "cell",
        "winner",
        "Algo",
        "bids",
        "outcome",
        "verified",
    ):
        t.add_column(col)
    audited = result.get("audit", {}).get("jobs", {})
    resale = result.get("resale")
    for who, rows in (
        ("ground", result.get("orders", [])),
        ("robot", result.get("relay_orders", [])),
        ("ground", result.get("market_orders", [])),
        ("ground, client 2", [resale] if resale else []),
    ):
        for r in rows:
            # bids as the audit read them from every block; the client's own list is what its
            # follower had read when the auction closed (across the Earth link, often none yet)
            bids = audited.get(str(r["job_id"]), {}).get("bids", len(r.get("bids", [])))
            t.add_row(
                who,
                str(r["job_id"]),
                r["kind"],
                r["cell"],
                names.get(r.get("winner") or "", "-"),
                f"{r['price_microalgo'] / 1e6:.3f}",
                str(bids),
                r["outcome"],
                str(r.get("verify_ok")),
            )
    console.print(t)
    if resale:
        same = resale.get("asset_id") == resale.get("resold_asset")
        console.print(
            f"resale: map NFT {resale.get('resold_asset')} of the far cell listed by the ground; "
            f"job {resale['job_id']} {resale['outcome']}, "
            + (
                "the robot bought and delivered that NFT instead of driving behind the ridge"
                if same
                else f"delivered NFT {resale.get('asset_id')} (made, not bought)"
            )
        )
    kinds = [e.get("kind") for e in result.get("events", [])]
    console.print(
        f"cut-offs {kinds.count('cutoff')}, reconnections {kinds.count('reconnect')}, Earth "
        f"blackouts {kinds.count('blackout')}, relay decided by BackPropagation: "
        f"{any(e.get('kind') == 'bp' and e.get('relay') for e in result.get('events', []))}"
    )
    m = result.get("mesh_stats", {})
    console.print(
        f"ns-3 captures: {m.get('frames')} frames, {m.get('flows')} flows "
        f"({m.get('relayed_flows')} relayed over 2+ hops); pictures: "
        + ", ".join(result.get("pictures", []))
    )
    audit = result.get("audit", {})
    if audit.get("jobs"):
        console.print(
            "audit (from blocks): "
            + ", ".join(f"job {j} {v['status']}" for j, v in audit["jobs"].items())
            + f"; money flows balance: {audit.get('balanced')}"
        )
    console.print(
        f"run directory {result['run_dir']} (mob mesh stats --run-dir {result['run_dir']})"
    )


def _render_market(result: Any) -> None:
    from rich.table import Table

    t = Table(title=f"auctions on Template {result['app_id']}")
    for col in (
        "job",
        "kind",
        "cell",
        "winner",
        "mode",
        "Algo",
        "offers",
        "driven m",
        "NFT",
        "verified",
        "outcome",
    ):
        t.add_column(col)
    for j in result["jobs"]:
        t.add_row(
            str(j["job"]),
            j["kind"],
            j["cell"],
            j["winner"],
            j.get("mode", ""),
            f"{j['price_algo']:.3f}",
            str(j["offers"]),
            f"{j['distance_m']:.1f}",
            j.get("nft", ""),
            str(j["verified"]),
            j["outcome"],
        )
    console.print(t)
    r = Table(title="robots")
    for col in ("robot", "offers", "won", "completed", "driven m", "earned Algo"):
        r.add_column(col)
    for x in result["robots"]:
        r.add_row(
            x["robot"],
            str(x["offers"]),
            str(x["won"]),
            str(x["completed"]),
            f"{x['distance_m']:.1f}",
            f"{x['earned_algo']:.3f}",
        )
    console.print(r)
    rs = result.get("resale")
    if rs:
        console.print(
            f"make or buy: the map NFT of cell {rs['cell']} (pioneer {rs['pioneer']}) "
            f"listed at {rs['list_price_algo']:.3f} Algo, bought by {rs['bought_by'] or '-'} "
            f"for job {rs['job']} (pioneer commission {rs['commission_algo']:.3f} Algo), "
            f"same NFT delivered: {rs['delivered_same_nft']}, {rs['outcome']}"
        )
    console.print(
        f"NFTs minted {result['nfts_minted']}, settled {result['settled']}/{len(result['jobs'])}"
        + (
            f"; seed {result['seed']}: the lines above are the same on every run"
            if result.get("repeatable")
            else ""
        )
    )
    # what follows depends on which bid reached the chain first, and on the fees it cost
    if result.get("moves"):
        _render_moves(result["moves"])
    m = result["money"]
    console.print(
        "on chain: bids per job "
        + "/".join(str(j["bids"]) for j in result["jobs"])
        + "; NFT ids "
        + "/".join(str(j["asset"] or "-") for j in result["jobs"])
        + "; net of fees "
        + ", ".join(f"{x['robot']} {x['net_algo']:+.3f}" for x in result["robots"])
        + f" Algo; client {m['client_net_algo']:+.3f} Algo, robots {m['robots_net_algo']:+.3f} "
        "Algo; "
        + (
            f"audit over rounds {m['audit_rounds'][0]}-{m['audit_rounds'][1]}: "
            f"balanced={m['audit_balanced']} (net {m['audit_total_net_microalgo']} µAlgo, "
            f"fees {m['fees_microalgo']:,} µAlgo)"
            if "audit_balanced" in m
            else f"audit unavailable: {m.get('audit_error')}"
        )
    )
    console.print(f"elapsed {result['elapsed_s']} s; robot logs in {result['logs']}")


def _foundation(data_dir: Path, as_json: bool) -> None:
    from mob.localnet.demo import run_foundation_demo

    out = err_console if as_json else console
    with cli_errors():
        result = run_foundation_demo(data_dir, lambda m: out.print(f"[cyan]•[/] {m}"))
    if as_json:
        emit(result, True)
        return
    from rich.table import Table

    t = Table(title="confirmed rounds")
    t.add_column("step")
    t.add_column("round", justify="right")
    for k, v in result["rounds"].items():
        t.add_row(k, str(v))
    console.print(t)
    b = Table(title="balances (µAlgo)")
    b.add_column("account")
    b.add_column("µAlgo", justify="right")
    for k, v in result["balances_microalgo"].items():
        b.add_row(k, f"{v:,}")
    console.print(b)
    s = Table(title=f"app {result['app_id']} global state")
    s.add_column("key")
    s.add_column("value")
    for k, v in result["app_global_state"].items():
        s.add_row(k, str(v))
    console.print(s)


def _render_moves(moves: Any) -> None:
    from mob.scripts.common import make_table

    ra = moves["reauction"]
    t = make_table(
        f"re-auction of cell {ra['cell']}: {ra['outcome']} (excluded: "
        f"{', '.join(ra['excluded']) or '-'})",
        ("attempt", "job", "winner", "Algo", "collateral to client", "outcome"),
        left=("winner", "outcome"),
    )
    for a in ra["attempts"]:
        t.add_row(
            str(a["attempt"]),
            str(a["job"]),
            a["winner"],
            f"{a['price_algo']:.3f}",
            f"{a['collateral_received_algo']:.3f}",
            a["outcome"],
        )
    console.print(t)
    rg = moves["region"]
    t = make_table(
        f"region {rg['centre'][0]:.6f},{rg['centre'][1]:.6f} radius {rg['radius_m']:g} m: "
        f"{len(rg['cells'])} cells, {rg['spent_algo']:.3f} Algo",
        ("cell", "fate", "job", "winner", "Algo", "NFT"),
        left=("fate", "winner"),
    )
    for c in rg["cells"]:
        t.add_row(
            c["cell"], c["fate"], str(c["job"]), c["winner"], f"{c['price_algo']:.3f}",
            str(c["asset"]),
        )  # fmt: skip
    console.print(t)
    m = rg.get("mosaic")
    if m:
        console.print(
            f"mosaic: {m['sources']} cell maps, {m['width_px']}x{m['height_px']} px at "
            f"{m['metres_per_pixel']:g} m/px, {m['gap_pixels']} gap pixels; "
            f"{m['files'].get('geotiff')} (IPFS {m['cids'].get('geotiff', '-')})"
        )
    else:
        console.print(f"no mosaic: cells without a map {', '.join(rg['missing_cells'])}")
