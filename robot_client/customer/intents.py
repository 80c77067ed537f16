"""Acting through an order's journal: every chain step of an order as intents `<step>:<n>`.

A step's group is recorded (exact signed bytes) before it is sent and then resent as recorded
until the chain decides: confirmed, failed (refused, so it can never commit) or expired (past
its last valid round). Only then may a new group be signed - when the chain does not already
show the step's effect, and after a refusal that only says the chain's clock is behind a
deadline. Apart from the run because this is the protocol every step shares (the robots' side
of it is `mob.robot_client.chain.market.Market.send`), while the run decides what each step is.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, cast

import msgpack
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import SignedGroup, map_error
from mob.contracts.errors import RuleViolation
from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.chain.market import Market
from mob.robot_client.customer.record import checkpoint
from mob.robot_client.errors import JournalError, OrderError

log = logging.getLogger(__name__)

POLL_S = 0.25
RETRY_S = 0.5  # between tries of a group the chain's clock refused (deadline not reached yet)
TIME_RULE_WAIT_S = 30.0  # how long the chain's clock may lag our wall clock
REFUSAL_SETTLE_S = 2.0  # how long a refusal's cause may take to become readable
NEXT_BLOCK_WAIT_S = 5.0  # after a clock refusal: longest wait for the next block


def _within(seconds: float, ok: Callable[[], bool]) -> bool:
    """Whether `ok()` turns true within `seconds`, looking every POLL_S."""
    stop = time.monotonic() + seconds
    while time.monotonic() < stop:
        time.sleep(POLL_S)
        if ok():
            return True
    return False


def _never() -> SignedGroup:
    raise JournalError("a recorded group must not be signed again")


class Intents:
    """The journalled steps of one order: record, send, and decide when to sign again."""

    def __init__(self, algod: AlgodClient, journal: TxnJournal, market: Market) -> None:
        self.algod = algod
        self.journal = journal
        self.market = market

    def act(
        self,
        key: str,
        purpose: str,
        build: Callable[[], SignedGroup],
        meta: dict[str, object] | None = None,
    ) -> Intent:
        """Record `build()` under `key` unless it is recorded already, then send the recorded
        bytes (`Market.send`) until the chain has decided: confirmed, failed (refused, so it
        can never commit) or expired (past its last valid round; then forgotten)."""
        fresh = self.journal.get(key) is None
        t0 = time.monotonic()  # building reads the chain too: part of how long a step takes
        if fresh:
            self.journal.record(key, purpose, build(), meta)
            checkpoint(f"{purpose}:recorded")
        while True:
            intent = self.market.send(key, purpose, _never)
            if intent.state != "pending":
                break
            time.sleep(POLL_S)  # not confirmed within the wait: resend the same bytes
        if intent.state == "confirmed":
            if fresh:  # how long this node takes now (`latency`): the next request's lead
                self.market.confirm_times.add(time.monotonic() - t0)
            checkpoint(f"{purpose}:confirmed")
        return intent

    def attempt(
        self,
        prefix: str,
        purpose: str,
        build: Callable[[], SignedGroup],
        *,
        job_id: int,
        done: Callable[[], bool] | None = None,
        retry_rule: str | None = None,
        give_up: frozenset[str] = frozenset(),
    ) -> Intent | None:
        """One step of job `job_id` as intents `<prefix>:<n>`: the confirmed one if any; else
        the pending one is resent as recorded; else a new group is signed. A new group is
        signed only while `done()` (the chain already shows the step's effect) is false and
        after a refusal by `retry_rule` (the chain's clock is behind a deadline). Returns the
        confirmed intent, None when `done()`, the failed intent for a rule in `give_up`; any
        other refusal raises `OrderError` naming the rule."""
        # The clock's lag is timed from its first refusal, not from here: on a loaded node one
        # send can take 30 s itself (a batch's reruns), and an award refused by a block
        # proposed before its deadline must still get its retry (issue 19: an order failed
        # `award_after_deadline` once, its only send having taken 29.9 s).
        stop_at: float | None = None
        while True:
            mine = [
                i for i in self.journal.intents(purpose=purpose) if i.key.startswith(prefix + ":")
            ]
            ok = next((i for i in mine if i.state == "confirmed"), None)
            if ok is not None:
                return ok
            pending = next((i for i in mine if i.state == "pending"), None)
            if pending is None and done is not None and done():
                return None
            key = pending.key if pending is not None else f"{prefix}:{len(mine)}"
            intent = self.act(key, purpose, build, {"job_id": job_id})
            if intent.state == "confirmed":
                return intent
            if intent.state == "expired":
                continue  # forgotten: it can never commit, sign again
            rule = self.rule(intent)
            if done is not None and self._done_soon(done, waited=rule == retry_rule):
                return None
            if rule in give_up:
                return intent
            clock = rule is not None and rule == retry_rule
            if clock and stop_at is None:
                stop_at = time.monotonic() + TIME_RULE_WAIT_S
            if not clock or time.monotonic() > (stop_at or 0.0):
                raise OrderError(
                    f"{purpose}: the chain refused job {job_id}'s group "
                    f"({rule or intent.error}); fix it and run `mob order resume`"
                )
            log.info("%s of job %d: %s, trying again", purpose, job_id, rule)
            self._after_next_block()

    def _after_next_block(self) -> None:
        """Wait RETRY_S, then until the chain has made a block since (at most
        NEXT_BLOCK_WAIT_S): a step the chain's clock refused is refused again by every
        evaluation of the same block, and on a loaded node each costs a whole evaluator run
        (at 100 robots, expiries retried every 0.5 s were 47 refusals in 90 s)."""
        try:
            start = self._last_round()
        except Exception:  # unreadable now: fall back to the plain pause
            time.sleep(RETRY_S)
            return
        time.sleep(RETRY_S)

        def moved_on() -> bool:
            try:
                return self._last_round() > start
            except Exception:  # the outage policy above us handles it
                return True

        _within(NEXT_BLOCK_WAIT_S, moved_on)

    def _last_round(self) -> int:
        return int(cast(dict[str, Any], self.algod.status())["last-round"])

    @staticmethod
    def _done_soon(done: Callable[[], bool], *, waited: bool) -> bool:
        """`done()` now or, after a refusal that is not about the clock, within
        REFUSAL_SETTLE_S: a node may refuse a group because a rival's group of the same block
        got there first (a winner's own award) before that block is readable (algod's pool
        does; the embedded localnet answers after the block)."""
        return done() or (not waited and _within(REFUSAL_SETTLE_S, done))

    def rule(self, intent: Intent) -> str | None:
        """The contract rule that refused a failed intent (None: not a named rule)."""
        called: dict[str, int] = {}
        unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
        unpacker.feed(intent.stxns)
        for txid, stx in zip(intent.txids, unpacker, strict=False):
            txn = stx.get("txn", {})
            if txn.get("type") == "appl":
                called[txid] = int(txn.get("apid", 0))
        err = map_error(self.algod, Exception(intent.error or ""), called)
        return err.rule if isinstance(err, RuleViolation) else None
