"""`mob mesh ...`: Zenoh infrastructure for setups that need a router."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any

import typer

from mob.scripts.common import (
    JsonOpt,
    cli_errors,
    console,
    emit,
    err_console,
    fail,
    make_table,
    validation_message,
)

app = typer.Typer(
    help="The mesh: an emulated 802.11s lunar mesh (ns-3, network namespaces, the Earth "
    "link) and a Zenoh router for setups that need one.",
    no_args_is_help=True,
)


@app.command()
def router(
    listen: list[str] = typer.Option(
        ["tcp/127.0.0.1:7447"], "--listen", help="Endpoint to listen on (repeatable)."
    ),
    as_json: bool = typer.Option(
        False, "--json", help='Say {"listening": [...]} as one JSON line once it listens.'
    ),
) -> None:
    """Run a Zenoh router (a Python session in router mode) until interrupted."""
    from pydantic import ValidationError

    from mob.robot_client.mesh.transport import MeshConfig, run_router

    try:
        MeshConfig(mode="router", listen=listen)
    except ValidationError as exc:
        fail(f"--listen: {validation_message(exc.errors()[0])}")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with cli_errors():
        line = f"zenoh router listening on {', '.join(listen)} (Ctrl-C to stop)"
        run_router(listen, stop, on_listening=lambda: _said({"listening": listen}, as_json, line))


# -- the emulated lunar mesh (mob.simulation.emulation) -------------------------------------
def _default_run_dir() -> Path:
    from mob.core.settings import mob_home

    return mob_home() / "mesh" / "default"


RunDirOpt = typer.Option(
    None,
    "--run-dir",
    file_okay=False,
    help="The mesh's run directory (state, logs, pcaps); default $MOB_HOME/mesh/default.",
)


def _mesh(run_dir: Path | None) -> Any:
    from mob.simulation.emulation.emulator import Mesh

    return Mesh(run_dir or _default_run_dir())


@app.command()
def up(
    scenario: Path | None = typer.Option(
        None,
        "--scenario",
        dir_okay=False,
        help="Scenario file (.toml or .json; docs/mesh-emulation.md).",
    ),
    line: int = typer.Option(
        0, "--line", min=0, max=200, help="No file: N hosts on a line (the first is the lander)."
    ),
    spacing: float = typer.Option(
        100.0, "--spacing", min=1.0, max=10000.0, help="--line: metres between neighbours."
    ),
    earth: bool = typer.Option(False, "--earth", help="--line: add a ground station on Earth."),
    run_dir: Path | None = RunDirOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Bring an emulated 802.11s lunar mesh up: a network namespace per host, ns-3 carrying
    every packet, link losses from the radio model over the DEM, the Earth-Moon link."""
    from mob.simulation.emulation.scenario import EarthLinkSpec, line_scenario, load_scenario

    if (scenario is None) == (line == 0):
        fail("give exactly one of --scenario FILE or --line N")
    if line == 1:
        fail("--line: a mesh needs at least 2 hosts")
    with cli_errors():
        scn = (
            load_scenario(scenario)
            if scenario is not None
            else line_scenario(spacing, line, earth=EarthLinkSpec() if earth else None)
        )
        mesh = _mesh(run_dir)
        say = (lambda s: None) if as_json else (lambda s: err_console.print(s))
        run = mesh.up(scn, say=say)
    hosts = [
        {
            "name": h.name,
            "role": h.role,
            "netns": h.netns,
            "mesh_ip": h.mesh_ip,
            "earth_ip": h.earth_ip,
        }
        for h in run.hosts
    ]
    emit(
        {"run_dir": str(run.run_dir), "scenario": scn.name, "seed": scn.seed, "hosts": hosts},
        as_json,
        render=lambda d: _hosts_table(d["hosts"], f"mesh {d['scenario']} up in {d['run_dir']}"),
    )


def _hosts_table(hosts: list[dict[str, Any]], title: str) -> None:
    t = make_table(
        title, ("host", "role", "netns", "mesh ip", "earth ip"), left=("host", "role", "netns")
    )
    for h in hosts:
        t.add_row(h["name"], h["role"], h["netns"], h["mesh_ip"] or "-", h["earth_ip"] or "-")
    console.print(t)


@app.command()
def down(
    run_dir: Path | None = RunDirOpt,
    all_: bool = typer.Option(
        False, "--all", help="Also remove every mob mesh namespace and tap on this machine."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Stop every process in the hosts and the emulator; delete the namespaces and taps."""
    from mob.simulation.emulation.emulator import sweep_all

    with cli_errors():
        removed = _mesh(run_dir).down()
        if all_:
            removed += sweep_all()
    emit({"removed": removed}, as_json, title="mesh down")


@app.command()
def status(run_dir: Path | None = RunDirOpt, as_json: bool = JsonOpt) -> None:
    """Hosts, processes, real-time lag, links and the Earth link of a running mesh."""
    with cli_errors():
        st = _mesh(run_dir).status()
    emit(st, as_json, render=_render_status)


def _render_status(st: dict[str, Any]) -> None:
    m = st["mesh"]
    console.print(
        f"mesh {st['scenario']} ({st['run_dir']}): {'up' if st['up'] else 'DOWN'}, "
        f"ns-3 {m.get('state', '?')}, sim {m.get('sim_time_s', 0):.1f} s, "
        f"lag {m.get('lag_s', 0) * 1000:.1f} ms (max {m.get('lag_max_s', 0) * 1000:.1f} ms, "
        f"limit {m.get('max_lag_s', 0) * 1000:.0f} ms)"
    )
    if m.get("error"):
        console.print(f"[red]{m['error']}[/]")
    t = make_table(
        "hosts", ("host", "role", "ip", "x", "y", "processes"), left=("host", "role", "ip")
    )
    for h in st["hosts"]:
        pos = h["position"] or [None, None]
        t.add_row(
            h["name"],
            h["role"],
            h["mesh_ip"] or h["earth_ip"] or "-",
            "-" if pos[0] is None else f"{pos[0]:.1f}",
            "-" if pos[1] is None else f"{pos[1]:.1f}",
            str(h["processes"]),
        )
    console.print(t)
    lt = make_table(
        "radio links (model)", ("a", "b", "rx dBm", "loss dB", "los", "up"), left=("a", "b")
    )
    for ln in m.get("links", []):
        rx = ln["rx_dbm"]
        lt.add_row(
            ln["a"],
            ln["b"],
            "-" if rx is None else f"{rx:.1f}",
            f"{ln['loss_db']:.1f}",
            "yes" if ln["los"] else "no",
            "yes" if ln["up"] else "no",
        )
    console.print(lt)
    e = st["earth"]
    if e:
        up_, down_ = e.get("ground_to_lander", {}), e.get("lander_to_ground", {})
        console.print(
            f"Earth link: {e.get('delay_s')} s each way, {e.get('bandwidth_kbps')} kbit/s, "
            f"{'DARK' if e.get('dark') else 'lit'}; up {up_.get('frames_out', 0)} frames "
            f"({up_.get('dropped_blackout', 0)} lost to blackouts), down "
            f"{down_.get('frames_out', 0)} ({down_.get('dropped_blackout', 0)})"
        )


@app.command("exec", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def exec_(
    ctx: typer.Context,
    host: str = typer.Argument(..., help="Host name from the scenario."),
    run_dir: Path | None = RunDirOpt,
) -> None:
    """Run a command inside a host's network namespace: mob mesh exec HOST -- CMD ARGS..."""
    import os

    argv = list(ctx.args)
    if not argv:
        fail("give the command after --, e.g. mob mesh exec h1 -- ip addr")
    with cli_errors():
        full = _mesh(run_dir).exec_argv(host, argv)
    os.execvp(full[0], full)


# negative coordinates as plain arguments (`move r1 -5 3`), not mistaken for options
@app.command(context_settings={"ignore_unknown_options": True})
def move(
    host: str = typer.Argument(..., help="Host name from the scenario."),
    x: float = typer.Argument(..., help="Metres east of the lander."),
    y: float = typer.Argument(..., help="Metres north of the lander."),
    run_dir: Path | None = RunDirOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Put a host somewhere else (what a robot daemon's drive reports at >= 2 Hz)."""
    with cli_errors():  # x, y are finite: the root command refuses nan/inf before this
        _mesh(run_dir).move(host, x, y, wait_s=5.0)
    _said({"host": host, "x": x, "y": y}, as_json, f"{host} at ({x:.1f}, {y:.1f})")


def _said(data: dict[str, Any], as_json: bool, line: str) -> None:
    """A control command's outcome: its JSON, or one line."""
    emit(data, as_json, render=lambda _: console.print(line))


@app.command()
def cut(
    a: str = typer.Argument(..., help="A host with a radio."),
    b: str = typer.Argument(..., help="Another one."),
    restore: bool = typer.Option(False, "--restore", help="Give the link back to the model."),
    run_dir: Path | None = RunDirOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Force the radio link between two hosts down (jamming, a failed radio), or --restore it."""
    with cli_errors():
        _mesh(run_dir).cut(a, b, down=not restore)
    state = "restored" if restore else "cut"
    _said({"a": a, "b": b, "link": state}, as_json, f"link {a}-{b} {state}")


@app.command()
def blackout(
    seconds: float = typer.Argument(..., min=0.001, max=86400.0, help="How long, s."),
    in_s: float = typer.Option(
        0.0, "--in", min=0.0, max=86400.0, help="Start this many s from now."
    ),
    run_dir: Path | None = RunDirOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Cut the Earth-Moon link for a while (on top of the scenario's scheduled blackouts)."""
    with cli_errors():
        _mesh(run_dir).blackout(seconds, in_s)
    _said(
        {"blackout_s": seconds, "starts_in_s": in_s},
        as_json,
        f"Earth link blackout: {seconds:g} s, starting in {in_s:g} s",
    )


@app.command()
def stats(run_dir: Path | None = RunDirOpt, as_json: bool = JsonOpt) -> None:
    """Per-flow delivery, delay, hop count, reachability tau(t) and bytes on the wire vs
    payload, from ns-3's own captures (complete once the mesh is down)."""
    with cli_errors():
        st = _mesh(run_dir).stats()
    emit(st, as_json, render=_render_stats)


def _render_stats(st: dict[str, Any]) -> None:
    t = make_table(
        f"mesh flows ({st['frames']} frames, {st['wire_bytes']} B on air, "
        f"{st['management_bytes']} B mesh management)",
        ("flow", "sent", "deliv.", "p50 ms", "p95 ms", "hops", "R", "wire/payload"),
        left=("flow",),
    )
    for r in st["flows"]:
        t.add_row(
            r["flow"],
            str(r["sent"]),
            str(r["delivered"]),
            "-" if r["delay_ms_p50"] is None else f"{r['delay_ms_p50']:.3f}",
            "-" if r["delay_ms_p95"] is None else f"{r['delay_ms_p95']:.3f}",
            "-" if r["hops_mean"] is None else f"{r['hops_mean']:.2f}",
            "-" if r["reachability"] is None else f"{r['reachability']:.2f}",
            "-" if r["overhead"] is None else f"{r['overhead']:.2f}",
        )
    console.print(t)
    if st.get("earth"):
        console.print(f"Earth link: {st['earth']}")
