"""A robot daemon as a child process (`python -m mob.robot_client.robot CONFIG.json`): what the
fault matrix and the tests start, kill and restart. The config is written next to the
journal; each start logs to a file of its own, so a restart never hides the previous run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mob.robot_client.robot.config import DaemonConfig
from mob.robot_client.robot.state import RobotStatusFile, read_status


@dataclass(kw_only=True)
class DaemonProcess:
    cfg: DaemonConfig
    address: str
    proc: subprocess.Popen[bytes] | None = None
    starts: int = 0
    logs: list[Path] = field(default_factory=list)
    log_dir: Path | None = None  # default: the state directory
    log_name: str = "daemon"  # logs are <log_name>-<start>.log
    env: dict[str, str] | None = None  # None: this process's environment
    own_session: bool = False  # a process group of its own (killed as a whole)
    prefix: list[str] = field(default_factory=list)  # e.g. `ip netns exec HOST` (it execs)

    def start(self) -> None:
        log_path = (self.log_dir or self.cfg.state_dir) / f"{self.log_name}-{self.starts}.log"
        self.logs.append(log_path)
        cfg_path = self.cfg.state_dir / "config.json"
        cfg_path.write_text(self.cfg.model_dump_json())
        with open(log_path, "wb") as fh:
            self.proc = subprocess.Popen(
                [*self.prefix, sys.executable, "-m", "mob.robot_client.robot", str(cfg_path)],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=self.own_session,
                env=self.env,
            )
        self.starts += 1

    def kill9(self) -> None:
        """SIGKILL (the whole group with `own_session`) and reap it."""
        if self.proc is None or self.proc.poll() is not None:
            return
        if self.own_session:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        else:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def stop(self, timeout_s: float = 15.0) -> None:
        """SIGTERM (the daemon finishes its tick and writes its last status), then SIGKILL."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill9()

    def status(self) -> RobotStatusFile:
        return read_status(self.cfg.state_dir)

    def ready(self) -> bool:
        """Started and past start-up (its status file is its own, not a previous run's)."""
        st = self.status()
        return self.proc is not None and st.state != "starting" and st.pid == self.proc.pid

    def log_text(self) -> str:
        return "\n".join(p.read_text(errors="replace") for p in self.logs if p.exists())
