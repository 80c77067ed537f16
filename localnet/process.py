"""Run the localnet as a background process: start, stop, status, reset, with pid/port files."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from mob.core.net import port_in_use
from mob.core.process import pid_alive
from mob.localnet.errors import NodeStateError
from mob.localnet.node import CONFIG_FILE
from mob.localnet.server import (
    DEFAULT_INDEXER_PORT,
    DEFAULT_KMD_PORT,
    INDEXER_PORT_FILE,
    KMD_PORT_FILE,
    PID_FILE,
    PORT_FILE,
)

LOG_FILE = "localnet.log"
# A KMD/indexer port of AUTO_PORT means AlgoKit's port (4002, 8980) when algod has a fixed port,
# and any free port when algod's is 0, so `--port 0` never collides with another localnet.
AUTO_PORT = -2


def _service_port(requested: int | None, algod_port: int, default: int) -> int | None:
    if requested == AUTO_PORT:
        return 0 if algod_port == 0 else default
    return requested


@dataclass(frozen=True)
class LocalnetStatus:
    running: bool
    data_dir: Path
    pid: int | None = None
    port: int | None = None
    token: str = ""
    round: int | None = None
    kmd_port: int | None = None
    indexer_port: int | None = None

    @property
    def algod_server(self) -> str:
        return f"http://127.0.0.1:{self.port}" if self.port else ""

    @property
    def kmd_server(self) -> str:
        return f"http://127.0.0.1:{self.kmd_port}" if self.kmd_port else ""

    @property
    def indexer_server(self) -> str:
        return f"http://127.0.0.1:{self.indexer_port}" if self.indexer_port else ""

    def env(self) -> dict[str, str]:
        """AlgoKit's environment variables for the running services (`mob localnet env`)."""
        out: dict[str, str] = {}
        for prefix, port in (
            ("ALGOD", self.port),
            ("KMD", self.kmd_port),
            ("INDEXER", self.indexer_port),
        ):
            if port:
                out[f"{prefix}_SERVER"] = "http://127.0.0.1"
                out[f"{prefix}_PORT"] = str(port)
                out[f"{prefix}_TOKEN"] = self.token
        return out

    def as_dict(self) -> dict[str, object]:
        return {
            "running": self.running,
            "algod_server": self.algod_server,
            "kmd_server": self.kmd_server,
            "indexer_server": self.indexer_server,
            "token": self.token,
            "round": self.round,
            "pid": self.pid,
            "port": self.port,
            "kmd_port": self.kmd_port,
            "indexer_port": self.indexer_port,
            "data_dir": str(self.data_dir),
        }


def _read_int(path: Path) -> int | None:
    try:
        return int(path.read_text().strip())
    except (FileNotFoundError, ValueError):
        return None


def _token(data_dir: Path) -> str:
    try:
        return str(json.loads((data_dir / CONFIG_FILE).read_text())["token"])
    except (FileNotFoundError, KeyError, ValueError):
        return ""


def _round(port: int, token: str, timeout: float = 2.0) -> int | None:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}/v2/status", headers={"X-Algo-API-Token": token}
    )
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return int(json.loads(resp.read())["last-round"])
    except (urllib.error.URLError, OSError, ValueError, KeyError):
        return None


def read_status(data_dir: Path) -> LocalnetStatus:
    data_dir = Path(data_dir)
    pid = _read_int(data_dir / PID_FILE)
    port = _read_int(data_dir / PORT_FILE)
    token = _token(data_dir)
    if not pid_alive(pid) or port is None:
        return LocalnetStatus(False, data_dir, token=token)
    return LocalnetStatus(
        True,
        data_dir,
        pid,
        port,
        token,
        _round(port, token),
        _read_int(data_dir / KMD_PORT_FILE),
        _read_int(data_dir / INDEXER_PORT_FILE),
    )


def start(
    data_dir: Path,
    port: int = 4001,
    *,
    kmd_port: int | None = AUTO_PORT,
    indexer_port: int | None = AUTO_PORT,
    seed: str | None = None,
    block_interval_s: float = 0.0,
    timeout_s: float = 30.0,
    host: str = "127.0.0.1",
) -> LocalnetStatus:
    """Start the node (algod, and KMD and the indexer unless their port is None; see AUTO_PORT)
    in the background and wait until it answers; idempotent when running. `host`: the address
    to bind ("0.0.0.0" inside an emulated lander, so the mesh reaches it; this process still
    talks to it over loopback)."""
    kmd_port = _service_port(kmd_port, port, DEFAULT_KMD_PORT)
    indexer_port = _service_port(indexer_port, port, DEFAULT_INDEXER_PORT)
    data_dir = Path(data_dir)
    current = read_status(data_dir)
    if current.running:
        if port not in (0, current.port):
            raise NodeStateError(
                f"a localnet already runs in {data_dir} on port {current.port}, not {port}"
            )
        return current
    # a port in use fails here, in one line, before a ledger is created or a child started
    for flag, p in (("--port", port), ("--kmd-port", kmd_port), ("--indexer-port", indexer_port)):
        if p and port_in_use(p, host):
            raise NodeStateError(f"{flag}: {host}:{p} is already in use (pick another, or 0)")
    data_dir.mkdir(parents=True, exist_ok=True)
    for stale in (PID_FILE, PORT_FILE, KMD_PORT_FILE, INDEXER_PORT_FILE):
        (data_dir / stale).unlink(missing_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "mob.localnet.server",
        "--data-dir",
        str(data_dir),
        "--host",
        host,
        "--port",
        str(port),
        "--kmd-port",
        str(-1 if kmd_port is None else kmd_port),
        "--indexer-port",
        str(-1 if indexer_port is None else indexer_port),
    ]
    if seed is not None:
        cmd += ["--seed", seed]
    if block_interval_s:
        cmd += ["--block-interval", str(block_interval_s)]
    with open(data_dir / LOG_FILE, "ab") as log:
        proc = subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = (data_dir / LOG_FILE).read_text(errors="replace")[-2000:]
            raise NodeStateError(f"localnet exited with code {proc.returncode}:\n{tail}")
        st = read_status(data_dir)
        if st.running and st.round is not None:
            return st
        time.sleep(0.05)
    proc.kill()
    raise NodeStateError(
        f"localnet did not answer within {timeout_s}s (log: {data_dir / LOG_FILE})"
    )


def stop(data_dir: Path, timeout_s: float = 10.0) -> bool:
    """Stop the node (SIGTERM, then SIGKILL); False when none was running."""
    data_dir = Path(data_dir)
    pid = _read_int(data_dir / PID_FILE)
    if not pid_alive(pid):
        for stale in (PID_FILE, PORT_FILE, KMD_PORT_FILE, INDEXER_PORT_FILE):
            (data_dir / stale).unlink(missing_ok=True)
        return False
    assert pid is not None
    os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and pid_alive(pid):
        time.sleep(0.05)
    if pid_alive(pid):
        os.kill(pid, signal.SIGKILL)
        while pid_alive(pid):
            time.sleep(0.05)
    for stale in (PID_FILE, PORT_FILE, KMD_PORT_FILE, INDEXER_PORT_FILE):
        (data_dir / stale).unlink(missing_ok=True)
    return True


def reset(data_dir: Path) -> None:
    """Stop the node and delete its ledger and index (keeps node.json: seed and token)."""
    data_dir = Path(data_dir)
    stop(data_dir)
    shutil.rmtree(data_dir / "mobjig", ignore_errors=True)
    # KMD wallets go too: the default wallet's accounts are those of the ledger being deleted.
    shutil.rmtree(data_dir / "kmd", ignore_errors=True)
    for base in ("index.sqlite", "blocks.sqlite"):
        for suffix in ("", "-wal", "-shm"):
            (data_dir / f"{base}{suffix}").unlink(missing_ok=True)
