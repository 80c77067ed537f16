"""Indexer v2 REST API beside the embedded algod, served from the block index `mob audit` uses.

Transactions, logs, creation rounds and blocks come from `mob.localnet.blockindex.BlockIndex` (the one
follower and schema: each query first indexes any new block of the local ledger). Current state -
accounts, holdings, apps, assets, boxes - comes from the node's ledger index, as the real Indexer
keeps its own copy of it. Shapes, parameter names and `next` tokens follow the Indexer OpenAPI
spec (algorand/indexer api/indexer.oas2.json). Differences: deleted apps/assets/holdings are not
kept (`include-all` shows live ones only), `opted-in-at-round`/`closed-at-round` are absent, and
search by `sig-type` is not supported.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import msgpack
from algosdk import encoding

from mob.localnet import convert, httpapi
from mob.localnet.blockindex import BlockIndex
from mob.localnet.errors import BadRequestError, NotFoundError
from mob.localnet.evaluator import GENESIS_HASH, GENESIS_ID
from mob.localnet.httpapi import Request, Routes, box_name, uint

if TYPE_CHECKING:
    from mob.localnet.node import LocalnetNode

TOKEN_HEADER = "X-Indexer-API-Token"
INDEXER_VERSION = "2.15.4"  # the Indexer release whose API this follows (AlgoKit LocalNet's era)
# The Indexer's default and maximum page sizes (its config defaults).
LIMITS = {
    "transactions": (1000, 10000),
    "accounts": (100, 1000),
    "assets": (100, 1000),
    "balances": (1000, 10000),
    "applications": (100, 1000),
    "boxes": (1000, 10000),
    "logs": (10000, 10000),
}
_ON_COMPLETION = ["noop", "optin", "closeout", "clear", "update", "delete"]
_TX_TYPES = {"pay", "keyreg", "acfg", "axfer", "afrz", "appl", "stpf"}


def _text(value: str, _name: str) -> str:
    return value


Parse = Callable[[str, str], Any]

#: query parameter -> (SQL condition, parser): the plain filters of the transaction search
TXN_FILTERS: dict[str, tuple[str, Parse]] = {
    "txid": ("t.txid = ?", _text),
    "round": ("t.round = ?", uint),
    "min-round": ("t.round >= ?", uint),
    "max-round": ("t.round <= ?", uint),
    "before-time": ("t.ts < ?", lambda v, n: _time(v, n)),
    "after-time": ("t.ts > ?", lambda v, n: _time(v, n)),
}
#: ... and of an application's logs
LOG_FILTERS: dict[str, tuple[str, Parse]] = {
    "txid": ("txid = ?", _text),
    "min-round": ("round >= ?", uint),
    "max-round": ("round <= ?", uint),
    "sender-address": ("sender = ?", _text),
}


def _filter(
    q: dict[str, str], where: list[str], args: list[Any], filters: dict[str, tuple[str, Parse]]
) -> None:
    """Add the condition of every filter `q` sets (each value parsed and named on error)."""
    for param, (condition, parse) in filters.items():
        if q.get(param):
            where.append(condition)
            args.append(parse(q[param], param))


class IndexerService:
    """Queries over the block index and the node's state, for the HTTP routes below."""

    def __init__(self, node: LocalnetNode) -> None:
        self.node = node
        self.blocks = BlockIndex(node.data_dir / "blocks.sqlite", threadsafe=True)

    def sync(self) -> int:
        """Index every block the ledger has and this index has not; returns the round."""
        latest = self.node.latest_round()
        with self.blocks.lock:
            if self.blocks.last_round < latest:
                self.blocks.sync_blocks(self.node.block, latest, GENESIS_ID, GENESIS_HASH)
            return self.blocks.last_round

    def rows(self, sql: str, args: list[Any]) -> list[dict[str, Any]]:
        with self.blocks.lock:
            return self.blocks.rows(sql, args)

    # -- health --------------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        rnd = self.sync()
        return {
            "data": {"migration-required": False, "read-only-mode": False},
            "db-available": True,
            "is-migrating": False,
            "message": str(rnd),
            "round": rnd,
            "version": INDEXER_VERSION,
        }

    # -- transactions --------------------------------------------------------------------------
    def search_transactions(self, q: dict[str, str], **fixed: Any) -> dict[str, Any]:
        rnd = self.sync()
        q = {**q, **{k: str(v) for k, v in fixed.items()}}
        where: list[str] = ["t.path = ''", "t.raw IS NOT NULL"]
        args: list[Any] = []
        address = q.get("address")
        if address:
            _address(address)
            role = q.get("address-role", "")
            roles = {
                "sender": ["sender"],
                "receiver": ["receiver"],
                "freeze-target": ["freeze-target"],
            }
            if role and role not in roles:
                raise BadRequestError(f"invalid address-role: {role!r}")
            sub = "SELECT 1 FROM txn_parties p WHERE p.address = ? AND p.round = t.round AND p.intra = t.intra"
            args.append(address)
            if role:
                sub += " AND p.role = ?"
                args.append(role)
            where.append(f"EXISTS ({sub})")
            if q.get("exclude-close-to") == "true":
                where.append(
                    "NOT EXISTS (SELECT 1 FROM txns c WHERE c.round = t.round AND c.intra = t.intra AND (c.close_to = ? OR c.asset_close_to = ?) AND c.sender != ? AND COALESCE(c.receiver, '') != ? AND COALESCE(c.asset_receiver, '') != ?)"
                )
                args += [address] * 5
        # Filters on any transaction of the tree (inner ones match their root, as on the Indexer).
        inner: list[str] = []
        inner_args: list[Any] = []
        if q.get("tx-type"):
            if q["tx-type"] not in _TX_TYPES:
                raise BadRequestError(f"invalid tx-type: {q['tx-type']!r}")
            inner.append("i.type = ?")
            inner_args.append(q["tx-type"])
        if q.get("asset-id"):
            inner.append("i.asset_id = ?")
            inner_args.append(uint(q["asset-id"], "asset-id"))
        if q.get("application-id"):
            app = uint(q["application-id"], "application-id")
            inner.append("(i.app_id = ? OR i.created_app = ?)")
            inner_args += [app, app]
        if q.get("note-prefix"):
            prefix = _b64_param(q["note-prefix"], "note-prefix")
            inner.append("substr(i.note, 1, ?) = ?")
            inner_args += [len(prefix), prefix]
        if q.get("rekey-to"):
            if q["rekey-to"] == "true":
                inner.append("i.rekey_to IS NOT NULL")
            elif q["rekey-to"] != "false":
                raise BadRequestError("invalid rekey-to: expected true or false")
        gt, lt = q.get("currency-greater-than"), q.get("currency-less-than")
        if gt or lt:
            amount = "(CASE WHEN i.asset_id IS NOT NULL AND i.type = 'axfer' THEN i.asset_amount ELSE i.amount END)"
            if gt:
                inner.append(f"{amount} > ?")
                inner_args.append(uint(gt, "currency-greater-than"))
            if lt:
                inner.append(f"{amount} < ?")
                inner_args.append(uint(lt, "currency-less-than"))
        if q.get("sig-type"):
            raise BadRequestError("sig-type search is not supported by the embedded indexer")
        if inner:
            where.append(
                "EXISTS (SELECT 1 FROM txns i WHERE i.round = t.round AND i.intra = t.intra AND "
                + " AND ".join(inner)
                + ")"
            )
            args += inner_args
        _filter(q, where, args, TXN_FILTERS)
        # An account's history reads newest first on the Indexer; a global search oldest first.
        desc = bool(address)
        if q.get("next"):
            r0, i0 = _round_token(q["next"])
            where.append("(t.round, t.intra) " + ("<" if desc else ">") + " (?, ?)")
            args += [r0, i0]
        limit = _limit(q, "transactions")
        order = "DESC" if desc else "ASC"
        rows = self.rows(
            f"SELECT t.txid, t.round, t.intra, t.ts, t.raw FROM txns t WHERE {' AND '.join(where)} "
            f"ORDER BY t.round {order}, t.intra {order} LIMIT ?",
            [*args, limit],
        )
        out: dict[str, Any] = {
            "current-round": rnd,
            "transactions": [self._txn_json(r) for r in rows],
        }
        if len(rows) == limit:
            out["next-token"] = _token(f"{rows[-1]['round']}:{rows[-1]['intra']}")
        return out

    def _txn_json(self, row: dict[str, Any]) -> dict[str, Any]:
        stib = msgpack.unpackb(
            row["raw"], raw=False, strict_map_key=False, unicode_errors="surrogateescape"
        )
        out = indexer_txn(stib, int(row["round"]), int(row["intra"]), int(row["ts"]))
        out["id"] = row["txid"]
        return out

    def transaction(self, txid: str) -> dict[str, Any]:
        rnd = self.sync()
        rows = self.rows(
            "SELECT txid, round, intra, ts, raw FROM txns WHERE txid = ? AND path = '' AND raw IS NOT NULL",
            [txid],
        )
        if not rows:
            raise NotFoundError(f"no transaction found for transaction id: {txid}")
        return {"current-round": rnd, "transaction": self._txn_json(rows[0])}

    # -- accounts ------------------------------------------------------------------------------
    def _created_round(self, column: str, ident: int) -> int | None:
        rows = self.rows(f"SELECT MIN(round) AS r FROM txns WHERE {column} = ?", [ident])
        return int(rows[0]["r"]) if rows and rows[0]["r"] is not None else None

    def _account_created_round(self, address: str) -> int:
        rows = self.rows("SELECT MIN(round) AS r FROM txn_parties WHERE address = ?", [address])
        return int(rows[0]["r"]) if rows and rows[0]["r"] is not None else 0

    def _account(
        self, raw: bytes, data: dict[str, Any], rnd: int, exclude: set[str]
    ) -> dict[str, Any]:
        acct = convert.account(raw, data, rnd, "")
        address = acct["address"]
        acct["created-at-round"] = self._account_created_round(address)
        acct["deleted"] = False
        acct["assets"] = [dict(h, deleted=False) for h in acct.get("assets", [])]
        acct["created-assets"] = [
            self._asset_json(a["index"], raw, data) for a in acct.get("created-assets", [])
        ]
        acct["created-apps"] = [
            self._app_json(a["id"], raw, data) for a in acct.get("created-apps", [])
        ]
        acct["apps-local-state"] = [
            dict(ls, deleted=False) for ls in acct.get("apps-local-state", [])
        ]
        for key, name in (
            ("assets", "assets"),
            ("created-assets", "created-assets"),
            ("created-apps", "created-apps"),
            ("apps-local-state", "apps-local-state"),
        ):
            if "all" in exclude or name in exclude or not acct[key]:
                del acct[key]
        return acct

    def account(self, address: str, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        raw = _address(address)
        data = self.node.index.account_data(raw)
        if not data and not self._account_created_round(address):
            raise NotFoundError(f"no accounts found for address: {address}")
        exclude = set(filter(None, q.get("exclude", "").split(",")))
        return {"account": self._account(raw, data, rnd, exclude), "current-round": rnd}

    def search_accounts(self, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        limit = _limit(q, "accounts")
        after = q.get("next", "")
        asset = uint(q["asset-id"], "asset-id") if q.get("asset-id") else None
        app = uint(q["application-id"], "application-id") if q.get("application-id") else None
        gt = (
            uint(q["currency-greater-than"], "currency-greater-than")
            if q.get("currency-greater-than")
            else None
        )
        lt = (
            uint(q["currency-less-than"], "currency-less-than")
            if q.get("currency-less-than")
            else None
        )
        auth = _address(q["auth-addr"]) if q.get("auth-addr") else None
        exclude = set(filter(None, q.get("exclude", "").split(",")))
        found = []
        for raw, data in sorted(self.node.index.accounts(), key=lambda x: convert.addr(x[0])):
            address = convert.addr(raw)
            if after and address <= after:
                continue
            if asset is not None:
                holding = (data.get("asset") or {}).get(asset)
                if holding is None:
                    continue
                amount = int(holding.get("a", 0))
            else:
                amount = int(data.get("algo", 0))
            if (
                app is not None
                and app not in (data.get("appl") or {})
                and app not in (data.get("appp") or {})
            ):
                continue
            if gt is not None and not amount > gt:
                continue
            if lt is not None and not amount < lt:
                continue
            if auth is not None and convert.as_bytes(data.get("spend")) != auth:
                continue
            found.append(self._account(raw, data, rnd, exclude))
            if len(found) == limit:
                break
        out: dict[str, Any] = {"accounts": found, "current-round": rnd}
        if len(found) == limit:
            out["next-token"] = found[-1]["address"]
        return out

    def account_assets(self, address: str, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        data = self.node.index.account_data(_address(address))
        want = uint(q["asset-id"], "asset-id") if q.get("asset-id") else None
        items = [
            dict(convert.asset_holding(int(aid), h), deleted=False)
            for aid, h in sorted((data.get("asset") or {}).items())
            if want is None or int(aid) == want
        ]
        return self._page(items, q, "assets", "asset-id", "assets", rnd)

    def account_created_assets(self, address: str, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        raw = _address(address)
        data = self.node.index.account_data(raw)
        items = [self._asset_json(int(aid), raw, data) for aid in sorted(data.get("apar") or {})]
        return self._page(items, q, "assets", "index", "assets", rnd)

    def account_created_apps(self, address: str, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        raw = _address(address)
        data = self.node.index.account_data(raw)
        items = [self._app_json(int(aid), raw, data) for aid in sorted(data.get("appp") or {})]
        return self._page(items, q, "applications", "id", "applications", rnd)

    def account_local_states(self, address: str, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        data = self.node.index.account_data(_address(address))
        want = uint(q["application-id"], "application-id") if q.get("application-id") else None
        items = [
            dict(convert.app_local_state(int(aid), ls), deleted=False)
            for aid, ls in sorted((data.get("appl") or {}).items())
            if want is None or int(aid) == want
        ]
        return self._page(items, q, "apps-local-states", "id", "applications", rnd)

    @staticmethod
    def _page(
        items: list[dict[str, Any]], q: dict[str, str], key: str, id_key: str, kind: str, rnd: int
    ) -> dict[str, Any]:
        if q.get("next"):
            after = uint(q["next"], "next")
            items = [i for i in items if int(i[id_key]) > after]
        limit = _limit(q, kind)
        page = items[:limit]
        out: dict[str, Any] = {key: page, "current-round": rnd}
        if len(page) == limit:
            out["next-token"] = str(page[-1][id_key])
        return out

    # -- applications --------------------------------------------------------------------------
    def _app_json(self, app: int, creator: bytes, data: dict[str, Any]) -> dict[str, Any]:
        params = (data.get("appp") or {}).get(app) or {}
        out: dict[str, Any] = {
            "id": app,
            "params": convert.app_params(params, creator),
            "deleted": False,
        }
        created = self._created_round("created_app", app)
        if created is not None:
            out["created-at-round"] = created
        else:
            out["created-at-round"] = 0
        return out

    def application(self, app: int) -> dict[str, Any]:
        rnd = self.sync()
        creator = self.node.index.app_creator(app)
        if creator is None:
            raise NotFoundError(f"no application found for application-id: {app}")
        return {
            "application": self._app_json(app, creator, self.node.index.account_data(creator)),
            "current-round": rnd,
        }

    def search_applications(self, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        want = uint(q["application-id"], "application-id") if q.get("application-id") else None
        creator = _address(q["creator"]) if q.get("creator") else None
        items = [
            self._app_json(app, c, self.node.index.account_data(c))
            for app, c in self.node.index.apps()
            if (want is None or app == want) and (creator is None or c == creator)
        ]
        return self._page(items, q, "applications", "id", "applications", rnd)

    def application_logs(self, app: int, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        where = ["(app_id = ? OR created_app = ?)", "logs IS NOT NULL", "logs != '[]'"]
        args: list[Any] = [app, app]
        _filter(q, where, args, LOG_FILTERS)
        if q.get("next"):
            r0, i0 = _round_token(q["next"])
            where.append("(round, intra) > (?, ?)")
            args += [r0, i0]
        limit = _limit(q, "logs")
        rows = self.rows(
            f"SELECT txid, round, intra, logs FROM txns WHERE {' AND '.join(where)} "
            "ORDER BY round, intra, path LIMIT ?",
            [*args, limit],
        )
        out: dict[str, Any] = {
            "application-id": app,
            "current-round": rnd,
            "log-data": [{"txid": r["txid"], "logs": json.loads(r["logs"])} for r in rows],
        }
        if len(rows) == limit:
            out["next-token"] = _token(f"{rows[-1]['round']}:{rows[-1]['intra']}")
        return out

    def boxes(self, app: int, q: dict[str, str]) -> dict[str, Any]:
        self.sync()
        if self.node.index.app_creator(app) is None:
            raise NotFoundError(f"no application found for application-id: {app}")
        names = self.node.index.box_names(app)
        if q.get("next"):
            after = _b64_param(q["next"], "next")
            names = [n for n in names if n > after]
        limit = _limit(q, "boxes")
        page = names[:limit]
        out: dict[str, Any] = {
            "application-id": app,
            "boxes": [{"name": convert.b64(n)} for n in page],
        }
        if len(page) == limit:
            out["next-token"] = convert.b64(page[-1])
        return out

    def box(self, app: int, name: bytes) -> dict[str, Any]:
        rnd = self.sync()
        value = self.node.index.box(app, name)
        if value is None:
            raise NotFoundError(f"no application boxes found for application-id: {app}")
        return {"name": convert.b64(name), "round": rnd, "value": convert.b64(value)}

    # -- assets --------------------------------------------------------------------------------
    def _asset_json(self, asset: int, creator: bytes, data: dict[str, Any]) -> dict[str, Any]:
        params = (data.get("apar") or {}).get(asset) or {}
        created = self._created_round("created_asset", asset)
        return {
            "index": asset,
            "params": convert.asset_params(params, creator),
            "deleted": False,
            "created-at-round": created or 0,
        }

    def asset(self, asset: int) -> dict[str, Any]:
        rnd = self.sync()
        creator = self.node.index.asset_creator(asset)
        if creator is None:
            raise NotFoundError(f"no assets found for asset-id: {asset}")
        return {
            "asset": self._asset_json(asset, creator, self.node.index.account_data(creator)),
            "current-round": rnd,
        }

    def search_assets(self, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        want = uint(q["asset-id"], "asset-id") if q.get("asset-id") else None
        creator = _address(q["creator"]) if q.get("creator") else None
        name, unit = q.get("name"), q.get("unit")
        items = []
        for asset, c in self.node.index.assets():
            if (want is not None and asset != want) or (creator is not None and c != creator):
                continue
            a = self._asset_json(asset, c, self.node.index.account_data(c))
            # The Indexer matches name and unit case-insensitively as prefixes.
            if name and not str(a["params"].get("name", "")).lower().startswith(name.lower()):
                continue
            if unit and not str(a["params"].get("unit-name", "")).lower().startswith(unit.lower()):
                continue
            items.append(a)
        return self._page(items, q, "assets", "index", "assets", rnd)

    def asset_balances(self, asset: int, q: dict[str, str]) -> dict[str, Any]:
        rnd = self.sync()
        if self.node.index.asset_creator(asset) is None:
            raise NotFoundError(f"no assets found for asset-id: {asset}")
        gt = (
            uint(q["currency-greater-than"], "currency-greater-than")
            if q.get("currency-greater-than")
            else None
        )
        lt = (
            uint(q["currency-less-than"], "currency-less-than")
            if q.get("currency-less-than")
            else None
        )
        after = q.get("next", "")
        limit = _limit(q, "balances")
        found = []
        for raw, data in sorted(self.node.index.accounts(), key=lambda x: convert.addr(x[0])):
            holding = (data.get("asset") or {}).get(asset)
            address = convert.addr(raw)
            if holding is None or (after and address <= after):
                continue
            amount = int(holding.get("a", 0))
            if (gt is not None and not amount > gt) or (lt is not None and not amount < lt):
                continue
            found.append(
                {
                    "address": address,
                    "amount": amount,
                    "is-frozen": bool(holding.get("f", False)),
                    "deleted": False,
                }
            )
            if len(found) == limit:
                break
        out: dict[str, Any] = {"balances": found, "current-round": rnd}
        if len(found) == limit:
            out["next-token"] = found[-1]["address"]
        return out

    # -- blocks --------------------------------------------------------------------------------
    def block(self, rnd: int) -> dict[str, Any]:
        self.sync()
        rows = self.rows("SELECT round, ts, header FROM blocks WHERE round = ?", [rnd])
        if not rows or rows[0]["header"] is None:
            raise NotFoundError(f"error while looking up block for round '{rnd}': block not found")
        hdr = msgpack.unpackb(
            rows[0]["header"], raw=False, strict_map_key=False, unicode_errors="surrogateescape"
        )
        txns = self.rows(
            "SELECT txid, round, intra, ts, raw FROM txns WHERE round = ? AND path = '' AND raw IS NOT NULL ORDER BY intra",
            [rnd],
        )
        return indexer_block(hdr, [self._txn_json(t) for t in txns])


# -- shapes ------------------------------------------------------------------------------------
def indexer_txn(stib: dict[str, Any], rnd: int, intra: int, ts: int) -> dict[str, Any]:
    """The Indexer's `Transaction` for a block's SignedTxnInBlock (or an inner ApplyData)."""
    t = stib.get("txn") or {}
    kind = str(t.get("type", ""))
    out: dict[str, Any] = {
        "confirmed-round": rnd,
        "fee": int(t.get("fee", 0)),
        "first-valid": int(t.get("fv", 0)),
        "intra-round-offset": intra,
        "last-valid": int(t.get("lv", 0)),
        "round-time": ts,
        "sender": convert.addr(t.get("snd")),
        "tx-type": kind,
        "close-rewards": int(stib.get("rc", 0) or 0),
        "closing-amount": int(stib.get("ca", 0) or 0),
        "receiver-rewards": int(stib.get("rr", 0) or 0),
        "sender-rewards": int(stib.get("rs", 0) or 0),
    }
    if "txn" in stib and (stib.get("hgi") or t.get("gen")):
        out["genesis-id"] = GENESIS_ID
    out["genesis-hash"] = convert.b64(GENESIS_HASH)
    for short, name in (("note", "note"), ("grp", "group"), ("lx", "lease")):
        if t.get(short):
            out[name] = convert.b64(t[short])
    if t.get("rekey"):
        out["rekey-to"] = convert.addr(t["rekey"])
    if stib.get("sgnr"):
        out["auth-addr"] = convert.addr(stib["sgnr"])
    sig = _signature(stib)
    if sig:
        out["signature"] = sig
    if kind == "pay":
        pay: dict[str, Any] = {
            "amount": int(t.get("amt", 0)),
            "receiver": convert.addr(t.get("rcv")),
            "close-amount": int(stib.get("ca", 0) or 0),
        }
        if t.get("close"):
            pay["close-remainder-to"] = convert.addr(t["close"])
        out["payment-transaction"] = pay
    elif kind == "axfer":
        ax: dict[str, Any] = {
            "amount": int(t.get("aamt", 0)),
            "asset-id": int(t.get("xaid", 0)),
            "close-amount": int(stib.get("aca", 0) or 0),
            "receiver": convert.addr(t.get("arcv")),
        }
        if t.get("aclose"):
            ax["close-to"] = convert.addr(t["aclose"])
        if t.get("asnd"):
            ax["sender"] = convert.addr(t["asnd"])
        out["asset-transfer-transaction"] = ax
    elif kind == "acfg":
        cfg: dict[str, Any] = {"asset-id": int(t.get("caid", 0))}
        if t.get("apar"):
            cfg["params"] = convert.asset_params(t["apar"], b"")
            cfg["params"].pop("creator", None)
        out["asset-config-transaction"] = cfg
        if stib.get("caid"):
            out["created-asset-index"] = int(stib["caid"])
    elif kind == "afrz":
        out["asset-freeze-transaction"] = {
            "address": convert.addr(t.get("fadd")),
            "asset-id": int(t.get("faid", 0)),
            "new-freeze-status": bool(t.get("afrz", False)),
        }
    elif kind == "keyreg":
        kr: dict[str, Any] = {
            "non-participation": bool(t.get("nonpart", False)),
            "vote-first-valid": int(t.get("votefst", 0)),
            "vote-last-valid": int(t.get("votelst", 0)),
            "vote-key-dilution": int(t.get("votekd", 0)),
        }
        for short, name in (
            ("votekey", "vote-participation-key"),
            ("selkey", "selection-participation-key"),
            ("sprfkey", "state-proof-key"),
        ):
            if t.get(short):
                kr[name] = convert.b64(t[short])
        out["keyreg-transaction"] = kr
    elif kind == "appl":
        out["application-transaction"] = _app_call(t)
        if stib.get("apid"):
            out["created-application-index"] = int(stib["apid"])
    dt = stib.get("dt") or {}
    if dt.get("gd"):
        out["global-state-delta"] = convert.state_delta(dt["gd"])
    if dt.get("ld"):
        refs = [convert.as_bytes(t.get("snd"))] + [convert.as_bytes(a) for a in t.get("apat") or []]
        out["local-state-delta"] = [
            {
                "address": convert.addr(refs[int(i)] if int(i) < len(refs) else bytes(32)),
                "delta": convert.state_delta(dt["ld"][i]),
            }
            for i in sorted(dt["ld"])
        ]
    if dt.get("lg"):
        out["logs"] = [convert.b64(x) for x in dt["lg"]]
    if dt.get("itx"):
        out["inner-txns"] = [indexer_txn(i, rnd, intra, ts) for i in dt["itx"]]
    return out


def _app_call(t: dict[str, Any]) -> dict[str, Any]:
    oc = int(t.get("apan", 0))
    out: dict[str, Any] = {
        "application-id": int(t.get("apid", 0)),
        "on-completion": _ON_COMPLETION[oc] if oc < len(_ON_COMPLETION) else str(oc),
        "application-args": [convert.b64(a) for a in t.get("apaa") or []],
        "accounts": [convert.addr(a) for a in t.get("apat") or []],
        "foreign-apps": [int(a) for a in t.get("apfa") or []],
        "foreign-assets": [int(a) for a in t.get("apas") or []],
        "global-state-schema": convert.schema(t.get("apgs")),
        "local-state-schema": convert.schema(t.get("apls")),
    }
    if t.get("apap"):
        out["approval-program"] = convert.b64(t["apap"])
    if t.get("apsu"):
        out["clear-state-program"] = convert.b64(t["apsu"])
    if t.get("apep"):
        out["extra-program-pages"] = int(t["apep"])
    if t.get("apbx"):
        out["box-references"] = [
            {"app": int(b.get("i", 0)), "name": convert.b64(b.get("n", b""))} for b in t["apbx"]
        ]
    return out


def _signature(stib: dict[str, Any]) -> dict[str, Any]:
    if stib.get("sig"):
        return {"sig": convert.b64(stib["sig"])}
    if stib.get("msig"):
        return {"multisig": _msig(stib["msig"])}
    if stib.get("lsig"):
        ls = stib["lsig"]
        out: dict[str, Any] = {
            "logic": convert.b64(ls.get("l", b"")),
            "args": [convert.b64(a) for a in ls.get("arg") or []],
        }
        if ls.get("sig"):
            out["signature"] = convert.b64(ls["sig"])
        if ls.get("msig"):
            out["multisig-signature"] = _msig(ls["msig"])
        return {"logicsig": out}
    return {}


def _msig(m: dict[str, Any]) -> dict[str, Any]:
    subs = []
    for s in m.get("subsig") or []:
        sub = {"public-key": convert.b64(s.get("pk", b""))}
        if s.get("s"):
            sub["signature"] = convert.b64(s["s"])
        subs.append(sub)
    return {"subsignature": subs, "threshold": int(m.get("thr", 0)), "version": int(m.get("v", 0))}


def indexer_block(hdr: dict[str, Any], txns: list[dict[str, Any]]) -> dict[str, Any]:
    """The Indexer's `Block` from a go-algorand header map."""
    out: dict[str, Any] = {
        "genesis-hash": convert.b64(hdr.get("gh", b"")),
        "genesis-id": str(hdr.get("gen", "")),
        "previous-block-hash": convert.b64(hdr.get("prev", b"")),
        "rewards": {
            "fee-sink": convert.addr(hdr.get("fees")),
            "rewards-calculation-round": int(hdr.get("rwcalr", 0)),
            "rewards-level": int(hdr.get("earn", 0)),
            "rewards-pool": convert.addr(hdr.get("rwd")),
            "rewards-rate": int(hdr.get("rate", 0)),
            "rewards-residue": int(hdr.get("frac", 0)),
        },
        "round": int(hdr.get("rnd", 0)),
        "seed": convert.b64(hdr.get("seed", b"")),
        "timestamp": int(hdr.get("ts", 0)),
        "transactions": txns,
        "transactions-root": convert.b64(hdr.get("txn", b"")),
        "transactions-root-sha256": convert.b64(hdr.get("txn256", b"")),
        "txn-counter": int(hdr.get("tc", 0)),
        "upgrade-state": {
            "current-protocol": str(hdr.get("proto", "")),
            "next-protocol-approvals": int(hdr.get("nextyes", 0)),
            "next-protocol-switch-on": int(hdr.get("nextswitch", 0)),
            "next-protocol-vote-before": int(hdr.get("nextbefore", 0)),
        },
        "upgrade-vote": {"upgrade-approve": False, "upgrade-delay": 0},
    }
    return out


# -- parameters --------------------------------------------------------------------------------
def _address(address: str) -> bytes:
    if not encoding.is_valid_address(address):
        raise BadRequestError(f"unable to parse address: {address!r}")
    return bytes(encoding.decode_address(address))


def _b64_param(value: str, name: str) -> bytes:
    try:
        pad = "=" * (-len(value) % 4)
        return base64.b64decode(
            value + pad, altchars=b"-_" if ("-" in value or "_" in value) else None
        )
    except ValueError:
        raise BadRequestError(f"invalid {name}: not base64") from None


def _time(value: str, name: str) -> int:
    try:
        dt = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise BadRequestError(f"invalid {name}: expected an RFC 3339 date-time") from None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return int(dt.timestamp())


def _token(text: str) -> str:
    return base64.urlsafe_b64encode(text.encode()).decode().rstrip("=")


def _round_token(token: str) -> tuple[int, int]:
    try:
        r, _, i = base64.urlsafe_b64decode(token + "=" * (-len(token) % 4)).decode().partition(":")
        return int(r), int(i)
    except (ValueError, UnicodeDecodeError):
        raise BadRequestError(f"invalid next token: {token!r}") from None


def _limit(q: dict[str, str], kind: str) -> int:
    default, maximum = LIMITS[kind]
    if not q.get("limit"):
        return default
    return max(1, min(uint(q["limit"], "limit"), maximum))


# -- HTTP --------------------------------------------------------------------------------------
def build_indexer_routes(svc: IndexerService) -> Routes:
    r = Routes()
    r.add("GET", "/health", lambda q: svc.health())
    r.add("GET", "/v2/transactions", lambda q: svc.search_transactions(q.query))
    r.add("GET", "/v2/transactions/{txid}", lambda q: svc.transaction(q.params["txid"]))
    r.add("GET", "/v2/accounts", lambda q: svc.search_accounts(q.query))
    r.add("GET", "/v2/accounts/{address}", lambda q: svc.account(q.params["address"], q.query))
    r.add(
        "GET",
        "/v2/accounts/{address}/transactions",
        lambda q: svc.search_transactions(q.query, address=_checked(q.params["address"])),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/assets",
        lambda q: svc.account_assets(q.params["address"], q.query),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/created-assets",
        lambda q: svc.account_created_assets(q.params["address"], q.query),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/created-applications",
        lambda q: svc.account_created_apps(q.params["address"], q.query),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/apps-local-state",
        lambda q: svc.account_local_states(q.params["address"], q.query),
    )
    r.add("GET", "/v2/applications", lambda q: svc.search_applications(q.query))
    r.add("GET", "/v2/applications/{app}", lambda q: svc.application(_app(q)))
    r.add("GET", "/v2/applications/{app}/logs", lambda q: svc.application_logs(_app(q), q.query))
    r.add("GET", "/v2/applications/{app}/boxes", lambda q: svc.boxes(_app(q), q.query))
    r.add("GET", "/v2/applications/{app}/box", lambda q: svc.box(_app(q), _box_name(q)))
    r.add("GET", "/v2/assets", lambda q: svc.search_assets(q.query))
    r.add("GET", "/v2/assets/{asset}", lambda q: svc.asset(uint(q.params["asset"], "asset-id")))
    r.add(
        "GET",
        "/v2/assets/{asset}/balances",
        lambda q: svc.asset_balances(uint(q.params["asset"], "asset-id"), q.query),
    )
    r.add(
        "GET",
        "/v2/assets/{asset}/transactions",
        lambda q: svc.search_transactions(
            q.query, **{"asset-id": uint(q.params["asset"], "asset-id")}
        ),
    )
    r.add("GET", "/v2/blocks/{round}", lambda q: svc.block(uint(q.params["round"], "round")))
    return r


def _checked(address: str) -> str:
    _address(address)
    return address


def _app(q: Request) -> int:
    return uint(q.params["app"], "application-id")


def _box_name(q: Request) -> bytes:

    return box_name(q.query.get("name", ""))


def indexer_service(svc: IndexerService, token: str) -> httpapi.Service:
    return httpapi.Service(
        build_indexer_routes(svc),
        token=token,
        token_header=TOKEN_HEADER,
        open_paths=frozenset({"/health"}),
        server_name="mob-localnet-indexer",
    )
