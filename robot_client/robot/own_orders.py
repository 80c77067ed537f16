"""The client orders a robot places itself: a RELAY job it hires (`relay_hire`), a part it buys
as a sub-job (`sub_jobs`).

Each is an ordinary journalled order in `state_dir/orders/<name>`, driven to its end in a thread
of its own so the daemon's tick goes on. Its journal is the truth: when it exists the order is
resumed (after a kill -9 or an outage), never placed a second time.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

MAX_RETRY_S = 30.0  # the longest wait before an order interrupted by an outage is resumed


class OwnOrders:
    """One thread per order name, and the loop that drives an order to its end."""

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self._threads: dict[str, threading.Thread] = {}

    @property
    def dir(self) -> Path:
        return self.ctx.cfg.state_dir / "orders"

    def start(self, name: str, target: Callable[..., None], *args: Any) -> None:
        """Run `target(*args)` in the thread of order `name`, unless that thread still runs."""
        t = self._threads.get(name)
        if t is not None and t.is_alive():
            return
        t = threading.Thread(target=target, args=args, name=name, daemon=True)
        self._threads[name] = t
        t.start()

    def drive(
        self,
        name: str,
        request: Callable[[], Any],
        progress: Callable[[str, Any], None],
        on_error: Callable[[str], None],
    ) -> Any:
        """Order `name` to its end (its `OrderResult`): resumed from its journal, or placed with
        `request()` (an `OrderRequest`; None: nothing to place, and None is returned). An error
        mid-order (an outage) is told to `on_error` and the order resumed after a backoff;
        None when the daemon stops meanwhile."""
        from mob.robot_client.customer import Buyer, Policy

        ctx = self.ctx
        buyer = Buyer(ctx.algod, ctx.tc.app_id, ctx.me, ipfs=ctx.ipfs(), mesh=ctx.mesh,
                      orders_dir=self.dir)  # fmt: skip
        state_dir = self.dir / name
        delay = 2.0
        while not ctx.stop_event.is_set():
            try:
                if (state_dir / "journal.sqlite").is_file():
                    return buyer.resume(state_dir, policy=Policy.VERIFY, progress=progress)
                req = request()
                if req is None:
                    return None
                return buyer.run(req, policy=Policy.VERIFY, progress=progress, name=name)
            except Exception as exc:  # an outage mid-order: its journal resumes it
                if ctx.stop_event.is_set():
                    return None
                log.warning("order %s: %s; resuming in %.0f s", name, exc, delay)
                on_error(str(exc)[:200])
                ctx.stop_event.wait(delay)
                delay = min(MAX_RETRY_S, delay * 2)
        return None
