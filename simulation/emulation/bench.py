"""`mob bench mesh`: what the emulator costs and what it delivers, against loopback.

For each mesh size (hosts on a line, 100 m apart, so host k is k hops from the lander):
set-up time (`mob mesh up` until every tap is in its host), the ns-3 process's CPU and its
real-time lag while every host pings its neighbour at 10 Hz. On the smallest mesh: UDP round
trip, jitter, TCP throughput and the delay of Zenoh messages over one hop and over three hops,
and the same probes over loopback in the root namespace measured in the same run (the
baseline of the ratios). With `ridge`, the rows of thesis Table 5.1 on the demo's topology: a
relay in line of sight of the lander (1 hop, LOS) and a robot behind the ridge reached only
through it (NLOS, via the relay).
"""

from __future__ import annotations

import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .emulator import Mesh
from .scenario import HostSpec, MeshScenario, Ridge, TerrainSpec, WifiSpec, line_scenario

PROBE = [sys.executable, "-m", "mob.simulation.emulation.probe"]
_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS  # utime + stime


def _probe(prefix: list[str], args: list[str], out: Path, timeout: float) -> list[dict[str, Any]]:
    subprocess.run([*prefix, *PROBE, *args, "--out", str(out)], check=True, timeout=timeout)
    rows: list[dict[str, Any]] = json.loads(out.read_text())
    return rows


def _rtt_ms(rows: list[dict[str, Any]]) -> tuple[float | None, float]:
    r = [x["rtt_s"] * 1000 for x in rows if x["rtt_s"] is not None]
    return (statistics.median(r) if r else None), len(r) / max(1, len(rows))


def _jitter_ms(rows: list[dict[str, Any]]) -> float | None:
    """One-way jitter as iperf reports it for a symmetric path: the mean change between
    consecutive round trips, halved."""
    r = [x["rtt_s"] * 1000 for x in rows if x["rtt_s"] is not None]
    if len(r) < 2:
        return None
    return statistics.mean(abs(b - a) for a, b in itertools.pairwise(r)) / 2.0


def ridge_scenario(seed: int = 0) -> MeshScenario:
    """`mob demo --mesh`'s geometry reduced to three hosts: the lander, a relay holding the
    cell the demo's far robot hires (in line of sight of both), and that robot at the end of
    its coverage path behind the 15 m ridge (no line of sight to the lander)."""
    ridge = Ridge(x0=55.0, y0=-5.0, x1=55.0, y1=90.0, height_m=15.0, width_m=6.0)
    return MeshScenario(
        name="ridge",
        seed=seed,
        hosts=[
            HostSpec(name="lander", role="lander"),
            HostSpec(name="relay", x=25.9, y=-47.5),
            HostSpec(name="far", x=107.4, y=32.5),
        ],
        terrain=TerrainSpec(kind="flat", size_m=600.0, ridges=[ridge]),
        wifi=WifiSpec(pcap=False),
    )


def _zenoh_row(
    name: str, pub: list[str], sub: list[str], sub_ip: str, tmp: Path, count: int
) -> dict[str, Any]:
    """Median delay and delivery of `count` 256 B Zenoh puts at 20 Hz, peer to peer."""
    out = tmp / f"{name}-zenoh.json"
    ready = tmp / f"{name}-zenoh.ready"
    ep = f"tcp/{sub_ip}:7450"
    duration = 4.0 + count * 0.05 + 4.0
    p = subprocess.Popen(
        [
            *sub,
            *PROBE,
            "zenoh-sub",
            "--listen",
            ep,
            "--duration",
            str(duration),
            "--out",
            str(out),
            "--ready",
            str(ready),
        ]
    )
    try:
        end = time.monotonic() + 30
        while not ready.exists() and time.monotonic() < end:
            time.sleep(0.05)
        subprocess.run(
            [
                *pub,
                *PROBE,
                "zenoh-pub",
                "--connect",
                ep,
                "--count",
                str(count),
                "--interval",
                "0.05",
                "--warmup",
                "3",
                "--size",
                "256",
            ],
            check=True,
            timeout=count * 0.1 + 60,
        )
        p.wait(timeout=duration + 30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    got: list[dict[str, Any]] = json.loads(out.read_text()) if out.exists() else []
    seqs = {g["seq"] for g in got}
    delays = [g["delay_s"] * 1000 for g in got]
    return {
        "zenoh_ms_p50": statistics.median(delays) if delays else None,
        "zenoh_delivery": len(seqs) / count,
    }


def _servers(prefix: list[str], ip: str, tmp: Path) -> list[subprocess.Popen[bytes]]:
    procs = []
    for kind, port in (("udp-echo", "9999"), ("tcp-sink", "9998")):
        ready = tmp / f"{kind}-{ip}-{time.monotonic_ns()}.ready"
        procs.append(
            subprocess.Popen(
                [*prefix, *PROBE, kind, "--bind", ip, "--port", port, "--ready", str(ready)]
            )
        )
        end = time.monotonic() + 20
        while not ready.exists() and time.monotonic() < end:
            time.sleep(0.05)
    return procs


def _every_host_serves(mesh: Mesh, tmp: Path) -> list[subprocess.Popen[bytes]]:
    """The UDP echo and TCP sink on every host's mesh address."""
    procs: list[subprocess.Popen[bytes]] = []
    for h in mesh.resolved().hosts:
        assert h.mesh_ip is not None
        procs += _servers(mesh.exec_argv(h.name, []), h.mesh_ip, tmp)
    return procs


def _path_row(
    name: str,
    prefix: list[str],
    to: str,
    tmp: Path,
    pings: int,
    tcp_s: float,
    to_prefix: list[str] | None = None,
) -> dict[str, Any]:
    """UDP round trips, jitter and TCP throughput from the host of `prefix` to `to`; with
    `to_prefix` (the other end's host) also the delay of Zenoh messages."""
    rows = _probe(
        prefix,
        ["udp-ping", "--to", to, "--count", str(pings), "--interval", "0.05", "--size", "256"],
        tmp / f"{name}-ping.json",
        timeout=pings * 1.2 + 30,
    )
    rtt, ok = _rtt_ms(rows)
    tcp = _probe(
        prefix,
        ["tcp-send", "--to", to, "--port", "9998", "--seconds", str(tcp_s), "--timeout", "20"],
        tmp / f"{name}-tcp.json",
        timeout=tcp_s + 60,
    )[0]
    row = {
        "path": name,
        "rtt_ms_p50": rtt,
        "jitter_ms": _jitter_ms(rows),
        "udp_delivery": ok,
        "tcp_mbit_s": tcp["mbit_s"],
    }
    if to_prefix is not None:
        row.update(_zenoh_row(name, prefix, to_prefix, to, tmp, pings))
    return row


def run_mesh_bench(
    sizes: tuple[int, ...] = (4, 8, 16),
    load_s: float = 10.0,
    pings: int = 40,
    tcp_s: float = 5.0,
    seed: int = 0,
    say: Callable[[str], None] = lambda s: None,
    ridge: bool = True,
) -> dict[str, Any]:
    out: dict[str, Any] = {"seed": seed, "sizes": [], "paths": []}
    with tempfile.TemporaryDirectory(prefix="mob-bench-mesh-") as td:
        tmp = Path(td)
        # baseline: the same probes over loopback in the root namespace
        base = _servers([], "127.0.0.1", tmp)
        try:
            out["paths"].append(
                _path_row("loopback", [], "127.0.0.1", tmp, pings, tcp_s, to_prefix=[])
            )
        finally:
            for p in base:
                p.kill()
                p.wait()
        for n in sizes:
            say(f"{n} hosts: bringing the mesh up")
            scn = line_scenario(100.0, n, pcap=False).model_copy(update={"seed": seed})
            mesh = Mesh(tmp / f"mesh{n}")
            t0 = time.monotonic()
            mesh.up(scn)
            setup_s = time.monotonic() - t0
            try:
                run = mesh.resolved()
                servers = _every_host_serves(mesh, tmp)
                if n == min(sizes):
                    for hops in (1, 3):
                        if hops < n:
                            target = run.hosts[hops]
                            assert target.mesh_ip is not None
                            say(f"{n} hosts: {hops} hop(s) delay and throughput")
                            row = _path_row(
                                f"{hops} hop{'s' if hops > 1 else ''}",
                                mesh.exec_argv("h0", []),
                                target.mesh_ip,
                                tmp,
                                pings,
                                tcp_s,
                                to_prefix=mesh.exec_argv(target.name, []),
                            )
                            out["paths"].append(row)
                say(f"{n} hosts: {load_s:g} s of neighbour pings at 10 Hz")
                pid = mesh.pids()["ns3"]
                c0, w0 = _cpu_s(pid), time.monotonic()
                lag0 = mesh.status()["mesh"].get("lag_max_s", 0.0)
                count = max(1, int(load_s * 10))
                pingers = [
                    subprocess.Popen(
                        [
                            *mesh.exec_argv(run.hosts[k].name, PROBE),
                            "udp-ping",
                            "--to",
                            str(run.hosts[k - 1].mesh_ip),
                            "--count",
                            str(count),
                            "--interval",
                            "0.1",
                            "--out",
                            str(tmp / f"load{n}-{k}.json"),
                        ]
                    )
                    for k in range(1, n)
                ]
                for p in pingers:
                    p.wait(timeout=load_s * 3 + 60)
                cpu = (_cpu_s(pid) - c0) / (time.monotonic() - w0)
                st = mesh.status()["mesh"]
                delivered = []
                for k in range(1, n):
                    delivered.append(
                        _rtt_ms(json.loads((tmp / f"load{n}-{k}.json").read_text()))[1]
                    )
                out["sizes"].append(
                    {
                        "hosts": n,
                        "setup_s": round(setup_s, 2),
                        "ns3_cpu_pct": round(100 * cpu, 1),
                        "lag_now_ms": round(1000 * st.get("lag_s", 0.0), 2),
                        "lag_max_ms": round(1000 * max(st.get("lag_max_s", 0.0), lag0), 2),
                        "ping_delivery": round(statistics.mean(delivered), 3),
                    }
                )
                for p in servers:
                    p.kill()
                    p.wait()
            finally:
                mesh.down()
        if ridge:
            out["paths"] += _ridge_rows(tmp, pings, tcp_s, seed, say)
    base_row = out["paths"][0]
    for row in out["paths"]:
        row["rtt_x_loopback"] = (
            round(row["rtt_ms_p50"] / base_row["rtt_ms_p50"], 1)
            if row["rtt_ms_p50"] and base_row["rtt_ms_p50"]
            else None
        )
        row["tcp_vs_loopback"] = round(row["tcp_mbit_s"] / base_row["tcp_mbit_s"], 5)
    return out


def _ridge_rows(
    tmp: Path, pings: int, tcp_s: float, seed: int, say: Callable[[str], None]
) -> list[dict[str, Any]]:
    """Thesis Table 5.1's two rows on the demo's topology (`ridge_scenario`)."""
    say("ridge (the demo's topology): 1 hop LOS, and behind the ridge via the relay")
    mesh = Mesh(tmp / "ridge")
    mesh.up(ridge_scenario(seed))
    rows = []
    try:
        run = mesh.resolved()
        servers = _every_host_serves(mesh, tmp)
        lander = mesh.exec_argv("lander", [])
        for name, host in (("ridge: 1 hop LOS", "relay"), ("ridge: via relay, NLOS", "far")):
            ip = run.host(host).mesh_ip
            assert ip is not None
            rows.append(
                _path_row(name, lander, ip, tmp, pings, tcp_s, to_prefix=mesh.exec_argv(host, []))
            )
        for p in servers:
            p.kill()
            p.wait()
    finally:
        mesh.down()
    return rows
