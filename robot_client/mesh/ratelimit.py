"""Per-sender rate limits of mesh messages: one token bucket per signing key.

A valid signature only proves who sent a message, not that the sender is worth listening to,
so every sender gets `burst` messages at once and `rate_per_s` after that. Keys are free, so
this bounds the work one key can cause, not a flood from many keys - which is why the market
treats every mesh message as a hint the chain must confirm. The table of buckets is bounded
too: the least recently heard sender is forgotten first (it comes back with a full bucket).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable

DEFAULT_RATE_PER_S = 20.0
DEFAULT_BURST = 100
DEFAULT_MAX_SENDERS = 4096


class TokenBucket:
    """`burst` tokens, refilled at `rate_per_s`; each accepted message takes one.

    Over any interval of t seconds at most `burst + rate_per_s * t` messages are accepted."""

    __slots__ = ("_at", "_tokens", "burst", "rate_per_s")

    def __init__(self, rate_per_s: float, burst: int, now: float) -> None:
        if rate_per_s < 0 or burst < 1:
            raise ValueError("rate_per_s must be >= 0 and burst >= 1")
        self.rate_per_s = rate_per_s
        self.burst = burst
        self._tokens = float(burst)
        self._at = now

    def take(self, now: float) -> bool:
        if now > self._at:  # a clock that goes back refills nothing
            self._tokens = min(float(self.burst), self._tokens + (now - self._at) * self.rate_per_s)
            self._at = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class SenderLimiter:
    """One `TokenBucket` per sender, at most `max_senders` of them (thread-safe)."""

    def __init__(
        self,
        rate_per_s: float = DEFAULT_RATE_PER_S,
        burst: int = DEFAULT_BURST,
        max_senders: int = DEFAULT_MAX_SENDERS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if max_senders < 1:
            raise ValueError("max_senders must be >= 1")
        TokenBucket(rate_per_s, burst, 0.0)  # validates the parameters now, not on first use
        self.rate_per_s, self.burst, self.max_senders = rate_per_s, burst, max_senders
        self._clock = clock
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()
        self._lock = threading.Lock()

    def allow(self, sender: str) -> bool:
        """Whether `sender` may deliver one more message now (takes a token if so)."""
        now = self._clock()
        with self._lock:
            bucket = self._buckets.get(sender)
            if bucket is None:
                bucket = self._buckets[sender] = TokenBucket(self.rate_per_s, self.burst, now)
                while len(self._buckets) > self.max_senders:
                    self._buckets.popitem(last=False)
            else:
                self._buckets.move_to_end(sender)
            return bucket.take(now)

    def __len__(self) -> int:
        with self._lock:
            return len(self._buckets)
