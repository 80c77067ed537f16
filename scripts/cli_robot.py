"""`mob robot ...`: run a robot bidder daemon and show its state (logic in mob.robot_client.robot)."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import cast

import typer

from mob.scripts.common import (
    JsonOpt,
    algo_amount,
    cli_errors,
    console,
    emit,
    fail,
    validation_message,
)

app = typer.Typer(
    help="Robot bidder daemons (one robot per process, or a fleet of agents in one).",
    no_args_is_help=True,
)


def _state_dir(state_dir: Path | None, datasheet: str) -> Path:
    from mob.core.settings import mob_home

    return state_dir or mob_home() / "robots" / datasheet


@app.command()
def run(
    datasheet: str = typer.Option(..., "--datasheet", help="Datasheet name, e.g. j100_0003."),
    datasheet_file: Path | None = typer.Option(
        None,
        "--datasheet-file",
        dir_okay=False,
        help="JSON list of your own robots' datasheets (the fields and format of the shipped "
        "engine/data/datasheets.json) to take --datasheet from; default the shipped ones "
        "(thesis Tables 4.7 and 6.4).",
    ),
    key: Path = typer.Option(
        ..., "--key", dir_okay=False, help="File with the owner's 25-word mnemonic."
    ),
    start: str | None = typer.Option(None, "--start", help="Start position LAT,LON (deg)."),
    lander: str | None = typer.Option(None, "--lander", help="Lander LAT,LON (local frame)."),
    state_dir: Path | None = typer.Option(
        None,
        "--state-dir",
        file_okay=False,
        help="Journal + status dir (default $MOB_HOME/robots/NAME).",
    ),
    app_id: int | None = typer.Option(None, "--app-id", help="Template app (default: deployed)."),
    ipfs_api: str | None = typer.Option(None, "--ipfs-api", envvar="IPFS_API", help="IPFS RPC."),
    connect: list[str] = typer.Option([], "--connect", help="Zenoh endpoint (repeatable)."),
    listen: list[str] = typer.Option([], "--listen", help="Zenoh listen endpoint (repeatable)."),
    time_scale: float = typer.Option(1.0, "--time-scale", help="Simulated s per wall s."),
    capacity: int = typer.Option(1, "--capacity", help="Auctions led + jobs won at once."),
    margin: float = typer.Option(0.2, "--margin", help="Profit margin of the first bid."),
    floor_margin: float = typer.Option(0.0, "--floor-margin", help="Re-bid floor over cost."),
    bidding: str = typer.Option(
        "descending",
        "--bidding",
        help="descending: re-bid one contract step under the best rival down to the floor "
        "(thesis 4.3); once: a single bid at the first price (Algorithm 1).",
    ),
    contention: str = typer.Option(
        "none",
        "--contention",
        help="none: bid as soon as the auction calls for it (the thesis); listen: announce each "
        "bid on the mesh just before sending it and hold one an announced rival would make the "
        "chain refuse, at most --intent-hold s per job state (needs --connect or --listen).",
    ),
    intent_hold: float = typer.Option(
        3.0, "--intent-hold", help="With --contention listen: longest hold per job state, s."
    ),
    intent_listen: float = typer.Option(
        0.0,
        "--intent-listen",
        min=0.0,
        max=30.0,
        help="With --contention listen: the longest wait, s, between announcing a bid and "
        "sending it (this x price / reserve: cheaper bids go first), so that a rival who "
        "announced a lower one at the same time is heard first (0: at once).",
    ),
    service_radius: float | None = typer.Option(
        None,
        "--service-radius",
        help="Operating area, m: decline (unpriced) every job whose cell centre is farther "
        "from the robot; default every cell, as the thesis's robots do.",
    ),
    poll: float = typer.Option(0.5, "--poll", help="Chain poll interval, s."),
    terrain_seed: int = typer.Option(0, "--seed", help="Terrain seed of the simulation."),
    scenario: Path | None = typer.Option(
        None,
        "--scenario",
        dir_okay=False,
        help="Mesh scenario file (.toml/.json, `mob mesh up --scenario`): drive on its DEM, "
        "around its ridges, instead of the procedural one.",
    ),
    relay_reserve: float | None = typer.Option(
        None,
        "--relay-reserve",
        help="With --scenario: before driving to a won task, check with BackPropagation that "
        "its goal stays in reach of the lander and, if not, hire a relay on the market (a "
        "RELAY job) paying at most this, Algo.",
    ),
    relay_hold: float = typer.Option(
        3600.0, "--relay-hold", help="How long the hired relay holds its point, simulated s."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Run one robot: follow jobs (chain + Zenoh), bid, execute in the simulation, deliver."""
    from mob.engine.errors import DatasheetError, UnknownDatasheetError
    from mob.robot_client.health.failure_policy import Unhealable
    from mob.robot_client.robot.config import (
        DEFAULT_LANDER,
        Bidding,
        Contention,
        DaemonConfig,
        RelayPolicy,
        parse_latlon,
        resolve_datasheet,
    )
    from mob.robot_client.robot.daemon import RobotDaemon, exit_unhealable
    from mob.robot_client.robot.state import read_status

    with cli_errors():
        if bidding not in ("descending", "once"):
            fail(f"--bidding must be descending or once (got {bidding!r})")
        if contention not in ("none", "listen"):
            fail(f"--contention must be none or listen (got {contention!r})")
        if contention == "listen" and not (connect or listen):
            fail("--contention: listen needs the mesh (--connect or --listen)")
        relay = None
        if relay_reserve is not None:
            reserve_micro = algo_amount(relay_reserve, "--relay-reserve")
            relay = RelayPolicy(reserve_microalgo=reserve_micro, hold_s=relay_hold)
        try:  # before anything else: a wrong name or file is the likelier mistake
            resolve_datasheet(datasheet, datasheet_file)
        except UnknownDatasheetError as exc:
            fail(f"--datasheet: {exc}")
        except DatasheetError as exc:
            fail(f"--datasheet-file: {exc}")
        cfg = DaemonConfig(
            datasheet=datasheet,
            datasheet_file=datasheet_file,
            key_file=key,
            state_dir=_state_dir(state_dir, datasheet),
            start=parse_latlon(start, "--start") if start else None,
            lander=parse_latlon(lander, "--lander") if lander else DEFAULT_LANDER,
            app_id=app_id,
            ipfs_api=ipfs_api,
            mesh_connect=connect,
            mesh_listen=listen,
            time_scale=time_scale,
            capacity=capacity,
            margin=margin,
            floor_margin=floor_margin,
            bidding=cast(Bidding, bidding),
            contention=cast(Contention, contention),
            intent_hold_s=intent_hold,
            intent_listen_s=intent_listen,
            service_radius_m=service_radius,
            poll_s=poll,
            terrain_seed=terrain_seed,
            scenario=scenario,
            relay=relay,
        )
        logging.getLogger("mob.robot_client").setLevel(logging.INFO)  # what the robot does
        if not logging.getLogger().handlers:
            logging.basicConfig(format="%(asctime)s %(name)s %(levelname)s %(message)s")
        daemon = RobotDaemon(cfg)
        if not as_json:
            console.print(
                f"robot [bold]{datasheet}[/] {daemon.me.address} on Template "
                f"{daemon.tc.app_id}; state in {cfg.state_dir} (Ctrl-C to stop)"
            )
        try:
            daemon.run()
        except Unhealable as exc:  # disk full, corrupt journal: for a supervisor to restart
            raise typer.Exit(exit_unhealable(exc)) from None
        emit(read_status(cfg.state_dir), as_json, render=_render)


@app.command()
def fleet(
    config: Path = typer.Option(
        ...,
        "--config",
        dir_okay=False,
        help='JSON file {"robots": [...]}: one `mob robot run` configuration per agent (the '
        "fields of DaemonConfig: datasheet, key_file, state_dir, start, app_id, ipfs_api, "
        "mesh_connect, ...); each needs a key and a state directory of its own.",
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Run many robot agents in one process, each exactly as `mob robot run` would run it.

    For market benchmarks, where one interpreter per robot does not fit the cores: every agent
    has its own key, journal, status and lock (a second daemon or fleet on its state directory
    is refused) and survives a kill -9 of the process as a daemon does. Ctrl-C stops them all.
    """
    import json

    from pydantic import ValidationError

    from mob.robot_client.robot.fleet import Fleet, FleetConfig
    from mob.robot_client.robot.state import read_status

    with cli_errors():
        try:
            raw = json.loads(config.read_text())
        except FileNotFoundError:
            fail(f"--config: no such file {config}")
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            fail(f"--config: not a JSON file ({exc})")
        try:
            cfg = FleetConfig.model_validate(raw)
        except ValidationError as exc:
            e = exc.errors()[0]
            where = ".".join(str(p) for p in e["loc"])
            fail(f"--config: {where + ': ' if where else ''}{validation_message(e)}")
        for i, robot in enumerate(cfg.robots):
            if not robot.key_file.is_file():
                fail(f"--config: robots.{i}.key_file: no such file {robot.key_file}")
        logging.getLogger("mob.robot_client").setLevel(logging.INFO)
        root = logging.getLogger()
        if not root.handlers:
            logging.basicConfig()
        for handler in root.handlers:  # each agent's thread is named after it
            handler.setFormatter(
                logging.Formatter("%(asctime)s %(threadName)s %(name)s %(levelname)s %(message)s")
            )
        agents = Fleet(cfg)
        if not as_json:
            console.print(
                f"fleet of {len(agents.daemons)} robots on Template "
                f"{agents.daemons[0].tc.app_id} (Ctrl-C to stop)"
            )
        codes = agents.run()
    rows = [
        {"agent": name, "exit": codes.get(name, 0), **_brief(read_status(d.cfg.state_dir))}
        for name, d in zip(agents.names, agents.daemons, strict=True)
    ]
    emit(rows, as_json, render=_render_fleet)
    worst = max(codes.values(), default=0)
    if agents.stuck:
        # their threads may sit in a Zenoh session's native close, and an interpreter exit
        # then aborts tearing them down (exit -6 seen at 100 agents); every journal and
        # status is written, so the process leaves without them
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(worst)
    if worst:
        raise typer.Exit(worst)


def _brief(s: object) -> dict[str, object]:
    from mob.robot_client.robot.state import RobotStatusFile

    assert isinstance(s, RobotStatusFile)
    outcomes = [r.outcome for r in s.jobs.values() if r.outcome]
    return {
        "robot": s.robot,
        "address": s.address,
        "bids": s.bids_placed,
        "won": sum(1 for o in outcomes if o == "settled"),
        "distance_m": round(s.distance_m, 1),
    }


def _render_fleet(rows: object) -> None:
    from mob.scripts.common import make_table

    assert isinstance(rows, list)
    cols = ["agent", "robot", "address", "bids", "won", "distance_m", "exit"]
    t = make_table("fleet", cols, left=("agent", "robot", "address"))
    for r in rows:
        t.add_row(*(str(r[c]) for c in cols))
    console.print(t)


@app.command()
def status(
    datasheet: str | None = typer.Option(None, "--datasheet", help="Robot (default: all)."),
    state_dir: Path | None = typer.Option(
        None, "--state-dir", file_okay=False, help="One robot's state dir."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Show robots' state: position, job, bids, distance driven, per-job outcomes."""
    from mob.core.settings import mob_home
    from mob.robot_client.robot.state import STATUS_FILE, read_status

    with cli_errors():
        if state_dir or datasheet:
            dirs = [_state_dir(state_dir, datasheet or "")]
        else:
            root = mob_home() / "robots"
            dirs = sorted(p.parent for p in root.glob(f"*/{STATUS_FILE}"))
            if not dirs:
                fail(f"no robot state under {root}; pass --state-dir")
        sts = [read_status(d) for d in dirs]
    if as_json:
        emit([{**s.model_dump(mode="json"), "alive": s.alive} for s in sts], True)
        return
    for s in sts:
        _render(s)


def _render(s: object) -> None:
    import time

    from rich.table import Table

    from mob.core.labels import duration, utc
    from mob.robot_client.robot.state import RobotStatusFile

    assert isinstance(s, RobotStatusFile)
    alive = "running" if s.alive else "not running"
    since = f"started {utc(s.started)}, status written {duration(time.time() - s.updated)} ago"
    console.print(
        f"[bold]{s.robot}[/] {s.address} ({alive}, pid {s.pid}) state [cyan]{s.state}[/]"
        f"{f' job {s.job_id}' if s.job_id else ''} at ({s.lat:.6f}, {s.lon:.6f}) "
        f"= ({s.x_m:.1f}, {s.y_m:.1f}) m; driven {s.distance_m:.1f} m; bids {s.bids_placed}; "
        f"dropped messages {s.dropped_messages}"
        + (
            f" ({', '.join(f'{k} {v}' for k, v in sorted(s.dropped_by_reason.items()))})"
            if s.dropped_by_reason
            else ""
        )
    )
    console.print(f"  {since}")
    for w in s.waiting if s.alive else []:
        console.print(f"  [yellow]{w.describe()}[/]")
    t = Table(show_header=True)
    cols = (
        "job",
        "kind",
        "cell",
        "decision",
        "mode",
        "last bid µAlgo",
        "floor",
        "outcome",
        "asset",
    )
    for col in cols:
        t.add_column(col)
    for j in sorted(s.jobs.values(), key=lambda j: j.job_id):
        t.add_row(
            str(j.job_id),
            j.kind,
            j.cell,
            j.decision_text,
            j.mode,
            f"{j.last_bid_microalgo:,}" if j.last_bid_microalgo else "",
            f"{j.floor_microalgo:,}" if j.floor_microalgo else "",
            j.outcome,
            str(j.asset_id or ""),
        )
    if s.jobs:
        console.print(t)
    for j in sorted(s.jobs.values(), key=lambda j: j.job_id):
        for part in j.parts:  # the parts a hybrid bid bought as sub-jobs
            sub = f"sub-job {part.sub_job_id}" if part.sub_job_id else "sub-job not requested yet"
            end = part.outcome or part.step or "pending"
            held = f", asset {part.asset_id}" if part.asset_id else ""
            console.print(
                f"  job {j.job_id}: {part.kind} part bought from {part.provider[:6]}… at "
                f"{part.price_microalgo:,} µAlgo (signed quote kept): {sub} {end}{held}"
                + (f" [yellow]{part.error}[/]" if part.error else "")
            )
