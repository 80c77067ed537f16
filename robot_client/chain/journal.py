"""Crash-safe journal of chain actions: record the intent, then act; on restart, finish.

Every transaction group a daemon sends is first written here - its exact signed bytes and txids,
under an idempotency key such as `bid:<job>:<price>` - in SQLite with WAL and `synchronous=FULL`,
and only then submitted. After a crash, `settle()` looks at every pending intent: confirmed on
chain -> done; still valid -> resubmit the *identical* bytes (an "already in ledger" answer counts
as success); past its last valid round and not on chain -> it can never commit, so it is marked
expired and only then may the caller sign a replacement. Nothing is ever re-signed with new
parameters while the old transaction might still commit, so no bid, payment or mint is lost or
made twice.
"""

from __future__ import annotations

import base64
import json
import logging
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

from algosdk import encoding, transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.core.sqlite_check import database_problem
from mob.robot_client.errors import JournalError

log = logging.getLogger(__name__)

State = Literal["pending", "confirmed", "expired", "failed"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS intents (
    key TEXT PRIMARY KEY,
    purpose TEXT NOT NULL,
    state TEXT NOT NULL,
    stxns BLOB NOT NULL,          -- the signed group, concatenated msgpack, exactly as sent
    txids TEXT NOT NULL,          -- JSON list
    last_valid INTEGER NOT NULL,
    confirmed_round INTEGER,
    error TEXT,
    meta TEXT NOT NULL,           -- JSON, caller's context (job id, price, asset id, ...)
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS facts (
    key TEXT PRIMARY KEY,         -- e.g. "pin:<cid>", "asset:<job>"
    value TEXT NOT NULL,
    updated REAL NOT NULL
);
"""


@dataclass(frozen=True)
class Intent:
    key: str
    purpose: str
    state: State
    stxns: bytes
    txids: list[str]
    last_valid: int
    confirmed_round: int | None
    error: str | None
    meta: dict[str, Any]


def _encode_group(stxns: list[transaction.SignedTransaction]) -> bytes:
    return b"".join(base64.b64decode(encoding.msgpack_encode(s)) for s in stxns)


class TxnJournal:
    """SQLite journal (WAL, synchronous=FULL) shared by the threads of one daemon."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        why = database_problem(self.path)
        if why is not None:  # never append to a damaged journal: it is what survives a crash
            raise JournalError(f"journal {self.path} is unreadable: it {why}")
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise JournalError(f"journal {self.path}: {exc}") from exc

    def close(self) -> None:
        self._db.close()

    # -- intents -------------------------------------------------------------------------------
    def record(
        self,
        key: str,
        purpose: str,
        stxns: list[transaction.SignedTransaction],
        meta: dict[str, Any] | None = None,
    ) -> Intent:
        """Durably record a signed group before it is sent. Recording the same key again
        returns the existing intent unchanged (its bytes are the ones to send)."""
        if not stxns:
            raise JournalError(f"intent {key}: empty transaction group")
        with self._lock:
            existing = self.get(key)
            if existing is not None:
                return existing
            txids = [str(s.get_txid()) for s in stxns]  # type: ignore[no-untyped-call]
            last_valid = min(int(s.transaction.last_valid_round) for s in stxns)
            now = time.time()
            self._db.execute(
                "INSERT INTO intents (key, purpose, state, stxns, txids, last_valid, meta, created,"
                " updated) VALUES (?, ?, 'pending', ?, ?, ?, ?, ?, ?)",
                [
                    key,
                    purpose,
                    _encode_group(stxns),
                    json.dumps(txids),
                    last_valid,
                    json.dumps(meta or {}),
                    now,
                    now,
                ],
            )
            return cast(Intent, self.get(key))

    def get(self, key: str) -> Intent | None:
        row = self._db.execute(
            "SELECT key, purpose, state, stxns, txids, last_valid, confirmed_round, error, meta "
            "FROM intents WHERE key = ?",
            [key],
        ).fetchone()
        if row is None:
            return None
        return Intent(
            row[0],
            row[1],
            row[2],
            bytes(row[3]),
            json.loads(row[4]),
            int(row[5]),
            row[6],
            row[7],
            json.loads(row[8]),
        )

    def intents(self, state: State | None = None, purpose: str | None = None) -> list[Intent]:
        q = "SELECT key FROM intents WHERE 1=1"
        args: list[Any] = []
        if state:
            q += " AND state = ?"
            args.append(state)
        if purpose:
            q += " AND purpose = ?"
            args.append(purpose)
        keys = [r[0] for r in self._db.execute(q + " ORDER BY created", args)]
        return [cast(Intent, self.get(k)) for k in keys]

    def _mark(
        self, key: str, state: State, rnd: int | None = None, error: str | None = None
    ) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE intents SET state = ?, confirmed_round = COALESCE(?, confirmed_round), "
                "error = ?, updated = ? WHERE key = ?",
                [state, rnd, error, time.time(), key],
            )

    def forget_expired(self, key: str) -> None:
        """Drop an expired intent so the caller may sign a replacement under the same key."""
        intent = self.get(key)
        if intent is None or intent.state != "expired":
            raise JournalError(f"intent {key}: only an expired intent can be replaced")
        with self._lock:
            self._db.execute("DELETE FROM intents WHERE key = ?", [key])

    # -- facts (pins, minted assets, delivered jobs) -----------------------------------------
    def set_fact(self, key: str, value: Any) -> None:
        with self._lock:
            self._db.execute(
                "INSERT INTO facts (key, value, updated) VALUES (?, ?, ?) "
                "ON CONFLICT(key) DO UPDATE SET value = excluded.value, updated = excluded.updated",
                [key, json.dumps(value), time.time()],
            )

    def fact(self, key: str, default: Any = None) -> Any:
        row = self._db.execute("SELECT value FROM facts WHERE key = ?", [key]).fetchone()
        return default if row is None else json.loads(row[0])

    def facts_under(self, prefix: str) -> dict[str, Any]:
        """Every fact whose key starts with `prefix`, by key."""
        rows = self._db.execute(
            "SELECT key, value FROM facts WHERE substr(key, 1, ?) = ?", [len(prefix), prefix]
        ).fetchall()
        return {str(k): json.loads(v) for k, v in rows}

    # -- acting --------------------------------------------------------------------------------
    def submit(
        self,
        algod: AlgodClient,
        key: str,
        purpose: str,
        stxns: list[transaction.SignedTransaction],
        meta: dict[str, Any] | None = None,
        wait_rounds: int = 10,
    ) -> Intent:
        """Record, send, wait for confirmation. Idempotent per key."""
        intent = self.record(key, purpose, stxns, meta)
        if intent.state != "pending":
            return intent
        return self._drive(algod, intent, wait_rounds)

    def resume(self, algod: AlgodClient, key: str, wait_rounds: int = 10) -> Intent:
        """Drive one recorded intent to its end (pending ones are resent with identical bytes)."""
        intent = self.get(key)
        if intent is None:
            raise JournalError(f"intent {key}: not in the journal")
        if intent.state != "pending":
            return intent
        return self._drive(algod, intent, wait_rounds)

    def settle(self, algod: AlgodClient, wait_rounds: int = 10) -> list[Intent]:
        """Finish every pending intent after a restart; returns their final states."""
        return [self._drive(algod, i, wait_rounds) for i in self.intents("pending")]

    def _drive(self, algod: AlgodClient, intent: Intent, wait_rounds: int) -> Intent:
        confirmed = _confirmed_round(algod, intent.txids[0])
        if confirmed:
            self._mark(intent.key, "confirmed", confirmed)
            return cast(Intent, self.get(intent.key))
        last_round = int(cast(dict[str, Any], algod.status())["last-round"])
        if last_round > intent.last_valid:
            # algod's pending-transaction info is a cache that forgets confirmed txns; before
            # calling an intent dead (and letting the caller sign a replacement), look for it
            # in the blocks of its validity window, the ledger's own record
            found = _find_in_blocks(algod, intent)
            if found:
                self._mark(intent.key, "confirmed", found)
                return cast(Intent, self.get(intent.key))
            self._mark(
                intent.key,
                "expired",
                error=f"not on chain and past last valid round {intent.last_valid}",
            )
            return cast(Intent, self.get(intent.key))
        try:
            algod.send_raw_transaction(base64.b64encode(intent.stxns))
        except AlgodHTTPError as exc:
            msg = str(exc)
            if "already in ledger" not in msg:
                self._mark(intent.key, "failed", error=msg)
                log.info("intent %s failed: %s", intent.key, msg)
                return cast(Intent, self.get(intent.key))
        try:
            info = transaction.wait_for_confirmation(algod, intent.txids[0], wait_rounds)
        except Exception as exc:  # still pending; settle() will look again
            log.warning("intent %s not confirmed yet: %s", intent.key, exc)
            return cast(Intent, self.get(intent.key))
        self._mark(intent.key, "confirmed", int(info["confirmed-round"]))
        return cast(Intent, self.get(intent.key))


def _confirmed_round(algod: AlgodClient, txid: str) -> int | None:
    try:
        info = cast(dict[str, Any], algod.pending_transaction_info(txid))
    except AlgodHTTPError:
        return None
    rnd = info.get("confirmed-round")
    return int(rnd) if rnd else None


def _find_in_blocks(algod: AlgodClient, intent: Intent) -> int | None:
    """Round of the block holding the intent's first txn, scanning its validity window."""
    import msgpack

    from mob.localnet.blockindex import block_txid, fetch_block

    first = msgpack.Unpacker(raw=False, strict_map_key=False, unicode_errors="surrogateescape")
    first.feed(intent.stxns)
    txn = next(iter(first))["txn"]
    start, end = int(txn.get("fv", 1)), int(txn.get("lv", intent.last_valid))
    for rnd in range(max(1, start), end + 1):
        try:
            block = fetch_block(algod, rnd)
        except AlgodHTTPError:  # not kept by this node (archival nodes keep every block)
            continue
        for stib in block.get("txns", []) or []:
            if block_txid(stib, str(block.get("gen", "")), bytes(block["gh"])) == intent.txids[0]:
                return rnd
    return None
