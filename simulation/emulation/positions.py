"""The out-of-band channel from the hosts' kinematics to the emulator: JSON datagrams on a Unix
socket (`RUN_DIR/positions.sock`; a filesystem socket crosses network namespaces, so a daemon
inside its host reaches the emulator without using the emulated network)."""

from __future__ import annotations

import json
import logging
import socket
import threading
from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from mob.simulation.errors import EmulationError

log = logging.getLogger(__name__)

MIN_RATE_HZ = 2.0  # what the emulator needs to follow a drive


class PositionUpdate(BaseModel):
    """One datagram: a host is at (x, y), metres east and north of the lander."""

    model_config = ConfigDict(extra="forbid")

    host: str = Field(min_length=1, max_length=8)
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)


class LinkOverride(BaseModel):
    """One datagram: force the radio link between two hosts down (jamming, a failed radio, an
    outage a test orders) or give it back to the radio model."""

    model_config = ConfigDict(extra="forbid")

    cut: tuple[str, str]
    down: bool = True


def send_datagram(sock_path: Path, payload: dict[str, object]) -> None:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        s.sendto(json.dumps(payload).encode(), str(sock_path))
    except OSError as exc:
        raise EmulationError(f"emulator socket {sock_path}: {exc} (is the mesh up?)") from exc
    finally:
        s.close()


def send_position(sock_path: Path, host: str, x: float, y: float) -> None:
    send_datagram(sock_path, {"host": host, "x": x, "y": y})


class PositionReporter:
    """Sends `where()` for `host` every `1/rate_hz` s from a thread until `stop()`; an emulator
    that is not there (yet, or any more) costs one debug line per failure, nothing else."""

    def __init__(
        self,
        sock_path: Path,
        host: str,
        where: Callable[[], tuple[float, float]],
        rate_hz: float = 4.0,
    ) -> None:
        if rate_hz < MIN_RATE_HZ:
            raise EmulationError(f"rate_hz: at least {MIN_RATE_HZ} (got {rate_hz})")
        self.sock_path, self.host, self.where, self.period = sock_path, host, where, 1.0 / rate_hz
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="position-report", daemon=True)

    def start(self) -> PositionReporter:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            try:
                x, y = self.where()
                send_position(self.sock_path, self.host, x, y)
                self.sent += 1
            except Exception as exc:
                log.debug("position not reported: %s", exc)
