"""Translate go-algorand's msgpack structures into the algod v2 REST shapes (JSON and msgpack).

Field names follow algod's OpenAPI (`amount`, `min-balance`, `global-state`, ...). Values derive only
from what go-algorand reported; the one computed value, the minimum balance, uses the same
consensus constants as go-algorand's `MinBalance` for the `future` protocol.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
from typing import Any

from algosdk import encoding

from mob.localnet.evaluator import GENESIS_HASH, GENESIS_ID

# Consensus constants (go-algorand config/consensus.go, protocol "future" at v3.17).
MIN_BALANCE = 100_000
APP_FLAT_PARAMS_MIN_BALANCE = 100_000
APP_FLAT_OPTIN_MIN_BALANCE = 100_000
SCHEMA_MIN_BALANCE_PER_ENTRY = 25_000
SCHEMA_UINT_MIN_BALANCE = 3_500
SCHEMA_BYTES_MIN_BALANCE = 25_000
BOX_FLAT_MIN_BALANCE = 2_500
BOX_BYTE_MIN_BALANCE = 400
MIN_TXN_FEE = 1_000

# Transaction fields holding an address (encoded as a string in algod's JSON).
_ADDRESS_FIELDS = {"snd", "rcv", "close", "rekey", "arcv", "aclose", "asnd", "fadd", "sgnr"}
_ASSET_PARAM_ADDRESS_FIELDS = {"m", "r", "f", "c"}


def b64(data: bytes | bytearray | str) -> str:
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogateescape")
    return base64.b64encode(bytes(data)).decode()


def as_bytes(data: bytes | str | None) -> bytes:
    if data is None:
        return b""
    if isinstance(data, str):
        return data.encode("utf-8", "surrogateescape")
    return bytes(data)


def addr(data: bytes | str | None) -> str:
    raw = as_bytes(data)
    if not raw:
        raw = bytes(32)
    return str(encoding.encode_address(raw))


def _is_zero(raw: bytes | str | None) -> bool:
    return not raw or as_bytes(raw) == bytes(32)


# -- state values ------------------------------------------------------------------------------
def teal_kv(tkv: dict[Any, Any] | None) -> list[dict[str, Any]]:
    out = []
    for key in sorted(tkv or {}, key=as_bytes):
        v = tkv[key]  # type: ignore[index]
        tt = int(v.get("tt", 0))
        value: dict[str, Any] = {"type": tt, "bytes": b64(v.get("tb", b"")), "uint": 0}
        if tt == 2:
            value = {"type": 2, "bytes": "", "uint": int(v.get("ui", 0))}
        out.append({"key": b64(key), "value": value})
    return out


def state_delta(delta: dict[Any, Any] | None) -> list[dict[str, Any]]:
    out = []
    for key in sorted(delta or {}, key=as_bytes):
        d = delta[key]  # type: ignore[index]
        action = int(d.get("at", 0))
        value: dict[str, Any] = {"action": action}
        if action == 1:
            value["bytes"] = b64(d.get("bs", b""))
        elif action == 2:
            value["uint"] = int(d.get("ui", 0))
        out.append({"key": b64(key), "value": value})
    return out


def schema(s: dict[str, Any] | None) -> dict[str, int]:
    s = s or {}
    return {"num-uint": int(s.get("nui", 0)), "num-byte-slice": int(s.get("nbs", 0))}


# -- assets and apps ---------------------------------------------------------------------------
def asset_params(p: dict[str, Any], creator: bytes) -> dict[str, Any]:
    out: dict[str, Any] = {
        "creator": addr(creator),
        "total": int(p.get("t", 0)),
        "decimals": int(p.get("dc", 0)),
        "default-frozen": bool(p.get("df", False)),
    }
    for short, name in (("un", "unit-name"), ("an", "name"), ("au", "url")):
        if short in p:
            raw = as_bytes(p[short])
            out[f"{name}-b64"] = b64(raw)
            with contextlib.suppress(UnicodeDecodeError):
                out[name] = raw.decode("utf-8")
    if p.get("am"):
        out["metadata-hash"] = b64(p["am"])
    for short, name in (("m", "manager"), ("r", "reserve"), ("f", "freeze"), ("c", "clawback")):
        if not _is_zero(p.get(short)):
            out[name] = addr(p[short])
    return out


def app_params(p: dict[str, Any], creator: bytes) -> dict[str, Any]:
    out: dict[str, Any] = {
        "creator": addr(creator),
        "approval-program": b64(p.get("approv", b"")),
        "clear-state-program": b64(p.get("clearp", b"")),
        "global-state-schema": schema(p.get("gsch")),
        "local-state-schema": schema(p.get("lsch")),
    }
    if p.get("gs"):
        out["global-state"] = teal_kv(p.get("gs"))
    if p.get("epp"):
        out["extra-program-pages"] = int(p["epp"])
    return out


def min_balance(data: dict[str, Any]) -> int:
    tsch = data.get("tsch") or {}
    nui, nbs = int(tsch.get("nui", 0)), int(tsch.get("nbs", 0))
    return (
        MIN_BALANCE
        + MIN_BALANCE * len(data.get("asset") or {})
        + (SCHEMA_MIN_BALANCE_PER_ENTRY + SCHEMA_UINT_MIN_BALANCE) * nui
        + (SCHEMA_MIN_BALANCE_PER_ENTRY + SCHEMA_BYTES_MIN_BALANCE) * nbs
        + APP_FLAT_PARAMS_MIN_BALANCE * len(data.get("appp") or {})
        + APP_FLAT_OPTIN_MIN_BALANCE * len(data.get("appl") or {})
        + APP_FLAT_PARAMS_MIN_BALANCE * int(data.get("teap", 0))
        + BOX_FLAT_MIN_BALANCE * int(data.get("tbx", 0))
        + BOX_BYTE_MIN_BALANCE * int(data.get("tbxb", 0))
    )


def account(
    address: bytes, data: dict[str, Any] | None, rnd: int, exclude: str = ""
) -> dict[str, Any]:
    """algod's `Account` model for the go-algorand `basics.AccountData` of `address`."""
    data = data or {}
    amount = int(data.get("algo", 0))
    status = {0: "Offline", 1: "Online", 2: "NotParticipating"}.get(
        int(data.get("onl", 0)), "Offline"
    )
    out: dict[str, Any] = {
        "address": addr(address),
        "amount": amount,
        "amount-without-pending-rewards": amount,
        # algod computes the protocol minimum for every account, funded or not.
        "min-balance": min_balance(data),
        "pending-rewards": 0,
        "rewards": int(data.get("ern", 0)),
        "reward-base": int(data.get("ebase", 0)),
        "round": rnd,
        "status": status,
        "total-apps-opted-in": len(data.get("appl") or {}),
        "total-assets-opted-in": len(data.get("asset") or {}),
        "total-created-apps": len(data.get("appp") or {}),
        "total-created-assets": len(data.get("apar") or {}),
        "total-boxes": int(data.get("tbx", 0)),
        "total-box-bytes": int(data.get("tbxb", 0)),
        "apps-total-schema": schema(data.get("tsch")),
        "apps-total-extra-pages": int(data.get("teap", 0)),
    }
    if not _is_zero(data.get("spend")):
        out["auth-addr"] = addr(data["spend"])
    if exclude != "all":
        out["assets"] = [
            asset_holding(int(aid), h) for aid, h in sorted((data.get("asset") or {}).items())
        ]
        out["created-assets"] = [
            {"index": int(aid), "params": asset_params(p, address)}
            for aid, p in sorted((data.get("apar") or {}).items())
        ]
        out["created-apps"] = [
            {"id": int(aid), "params": app_params(p, address)}
            for aid, p in sorted((data.get("appp") or {}).items())
        ]
        out["apps-local-state"] = [
            app_local_state(int(aid), ls) for aid, ls in sorted((data.get("appl") or {}).items())
        ]
    return out


def asset_holding(aid: int, h: dict[str, Any]) -> dict[str, Any]:
    return {"asset-id": aid, "amount": int(h.get("a", 0)), "is-frozen": bool(h.get("f", False))}


def app_local_state(aid: int, ls: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"id": aid, "schema": schema(ls.get("hsch"))}
    if ls.get("tkv"):
        out["key-value"] = teal_kv(ls.get("tkv"))
    return out


# -- transactions ------------------------------------------------------------------------------
def txn_to_json(txn: dict[str, Any]) -> dict[str, Any]:
    """A msgpack transaction map as algod's JSON encodes it (addresses as strings, bytes as b64)."""
    out: dict[str, Any] = {}
    for k, v in txn.items():
        if k in _ADDRESS_FIELDS:
            out[k] = addr(v)
        elif k == "apat":
            out[k] = [addr(a) for a in v]
        elif k == "apar" and isinstance(v, dict):
            out[k] = {
                pk: (addr(pv) if pk in _ASSET_PARAM_ADDRESS_FIELDS else _jsonish(pv))
                for pk, pv in v.items()
            }
        else:
            out[k] = _jsonish(v)
    return out


def signed_txn_to_json(stxn: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in stxn.items():
        if k == "txn":
            out[k] = txn_to_json(v)
        elif k == "sgnr":
            out[k] = addr(v)
        else:
            out[k] = _jsonish(v)
    return out


def _jsonish(v: Any) -> Any:
    if isinstance(v, bytes | bytearray):
        return b64(v)
    if isinstance(v, dict):
        return {str(k): _jsonish(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_jsonish(x) for x in v]
    return v


def restore_genesis(txn: dict[str, Any], has_gen_id: bool) -> dict[str, Any]:
    """Blocks strip the genesis id/hash from transactions; put them back (for hashing/JSON)."""
    txn = dict(txn)
    if has_gen_id:
        txn["gen"] = GENESIS_ID
    txn["gh"] = GENESIS_HASH
    return txn


def txid(txn: dict[str, Any], *, is_canonical: bool = False) -> str:
    """Transaction id of a msgpack transaction map (with genesis fields restored);
    `is_canonical`: the map already went through `evaluator.canonical` (skips a pass)."""
    from mob.localnet.evaluator import canonical, pack

    digest = _sha512_256(b"TX" + pack(txn if is_canonical else canonical(txn)))
    return str(base64.b32encode(digest).decode().rstrip("="))


def _sha512_256(data: bytes) -> bytes:
    # OpenSSL's SHA-512/256 is ~5x cheaper than a pycryptodome hash object (every submission
    # hashes its first transaction); the SDK's checksum where OpenSSL lacks it
    try:
        return hashlib.new("sha512_256", data).digest()
    except ValueError:
        return bytes(encoding.checksum(data))


def apply_data_to_pending(
    stib: dict[str, Any], confirmed_round: int | None, account_refs: list[bytes]
) -> dict[str, Any]:
    """algod's PendingTransactionResponse (JSON) from a SignedTxn(InBlock/WithAD) map."""
    stxn: dict[str, Any] = {k: stib[k] for k in ("sig", "msig", "lsig", "sgnr", "txn") if k in stib}
    out: dict[str, Any] = {"pool-error": "", "txn": signed_txn_to_json(stxn)}
    if confirmed_round is not None:
        out["confirmed-round"] = confirmed_round
    out.update(_apply_data_json(stib, account_refs))
    return out


def _apply_data_json(ad: dict[str, Any], account_refs: list[bytes]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if ad.get("ca"):
        out["closing-amount"] = int(ad["ca"])
    if ad.get("aca"):
        out["asset-closing-amount"] = int(ad["aca"])
    for short, name in (
        ("rs", "sender-rewards"),
        ("rr", "receiver-rewards"),
        ("rc", "close-rewards"),
    ):
        if ad.get(short):
            out[name] = int(ad[short])
    if ad.get("apid"):
        out["application-index"] = int(ad["apid"])
    if ad.get("caid"):
        out["asset-index"] = int(ad["caid"])
    dt = ad.get("dt") or {}
    if dt.get("gd"):
        out["global-state-delta"] = state_delta(dt["gd"])
    if dt.get("ld"):
        txn = ad.get("txn", {})
        refs = [as_bytes(txn.get("snd"))] + [as_bytes(a) for a in txn.get("apat", [])]
        refs += [as_bytes(a) for a in dt.get("sa", [])]
        deltas = []
        for idx in sorted(dt["ld"]):
            who = refs[int(idx)] if int(idx) < len(refs) else bytes(32)
            deltas.append({"address": addr(who), "delta": state_delta(dt["ld"][idx])})
        out["local-state-delta"] = deltas
    if dt.get("lg"):
        out["logs"] = [b64(entry) for entry in dt["lg"]]
    if dt.get("itx"):
        inner = []
        for itx in dt["itx"]:
            item: dict[str, Any] = {
                "pool-error": "",
                "txn": signed_txn_to_json({"txn": itx["txn"]}),
            }
            item.update(_apply_data_json(itx, account_refs))
            inner.append(item)
        out["inner-txns"] = inner
    return out


def _stib_to_json(stib: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in stib.items():
        if k == "txn":
            out[k] = txn_to_json(v)
        elif k == "sgnr":
            out[k] = addr(v)
        elif k == "dt" and isinstance(v, dict):
            dt = {dk: _jsonish(dv) for dk, dv in v.items() if dk != "itx"}
            if v.get("itx"):
                dt["itx"] = [_stib_to_json(i) for i in v["itx"]]
            out[k] = dt
        else:
            out[k] = _jsonish(v)
    return out


def block_to_json(block: dict[str, Any]) -> dict[str, Any]:
    """A block as algod's JSON shows it: addresses as strings, other bytes as base64."""
    out: dict[str, Any] = {}
    for k, v in block.items():
        if k in ("fees", "rwd"):
            out[k] = addr(v)
        elif k == "txns":
            out[k] = [_stib_to_json(t) for t in v]
        else:
            out[k] = _jsonish(v)
    return out


_BYTES_KEYS = {
    "key",
    "bytes",
    "logs",
    "approval-program",
    "clear-state-program",
    "metadata-hash",
    "name-b64",
    "unit-name-b64",
    "url-b64",
    "value",
}


def b64_to_bytes(obj: Any, key: str = "") -> Any:
    """Our JSON shapes carry bytes as base64; msgpack clients expect them as bin."""
    if isinstance(obj, dict):
        return {k: b64_to_bytes(v, k) for k, v in obj.items()}
    if isinstance(obj, list):
        return [b64_to_bytes(v, key) for v in obj]
    if key in _BYTES_KEYS and isinstance(obj, str):
        return base64.b64decode(obj)
    return obj
