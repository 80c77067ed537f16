"""The node's index beside the Go ledger: latest account data, creators, boxes and txids.

go-algorand's tracker database lags the latest block by a few rounds and is not meant to be read
from outside, so after every block we store what the evaluator reported (full `AccountData` of
every account the block names - probes included, see `node.py` - and all boxes) in our own SQLite
file, in one transaction together with the round it describes.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mob.localnet.convert import as_bytes, restore_genesis, txid
from mob.localnet.evaluator import EvalResult, pack, unpack

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS accounts (address BLOB PRIMARY KEY, data BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS app_creator (app INTEGER PRIMARY KEY, creator BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS asset_creator (asset INTEGER PRIMARY KEY, creator BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS boxes (app INTEGER NOT NULL, name BLOB NOT NULL, value BLOB NOT NULL,
                                  PRIMARY KEY (app, name));
CREATE TABLE IF NOT EXISTS txns (txid TEXT PRIMARY KEY, round INTEGER NOT NULL, idx INTEGER NOT NULL);
"""


class LedgerIndex:
    """SQLite index of the latest ledger state; safe to read from many threads."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._local = threading.local()
        with self.connect() as db:
            db.executescript(_SCHEMA)

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            self._local.conn = conn
        return conn

    @contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        yield self._conn()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        db = self._conn()
        db.execute("BEGIN IMMEDIATE")
        try:
            yield db
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    # -- meta ----------------------------------------------------------------------------------
    def get_meta(self, key: str, default: str | None = None) -> str | None:
        row = self._conn().execute("SELECT value FROM meta WHERE key = ?", [key]).fetchone()
        return default if row is None else str(row[0])

    def set_meta(self, key: str, value: str, db: sqlite3.Connection | None = None) -> None:
        (db or self._conn()).execute(
            "INSERT INTO meta (key, value) VALUES (?, ?) "
            "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            [key, value],
        )

    @property
    def round(self) -> int:
        return int(self.get_meta("round", "0") or 0)

    # -- reads ---------------------------------------------------------------------------------
    def account_data(self, address: bytes) -> dict[str, Any]:
        row = (
            self._conn()
            .execute("SELECT data FROM accounts WHERE address = ?", [address])
            .fetchone()
        )
        return {} if row is None else dict(unpack(row[0]))

    def app_creator(self, app: int) -> bytes | None:
        row = (
            self._conn().execute("SELECT creator FROM app_creator WHERE app = ?", [app]).fetchone()
        )
        return None if row is None else bytes(row[0])

    def asset_creator(self, asset: int) -> bytes | None:
        row = (
            self._conn()
            .execute("SELECT creator FROM asset_creator WHERE asset = ?", [asset])
            .fetchone()
        )
        return None if row is None else bytes(row[0])

    def box_names(self, app: int, limit: int | None = None) -> list[bytes]:
        q = "SELECT name FROM boxes WHERE app = ? ORDER BY name"
        rows = self._conn().execute(q + (f" LIMIT {int(limit)}" if limit else ""), [app])
        return [bytes(r[0]) for r in rows]

    def box(self, app: int, name: bytes) -> bytes | None:
        row = (
            self._conn()
            .execute("SELECT value FROM boxes WHERE app = ? AND name = ?", [app, name])
            .fetchone()
        )
        return None if row is None else bytes(row[0])

    def txn_location(self, tx: str) -> tuple[int, int] | None:
        row = self._conn().execute("SELECT round, idx FROM txns WHERE txid = ?", [tx]).fetchone()
        return None if row is None else (int(row[0]), int(row[1]))

    def apps(self) -> list[tuple[int, bytes]]:
        """(app id, creator) of every live app, by id."""
        rows = self._conn().execute("SELECT app, creator FROM app_creator ORDER BY app")
        return [(int(r[0]), bytes(r[1])) for r in rows]

    def assets(self) -> list[tuple[int, bytes]]:
        """(asset id, creator) of every live asset, by id."""
        rows = self._conn().execute("SELECT asset, creator FROM asset_creator ORDER BY asset")
        return [(int(r[0]), bytes(r[1])) for r in rows]

    def accounts(self) -> list[tuple[bytes, dict[str, Any]]]:
        """Every account the ledger holds data for, by address bytes."""
        rows = self._conn().execute("SELECT address, data FROM accounts ORDER BY address")
        return [(bytes(r[0]), dict(unpack(r[1]))) for r in rows]

    def txn_count(self) -> int:
        return int(self._conn().execute("SELECT COUNT(*) FROM txns").fetchone()[0])

    def known_addresses(self) -> list[bytes]:
        return [bytes(r[0]) for r in self._conn().execute("SELECT address FROM accounts")]

    # -- writes --------------------------------------------------------------------------------
    def apply_block(self, result: EvalResult, rnd: int) -> None:
        """Record block `rnd` and the state the evaluator reported after it, atomically."""
        block = result.block
        reported = set(result.accounts)
        with self.transaction() as db:
            for address, data in result.accounts.items():
                self._store_account(db, address, data)
            # Inner calls can change the global state of an app whose creator the evaluator did
            # not report; apply those deltas ourselves so the creator's record stays current.
            for stib in block.get("txns") or []:
                self._apply_unreported_global_deltas(db, stib, reported)
            db.execute("DELETE FROM boxes")
            for key, value in result.boxes.items():
                # key = "bx:" | app id (8 bytes, big endian) | name
                db.execute(
                    "INSERT INTO boxes (app, name, value) VALUES (?, ?, ?)",
                    [int.from_bytes(key[3:11], "big"), key[11:], value],
                )
            for idx, stib in enumerate(block.get("txns") or []):
                tx = txid(restore_genesis(stib["txn"], bool(stib.get("hgi"))))
                db.execute(
                    "INSERT OR REPLACE INTO txns (txid, round, idx) VALUES (?, ?, ?)",
                    [tx, rnd, idx],
                )
            self.set_meta("round", str(rnd), db)

    def index_block_txns(self, block: dict[str, Any], rnd: int) -> None:
        with self.transaction() as db:
            for idx, stib in enumerate(block.get("txns") or []):
                tx = txid(restore_genesis(stib["txn"], bool(stib.get("hgi"))))
                db.execute(
                    "INSERT OR REPLACE INTO txns (txid, round, idx) VALUES (?, ?, ?)",
                    [tx, rnd, idx],
                )

    def _store_account(self, db: sqlite3.Connection, address: bytes, data: dict[str, Any]) -> None:
        if data:
            db.execute(
                "INSERT INTO accounts (address, data) VALUES (?, ?) "
                "ON CONFLICT(address) DO UPDATE SET data = excluded.data",
                [address, pack(data)],
            )
        else:
            db.execute("DELETE FROM accounts WHERE address = ?", [address])
        apps = {int(a) for a in (data.get("appp") or {})}
        assets = {int(a) for a in (data.get("apar") or {})}
        db.execute("DELETE FROM app_creator WHERE creator = ?", [address])
        db.execute("DELETE FROM asset_creator WHERE creator = ?", [address])
        for app in apps:
            db.execute(
                "INSERT OR REPLACE INTO app_creator (app, creator) VALUES (?, ?)", [app, address]
            )
        for asset in assets:
            db.execute(
                "INSERT OR REPLACE INTO asset_creator (asset, creator) VALUES (?, ?)",
                [asset, address],
            )

    def _apply_unreported_global_deltas(
        self, db: sqlite3.Connection, ad: dict[str, Any], reported: set[bytes]
    ) -> None:
        txn = ad.get("txn") or {}
        dt = ad.get("dt") or {}
        app = int(txn.get("apid", 0) or ad.get("apid", 0) or 0)
        if app and dt.get("gd"):
            row = db.execute("SELECT creator FROM app_creator WHERE app = ?", [app]).fetchone()
            if row is not None and bytes(row[0]) not in reported:
                creator = bytes(row[0])
                data_row = db.execute(
                    "SELECT data FROM accounts WHERE address = ?", [creator]
                ).fetchone()
                if data_row is not None:
                    data = dict(unpack(data_row[0]))
                    params = (data.get("appp") or {}).get(app)
                    if params is not None:
                        gs = dict(params.get("gs") or {})
                        for key, delta in dt["gd"].items():
                            action = int(delta.get("at", 0))
                            if action == 1:
                                gs[key] = {"tt": 1, "tb": as_bytes(delta.get("bs", b""))}
                            elif action == 2:
                                gs[key] = {"tt": 2, "ui": int(delta.get("ui", 0))}
                            elif action == 3:
                                gs.pop(key, None)
                        params["gs"] = gs
                        db.execute(
                            "UPDATE accounts SET data = ? WHERE address = ?", [pack(data), creator]
                        )
        for inner in dt.get("itx") or []:
            self._apply_unreported_global_deltas(db, inner, reported)


def addresses_in(ad: dict[str, Any]) -> Iterable[bytes]:
    """Every address a (possibly inner) transaction names, recursively through inner txns."""
    txn = ad.get("txn") or {}
    for key in ("snd", "rcv", "close", "arcv", "aclose", "asnd", "fadd"):
        if txn.get(key):
            yield as_bytes(txn[key])
    for a in txn.get("apat") or []:
        yield as_bytes(a)
    for inner in (ad.get("dt") or {}).get("itx") or []:
        yield from addresses_in(inner)


def configured_assets(ad: dict[str, Any]) -> Iterable[int]:
    """Ids of the existing assets a (possibly inner) asset-config transaction reconfigures or
    destroys, recursively through inner txns: their params live in the creator's account, which
    the transaction need not name."""
    txn = ad.get("txn") or {}
    if txn.get("type") == "acfg" and txn.get("caid"):
        yield int(txn["caid"])
    for inner in (ad.get("dt") or {}).get("itx") or []:
        yield from configured_assets(inner)
