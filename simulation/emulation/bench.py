"""`mob bench mesh`: what the emulator costs and what it delivers, against loopback.

For each mesh size (hosts on a line, 100 m apart, so host k is k hops from the lander):
set-up time (`mob mesh up` until every tap is in its host), the ns-3 process's CPU and its
real-time lag while every host pings its neighbour at 10 Hz. On the smallest mesh: UDP round
trip and TCP throughput over one hop and over three hops, and the same probes over loopback
in the root namespace measured in the same run (the baseline of the ratios).
"""

from __future__ import annotations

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
from .scenario import line_scenario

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


def _path_row(
    name: str, prefix: list[str], to: str, tmp: Path, pings: int, tcp_s: float
) -> dict[str, Any]:
    rtt, ok = _rtt_ms(
        _probe(
            prefix,
            ["udp-ping", "--to", to, "--count", str(pings), "--interval", "0.05", "--size", "256"],
            tmp / f"{name}-ping.json",
            timeout=pings * 1.2 + 30,
        )
    )
    tcp = _probe(
        prefix,
        ["tcp-send", "--to", to, "--port", "9998", "--seconds", str(tcp_s), "--timeout", "20"],
        tmp / f"{name}-tcp.json",
        timeout=tcp_s + 60,
    )[0]
    return {"path": name, "rtt_ms_p50": rtt, "udp_delivery": ok, "tcp_mbit_s": tcp["mbit_s"]}


def run_mesh_bench(
    sizes: tuple[int, ...] = (4, 8, 16),
    load_s: float = 10.0,
    pings: int = 40,
    tcp_s: float = 5.0,
    seed: int = 0,
    say: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    out: dict[str, Any] = {"seed": seed, "sizes": [], "paths": []}
    with tempfile.TemporaryDirectory(prefix="mob-bench-mesh-") as td:
        tmp = Path(td)
        # baseline: the same probes over loopback in the root namespace
        base = _servers([], "127.0.0.1", tmp)
        try:
            out["paths"].append(_path_row("loopback", [], "127.0.0.1", tmp, pings, tcp_s))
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
                servers: list[subprocess.Popen[bytes]] = []
                for h in run.hosts:
                    assert h.mesh_ip is not None
                    servers += _servers(mesh.exec_argv(h.name, []), h.mesh_ip, tmp)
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
    base_row = out["paths"][0]
    for row in out["paths"]:
        row["rtt_x_loopback"] = (
            round(row["rtt_ms_p50"] / base_row["rtt_ms_p50"], 1)
            if row["rtt_ms_p50"] and base_row["rtt_ms_p50"]
            else None
        )
        row["tcp_vs_loopback"] = round(row["tcp_mbit_s"] / base_row["tcp_mbit_s"], 5)
    return out
