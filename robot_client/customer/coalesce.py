"""One job at a time for many callers, each caller's need met (`CoalescedRuns`).

A client's orders share one account. When each order ends it withdraws the credits the
Template holds for that account; the first withdrawal takes all of them, so a second sent
beside it is refused (`refund_positive`), and on a batching node every refused group costs a
whole evaluator run. The orders of one `Buyer` therefore withdraw through one `CoalescedRuns`:
never two at once, and an order that finds one under way leaves it to go once more for it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class CoalescedRuns:
    """`run(fn)`: `fn` runs after the call began, unless another run started after it did;
    never two runs at once; a caller that finds a run under way returns at once and that run's
    caller runs once more (with `turn` counting up), so no request is lost."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._wanted = False

    def run(self, fn: Callable[[int], None]) -> None:
        # the request is raised before the lock is tried: a runner that has lowered it and
        # is still inside then sees it raised again after its run and goes once more
        self._wanted = True
        turn = 0
        while self._wanted:
            if not self._lock.acquire(blocking=False):
                return
            try:
                self._wanted = False
                fn(turn)
            finally:
                self._lock.release()
            turn += 1
