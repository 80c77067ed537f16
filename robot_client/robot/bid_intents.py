"""Listen before bidding (`contention="listen"`, issue 19): our variant, not the thesis's.

Under the thesis's protocol every robot that wants a job bids the same next price at the same
moment (one contract step under the best rival), so of N robots at most one bid per block and
per job is taken and the other N-1 are refused. On a real network a refused transaction costs
little; on the embedded localnet each one costs a whole evaluator run (~0.1 s idle, counted by `mob
bench market`), and at 100 robots the node spends its time refusing bids.

With `listen`, a robot tells the mesh which bid it is about to send (a signed `BidIntent`: the
job, the auction state it answers - the job's bid count - and the price). It then holds any bid
of its own that a rival's earlier intent would make the chain refuse: the same job and state,
and not one contract step under the rival's price. The hold ends when the state moves (the
rival's bid landed) or after `hold_s`, whichever comes first, and a robot holds at most once per
job state. Any key signs an intent validly, so a flood of fake ones can delay a bid by at most
`hold_s` per state change and never stop it. The chain stays the auction: an intent changes
when a robot sends its bid, never what it bids or who wins.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mob.robot_client.mesh.transport import BidIntent, MessageRejected, key_expr

log = logging.getLogger(__name__)

MAX_JOBS = 4096  # jobs whose intents are remembered (oldest forgotten first)
MAX_RIVALS = 64  # intents remembered per job (the newest)


@dataclass(frozen=True)
class _Heard:
    sender: str
    bid_count: int
    price: int
    at: float


class BidIntents:
    def __init__(
        self,
        me: str,
        market: int,
        hold_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.me = me
        self.market = market
        self.hold_s = hold_s
        self.clock = clock
        self._heard: dict[int, list[_Heard]] = {}  # job -> newest last
        self._held: dict[tuple[int, int], float] = {}  # (job, bid count) -> hold ends
        self.holds = 0  # bids held (counted once per job state)
        self.announced = 0
        self._mine: dict[int, tuple[int, int, float]] = {}  # job -> (bid count, price, when)

    # -- the mesh side ---------------------------------------------------------------------------
    def heard(self, env: Any, body: BidIntent) -> None:
        """A verified intent from the mesh (the transport checked signature, time, replay)."""
        if body.market != self.market:
            raise MessageRejected(f"hint: intent for market {body.market}, not {self.market}")
        if env.sender == self.me:
            return  # our own, echoed back
        rivals = self._heard.pop(body.job_id, [])
        rivals.append(_Heard(env.sender, body.bid_count, body.price_microalgo, self.clock()))
        self._heard[body.job_id] = rivals[-MAX_RIVALS:]  # re-inserted: the newest job last
        while len(self._heard) > MAX_JOBS:
            self._heard.pop(next(iter(self._heard)))

    def announce(self, mesh: Any, job_id: int, bid_count: int, price: int) -> None:
        """Tell the mesh the bid we are about to send (best effort: the bid goes anyway)."""
        try:
            mesh.publish(
                key_expr(self.market, "intent", job_id),
                "intent",
                BidIntent(
                    market=self.market, job_id=job_id, bid_count=bid_count, price_microalgo=price
                ),
            )
            self.announced += 1
        except Exception as exc:
            log.debug("intent not sent: %s", exc)
        self._mine.pop(job_id, None)
        self._mine[job_id] = (bid_count, price, self.clock())  # re-inserted: the newest last
        while len(self._mine) > MAX_JOBS:
            self._mine.pop(next(iter(self._mine)))

    def listened(self, job_id: int, bid_count: int, price: int, listen_s: float) -> bool | None:
        """Whether we announced `price` on `job_id` in state `bid_count` at least `listen_s`
        ago (True: send it now), less long ago (False: listen on), or not at all (None)."""
        mine = self._mine.get(job_id)
        if mine is None or mine[:2] != (bid_count, price):
            return None
        return self.clock() - mine[2] >= listen_s

    def rivals(self, job_id: int) -> list[str]:
        """Who announced a bid on `job_id`, newest first: any of them may lead when our bid
        lands, and the bid must then reference that leader's rep box (`add_bid(rivals=)`)."""
        out: list[str] = []
        for h in reversed(self._heard.get(job_id, ())):
            if h.sender not in out:
                out.append(h.sender)
        return out

    # -- the decision ----------------------------------------------------------------------------
    def hold(
        self,
        job_id: int,
        bid_count: int,
        price: int,
        step: Callable[[int], int],
        hold_s: float | None = None,
    ) -> str | None:
        """Why our bid of `price` on `job_id` in state `bid_count` waits now, or None to send
        it. `step(p)` is the contract's minimum step under a best price p. `hold_s` (default
        the constructor's): the longest wait in this state - on a loaded node a rival's bid
        takes seconds to land, and the caller passes that lead time."""
        hold_for = self.hold_s if hold_s is None else hold_s
        now = self.clock()
        key = (job_id, bid_count)
        ends = self._held.get(key)
        if ends is not None and now >= ends:
            return None  # held once in this state already: send
        blocking = [
            h
            for h in self._heard.get(job_id, ())
            if h.bid_count == bid_count and now - h.at <= hold_for and price > h.price - step(h.price)
        ]  # fmt: skip
        if not blocking:
            return None
        if ends is None:
            self._held[key] = now + hold_for
            self.holds += 1
            if len(self._held) > MAX_JOBS:
                self._held.pop(next(iter(self._held)))
        first = min(blocking, key=lambda h: h.price)
        return f"{first.sender[:8]} announced {first.price} in state {bid_count}"
