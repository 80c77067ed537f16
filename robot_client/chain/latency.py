"""How long a node takes to confirm a group right now, as seen by the groups this process sent.

A deadline on chain is checked against the block a group lands in, not against the clock when
it was signed. On a loaded node (a hundred robots on one localnet, issue 19) a group can wait
several seconds for its block; a bid signed 1.5 s before its deadline then lands after it, and
a job request's bid window shrinks by the wait. Both the robots (`Market`) and the clients
(`Intents`) record each confirmed group's send-to-confirmation time here, per node and shared
by every agent and order of the process, and take their lead time from it.
"""

from __future__ import annotations

import threading
import time
from collections import deque

__all__ = ["ConfirmTimes", "confirm_times"]

#: the recent confirmations kept per node
WINDOW = 32
#: lead = this x the 75th percentile of the recent confirmation times
LEAD_FACTOR = 1.5
#: samples older than this say nothing about the node's load now
MAX_AGE_S = 120.0


class ConfirmTimes:
    """Recent send-to-confirmation times of one node (thread-safe)."""

    def __init__(self, window: int = WINDOW) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)  # (when, seconds)
        self._lock = threading.Lock()

    def add(self, seconds: float) -> None:
        if seconds >= 0:
            with self._lock:
                self._samples.append((time.monotonic(), seconds))

    def lead_s(self, floor_s: float = 0.0) -> float:
        """`floor_s`, or LEAD_FACTOR x the 75th percentile of the recent times when larger."""
        now = time.monotonic()
        with self._lock:
            xs = sorted(s for t, s in self._samples if now - t <= MAX_AGE_S)
        if not xs:
            return floor_s
        return max(floor_s, LEAD_FACTOR * xs[(3 * len(xs)) // 4])


_BY_NODE: dict[str, ConfirmTimes] = {}
_LOCK = threading.Lock()


def confirm_times(node: str) -> ConfirmTimes:
    """The process's tracker for the node at address `node`."""
    with _LOCK:
        t = _BY_NODE.get(node)
        if t is None:
            t = _BY_NODE[node] = ConfirmTimes()
        return t
