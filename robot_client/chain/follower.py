"""Follow the market's events block by block (`GET /v2/blocks/{round}`, msgpack).

Every app call of the Template - and of the Job apps it creates, which the follower learns from
`JobAwarded` - is walked with its inner transactions, and each log line is decoded with
`mob.contracts.events.decode_event`. The result is the complete, ordered event stream of the market
(every bid, not just the best one a box poll happens to see), with the round of each event. It
is stateless apart from the next round to read, so a daemon persists that one number.
"""

from __future__ import annotations

import logging
from typing import Any, cast

from algosdk.v2client.algod import AlgodClient

from mob.contracts.events import decode_event
from mob.localnet.blockindex import fetch_block

log = logging.getLogger(__name__)


def _log_bytes(x: Any) -> bytes:
    # go-algorand encodes logs as msgpack strings; keep the raw bytes
    return x.encode("utf-8", "surrogateescape") if isinstance(x, str) else bytes(x)


class EventFollower:
    def __init__(self, algod: AlgodClient, app_id: int, next_round: int | None = None) -> None:
        self.algod = algod
        self.app_id = app_id
        self.apps: set[int] = {app_id}
        if next_round is None:
            next_round = int(cast(dict[str, Any], algod.status())["last-round"]) + 1
        self.next_round = next_round
        #: timestamp of the last block read (0: none yet): a block's programs see the one
        #: before it, so no bid lands after a deadline once a block stamped at or after it exists
        self.last_ts = 0

    def poll(self, max_blocks: int = 500) -> list[dict[str, Any]]:
        """Events of the blocks not read yet (at most `max_blocks` of them per call)."""
        latest = int(cast(dict[str, Any], self.algod.status())["last-round"])
        out: list[dict[str, Any]] = []
        end = min(latest, self.next_round + max_blocks - 1)
        for rnd in range(self.next_round, end + 1):
            block = fetch_block(self.algod, rnd)
            self.last_ts = int(block.get("ts", 0) or 0)
            for stib in block.get("txns", []) or []:
                self._walk(stib, rnd, out, in_market=False)
            self.next_round = rnd + 1
        return out

    def _walk(
        self, stib: dict[str, Any], rnd: int, out: list[dict[str, Any]], in_market: bool
    ) -> None:
        txn = stib.get("txn") or {}
        app = int(txn.get("apid", 0) or 0)
        mine = in_market or (txn.get("type") == "appl" and app in self.apps)
        dt = stib.get("dt") or {}
        if mine:
            for line in dt.get("lg") or []:
                ev = decode_event(_log_bytes(line))
                if ev is None:
                    continue
                ev["round"] = ev.get("round", rnd) if ev["event"] == "BidPlaced" else rnd
                ev["app"] = app
                if ev["event"] == "JobAwarded" and app == self.app_id:
                    # only the Template's own log names a Job (issue 12 finding 5: any app
                    # can create an app with the Job's code, or log a look-alike event)
                    self.apps.add(int(ev["job_app"]))
                out.append(ev)
        for inner in dt.get("itx") or []:
            self._walk(inner, rnd, out, in_market=mine)
