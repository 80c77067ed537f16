"""What a mesh session dropped, in bounded memory, logged in aggregate.

A flood of bad messages must not become a flood of log lines or a growing list: each drop
adds to a counter by reason class (`size`, `sig`, `replay`, `rate`, `hint`, ...), only the
last few reasons are kept verbatim, and the log gets at most one line per reason class per
interval (the first drop of a class, with its detail) plus one summary line per interval with
the counts ("dropped 8132 messages in the last 60 s: rate 8000, replay 132"); a class that
keeps being dropped window after window gets its detail line only once, then the summaries.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable

DEFAULT_LOG_INTERVAL_S = 60.0
RECENT = 20  # verbatim reasons kept, newest last

# the first word of a `MessageRejected` message names the field; a few read better renamed
_CLASS_NAMES = {"nonce": "replay", "ts": "clock", "message": "schema"}


def reason_class(reason: str) -> str:
    """The short class of a drop reason: `"body.kind: ..."` -> `body`, `"nonce: ..."` ->
    `replay` (the classes are few, so a counter keyed by them stays small)."""
    head = reason.split(":", 1)[0].split(".", 1)[0].strip()
    head = head if head.isidentifier() and len(head) <= 24 else "other"
    return _CLASS_NAMES.get(head, head)


class DropLog:
    """Counts of dropped messages by reason class, the last `recent` reasons, and the
    aggregated log lines (thread-safe)."""

    def __init__(
        self,
        logger: logging.Logger,
        interval_s: float = DEFAULT_LOG_INTERVAL_S,
        recent: int = RECENT,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.log = logger
        self.interval_s = interval_s
        self.total = 0
        self.by_reason: Counter[str] = Counter()  # since the start, one key per class
        self.recent: deque[str] = deque(maxlen=recent)
        self._clock = clock
        self._window: Counter[str] = Counter()  # since the last summary
        self._before: set[str] = set()  # the classes of the previous window
        self._window_start = clock()
        self._lock = threading.Lock()

    def drop(self, reason: str, where: str = "") -> None:
        """Count one dropped message (`reason`: a `MessageRejected` text)."""
        cls = reason_class(reason)
        now = self._clock()
        with self._lock:
            self.total += 1
            self.by_reason[cls] += 1
            self.recent.append(reason)
            first = self._window[cls] == 0 and cls not in self._before
            self._window[cls] += 1
            summary = self._summary_due(now)
        if first:
            self.log.warning(
                "dropped message%s: %s (further %r drops are counted, summarised every %.0f s)",
                f" on {where}" if where else "",
                reason,
                cls,
                self.interval_s,
            )
        if summary:
            self.log.warning("%s", summary)

    def flush(self) -> None:
        """Log the summary of the current window now (e.g. when the session closes)."""
        with self._lock:
            summary = self._summary(self._clock())
        if summary:
            self.log.warning("%s", summary)

    def _summary_due(self, now: float) -> str | None:
        if now - self._window_start < self.interval_s:
            return None
        return self._summary(now)

    def _summary(self, now: float) -> str | None:
        """The window's summary line, and a new window (None: nothing dropped in it)."""
        window, start = self._window, self._window_start
        self._window, self._window_start, self._before = Counter(), now, set(window)
        n = sum(window.values())
        if n == 0:
            return None
        counts = ", ".join(f"{cls} {k}" for cls, k in window.most_common())
        return f"dropped {n} messages in the last {now - start:.0f} s: {counts}"

    def reasons(self) -> list[str]:
        """The last reasons kept verbatim, newest last."""
        with self._lock:
            return list(self.recent)

    def stats(self) -> dict[str, int]:
        """Drops by reason class since the start."""
        with self._lock:
            return dict(self.by_reason)
