"""`POST /v2/transactions/simulate` on a scratch copy of the ledger.

go-algorand's evaluator always checks signatures, so "allow empty signatures" is done the way a
throwaway ledger permits: in a copy of the ledger each sender is made to authorise a scratch key
(its auth address is rewritten in the copied account base, which replay of the last rounds carries
forward), the group is re-signed with that key and evaluated in one block, and the copy is thrown
away. The live ledger is never touched. Opcode budget figures are not reported: the evaluator
binary does not expose them (algod's `app-budget-consumed` is absent from our responses).
"""

from __future__ import annotations

import hashlib
import sqlite3
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nacl.signing import SigningKey

from mob.localnet import convert
from mob.localnet.errors import BadRequestError, RejectedError
from mob.localnet.evaluator import Evaluator, canonical, pack, unpack

if TYPE_CHECKING:
    from mob.localnet.node import LocalnetNode

_SIM_KEY = SigningKey(hashlib.sha256(b"mob-localnet simulate key").digest())
_SIM_ADDR = bytes(_SIM_KEY.verify_key)
MAX_SIM_GROUPS = 16


def _groups(request: dict[str, Any]) -> list[list[dict[str, Any]]]:
    groups = request.get("txn-groups")
    if not isinstance(groups, list) or not groups:
        raise BadRequestError("txn-groups: expected a non-empty list of transaction groups")
    if len(groups) > MAX_SIM_GROUPS:
        raise BadRequestError(f"txn-groups: at most {MAX_SIM_GROUPS} groups per request")
    out = []
    for gi, g in enumerate(groups):
        txns = g.get("txns") if isinstance(g, dict) else None
        if not isinstance(txns, list) or not txns or len(txns) > 16:
            raise BadRequestError(f"txn-groups[{gi}].txns: expected 1 to 16 signed transactions")
        for ti, st in enumerate(txns):
            if not isinstance(st, dict) or not isinstance(st.get("txn"), dict):
                raise BadRequestError(f"txn-groups[{gi}].txns[{ti}]: not a signed transaction")
        out.append(txns)
    return out


def _resign(txn: dict[str, Any]) -> bytes:
    txn = canonical(txn)
    msg = b"TX" + pack(txn)
    sig = _SIM_KEY.sign(msg).signature
    return pack({"sgnr": _SIM_ADDR, "sig": sig, "txn": txn})


def _authorise_scratch_key(tracker: Path, senders: set[bytes]) -> None:
    with sqlite3.connect(tracker) as db:
        for sender in senders:
            row = db.execute("SELECT data FROM accountbase WHERE address = ?", [sender]).fetchone()
            if row is None:
                db.execute(
                    "INSERT INTO accountbase (address, data) VALUES (?, ?)",
                    [sender, pack({"e": _SIM_ADDR})],
                )
            else:
                data = unpack(row[0])
                data["e"] = _SIM_ADDR
                db.execute(
                    "UPDATE accountbase SET data = ? WHERE address = ?", [pack(data), sender]
                )


def _check_options(request: dict[str, Any]) -> dict[str, bool]:
    """Refuse what the evaluator cannot do instead of ignoring it; returns the trace config."""
    if int(request.get("extra-opcode-budget") or 0) > 0:
        raise BadRequestError(
            "extra-opcode-budget is not supported by the embedded localnet: its evaluator runs "
            "programs with the protocol's budget only"
        )
    if request.get("allow-unnamed-resources"):
        raise BadRequestError(
            "allow-unnamed-resources is not supported by the embedded localnet (go-algorand "
            "v3.17's evaluator has no unnamed-resource simulation)"
        )
    if request.get("round") not in (None, 0):
        raise BadRequestError(
            "simulating at a past round is not supported by the embedded localnet"
        )
    cfg = request.get("exec-trace-config") or {}
    if not isinstance(cfg, dict):
        raise BadRequestError("exec-trace-config: expected an object")
    return {
        k: bool(cfg.get(k))
        for k in ("enable", "stack-change", "scratch-change", "state-change")
        if cfg.get(k)
    }


def _exec_trace(node: LocalnetNode, stib: dict[str, Any]) -> dict[str, Any]:
    """The part of algod's exec trace we can state truthfully: which programs ran (their hashes),
    nested like the inner transactions. The evaluator records no per-opcode steps, so
    `approval-program-trace` & co. are absent (all exec-trace fields are optional)."""
    out: dict[str, Any] = {}
    txn = stib.get("txn") or {}
    if txn.get("type") == "appl":
        app = int(txn.get("apid", 0) or 0)
        approval, clear = txn.get("apap"), txn.get("apsu")
        if app and not approval:
            params = _app_params(node, app)
            approval, clear = params.get("approv"), params.get("clearp")
        key = "clear-state-program-hash" if int(txn.get("apan", 0) or 0) == 3 else None
        program = clear if key else approval
        if program:
            out[key or "approval-program-hash"] = convert.b64(
                hashlib.new("sha512_256", convert.as_bytes(program)).digest()
            )
    inner = [_exec_trace(node, i) for i in (stib.get("dt") or {}).get("itx") or []]
    if inner:
        out["inner-trace"] = inner
    return out


def _app_params(node: LocalnetNode, app: int) -> dict[str, Any]:
    creator = node.index.app_creator(app)
    if creator is None:
        return {}
    return dict((node.index.account_data(creator).get("appp") or {}).get(app) or {})


def simulate(node: LocalnetNode, request: dict[str, Any]) -> dict[str, Any]:
    trace_config = _check_options(request)
    groups = _groups(request)
    flat = [st for g in groups for st in g]
    if not request.get("allow-empty-signatures"):
        for i, st in enumerate(flat):
            if not (st.get("sig") or st.get("msig") or st.get("lsig")):
                raise BadRequestError(
                    f"transaction {i} has no signature (set allow-empty-signatures to simulate it)"
                )
    senders = {convert.as_bytes(st["txn"].get("snd")) for st in flat}
    with tempfile.TemporaryDirectory(prefix="mob-simulate-") as tmp:
        scratch = Path(tmp)
        with node._lock:  # no block is being written meanwhile
            node.evaluator.snapshot(scratch / "mobjig")
            last_round = node.latest_round()
        _authorise_scratch_key(scratch / "mobjig" / node.evaluator.tracker_db.name, senders)
        ev = Evaluator(scratch, binary=node.evaluator.install_binary())
        stxns = [_resign(st["txn"]) for st in flat]
        results: list[dict[str, Any]] = []
        failure: dict[str, Any] = {}
        try:
            res = ev.eval(stxns)
            payset = res.block.get("txns") or []
            for stib in payset:
                stib = dict(stib)
                stib["txn"] = convert.restore_genesis(stib["txn"], bool(stib.get("hgi")))
                entry: dict[str, Any] = {
                    "txn-result": convert.apply_data_to_pending(stib, None, [])
                }
                if trace_config.get("enable"):
                    entry["exec-trace"] = _exec_trace(node, stib)
                results.append(entry)
        except RejectedError as exc:
            idx = 0
            for i, st in enumerate(flat):
                if exc.txid and convert.txid(st["txn"]) == exc.txid:
                    idx = i
            failure = {"failure-message": exc.message, "failed-at": [idx]}
            results = [
                {"txn-result": {"pool-error": "", "txn": convert.signed_txn_to_json(st)}}
                for st in flat
            ]
            if trace_config.get("enable"):
                for result, st in zip(results, flat, strict=True):
                    result["exec-trace"] = _exec_trace(node, st)
    out_groups = []
    pos = 0
    for g in groups:
        group_results = results[pos : pos + len(g)]
        group_entry: dict[str, Any] = {"txn-results": group_results}
        if failure:
            group_entry.update(failure)
        out_groups.append(group_entry)
        pos += len(g)
    # Only overrides actually applied are echoed: `allow-more-logging` is accepted (AlgoKit sends
    # it with every read-only call) but the evaluator keeps the protocol's log limits, so no
    # max-log-calls/max-log-size appear.
    out: dict[str, Any] = {
        "version": 2,
        "last-round": last_round,
        "txn-groups": out_groups,
        "eval-overrides": {"allow-empty-signatures": True}
        if request.get("allow-empty-signatures")
        else {},
    }
    if trace_config.get("enable"):
        out["exec-trace-config"] = trace_config
    return out
