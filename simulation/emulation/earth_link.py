"""The Earth-Moon link between the ground station and the lander: a delay line over two taps.

    python -m mob.simulation.emulation.earth_link RUN_DIR

It plays the role of the lab's FreeBSD delay computer (thesis 3.2.2, two ipfw rules delaying
each direction by 2.5 s): every Ethernet frame from one side is held for the one-way delay,
sent no faster than the bandwidth cap (a FIFO serialiser per direction, drop-tail past
`queue_s` of backlog), and dropped when it would leave or arrive during a blackout. It is our
own process, not ns-3: the link is a wire with a delay, not a radio; its counters (frames and
bytes in, out and dropped by reason, every blackout) are in `RUN_DIR/earth.status.json`.
"""

from __future__ import annotations

import bisect
import logging
import os
import select
import signal
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import netns
from .scenario import EarthLinkSpec, ResolvedRun, merge_intervals
from .status import write_status

log = logging.getLogger(__name__)

MAX_FRAME = 65536


@dataclass
class Direction:
    name: str
    src_fd: int
    dst_fd: int
    queue: deque[tuple[float, bytes]] = field(default_factory=deque)
    busy_until: float = 0.0  # when the serialiser finishes the last accepted frame
    frames_in: int = 0
    bytes_in: int = 0
    frames_out: int = 0
    bytes_out: int = 0
    dropped_blackout: int = 0
    dropped_queue: int = 0

    def counters(self) -> dict[str, int]:
        return {
            "frames_in": self.frames_in,
            "bytes_in": self.bytes_in,
            "frames_out": self.frames_out,
            "bytes_out": self.bytes_out,
            "dropped_blackout": self.dropped_blackout,
            "dropped_queue": self.dropped_queue,
            "queued": len(self.queue),
        }


class EarthLink:
    def __init__(self, spec: EarthLinkSpec, blackouts: list[tuple[float, float]], t0: float):
        self.spec = spec
        self.blackouts = blackouts
        self._starts = [s for s, _ in blackouts]
        self.t0 = t0
        self.rate_bps = spec.bandwidth_kbps * 1000.0

    def add_blackout(self, start_rel: float, duration_s: float) -> None:
        """A blackout ordered at run time (`mob mesh blackout`)."""
        self.blackouts[:] = merge_intervals([*self.blackouts, (start_rel, start_rel + duration_s)])
        self._starts = [s for s, _ in self.blackouts]

    def dark(self, t: float) -> bool:
        """Is the link in a blackout at monotonic time t?"""
        rel = t - self.t0
        k = bisect.bisect_right(self._starts, rel) - 1
        return k >= 0 and rel < self.blackouts[k][1]

    def accept(self, d: Direction, frame: bytes, now: float) -> None:
        d.frames_in += 1
        d.bytes_in += len(frame)
        if self.dark(now):
            d.dropped_blackout += 1
            return
        start = max(now, d.busy_until)
        if start - now > self.spec.queue_s:
            d.dropped_queue += 1
            return
        d.busy_until = start + len(frame) * 8.0 / self.rate_bps
        d.queue.append((d.busy_until + self.spec.delay_s, frame))

    def deliver(self, d: Direction, now: float) -> None:
        while d.queue and d.queue[0][0] <= now:
            due, frame = d.queue.popleft()
            if self.dark(due):
                d.dropped_blackout += 1
                continue
            try:
                os.write(d.dst_fd, frame)
            except OSError:
                # a full tap queue, or a tap not up yet (not moved / configured): the frame is
                # lost, as on a link whose far end is not listening
                d.dropped_queue += 1
                continue
            d.frames_out += 1
            d.bytes_out += len(frame)


def main(argv: list[str]) -> int:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s earth-link %(levelname)s %(message)s"
    )
    run = ResolvedRun.model_validate_json((Path(argv[0]) / "run.json").read_text())
    spec = run.scenario.earth
    assert spec is not None
    lander = next(h for h in run.hosts if h.role == "lander")
    ground = next(h for h in run.hosts if h.role == "ground")
    assert lander.earth_tap and ground.earth_tap
    fd_l = netns.open_tap(lander.earth_tap)
    fd_g = netns.open_tap(ground.earth_tap)
    blackouts = spec.schedule(run.scenario.seed)
    t0 = time.monotonic()
    link = EarthLink(spec, blackouts, t0)
    up = Direction("ground->lander", fd_g, fd_l)
    down = Direction("lander->ground", fd_l, fd_g)
    by_fd = {fd_g: up, fd_l: down}
    stopping = False

    def _stop(*_: object) -> None:
        nonlocal stopping
        stopping = True

    ctl_path = run.run_dir / "earth.sock"
    ctl_path.unlink(missing_ok=True)
    ctl = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    ctl.bind(str(ctl_path))
    ctl.setblocking(False)
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    status_path = run.run_dir / "earth.status.json"
    wall0 = time.time()
    last_status = 0.0
    while not stopping:
        now = time.monotonic()
        due = [d.queue[0][0] for d in (up, down) if d.queue]
        timeout = max(0.0, min([*due, now + 0.25]) - now)
        try:
            ready, _, _ = select.select([fd_g, fd_l, ctl.fileno()], [], [], timeout)
        except InterruptedError:
            continue
        now = time.monotonic()
        for fd in ready:
            if fd == ctl.fileno():
                _control(ctl, link, now - t0)
                continue
            d = by_fd[fd]
            for _ in range(64):
                try:
                    frame = os.read(fd, MAX_FRAME)
                except (BlockingIOError, OSError):
                    break
                link.accept(d, frame, now)
        for d in (up, down):
            link.deliver(d, now)
        if now - last_status >= 0.5:
            last_status = now
            rel = now - t0
            write_status(
                status_path,
                {
                    "pid": os.getpid(),
                    "state": "running",
                    "started_at": wall0,
                    "elapsed_s": rel,
                    "delay_s": spec.delay_s,
                    "bandwidth_kbps": spec.bandwidth_kbps,
                    "dark": link.dark(now),
                    "blackouts": [[s, e] for s, e in blackouts if s < rel + 3600][:50],
                    "ground_to_lander": up.counters(),
                    "lander_to_ground": down.counters(),
                },
            )
    write_status(
        status_path,
        {
            "pid": os.getpid(),
            "state": "stopped",
            "started_at": wall0,
            "ground_to_lander": up.counters(),
            "lander_to_ground": down.counters(),
        },
    )
    ctl.close()
    ctl_path.unlink(missing_ok=True)
    return 0


class BlackoutOrder(BaseModel):
    model_config = ConfigDict(extra="forbid")

    duration_s: float = Field(gt=0, le=86400)
    in_s: float = Field(default=0.0, ge=0, le=86400)


def _control(ctl: socket.socket, link: EarthLink, rel: float) -> None:
    try:
        data = ctl.recv(4096)
        order = BlackoutOrder.model_validate_json(data)
    except (OSError, ValidationError) as exc:
        log.warning("ignored a bad control datagram: %s", exc)
        return
    link.add_blackout(rel + order.in_s, order.duration_s)
    log.info("blackout ordered: %.1f s from %.1f s", order.duration_s, rel + order.in_s)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
