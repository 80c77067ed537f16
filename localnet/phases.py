"""Where the node's time goes: seconds and counts per phase of a submission and of a block,
summed since start and served on `/metrics` (`mob_localnet_phase_seconds_total{phase=...}`).

Phases of one `POST /v2/transactions`: `submit` (the whole call inside the node), `decode`
(msgpack checks and re-encoding), `queue` (batching mode: waiting for the block to start).
Phases of one block: `block` (all of it), `evaluate` (the go-algorand evaluator binary),
`index` (the ledger index of the new block). `rejected` counts the evaluator runs that refused
their block (in batching mode a refused group is taken out and the rest evaluated again, so each
refused group costs one whole run; they are in `evaluate` too). What a client measures beyond
`submit` is HTTP:
its own request, the server's parsing and the socket.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

PHASES = ("submit", "decode", "queue", "block", "evaluate", "index", "rejected")


class PhaseClock:
    """Thread-safe running sums of seconds and counts per phase."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seconds = dict.fromkeys(PHASES, 0.0)
        self._counts = dict.fromkeys(PHASES, 0)
        self._txns = 0

    def add(self, phase: str, seconds: float, n: int = 1) -> None:
        with self._lock:
            self._seconds[phase] = self._seconds.get(phase, 0.0) + seconds
            self._counts[phase] = self._counts.get(phase, 0) + n

    def add_txns(self, n: int) -> None:
        with self._lock:
            self._txns += n

    @contextmanager
    def timed(self, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(phase, time.perf_counter() - t0)

    def snapshot(self) -> dict[str, tuple[int, float]]:
        """{phase: (count, seconds)}, plus `txns`: (transactions in blocks, 0)."""
        with self._lock:
            out = {p: (self._counts[p], self._seconds[p]) for p in self._seconds}
            out["txns"] = (self._txns, 0.0)
            return out

    def prometheus(self) -> list[str]:
        """The sums in Prometheus' text format."""
        snap = self.snapshot()
        txns = snap.pop("txns")[0]
        lines: list[str] = []
        for metric, what, value in (
            ("mob_localnet_phase_seconds_total", "Seconds spent per phase since start", 1),
            ("mob_localnet_phase_count_total", "Times each phase ran since start", 0),
        ):
            lines += [f"# HELP {metric} {what}", f"# TYPE {metric} counter"]
            lines += [f'{metric}{{phase="{p}"}} {cs[value]}' for p, cs in snap.items()]
        metric = "mob_localnet_block_txns_total"
        lines += [
            f"# HELP {metric} Transactions evaluated into blocks since start",
            f"# TYPE {metric} counter",
            f"{metric} {txns}",
        ]
        return lines


def fetch_phases(server: str, token: str) -> dict[str, tuple[int, float]]:
    """A running node's phase sums, read from its `/metrics` (the benchmarks' view)."""
    import httpx

    r = httpx.get(f"{server}/metrics", headers={"X-Algo-API-Token": token}, timeout=30)
    r.raise_for_status()
    return parse_prometheus(r.text)


def parse_prometheus(text: str) -> dict[str, tuple[int, float]]:
    """`PhaseClock.snapshot()` back from a `/metrics` body (the benchmark's view)."""
    secs: dict[str, float] = {}
    counts: dict[str, int] = {}
    txns = 0
    for line in text.splitlines():
        if line.startswith("mob_localnet_phase_seconds_total{"):
            phase = line.split('"')[1]
            secs[phase] = float(line.rsplit(" ", 1)[1])
        elif line.startswith("mob_localnet_phase_count_total{"):
            phase = line.split('"')[1]
            counts[phase] = int(line.rsplit(" ", 1)[1])
        elif line.startswith("mob_localnet_block_txns_total "):
            txns = int(line.rsplit(" ", 1)[1])
    out = {p: (counts.get(p, 0), secs.get(p, 0.0)) for p in secs}
    out["txns"] = (txns, 0.0)
    return out
