"""Follow blocks from any algod (`GET /v2/blocks/{round}`, msgpack) into a local SQLite index.

One index, two readers: `mob audit` (robot_client/audit, which adds market-event decoding) and the
embedded localnet's Indexer v2 API (localnet/indexer_api.py). It lives here, below both, so the
localnet needs nothing from robot_client.

Resumable: the index stores the last round it finished, one SQLite transaction per block, so an
interrupted sync continues where it stopped and never records a block twice. Inner transactions
are flattened with their parent's txid and a path (`0`, `0.1`, ...); each top-level transaction
also keeps its raw block entry (`raw`, msgpack) and every account it changes is listed in
`txn_parties` against its root transaction, which is what the Indexer API searches. App logs are
kept, and decoded as events by the `decode_event` hook when one is given.
"""

from __future__ import annotations

import base64
import json
import logging
import sqlite3
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import msgpack
from algosdk import encoding
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.core.sqlite_check import check_database
from mob.localnet.errors import LocalnetError

log = logging.getLogger(__name__)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS blocks (round INTEGER PRIMARY KEY, ts INTEGER NOT NULL, txns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS txns (
    txid TEXT NOT NULL,          -- top-level txid (inner txns share their parent's)
    path TEXT NOT NULL,          -- "" for top level, "0", "0.2", ... for inner txns
    round INTEGER NOT NULL,
    intra INTEGER NOT NULL,
    ts INTEGER NOT NULL,
    grp TEXT,
    type TEXT NOT NULL,
    sender TEXT NOT NULL,
    receiver TEXT,
    amount INTEGER NOT NULL DEFAULT 0,
    fee INTEGER NOT NULL DEFAULT 0,
    close_to TEXT,
    close_amount INTEGER NOT NULL DEFAULT 0,
    asset_id INTEGER,
    asset_amount INTEGER NOT NULL DEFAULT 0,
    asset_receiver TEXT,
    asset_sender TEXT,
    asset_close_to TEXT,
    asset_close_amount INTEGER NOT NULL DEFAULT 0,
    app_id INTEGER,
    on_completion INTEGER,
    created_app INTEGER,
    created_asset INTEGER,
    rekey_to TEXT,
    note BLOB,
    asset_params TEXT,           -- JSON of acfg params (for NFT lineage)
    app_args TEXT,               -- JSON list of base64 args
    accounts TEXT,               -- JSON list
    logs TEXT,                   -- JSON list of base64 logs
    freeze_account TEXT,         -- afrz target
    raw BLOB,                    -- top level only: the block's SignedTxnInBlock, msgpack
    PRIMARY KEY (txid, path)
);
CREATE INDEX IF NOT EXISTS txns_sender ON txns(sender);
CREATE INDEX IF NOT EXISTS txns_receiver ON txns(receiver);
CREATE INDEX IF NOT EXISTS txns_app ON txns(app_id);
CREATE INDEX IF NOT EXISTS txns_asset ON txns(asset_id);
CREATE INDEX IF NOT EXISTS txns_round ON txns(round, intra);
CREATE INDEX IF NOT EXISTS txns_created_app ON txns(created_app);
CREATE INDEX IF NOT EXISTS txns_created_asset ON txns(created_asset);
CREATE TABLE IF NOT EXISTS events (
    txid TEXT NOT NULL, path TEXT NOT NULL, idx INTEGER NOT NULL,
    round INTEGER NOT NULL, ts INTEGER NOT NULL, app_id INTEGER NOT NULL,
    name TEXT NOT NULL, args TEXT NOT NULL,
    PRIMARY KEY (txid, path, idx)
);
CREATE INDEX IF NOT EXISTS events_name ON events(name);
-- Accounts a transaction (or any of its inner transactions) changes, against its root: sender,
-- receiver, close-to, asset sender/receiver/close-to, freeze target. role: sender, receiver,
-- freeze-target (the Indexer API's address-role values).
CREATE TABLE IF NOT EXISTS txn_parties (
    address TEXT NOT NULL, round INTEGER NOT NULL, intra INTEGER NOT NULL, role TEXT NOT NULL,
    PRIMARY KEY (address, round, intra, role)
);
CREATE INDEX IF NOT EXISTS txn_parties_round ON txn_parties(round, intra);
"""

# Columns added after the first release: old index files get them on open (NULL in old rows).
_ADDED_COLUMNS = {
    "txns": {"freeze_account": "TEXT", "raw": "BLOB"},
    "blocks": {"header": "BLOB"},
}

EventDecoder = Callable[[bytes], dict[str, Any] | None]


class BlockIndexError(LocalnetError, RuntimeError):
    """The block index cannot follow this algod (unreachable, another network, a missing block)."""


def _addr(raw: Any) -> str | None:
    if raw is None:
        return None
    b = bytes(raw) if not isinstance(raw, str) else raw.encode("utf-8", "surrogateescape")
    if not b or b == bytes(32):
        return None
    return str(encoding.encode_address(b))


def _b(raw: Any) -> bytes:
    if raw is None:
        return b""
    if isinstance(raw, str):
        return raw.encode("utf-8", "surrogateescape")
    return bytes(raw)


def fetch_block(algod: AlgodClient, rnd: int) -> dict[str, Any]:
    """Block `rnd` as go-algorand encodes it (`GET /v2/blocks/{round}?format=msgpack`); byte
    strings stay bytes, logs keep their raw bytes. A client that decodes blocks once for
    many readers (`RoundCachedAlgod.decoded_block`, a fleet's) answers it: the dict is then
    shared, and callers only read it."""
    shared = getattr(algod, "decoded_block", None)
    if shared is not None:
        return cast(dict[str, Any], shared(rnd))
    return decode_block(cast(bytes, algod.block_info(rnd, response_format="msgpack")))


def decode_block(raw: bytes) -> dict[str, Any]:
    """The block of a msgpack `GET /v2/blocks/{round}` answer (`fetch_block`)."""
    data = msgpack.unpackb(raw, raw=False, strict_map_key=False, unicode_errors="surrogateescape")
    return cast(dict[str, Any], data["block"])


def block_txid(stib: dict[str, Any], genesis_id: str, genesis_hash: bytes) -> str:
    """The txid of a transaction as stored in a block (genesis fields restored)."""
    from mob.localnet.evaluator import canonical, pack

    txn = dict(stib["txn"])
    if stib.get("hgi"):
        txn["gen"] = genesis_id
    txn["gh"] = genesis_hash
    digest = encoding.checksum(b"TX" + pack(canonical(txn)))
    return base64.b32encode(digest).decode().rstrip("=")


@dataclass(frozen=True)
class SyncReport:
    first_round: int
    last_round: int
    blocks: int
    txns: int


class BlockIndex:
    """The local index; `sync(algod)` brings it up to the chain's latest round.

    `decode_event` turns an app log into `{"event": name, ...}` (or None); `threadsafe` lets
    several threads share the one connection (callers serialise access, e.g. with `lock`).
    """

    error: type[Exception] = BlockIndexError

    def __init__(
        self,
        path: Path | str,
        decode_event: EventDecoder | None = None,
        threadsafe: bool = False,
    ) -> None:
        import threading

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.decode_event = decode_event
        self.lock = threading.RLock()
        check_database(self.path, "block index")  # named in one line, never half-used
        self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=not threadsafe)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.executescript(_SCHEMA)
        for table, columns in _ADDED_COLUMNS.items():
            have = {r[1] for r in self.db.execute(f"PRAGMA table_info({table})")}
            for name, kind in columns.items():
                if name not in have:
                    self.db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")

    def close(self) -> None:
        self.db.close()

    def meta(self, key: str, default: str | None = None) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", [key]).fetchone()
        return default if row is None else str(row[0])

    @property
    def last_round(self) -> int:
        return int(self.meta("last_round", "0") or 0)

    def sync(
        self,
        algod: AlgodClient,
        until: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> SyncReport:
        """Index every block after `last_round` up to `until` (default: the chain's latest)."""
        try:
            status = cast(dict[str, Any], algod.status())
            params = cast(dict[str, Any], algod.suggested_params().__dict__)
        except AlgodHTTPError as exc:
            raise self.error(f"algod refused: {exc}") from exc
        except Exception as exc:
            raise self.error(f"cannot reach algod: {exc}") from exc
        latest = (
            int(status["last-round"])
            if until is None
            else min(int(until), int(status["last-round"]))
        )
        return self.sync_blocks(
            lambda rnd: self._fetch(algod, rnd),
            latest,
            str(params["gen"]),
            base64.b64decode(params["gh"]),
            progress,
        )

    def sync_blocks(
        self,
        fetch: Callable[[int], dict[str, Any]],
        latest: int,
        genesis_id: str,
        genesis_hash: bytes,
        progress: Callable[[int, int], None] | None = None,
    ) -> SyncReport:
        """Index blocks `last_round + 1 .. latest` as `fetch(round)` returns them (decoded
        go-algorand `Block` maps): the one follower loop, fed by algod or by a local ledger."""
        gh = base64.b64encode(genesis_hash).decode()
        with self.lock:
            known = self.meta("genesis_hash")
            if known is None:
                self._set_meta("genesis_hash", gh)
                self._set_meta("genesis_id", genesis_id)
            elif known != gh:
                raise self.error(
                    f"index {self.path} belongs to another network (genesis {known}); "
                    f"this algod serves {gh}: use another --index"
                )
            start = self.last_round + 1
            n_txns = 0
            for rnd in range(start, latest + 1):
                block = fetch(rnd)
                n_txns += self._store_block(rnd, block, genesis_id, genesis_hash)
                if progress:
                    progress(rnd - start + 1, latest - start + 1)
            return SyncReport(start, latest, max(0, latest - start + 1), n_txns)

    def _fetch(self, algod: AlgodClient, rnd: int) -> dict[str, Any]:
        try:
            return fetch_block(algod, rnd)
        except AlgodHTTPError as exc:
            raise self.error(f"round {rnd}: {exc}") from exc

    def _set_meta(self, key: str, value: str) -> None:
        self.db.execute(
            "INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            [key, value],
        )

    def _store_block(self, rnd: int, block: dict[str, Any], gen: str, gh: bytes) -> int:
        ts = int(block.get("ts", 0))
        payset = block.get("txns") or []
        self.db.execute("BEGIN IMMEDIATE")
        try:
            for intra, stib in enumerate(payset):
                tx = block_txid(stib, gen, gh)
                for path, ad in _flatten(stib):
                    self._store_txn(tx, path, rnd, intra, ts, ad)
                    for address, role in _parties(ad.get("txn") or {}):
                        self.db.execute(
                            "INSERT OR IGNORE INTO txn_parties (address, round, intra, role) "
                            "VALUES (?, ?, ?, ?)",
                            [address, rnd, intra, role],
                        )
                self.db.execute(
                    "UPDATE txns SET raw = ? WHERE txid = ? AND path = ''",
                    [msgpack.packb(stib, use_bin_type=True, unicode_errors="surrogateescape"), tx],
                )
            header = {k: v for k, v in block.items() if k != "txns"}
            self.db.execute(
                "INSERT INTO blocks (round, ts, txns, header) VALUES (?, ?, ?, ?)",
                [
                    rnd,
                    ts,
                    len(payset),
                    msgpack.packb(header, use_bin_type=True, unicode_errors="surrogateescape"),
                ],
            )
            self._set_meta("last_round", str(rnd))
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")
        return len(payset)

    def _store_txn(
        self, tx: str, path: str, rnd: int, intra: int, ts: int, ad: dict[str, Any]
    ) -> None:
        t = ad.get("txn") or {}
        dt = ad.get("dt") or {}
        logs = [_b(x) for x in dt.get("lg") or []]
        app_id = int(t.get("apid", 0) or 0) or None
        created_app = int(ad.get("apid", 0) or 0) or None
        created_asset = int(ad.get("caid", 0) or 0) or None
        asset_id = (
            int(t.get("xaid", 0) or t.get("caid", 0) or t.get("faid", 0) or 0) or created_asset
        )
        params = t.get("apar")
        row: dict[str, Any] = {
            "txid": tx,
            "path": path,
            "round": rnd,
            "intra": intra,
            "ts": ts,
            "grp": base64.b64encode(_b(t["grp"])).decode() if t.get("grp") else None,
            "type": t.get("type", ""),
            "sender": _addr(t.get("snd")) or "",
            "receiver": _addr(t.get("rcv")),
            "amount": int(t.get("amt", 0)),
            "fee": int(t.get("fee", 0)),
            "close_to": _addr(t.get("close")),
            "close_amount": int(ad.get("ca", 0) or 0),
            "asset_id": asset_id,
            "asset_amount": int(t.get("aamt", 0)),
            "asset_receiver": _addr(t.get("arcv")),
            "asset_sender": _addr(t.get("asnd")),
            "asset_close_to": _addr(t.get("aclose")),
            "asset_close_amount": int(ad.get("aca", 0) or 0),
            "app_id": app_id,
            "on_completion": int(t.get("apan", 0)),
            "created_app": created_app,
            "created_asset": created_asset,
            "rekey_to": _addr(t.get("rekey")),
            "note": _b(t.get("note")) or None,
            "asset_params": json.dumps(_params_json(params)) if params else None,
            "app_args": json.dumps([base64.b64encode(_b(a)).decode() for a in t.get("apaa") or []]),
            "accounts": json.dumps([_addr(a) for a in t.get("apat") or []]),
            "logs": json.dumps([base64.b64encode(x).decode() for x in logs]),
            "freeze_account": _addr(t.get("fadd")),
        }
        self.db.execute(
            f"INSERT INTO txns ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})",
            list(row.values()),
        )
        emitter = app_id or created_app
        for i, line in enumerate(logs):
            ev = self.decode_event(line) if self.decode_event else None
            if ev is not None and emitter:
                name = ev.pop("event")
                self.db.execute(
                    "INSERT INTO events VALUES (?,?,?,?,?,?,?,?)",
                    [tx, path, i, rnd, ts, emitter, name, json.dumps(ev, default=_json_default)],
                )

    # -- queries used by the reports -------------------------------------------------------
    def rows(self, sql: str, args: list[Any] | None = None) -> list[dict[str, Any]]:
        cur = self.db.execute(sql, args or [])
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, r, strict=True)) for r in cur.fetchall()]


def _json_default(v: Any) -> Any:
    if isinstance(v, bytes | bytearray):
        return base64.b64encode(bytes(v)).decode()
    return str(v)


def _params_json(p: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in p.items():
        if k in ("m", "r", "f", "c"):
            out[k] = _addr(v)
        elif isinstance(v, bytes | bytearray):
            out[k] = base64.b64encode(bytes(v)).decode()
        elif isinstance(v, str):
            out[k] = v.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        else:
            out[k] = v
    return out


def _parties(t: dict[str, Any]) -> Iterator[tuple[str, str]]:
    """(address, role) for every account a transaction changes, as the Indexer records them."""
    for key, role in (
        ("snd", "sender"),
        ("asnd", "sender"),
        ("rcv", "receiver"),
        ("close", "receiver"),
        ("arcv", "receiver"),
        ("aclose", "receiver"),
        ("fadd", "freeze-target"),
    ):
        a = _addr(t.get(key))
        if a:
            yield a, role


def _flatten(stib: dict[str, Any], path: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    yield path, stib
    for i, inner in enumerate((stib.get("dt") or {}).get("itx") or []):
        yield from _flatten(inner, f"{path}.{i}" if path else str(i))
