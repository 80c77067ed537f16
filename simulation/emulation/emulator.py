"""Bring an emulated lunar mesh up and down: namespaces, taps, the ns-3 process, the Earth link.

`up` validates everything first, then builds in an order that `down` can always undo: the run
description (`run.json`) is written before anything exists, every name in it is derived from
the run directory, and `down` removes whatever of it is found, whether `up` finished, failed
half-way or its caller was killed. Hosts are network namespaces `mob-<run>-<host>`; each host
with a radio has `mesh0` (10.77.0.<n>/24, bridged by ns-3 into the 802.11s mesh); the lander
and the ground station also have `earth0` (10.78.0.1 and .2, joined by the Earth link).
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mob.simulation.errors import EmulationError, EmulationUnavailable

from . import netns
from .positions import send_datagram, send_position
from .scenario import MeshScenario, ResolvedRun, resolve
from .status import pid_alive, read_status

log = logging.getLogger(__name__)

START_TIMEOUT_S = 180.0  # ns-3's bindings load in ~15 s on an idle machine; a loaded one is slower
_CREATOR_RE = re.compile(rb"/[\x21-\x7e]*/ns3[.\d]*-tap-creator")


def check_ns3() -> None:
    if importlib.util.find_spec("ns") is None or importlib.util.find_spec("cppyy") is None:
        raise EmulationUnavailable(
            "mesh emulation needs ns-3, an optional GPL-2.0 extra: pip install -e '.[mesh]'"
        )


def check_machine() -> None:
    """Everything `up` needs, or `EmulationUnavailable` with the first thing missing."""
    netns.check_available()
    check_ns3()


def ns3_root() -> Path:
    spec = importlib.util.find_spec("ns")
    if spec is None or spec.origin is None:
        raise EmulationUnavailable("ns-3 is not installed (pip install -e '.[mesh]')")
    # the wheel installs a top-level `ns` shim beside its `ns3` tree of libraries
    return Path(spec.origin).resolve().parent.parent / "ns3"


def install_tap_creator() -> Path:
    """The wheel's TapBridge runs its helper from the absolute path it was built at (a
    `/gcl-builds/...` directory, compiled in), not from the wheel; put a wrapper there that
    runs the wheel's helper with the wheel's libraries."""
    root = ns3_root()
    libs = sorted((root / "lib64").glob("libns3*-tap-bridge*.so"))
    helpers = sorted((root / "libexec" / "ns3").glob("ns3*-tap-creator"))
    if not libs or not helpers:
        raise EmulationUnavailable(f"ns-3 at {root} has no tap-bridge module")
    m = _CREATOR_RE.search(libs[0].read_bytes())
    if m is None:
        raise EmulationUnavailable(f"{libs[0].name}: no tap-creator path inside")
    target = Path(m.group(0).decode())
    script = (
        "#!/bin/sh\n# written by mob mesh up: runs the ns3 wheel's tap creator\n"
        f"LD_LIBRARY_PATH={root / 'lib64'}${{LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}} "
        f'exec {helpers[0]} "$@"\n'
    )
    if not target.exists() or target.read_text(errors="replace") != script:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(script)
        target.chmod(0o755)
    return target


class Mesh:
    """One emulated mesh, identified by its run directory."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir.resolve()

    @property
    def run_path(self) -> Path:
        return self.run_dir / "run.json"

    def resolved(self) -> ResolvedRun:
        if not self.run_path.is_file():
            raise EmulationError(f"no mesh in {self.run_dir} (mob mesh up first)")
        return ResolvedRun.model_validate_json(self.run_path.read_text())

    def pids(self) -> dict[str, int]:
        try:
            data = json.loads((self.run_dir / "pids.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}
        return {k: int(v) for k, v in data.items()}

    def is_up(self) -> bool:
        return any(pid_alive(p) for p in self.pids().values())

    # -- up -----------------------------------------------------------------------------
    def up(
        self,
        scenario: MeshScenario,
        say: Callable[[str], None] = lambda s: None,
        timeout_s: float = START_TIMEOUT_S,
    ) -> ResolvedRun:
        check_machine()
        if self.is_up():
            raise EmulationError(f"a mesh is already up in {self.run_dir} (mob mesh down first)")
        if self.run_path.is_file():
            self.down()  # leftovers of a run that died
        self.run_dir.mkdir(parents=True, exist_ok=True)
        run = resolve(scenario, self.run_dir)
        clash = [h.netns for h in run.hosts if h.netns in netns.list_netns()]
        if clash:
            raise EmulationError(f"namespace {clash[0]} exists already (mob mesh down --all)")
        self.run_path.write_text(run.model_dump_json(indent=1))
        (self.run_dir / "logs").mkdir(exist_ok=True)
        try:
            self._build(run, say, timeout_s)
        except BaseException:
            self.down()
            raise
        return run

    def _spawn(self, name: str, module: str) -> subprocess.Popen[bytes]:
        log_path = self.run_dir / "logs" / f"{name}.log"
        with open(log_path, "ab") as fh:
            p = subprocess.Popen(
                [sys.executable, "-m", module, str(self.run_dir)],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # outlives `mob mesh up`; `down` stops it
            )
        pids = self.pids()
        pids[name] = p.pid
        (self.run_dir / "pids.json").write_text(json.dumps(pids))
        return p

    def _build(self, run: ResolvedRun, say: Callable[[str], None], timeout_s: float) -> None:
        install_tap_creator()
        for h in run.hosts:
            netns.add_netns(h.netns)
        say(f"{len(run.hosts)} host namespaces created")
        if run.scenario.earth is not None and any(h.role == "ground" for h in run.hosts):
            earth = self._spawn("earth", "mob.simulation.emulation.earth_link")
            taps = [h.earth_tap for h in run.hosts if h.earth_tap]
            self._wait(lambda: all(t in netns.links() for t in taps), earth, "earth link", 20.0)
            ends = [h for h in run.hosts if h.earth_tap and h.earth_ip]
            for h in ends:
                assert h.earth_ip is not None and h.earth_tap is not None
                netns.move_and_configure(h.earth_tap, h.netns, "earth0", f"{h.earth_ip}/30")
            for h in ends:  # each end knows the other's MAC: no ARP over 5 s round trips
                peer = next(p for p in ends if p is not h)
                assert peer.earth_ip is not None
                netns.static_neighbour(
                    h.netns, "earth0", peer.earth_ip, netns.mac_of("earth0", peer.netns)
                )
            say(
                f"Earth link up: {run.scenario.earth.delay_s} s each way, "
                f"{run.scenario.earth.bandwidth_kbps:g} kbit/s"
            )
        say("starting ns-3 (its bindings take ~15 s to load)")
        mesh = self._spawn("ns3", "mob.simulation.emulation.ns3_mesh")
        status = self.run_dir / "ns3.status.json"
        self._wait(
            lambda: read_status(status).get("state") == "running", mesh, "ns-3 mesh", timeout_s
        )
        for h in run.hosts:
            if h.mesh_tap and h.mesh_ip:
                netns.move_and_configure(h.mesh_tap, h.netns, "mesh0", f"{h.mesh_ip}/24")
        say(f"802.11s mesh up: {sum(1 for h in run.hosts if h.mesh_tap)} radios")

    def _wait(
        self,
        ok: Callable[[], bool],
        proc: subprocess.Popen[bytes],
        what: str,
        timeout_s: float,
    ) -> None:
        end = time.monotonic() + timeout_s
        while not ok():
            code = proc.poll()
            if code is not None:
                raise EmulationError(f"{what} exited with status {code}: {self._tail(proc)}")
            st = read_status(self.run_dir / "ns3.status.json")
            if st.get("state") == "failed":
                raise EmulationError(f"{what} failed: {st.get('error')}")
            if time.monotonic() > end:
                raise EmulationError(f"{what} not ready after {timeout_s:.0f} s")
            time.sleep(0.1)

    def _tail(self, proc: subprocess.Popen[bytes]) -> str:
        for name, pid in self.pids().items():
            if pid == proc.pid:
                text = (self.run_dir / "logs" / f"{name}.log").read_text(errors="replace")
                lines = [ln for ln in text.splitlines() if "materialize" not in ln]
                return " | ".join(lines[-3:])
        return ""

    # -- down ---------------------------------------------------------------------------
    def down(self, timeout_s: float = 15.0) -> list[str]:
        """Stop every process in the hosts and the emulator, delete namespaces and taps.
        Returns what was removed; safe to call any number of times."""
        removed: list[str] = []
        run: ResolvedRun | None = None
        try:
            run = self.resolved()
        except (EmulationError, ValueError):
            run = None
        spaces = [h.netns for h in run.hosts] if run else []
        present = set(netns.list_netns())
        for ns_name in spaces:
            if ns_name in present:
                pids = _terminate(netns.pids_in(ns_name), min(timeout_s, 5.0))
                removed += [f"pid {p}" for p in pids]
        for name, pid in self.pids().items():
            if pid_alive(pid):
                _terminate([pid], timeout_s)
                removed.append(f"{name} (pid {pid})")
        for ns_name in spaces:
            if ns_name in present:
                netns.del_netns(ns_name)
                removed.append(f"netns {ns_name}")
        if run:
            names = {t for h in run.hosts for t in (h.mesh_tap, h.earth_tap) if t}
            for link in netns.links():
                if link in names:
                    netns.del_link(link)
                    removed.append(f"tap {link}")
        (self.run_dir / "pids.json").unlink(missing_ok=True)
        (self.run_dir / "positions.sock").unlink(missing_ok=True)
        return removed

    # -- while up -------------------------------------------------------------------------
    def exec_argv(self, host: str, argv: list[str]) -> list[str]:
        return netns.exec_argv(self.resolved().host(host).netns, argv)

    def move(self, host: str, x: float, y: float, wait_s: float = 0.0) -> None:
        """Tell the emulator where `host` is now (what a daemon's drive does at >= 2 Hz)."""
        run = self.resolved()
        run.host(host)
        send_position(run.positions_socket, host, x, y)

        def moved(st: dict[str, Any]) -> bool:
            got = st.get("positions", {}).get(host)
            return bool(got) and abs(got[0] - x) < 1e-6 and abs(got[1] - y) < 1e-6

        if wait_s > 0:
            self._wait_applied(moved, wait_s, f"{host}'s move")

    def cut(self, a: str, b: str, down: bool = True, wait_s: float = 5.0) -> None:
        """Force the radio link a-b down (or give it back to the radio model)."""
        run = self.resolved()
        for h in (a, b):
            if run.host(h).index < 0:
                raise EmulationError(f"host {h} has no radio")
        if a == b:
            raise EmulationError("cut: two different hosts")
        send_datagram(run.positions_socket, {"cut": [a, b], "down": down})
        self._wait_applied(
            lambda st: (sorted([a, b]) in st.get("cuts", [])) == down, wait_s, f"the cut {a}-{b}"
        )

    def _wait_applied(
        self, done: Callable[[dict[str, Any]], bool], wait_s: float, what: str
    ) -> None:
        """Until the emulator's status shows an order applied (it is written every 0.5 s)."""
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            if done(read_status(self.run_dir / "ns3.status.json")):
                return
            time.sleep(0.05)
        raise EmulationError(f"the emulator did not apply {what} within {wait_s} s")

    def blackout(self, duration_s: float, in_s: float = 0.0) -> None:
        """Cut the Earth link for `duration_s`, starting `in_s` from now."""
        run = self.resolved()
        if run.scenario.earth is None or not any(h.role == "ground" for h in run.hosts):
            raise EmulationError("this mesh has no Earth link (no ground station)")
        send_datagram(self.run_dir / "earth.sock", {"duration_s": duration_s, "in_s": in_s})

    def stats(self) -> dict[str, Any]:
        """Per-flow statistics from the pcaps (`pcap_stats`) and the Earth link's counters."""
        from .pcap_stats import mesh_stats

        run = self.resolved()
        macs_path = self.run_dir / "macs.json"
        if not macs_path.is_file():
            raise EmulationError(f"no capture in {self.run_dir}: the mesh never came up")
        if not run.scenario.wifi.pcap:
            raise EmulationError("this scenario ran with wifi.pcap = false: nothing captured")
        macs = json.loads(macs_path.read_text())
        ips = {h.name: h.mesh_ip for h in run.hosts if h.mesh_ip}
        out = mesh_stats(self.run_dir / "pcap", macs, ips)
        out["complete"] = not self.is_up()  # the captures are flushed when the emulator stops
        out["earth"] = {
            k: v
            for k, v in read_status(self.run_dir / "earth.status.json").items()
            if k in ("ground_to_lander", "lander_to_ground", "blackouts", "delay_s")
        }
        return out

    def status(self) -> dict[str, Any]:
        run = self.resolved()
        pids = self.pids()
        ns3 = read_status(self.run_dir / "ns3.status.json")
        earth = read_status(self.run_dir / "earth.status.json")
        present = set(netns.list_netns())
        hosts = []
        for h in run.hosts:
            hosts.append(
                {
                    "name": h.name,
                    "role": h.role,
                    "netns": h.netns,
                    "mesh_ip": h.mesh_ip,
                    "earth_ip": h.earth_ip,
                    "up": h.netns in present,
                    "processes": len(netns.pids_in(h.netns)) if h.netns in present else 0,
                    "position": ns3.get("positions", {}).get(h.name),
                }
            )
        return {
            "run_dir": str(self.run_dir),
            "scenario": run.scenario.name,
            "up": any(pid_alive(p) for p in pids.values()),
            "processes": {k: {"pid": v, "alive": pid_alive(v)} for k, v in pids.items()},
            "hosts": hosts,
            "mesh": {k: v for k, v in ns3.items() if k != "positions"},
            "earth": earth,
        }


def _terminate(pids: list[int], timeout_s: float) -> list[int]:
    """SIGTERM, up to `timeout_s` to exit, then SIGKILL; reaps our own children."""
    for p in pids:
        try:
            os.kill(p, signal.SIGTERM)
        except ProcessLookupError:
            pass
    end = time.monotonic() + timeout_s
    while any(pid_alive(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.05)
    for p in pids:
        if pid_alive(p):
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            os.waitpid(p, os.WNOHANG)
        except ChildProcessError:
            pass
    return pids


def sweep_all() -> list[str]:
    """Remove every mesh namespace and tap on the machine (`mob mesh down --all`), whatever
    run directory they came from; their processes are killed first."""
    removed: list[str] = []
    for ns_name in netns.list_netns():
        if re.fullmatch(r"mob-[0-9a-f]{6}-[a-z][a-z0-9]{0,7}", ns_name):
            removed += [f"pid {p}" for p in _terminate(netns.pids_in(ns_name), 5.0)]
            netns.del_netns(ns_name)
            removed.append(f"netns {ns_name}")
    for pid in _terminate(_emulator_pids(), 5.0):
        removed.append(f"emulator pid {pid}")
    for link in netns.links():
        if re.fullmatch(r"m[0-9a-f]{6}\d{3}|e[0-9a-f]{6}[gl]", link):
            netns.del_link(link)
            removed.append(f"tap {link}")
    return removed


def _emulator_pids() -> list[int]:
    """ns-3 and Earth-link processes of any run (by their command line)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(
            c in (b"mob.simulation.emulation.ns3_mesh", b"mob.simulation.emulation.earth_link")
            for c in cmd
        ):
            out.append(int(d))
    return out
