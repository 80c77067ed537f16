"""One algod client whose reads a fleet's agents share, round by round (issue 19).

A hundred agents of one `mob robot fleet` each poll the same Template: its job counter, the
boxes of the jobs they track, the Job apps they won, the latest block. Uncached, that is a
hundred copies of every request per poll, and the node's HTTP API saturates before its
evaluator does (measured: 100 agents at a 1 s poll, 620 timeouts in 5 min and no bids).

`RoundCachedAlgod` is an `AlgodClient` (the kept-alive one: a few connections for all agents,
no handshake per request), so an agent runs the daemon's code unchanged; it only
answers a read it has already made *in the same round* from memory. Ledger state can change
only when a block commits, so a read of round R answered again while R is the latest round is
the answer the node would give - except in the moment between a block committing and the cache
noticing, which is bounded:

- the latest round is re-read at most every `refresh_s` (0.2 s), one request for all agents;
- any response that names a newer round (a confirmed transaction's `confirmed-round`, a
  status or wait-for-block `last-round`) moves the cache to it at once, so an agent that sees
  its own transaction confirmed never then reads the state from before it.

Blocks are immutable and kept by round (the last `BLOCKS_KEPT`). The dev-mode clock offset
moves without a block: it is kept `refresh_s` (every robot reads the chain's clock each tick and
before each bid). Writes (POST), pending transactions, waits and anything not listed below
always go to the node. An answer whose request was in flight when the round moved
is not kept (it may be of either round). Callers get a copy of a JSON answer, never the kept
one, so one agent cannot change what another reads. Concurrent misses for
one key make one request: the others wait for it (single flight). A 404 is an answer of its
round too (a job box that is gone) and is shared; any other error is not kept.
"""

from __future__ import annotations

import copy
import re
import threading
import time
from collections import OrderedDict
from typing import Any, cast

from algosdk.error import AlgodHTTPError
from pydantic import BaseModel

from mob.localnet.blockindex import decode_block
from mob.robot_client.chain.keepalive import KeepAliveAlgodClient

#: reads whose answer is a function of the ledger at the latest round (paths without /v2)
ROUND_SCOPED = re.compile(
    r"^/(status"
    r"|transactions/params"
    r"|applications/\d+(/box|/boxes)?"
    r"|assets/\d+"
    r"|accounts/[A-Z2-7]{58}(/assets/\d+|/applications/\d+)?)$"
)
BLOCK = re.compile(r"^/blocks/(\d+)$")
OFFSET = "/devmode/blocks/offset"
BLOCKS_KEPT = 64


class ReadStats(BaseModel):
    """How the cache served its callers: `requests` went to the node, `hits` did not."""

    requests: int = 0
    hits: int = 0
    rounds: int = 0


class _Flight:
    """One request in progress; the callers that wanted the same answer wait on it."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.value: Any = None
        self.error: BaseException | None = None


def _round_in(resp: Any) -> int:
    if isinstance(resp, dict):
        for key in ("last-round", "confirmed-round", "current-round"):
            v = resp.get(key)
            if isinstance(v, int):
                return v
    return 0


class RoundCachedAlgod(KeepAliveAlgodClient):
    def __init__(
        self, algod_token: str, algod_address: str, refresh_s: float = 0.2, **kw: Any
    ) -> None:
        super().__init__(algod_token, algod_address, **kw)
        self.refresh_s = refresh_s
        self.stats = ReadStats()
        self._lock = threading.Lock()
        self._round = 0
        self._round_read_at = -1e9
        self._answers: dict[Any, Any] = {}  # key -> response (or the 404 error) of self._round
        self._flights: dict[Any, _Flight] = {}
        self._blocks: OrderedDict[Any, Any] = OrderedDict()
        self._decoded: OrderedDict[int, dict[str, Any]] = OrderedDict()  # round -> block
        self._offset: tuple[float, Any] | None = None  # (read at, answer) of OFFSET

    def algod_request(
        self,
        method: str,
        requrl: str,
        params: Any = None,
        data: bytes | None = None,
        headers: dict[str, str] | None = None,
        response_format: str | None = "json",
        timeout: int | None = 30,
    ) -> Any:
        def fetch() -> Any:
            with self._lock:
                self.stats.requests += 1  # sent, whatever comes back
            resp = super(RoundCachedAlgod, self).algod_request(
                method, requrl, params, data, headers, response_format, timeout
            )
            self._saw_round(_round_in(resp))
            return resp

        if method != "GET" or data is not None or headers:
            return fetch()
        if requrl == OFFSET and not params:
            return self._clock_offset(fetch)
        block = BLOCK.match(requrl)
        if not block and not ROUND_SCOPED.match(requrl):
            return fetch()
        key = (requrl, tuple(sorted((params or {}).items())), response_format)
        if block:
            return self._shared(key, fetch, self._blocks)
        if requrl != "/status":
            self._refresh_round()
        return self._shared(key, fetch, self._answers)

    def decoded_block(self, rnd: int) -> dict[str, Any]:
        """Block `rnd` (msgpack) decoded once for every agent (`blockindex.fetch_block`):
        blocks are immutable, and a hundred agents each decoding every block was a tenth of
        a fleet's time. The dict is shared: callers must only read it."""
        with self._lock:
            hit = self._decoded.get(rnd)
            if hit is not None:
                self._decoded.move_to_end(rnd)
                return hit
        block = decode_block(cast(bytes, self.block_info(rnd, response_format="msgpack")))
        with self._lock:
            self._decoded[rnd] = block
            while len(self._decoded) > BLOCKS_KEPT:
                self._decoded.popitem(last=False)
        return block

    def _clock_offset(self, fetch: Any) -> Any:
        with self._lock:
            kept = self._offset
            if kept is not None and time.monotonic() - kept[0] < self.refresh_s:
                self.stats.hits += 1
                return copy.deepcopy(kept[1])
        value = fetch()  # errors (no dev mode on a real algod) are not kept
        with self._lock:
            self._offset = (time.monotonic(), value)
        return copy.deepcopy(value)

    # -- the latest round ------------------------------------------------------------------------
    def _refresh_round(self) -> None:
        with self._lock:
            due = time.monotonic() - self._round_read_at >= self.refresh_s
        if due:
            self.status()  # cached itself for refresh_s; moves the round on when it changed

    def _saw_round(self, rnd: int) -> None:
        with self._lock:
            if rnd > self._round:
                self._round = rnd
                self._answers.clear()  # everything read at the older round is stale now
                self.stats.rounds += 1

    def _shared(self, key: Any, fetch: Any, store: dict[Any, Any]) -> Any:
        status = key[0] == "/status"
        with self._lock:
            if status and time.monotonic() - self._round_read_at >= self.refresh_s:
                store.pop(key, None)  # the latest round is due for a re-read
            if key in store:
                self.stats.hits += 1
                return _answer(store[key])
            flight = self._flights.get(key)
            leader = flight is None
            if leader:
                flight = self._flights[key] = _Flight()
            started_at = self._round
        assert flight is not None
        if not leader:
            flight.done.wait()
            with self._lock:
                self.stats.hits += 1
            return _answer(flight.error if flight.error is not None else flight.value)
        try:
            flight.value = fetch()
            kept: Any = flight.value
        except AlgodHTTPError as exc:
            flight.error = exc
            kept = exc if exc.code == 404 and store is not self._blocks else None  # no block yet
        except BaseException as exc:
            flight.error, kept = exc, None
        finally:
            with self._lock:
                del self._flights[key]
                fresh = status or store is self._blocks or self._round == started_at
                if kept is not None and fresh:
                    store[key] = kept
                    if store is self._blocks:
                        self._blocks.move_to_end(key)
                        while len(self._blocks) > BLOCKS_KEPT:
                            self._blocks.popitem(last=False)
                if status:
                    self._round_read_at = time.monotonic()
            flight.done.set()
        return _answer(flight.error if flight.error is not None else flight.value)


def _answer(v: Any) -> Any:
    if isinstance(v, BaseException):
        raise v
    return copy.deepcopy(v) if isinstance(v, dict | list) else v
