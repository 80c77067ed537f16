"""Plumbing shared by the typed clients: committed build artefacts, ABI calls through
`AtomicTransactionComposer`, and mapping a logic error (pc) back to the rule that failed."""

from __future__ import annotations

import base64
import json
import logging
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, cast

from algosdk import abi, transaction
from algosdk.atomic_transaction_composer import (
    AtomicTransactionComposer,
    TransactionWithSigner,
)
from algosdk.error import AlgodHTTPError
from algosdk.source_map import SourceMap
from algosdk.v2client.algod import AlgodClient

from mob.contracts.errors import ConfigError, ContractsError, TransactionRejected, rule_error
from mob.contracts.events import decode_event
from mob.core.keys import Signer

log = logging.getLogger(__name__)

BUILD_DIR = Path(__file__).resolve().parents[1] / "build"
WAIT_ROUNDS = 10


@dataclass(frozen=True)
class Program:
    """One built app: TEAL lines, bytecode, ABI contract and the pc -> line map."""

    name: str
    teal_lines: list[str]
    approval: bytes
    clear: bytes
    contract: abi.Contract
    spec: dict[str, Any]
    pc_to_line: dict[int, int]

    def method(self, name: str) -> abi.Method:
        return self.contract.get_method_by_name(name)

    def rule_at(self, pc: int) -> tuple[str | None, int]:
        """Rule name (assert comment) and TEAL line (1-based) of the opcode at `pc`."""
        line = self.pc_to_line.get(pc)
        if line is None:
            return None, 0
        text = self.teal_lines[line].strip()
        if not text.startswith("assert"):
            return None, line + 1
        # PyTeal writes the assert comment on its own line just above the opcode
        for cand in (text, self.teal_lines[line - 1].strip() if line else ""):
            m = re.search(r"//\s*(\S+)", cand)
            if m:
                return m.group(1), line + 1
        return None, line + 1

    @property
    def global_schema(self) -> tuple[int, int]:
        g = self.spec["state"]["global"]
        return int(g["num_uints"]), int(g["num_byte_slices"])

    @property
    def extra_pages(self) -> int:
        return (len(self.approval) + len(self.clear) - 1) // 2048


@cache
def program(name: str) -> Program:
    d = BUILD_DIR / name
    if not d.exists():
        raise ContractsError(f"no build for {name}: run `mob contracts build`")
    sm = SourceMap(json.loads((d / "approval.map.json").read_text()))
    return Program(
        name=name,
        teal_lines=(d / "approval.teal").read_text().splitlines(),
        approval=bytes.fromhex((d / "approval.bin").read_text().strip()),
        clear=bytes.fromhex((d / "clear.bin").read_text().strip()),
        contract=abi.Contract.from_json((d / "contract.json").read_text()),
        spec=json.loads((d / "application.json").read_text()),
        pc_to_line=dict(sm.pc_to_line),
    )


class AppClient:
    """What every typed app client holds: the algod, the app id and address, its program."""

    def __init__(self, algod: AlgodClient, app_id: int, program_name: str) -> None:
        from algosdk.logic import get_application_address

        if app_id <= 0:
            raise ConfigError(f"app_id must be positive, got {app_id}")
        self.algod = algod
        self.app_id = app_id
        self.address = str(get_application_address(app_id))
        self.prog: Program = program(program_name)

    def add_method(
        self,
        atc: AtomicTransactionComposer,
        who: Signer,
        method: str,
        args: list[Any],
        inner: int,
        fee: int | None,
        boxes: list[tuple[int, bytes]],
        accounts: list[str] | None,
        apps: list[int] | None,
        assets: list[int] | None,
        on_complete: transaction.OnComplete,
    ) -> int:
        """One ABI call of this app into `atc`, its fee paying `inner` inner transactions
        (pooling) unless `fee` is given; returns the fee. The typed clients' `add_call`."""
        sp = suggested(self.algod, inner)
        if fee is not None:
            sp.fee = fee  # type: ignore[assignment]
        atc.add_method_call(
            app_id=self.app_id,
            method=self.prog.method(method),
            sender=who.address,
            sp=sp,
            signer=who.signer,
            method_args=args,
            boxes=boxes,
            accounts=accounts,
            foreign_apps=apps,
            foreign_assets=assets,
            on_complete=on_complete,
        )
        return int(sp.fee)

    def send(self, add: Callable[..., object], *args: Any, **kw: Any) -> CallResult:
        """Compose one group with the builder `add(atc, *args, **kw)` and execute it: how the
        typed methods send what their `add_<method>` builders compose."""
        atc = AtomicTransactionComposer()
        add(atc, *args, **kw)
        return execute(self.algod, atc)


def program_of_app(algod: AlgodClient, app_id: int) -> Program | None:
    """Which of our programs app `app_id` runs (compared by bytecode), if any - only to name
    the rule behind a logic error. Never to decide that an app *is* a Job of a market: any app
    can create an app with the Job's bytecode (issue 12 finding 5); a Job is the app id the
    Template recorded in its job box (`JobClient.of_job`, `TemplateClient.job`)."""
    try:
        info = algod.application_info(app_id)
    except AlgodHTTPError:
        return None
    approval = base64.b64decode(info["params"]["approval-program"])  # type: ignore[index, call-overload]
    for name in ("MobTemplate", "MobJob"):
        p = program(name)
        if p.approval == approval:
            return p
    return None


_PC = re.compile(r"pc=(\d+)")
_APP = re.compile(r"app=(\d+)")
_TXID = re.compile(r"transaction ([A-Z2-7]{52})")


def map_error(
    algod: AlgodClient, exc: Exception, called: dict[str, int] | None = None
) -> ContractsError:
    """Turn an algod rejection into `RuleViolation` (named rule) or `TransactionRejected`.

    The failing app is `app=N` when the node reports it (algod does); otherwise the app the
    rejected transaction called, then our other program (an inner call such as Job -> report)
    - the pc must land on an `assert` line of that program for a rule to be named."""
    message = str(exc)
    pcs = _PC.findall(message)
    txids = _TXID.findall(message)
    txid = txids[0] if txids else None
    # only a failed `assert` is a named rule: a fee shortfall or an inner-transaction error at a
    # pc that happens to sit on an assert line of the *other* program must not be named after it
    if not pcs or "assert failed" not in message:
        return TransactionRejected(message, txid=txid)
    apps = [int(a) for a in _APP.findall(message)]
    if txid and called and txid in called:
        apps.append(called[txid])
    apps.extend(a for a in (called or {}).values() if a not in apps)
    progs: list[tuple[Program, int]] = []
    for app_id in apps:
        prog = program_of_app(algod, app_id) if app_id else None
        if prog is not None and prog.name not in {p.name for p, _ in progs}:
            progs.append((prog, app_id))
    # an inner call into the other program (e.g. Template.report called by a Job)
    for name in ("MobTemplate", "MobJob"):
        if name not in {p.name for p, _ in progs}:
            progs.append((program(name), 0))
    # nested failures read "error: error: assert failed pc=<inner> ... pc=<outer>": the first
    # pc is the innermost program's, where the rule failed
    nested = message.count("logic eval error:") > 1 and len(pcs) > 1
    for k, pc_s in enumerate(pcs):
        pc = int(pc_s)
        order = progs[::-1] if (nested and k == 0) else progs  # inner pc: the other program
        for prog, app_id in order:
            rule, line = prog.rule_at(pc)
            if rule is not None:
                return rule_error(rule)(
                    rule, app=prog.name, app_id=app_id, pc=pc, line=line, message=message, txid=txid
                )
    return TransactionRejected(message, txid=txid)


@dataclass
class CallResult:
    """Outcome of one group: txids, round, ABI return value, decoded events, inner txns."""

    txids: list[str]
    round: int
    return_value: Any = None
    events: list[dict[str, Any]] = field(default_factory=list)
    inner_txns: list[dict[str, Any]] = field(default_factory=list)
    fees: int = 0
    tx_info: dict[str, Any] = field(default_factory=dict)


@dataclass(eq=False)  # identity: nested meters with equal counts are distinct
class Meter:
    """Counts what the groups sent while it is active cost (used by the benchmark)."""

    groups: int = 0
    txns: int = 0
    inner: int = 0
    fees: int = 0
    opcodes: int | None = None
    probe_s: float = 0.0  # time spent measuring (subtracted from wall times)


_meters: list[Meter] = []
BudgetProbe = Callable[[list[TransactionWithSigner]], "int | None"]
_probe: list[BudgetProbe] = []


@contextmanager
def budget_probe(probe: BudgetProbe) -> Iterator[None]:
    """While active, every metered group's opcode use is measured by `probe` (simulate)."""
    _probe.append(probe)
    try:
        yield
    finally:
        _probe.remove(probe)


@contextmanager
def metered() -> Iterator[Meter]:
    m = Meter()
    _meters.append(m)
    try:
        yield m
    finally:
        _meters.remove(m)


def _record(outer: int, inner: int, fees: int) -> None:
    for m in _meters:
        m.groups += 1
        m.txns += outer + inner
        m.inner += inner
        m.fees += fees


def collect_logged(
    info: dict[str, Any], events: list[dict[str, Any]], inner: list[dict[str, Any]]
) -> None:
    """Decoded events and inner transactions of a pending-transaction info, recursively."""
    for raw in info.get("logs", []) or []:
        ev = decode_event(base64.b64decode(raw))
        if ev is not None:
            events.append(ev)
    for itx in info.get("inner-txns", []) or []:
        inner.append(itx["txn"]["txn"])
        collect_logged(itx, events, inner)


def execute(algod: AlgodClient, atc: AtomicTransactionComposer) -> CallResult:
    """Send the group, wait, and decode events/inner txns of every app call in it; `fees` of
    the result is the sum of the group's outer fees (inner fees are 0 by construction)."""
    called: dict[str, int] = {}
    group = atc.build_group()
    fees = sum(int(tws.txn.fee) for tws in group)
    for tws in group:
        t = tws.txn
        if isinstance(t, transaction.ApplicationCallTxn):
            called[t.get_txid()] = int(t.index)  # type: ignore[no-untyped-call]
    if _meters and _probe and called:
        t0 = time.perf_counter()
        used = _probe[-1](list(group))
        spent = time.perf_counter() - t0
        for m in _meters:
            m.probe_s += spent
            if used is not None:
                m.opcodes = (m.opcodes or 0) + used
    try:
        res = atc.execute(algod, WAIT_ROUNDS)
    except AlgodHTTPError as exc:
        raise map_error(algod, exc, called) from exc
    events: list[dict[str, Any]] = []
    inner: list[dict[str, Any]] = []
    ret = None
    info: dict[str, Any] = {}
    for r in res.abi_results:
        info = r.tx_info
        collect_logged(r.tx_info, events, inner)
        if r.return_value is not None:
            ret = r.return_value
    if not res.abi_results:
        for txid in res.tx_ids:
            pinfo = algod.pending_transaction_info(txid)
            collect_logged(pinfo, events, inner)  # type: ignore[arg-type]
    _record(len(group), len(inner), fees)
    return CallResult(
        txids=list(res.tx_ids),
        round=int(res.confirmed_round),
        return_value=ret,
        events=events,
        inner_txns=inner,
        fees=fees,
        tx_info=info,
    )


def suggested(algod: AlgodClient, inner: int = 0) -> transaction.SuggestedParams:
    """Flat fee = (1 + inner txns) x min fee: the outer call pays its inner txns (pooling)."""
    sp = algod.suggested_params()
    sp.flat_fee = True
    sp.fee = max(sp.min_fee, 1000) * (1 + inner)  # type: ignore[operator]
    return sp


SignedGroup = list[transaction.SignedTransaction]


def signed(atc: AtomicTransactionComposer) -> SignedGroup:
    """The group composed in `atc`, signed and not sent: what a journal records before it
    submits (`mob.robot_client.chain.journal`)."""
    return cast(SignedGroup, list(atc.gather_signatures()))


def signed_group(add: Callable[..., object], *args: Any, **kw: Any) -> SignedGroup:
    """The group the builder `add(atc, *args, **kw)` composes, signed and not sent."""
    atc = AtomicTransactionComposer()
    add(atc, *args, **kw)
    return signed(atc)


def twsig(txn: transaction.Transaction, who: Signer) -> TransactionWithSigner:
    return TransactionWithSigner(txn, who.signer)


def box_value(algod: AlgodClient, app_id: int, name: bytes) -> bytes | None:
    try:
        resp = algod.application_box_by_name(app_id, name)
    except AlgodHTTPError as exc:
        if exc.code == 404:
            return None
        raise
    return base64.b64decode(resp["value"])  # type: ignore[index, call-overload]


def add_asset_close_out(
    atc: AtomicTransactionComposer, algod: AlgodClient, who: Signer, asset_id: int, to: str
) -> None:
    """[axfer 0 of `asset_id` closing `who`'s empty holding to `to`]: the opt-in's minimum
    balance (0.1 Algo) is `who`'s to spend again. `to` must be opted in: the creator always is."""
    txn = transaction.AssetCloseOutTxn(who.address, suggested(algod), to, asset_id)
    atc.add_transaction(twsig(txn, who))


def asset_holding(algod: AlgodClient, address: str, asset_id: int) -> int | None:
    """Units of `asset_id` that `address` holds; None when it is not opted in (algod's 404)."""
    if asset_id == 0:
        return None
    try:
        info: Any = algod.account_asset_info(address, asset_id)
    except AlgodHTTPError as exc:
        if exc.code == 404:
            return None
        raise
    return int(info["asset-holding"]["amount"])


def global_state(algod: AlgodClient, app_id: int) -> dict[str, int | bytes]:
    info = algod.application_info(app_id)
    out: dict[str, int | bytes] = {}
    for kv in info["params"].get("global-state", []):  # type: ignore[index, call-overload, union-attr]
        key = base64.b64decode(kv["key"]).decode()
        v = kv["value"]
        out[key] = int(v["uint"]) if v["type"] == 2 else base64.b64decode(v["bytes"])
    return out
