"""Run the solvency invariant (`mob.contracts.tools.solvency`) against a live chain, block by block.

`SolvencyWatcher.check()` walks every block since its last call (`GET /v2/blocks/{r}`, msgpack,
apply data included), and for each group in it

* classifies the Algo deltas of every account the group touched and refuses any payment made by a
  Template or Job inner transaction to a non-party (`mob.contracts.tools.solvency.check_group`);
* re-reads from algod only what the group can have changed - the accounts it named (senders,
  receivers, close-to, inner transactions), the Template boxes in its box references, the Jobs it
  called or that a touched job box names, their escrows - into caches of the chain state; when
  algod's box count / bytes of a Template differ from the cache, all its boxes are re-read;
* recomputes every ledger from those caches (`mob.contracts.tools.solvency.check_market`) and requires each
  contract's surplus to be >= 0 and not lower than before the block.

Templates are found from the chain: every app created with the MobTemplate program (plus the ids
passed in). Jobs are only those a Template's job box names (never identified by bytecode).
"""

from __future__ import annotations

import base64
import contextlib
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import box_value, program
from mob.contracts.constants import JOB_BOX, LISTING_BOX
from mob.contracts.tools.solvency import (
    AccountView,
    Finding,
    JobView,
    Parties,
    TemplateView,
    _addr,
    app_address,
    awarded_collateral,
    b64_state,
    check_group,
    check_market,
    claim_findings,
    claims,
    group_payments,
    split_groups,
    surplus_findings,
)


def fetch_block(algod: AlgodClient, rnd: int) -> dict[str, Any]:
    """Block `rnd` with its apply data (`GET /v2/blocks/{r}?format=msgpack`, bytes kept)."""
    data: Any = algod.block_info(rnd, response_format="msgpack")
    for _ in range(2):  # tolerate a server that wraps the msgpack body once more as bin
        if isinstance(data, bytes | bytearray):
            data = msgpack.unpackb(
                data, raw=False, strict_map_key=False, unicode_errors="surrogateescape"
            )
    return dict(data["block"])


class SolvencyError(AssertionError):
    """The invariant broke after a group."""


@dataclass
class _TemplateCache:
    app_id: int
    account: AccountView
    boxes: dict[bytes, bytes] = field(default_factory=dict)

    @property
    def address(self) -> str:
        return app_address(self.app_id)


@dataclass
class SolvencyWatcher:
    algod: AlgodClient
    template_ids: set[int] = field(default_factory=set)
    last_round: int = 0
    findings: list[Finding] = field(default_factory=list)
    groups_checked: int = 0
    seconds: float = 0.0
    templates: dict[int, _TemplateCache] = field(default_factory=dict)
    jobs: dict[int, JobView] = field(default_factory=dict)
    surplus: dict[str, int] = field(default_factory=dict)
    parties: Parties = field(default_factory=Parties)
    fee_sink: str = ""
    rescans: int = 0
    reported: int = 0  # findings already attributed to a test
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)
    _template_prog: bytes = b""

    def __post_init__(self) -> None:
        self._template_prog = program("MobTemplate").approval

    # -- reading ----------------------------------------------------------------------------
    def _account(self, address: str) -> AccountView:
        info: Any = self.algod.account_info(address)
        return AccountView.from_algod(info)

    def _job(self, app_id: int) -> JobView:
        try:
            info: Any = self.algod.application_info(app_id)
        except AlgodHTTPError as exc:
            if exc.code == 404:
                return JobView(app_id, exists=False)
            raise
        params = info["params"]
        state = b64_state(params.get("global-state") or [])
        view = JobView(app_id, True, str(params.get("creator", "")), state)
        esc = _addr(state.get("escrow"))
        escrow = self._account(esc) if esc else None
        return JobView(app_id, True, view.creator, state, self._account(view.address), escrow)

    def _rescan_boxes(self, t: _TemplateCache) -> None:
        resp: Any = self.algod.application_boxes(t.app_id)
        names = [base64.b64decode(b["name"]) for b in resp.get("boxes") or []]
        t.boxes = {}
        for n in names:
            v = box_value(self.algod, t.app_id, n)
            if v is not None:
                t.boxes[n] = v

    # -- one block ----------------------------------------------------------------------------
    def _scan(self, block: Mapping[str, Any]) -> tuple[set[str], dict[int, set[bytes]], set[int]]:
        """Addresses, Template box names and app ids the block's transactions name."""
        addrs: set[str] = set()
        boxes: dict[int, set[bytes]] = {}
        apps: set[int] = set()

        def walk(stib: Mapping[str, Any], outer: bool) -> None:
            t = stib.get("txn") or {}
            for k in ("snd", "rcv", "close", "arcv", "asnd", "aclose", "rekey"):
                a = _addr(t.get(k))
                if a:
                    addrs.add(a)
            for a in t.get("apat") or []:
                s = _addr(a)
                if s:
                    addrs.add(s)
            app = int(t.get("apid", 0) or 0)
            created = int(stib.get("apid", 0) or 0)
            foreign = [int(x) for x in t.get("apfa") or []]
            for x in (app, created, *foreign):
                if x:
                    apps.add(x)
            if (
                outer
                and t.get("type") == "appl"
                and app == 0
                and created
                and bytes(t.get("apap") or b"") == self._template_prog
            ):
                self.template_ids.add(created)
            for ref in t.get("apbx") or []:
                i = int(ref.get("i", 0) or 0)
                target = app if i == 0 else (foreign[i - 1] if i - 1 < len(foreign) else 0)
                if target:
                    boxes.setdefault(target, set()).add(bytes(ref.get("n") or b""))
            for inner in (stib.get("dt") or {}).get("itx") or []:
                walk(inner, False)

        for stib in block.get("txns") or []:
            walk(stib, True)
        return addrs, boxes, apps

    def _refresh(self, addrs: set[str], boxes: dict[int, set[bytes]], apps: set[int]) -> set[int]:
        """Re-read what the block can have changed; returns the Job app ids re-read."""
        for tid in sorted(self.template_ids):
            t = self.templates.get(tid)
            changed: list[bytes]
            if t is None:
                t = _TemplateCache(tid, self._account(app_address(tid)))
                self.templates[tid] = t
                self._rescan_boxes(t)
                changed = list(t.boxes)
            elif tid in apps or t.address in addrs:
                t.account = self._account(t.address)
                changed = sorted(boxes.get(tid, ()))
                for n in changed:  # only boxes a group referenced can have changed
                    v = box_value(self.algod, tid, n)
                    if v is None:
                        t.boxes.pop(n, None)
                    else:
                        t.boxes[n] = v
            else:
                continue
            if t.account.boxes != len(t.boxes) or t.account.box_bytes != sum(
                len(n) + len(v) for n, v in t.boxes.items()
            ):
                self.rescans += 1
                self._rescan_boxes(t)  # a box changed that no reference named: re-read all
                changed = list(t.boxes)
            self._box_parties(tid, t, changed, apps)
        refreshed: set[int] = set()
        for app in list(self.jobs):
            j = self.jobs[app]
            touched = (
                app in apps or app_address(app) in addrs or (j.exists and j.addr("escrow") in addrs)
            )
            if touched or (j.exists and j.account is None):
                j = self.jobs[app] = self._job(app)
                refreshed.add(app)
                if j.exists and j.state:
                    p = self.parties
                    p.jobs[app] = (j.addr("client"), j.addr("provider"), j.addr("sponsor"))
                    if _addr(j.state.get("escrow")):
                        p.escrows[j.addr("escrow")] = app
        return refreshed

    def _box_parties(self, tid: int, t: _TemplateCache, names: list[bytes], apps: set[int]) -> None:
        """Jobs named by job boxes, sellers of listings (parties only ever grow)."""
        p = self.parties
        jobs = p.templates.setdefault(tid, set())
        sellers = p.sellers.setdefault(tid, set())
        off = JOB_BOX.offset("job_app")
        for n in names:
            v = t.boxes.get(n)
            if v is None:
                continue
            if n[:1] == JOB_BOX.prefix and len(v) >= JOB_BOX.fixed_size:
                app = int.from_bytes(v[off : off + 8], "big")
                if app:
                    jobs.add(app_address(app))
                    if app not in self.jobs:
                        self.jobs[app] = JobView(app, exists=False)
                        apps.add(app)
            elif n[:1] == LISTING_BOX.prefix and len(v) >= 32:
                s = _addr(v[:32])
                if s:
                    sellers.add(s)

    def views(self) -> list[TemplateView]:
        return [
            TemplateView(tid, t.account, t.boxes, self.jobs) for tid, t in self.templates.items()
        ]

    # -- the check --------------------------------------------------------------------------
    def check(self) -> list[Finding]:
        """Check every block since the last call; returns (and records) new findings."""
        with self.lock:
            return self._check()

    def _check(self) -> list[Finding]:
        t0 = time.perf_counter()
        status: Any = self.algod.status()
        now = int(status["last-round"])
        new: list[Finding] = []
        for rnd in range(self.last_round + 1, now + 1):
            block = fetch_block(self.algod, rnd)
            self.fee_sink = _addr(block.get("fees")) or self.fee_sink
            txns = list(block.get("txns") or [])
            self.last_round = rnd
            if not txns:
                continue
            addrs, boxes, apps = self._scan(block)
            before = dict(self.surplus)
            old_views = {  # copies: the caches change in place
                v.app_id: (TemplateView(v.app_id, v.account, dict(v.boxes), {}), claims(v))
                for v in self.views()
                if v.app_id in apps
            }
            refreshed = self._refresh(addrs, boxes, apps)
            for i, g in enumerate(split_groups(txns)):
                rep = check_group(g, self.parties, self.fee_sink, f"group {rnd}:{i}")
                new.extend(rep.findings)
                self.groups_checked += 1
            for view in self.views():
                if view.app_id not in apps and view.address not in addrs and not refreshed:
                    continue
                report = check_market(view, jobs_to_check=refreshed)
                new.extend(report.findings)
                for k, led in report.ledgers.items():
                    self.surplus[k] = led.surplus
            new.extend(surplus_findings(before, self.surplus, f"round {rnd}"))
            for view in self.views():
                if view.app_id not in old_views:
                    continue
                old_view, old_claims = old_views[view.app_id]
                paid: dict[str, int] = {}
                for p, _t in group_payments(txns, self.fee_sink):
                    if p.app == view.app_id and p.sender == view.address and p.kind != "fee":
                        paid[p.receiver] = paid.get(p.receiver, 0) + p.amount
                new.extend(
                    claim_findings(
                        old_claims,
                        claims(view),
                        paid,
                        awarded_collateral(old_view, view),
                        f"round {rnd}",
                    )
                )
        self.findings.extend(new)
        self.seconds += time.perf_counter() - t0
        return new

    def state_findings(self) -> list[Finding]:
        """The state invariant on the current caches (no block walk)."""
        out: list[Finding] = []
        for view in self.views():
            out.extend(check_market(view).findings)
        return out

    def ledgers(self) -> dict[str, Any]:
        """Every ledger of every market now (for reports and the stateful test)."""
        out: dict[str, Any] = {}
        for view in self.views():
            out.update(check_market(view).ledgers)
        return out


def raise_on(findings: list[Finding], allowed: set[str] | None = None) -> None:
    bad = [f for f in findings if f.rule not in (allowed or set())]
    if bad:
        raise SolvencyError("solvency invariant broken:\n  " + "\n  ".join(map(str, bad)))


_POST_SEND = ("/transactions",)


@contextlib.contextmanager
def hooked(watcher: SolvencyWatcher) -> Iterator[SolvencyWatcher]:
    """While active, every successful `POST /v2/transactions` from any AlgodClient in this
    process is followed by `watcher.check()` (the embedded localnet commits one block per group
    before it answers, dev-mode algod likewise): so the invariant is checked after each group."""
    original = AlgodClient.algod_request
    busy = watcher.lock

    def wrapped(self: AlgodClient, method: str, requrl: str, *args: Any, **kw: Any) -> Any:
        resp = original(self, method, requrl, *args, **kw)
        # a send from another thread while a check runs is caught up by the next check
        if method == "POST" and requrl in _POST_SEND and busy.acquire(blocking=False):
            try:
                watcher.check()
            finally:
                busy.release()
        return resp

    AlgodClient.algod_request = wrapped  # type: ignore[method-assign]
    try:
        yield watcher
    finally:
        AlgodClient.algod_request = original  # type: ignore[method-assign]
