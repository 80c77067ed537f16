"""The embedded IPFS node: js-ipfs 0.66.1 serving the Kubo RPC API, as a background process.

`start` spawns `node jsnode.mjs` detached, waits for its "ready" line, and writes the pid,
ports and peer id under a data directory (default `$MOB_HOME/ipfs`, `MOB_HOME` defaulting to
`~/.local/share/mob`); `stop` and `status` read them back. The network is loopback only: no
bootstrap peers, no MDNS, no DHT, no preload, no NAT mapping. Everything else in mob talks to the
node through the RPC (mob.robot_client.ipfs.client), so a real Kubo daemon can replace it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

from pydantic import BaseModel, ConfigDict

from mob.core.net import free_port, port_in_use
from mob.core.process import pid_alive
from mob.robot_client.ipfs.errors import IpfsError, IpfsNodeError
from mob.robot_client.ipfs.paths import API_FILE, default_data_dir

log = logging.getLogger(__name__)

ENGINE = "js-ipfs 0.66.1 (ipfs-core 0.18.1) via npm"
SCRIPT = Path(__file__).with_name("jsnode.mjs")
DEFAULT_API_PORT = 5001
DEFAULT_SWARM_PORT = 4101  # 4001 is the localnet's algod port
STATE_FILE = "node.json"
PID_FILE = "node.pid"
LOG_FILE = "node.log"


class NodeStatus(BaseModel):
    """What `mob ipfs status` reports; `api` and `peer_id` are what other commands need."""

    model_config = ConfigDict(frozen=True)

    running: bool
    data_dir: str
    api: str | None = None
    peer_id: str | None = None
    swarm: str | None = None  # full multiaddr other nodes `swarm/connect` to
    pid: int | None = None
    api_port: int | None = None
    swarm_port: int | None = None
    engine: str = ENGINE
    agent_version: str | None = None
    started_at: float | None = None


def node_binary() -> str:
    """Path of the Node.js binary (`MOB_NODE` overrides the PATH lookup)."""
    exe = os.environ.get("MOB_NODE") or shutil.which("node")
    if not exe:
        raise IpfsNodeError("node: Node.js (>= 16) not found on PATH; install it (apt nodejs)")
    return exe


def find_node_modules() -> Path:
    """The node_modules holding js-ipfs (`MOB_NODE_MODULES`, else the repo root's)."""
    env = os.environ.get("MOB_NODE_MODULES")
    candidates = [Path(env)] if env else []
    for base in (Path(__file__).resolve(), Path.cwd().resolve()):
        candidates += [p / "node_modules" for p in base.parents]
    for c in candidates:
        if (c / "ipfs-core" / "package.json").is_file():
            return c
    raise IpfsNodeError(
        "node_modules: js-ipfs is not installed; run `make install` (it runs `npm ci` at the repo "
        "root) or set MOB_NODE_MODULES"
    )


def _is_our_node(pid: int) -> bool:
    """Guard against pid reuse: the process must run our jsnode.mjs."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return pid_alive(pid)
    return "jsnode.mjs" in cmd


def _read_state(data_dir: Path) -> dict[str, object] | None:
    try:
        obj = json.loads((data_dir / STATE_FILE).read_text())
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None


def _clear_state(data_dir: Path) -> None:
    for name in (STATE_FILE, PID_FILE, API_FILE):
        with contextlib.suppress(FileNotFoundError):
            (data_dir / name).unlink()


def status(data_dir: Path | None = None, *, probe: bool = True) -> NodeStatus:
    """The node's state from its files; with `probe`, also ask its RPC `id`."""
    d = Path(data_dir or default_data_dir()).expanduser()
    st = _read_state(d)
    if not st:
        return NodeStatus(running=False, data_dir=str(d))
    pid = int(str(st.get("pid", 0)))
    alive = pid > 0 and pid_alive(pid) and _is_our_node(pid)
    agent = None
    if alive and probe:
        from mob.robot_client.ipfs.client import IpfsClient

        try:
            with IpfsClient(str(st["api"]), timeout=5.0) as c:
                agent = c.id().agent_version
        except IpfsError:
            alive = False
    fields = {k: st.get(k) for k in NodeStatus.model_fields if k in st}
    fields.update(running=alive, data_dir=str(d), agent_version=agent)
    return NodeStatus.model_validate(fields)


def start(
    data_dir: Path | None = None,
    *,
    api_port: int | None = DEFAULT_API_PORT,
    swarm_port: int | None = DEFAULT_SWARM_PORT,
    timeout: float = 90.0,
    host: str = "127.0.0.1",
) -> NodeStatus:
    """Start a node under `data_dir` in the background (port 0 or None: pick a free one);
    `host`: the address it binds (0.0.0.0 inside an emulated lander; clients here still use
    loopback).

    Idempotent: a node already running there is returned as is.
    """
    d = Path(data_dir or default_data_dir()).expanduser()
    d.mkdir(parents=True, exist_ok=True)
    current = status(d)
    if current.running:
        log.info("IPFS node already running under %s (pid %s)", d, current.pid)
        return current
    _clear_state(d)
    # A node killed hard leaves the repo lock behind; nobody holds it now.
    lock = d / "repo" / "repo.lock"
    if lock.is_dir():
        shutil.rmtree(lock, ignore_errors=True)
    elif lock.exists():
        lock.unlink()
    api_p = api_port or free_port()
    swarm_p = swarm_port or free_port()
    if api_p == swarm_p:
        raise IpfsNodeError(f"--api-port and --swarm-port must differ (both {api_p})")
    for name, port in (("--api-port", api_p), ("--swarm-port", swarm_p)):  # the CLI flags
        if port_in_use(port):
            raise IpfsNodeError(f"{name}: 127.0.0.1:{port} is already in use")
    cmd = [
        node_binary(),
        str(SCRIPT),
        "--modules",
        str(find_node_modules()),
        "--repo",
        str(d / "repo"),
        "--api-port",
        str(api_p),
        "--swarm-port",
        str(swarm_p),
        "--host",
        host,
    ]
    log_path = d / LOG_FILE
    t0 = time.monotonic()
    with open(log_path, "wb") as log_fh:
        # Own session: the node outlives `mob ipfs start` and ignores the terminal's Ctrl-C.
        proc = subprocess.Popen(
            cmd,
            stdout=log_fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            cwd=str(d),
        )
    ready: dict[str, object] | None = None
    while time.monotonic() - t0 < timeout:
        ready = _ready_line(log_path)
        if ready is not None:
            break
        if proc.poll() is not None:
            raise IpfsNodeError(
                f"IPFS node exited with code {proc.returncode} during start-up:\n" + _tail(log_path)
            )
        time.sleep(0.05)
    if ready is None:
        proc.terminate()
        raise IpfsNodeError(f"IPFS node not ready within {timeout:g}s:\n" + _tail(log_path))
    peer_id = str(ready["peer_id"])
    state = {
        "pid": proc.pid,
        "api": f"http://127.0.0.1:{api_p}",
        "api_port": api_p,
        "swarm_port": swarm_p,
        "peer_id": peer_id,
        "swarm": f"/ip4/127.0.0.1/tcp/{swarm_p}/p2p/{peer_id}",
        "started_at": time.time(),
    }
    (d / STATE_FILE).write_text(json.dumps(state, indent=2) + "\n")
    (d / PID_FILE).write_text(f"{proc.pid}\n")
    (d / API_FILE).write_text(str(state["api"]) + "\n")
    log.info("IPFS node up in %.2fs: %s %s", time.monotonic() - t0, state["api"], peer_id)
    return status(d)


def _ready_line(path: Path) -> dict[str, object] | None:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith('{"ready":true'):
            try:
                obj = json.loads(line)
            except ValueError:
                return None
            return obj if isinstance(obj, dict) else None
    return None


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def stop(data_dir: Path | None = None, *, timeout: float = 15.0) -> NodeStatus:
    """Stop the node under `data_dir` (SIGTERM, then SIGKILL after `timeout`); idempotent."""
    d = Path(data_dir or default_data_dir()).expanduser()
    st = _read_state(d)
    if st:
        pid = int(str(st.get("pid", 0)))
        if pid > 0 and pid_alive(pid) and _is_our_node(pid):
            os.kill(pid, signal.SIGTERM)
            deadline = time.monotonic() + timeout
            while pid_alive(pid) and time.monotonic() < deadline:
                _reap(pid)
                time.sleep(0.05)
            if pid_alive(pid):
                log.warning("IPFS node %d ignored SIGTERM; killing it", pid)
                os.kill(pid, signal.SIGKILL)
            _reap(pid)
    _clear_state(d)
    return NodeStatus(running=False, data_dir=str(d))


def _reap(pid: int) -> None:
    # When the node is our own child (tests), collect it so it does not linger as a zombie.
    with contextlib.suppress(ChildProcessError, OSError):
        os.waitpid(pid, os.WNOHANG)
