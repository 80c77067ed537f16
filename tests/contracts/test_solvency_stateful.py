"""Solvency and liveness under attack: a hypothesis state machine on the real evaluator.

Honest parties (two clients, three providers) follow the protocol through the typed clients; an
attacker (who may also be a bidder, hence a provider) sends raw algosdk groups: every ABI method
of both apps with well-typed *and* malformed arguments (static arguments of the wrong length,
bad uint64s, string length prefixes that lie), payments missing, duplicated, misdirected or after
the call, calls in the wrong state, and it destroys its assets, opts out of NFTs and closes its
account; a rule moves the chain clock. The autouse `solvency_invariant` fixture re-checks the
invariant after every confirmed group (`tests/contracts/solvency.py`); `invariant()` below fails
the step that broke it. `teardown()` proves liveness from the state the example ended in: with
time moved past every deadline, each job of the example reaches a final state through the
exits its parties alone can take, its Job is closed and every refund credited to the example's
accounts can be withdrawn (all funds back where they belong).

CI runs a few short examples (~1-2 min); MOB_RUN_SLOW=1 (or `-m slow`) runs many more.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.encoding import decode_address
from algosdk.error import AlgodHTTPError
from algosdk.logic import get_application_address
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from mob.contracts.clients.client_base import Signer, execute, program, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import (
    EXCLUDED_SLOTS,
    JOB_BOX,
    Status,
    job_box_name,
    pioneer_box_name,
    rep_box_name,
)
from mob.contracts.errors import ContractsError
from tests.contracts.conftest import Market, fresh_cell
from tests.contracts.solvency import SolvencyWatcher

SLOW = bool(os.environ.get("MOB_RUN_SLOW"))
EXAMPLES = 60 if SLOW else 10
STEPS = 50 if SLOW else 30
MAX_JOBS = 3
BID_WINDOW, EXEC_WINDOW, REVIEW = 20, 40, 10
REFUSED = (ContractsError, AlgodHTTPError, ValueError, IndexError)  # chain or client refusals


OUTCOMES: dict[str, int] = {}


def attempt(fn: Any, *args: Any, **kw: Any) -> Any:
    """Run one action; a refusal by the chain is a legitimate outcome of any step."""
    name = getattr(fn, "__name__", "?")
    try:
        out = fn(*args, **kw)
    except REFUSED as exc:
        why = getattr(exc, "rule", None) or type(exc).__name__
        if why == "TransactionRejected":
            msg = str(exc)
            for cause in (
                "references exceed",
                "overspend",
                "below min",
                "logic eval",
                "err opcode",
            ):
                if cause in msg:
                    why += f" ({cause})"
                    break
            else:
                why += f" ({msg[-60:]})"
        key = f"{name}: {why}"
        OUTCOMES[key] = OUTCOMES.get(key, 0) + 1
        return None
    OUTCOMES[f"{name}: ok"] = OUTCOMES.get(f"{name}: ok", 0) + 1
    return out


@dataclass
class JobRef:
    job_id: int
    client: Signer
    cell: int
    app: int = 0
    escrow: Signer | None = None
    nfts: list[int] = field(default_factory=list)


# -- raw ABI argument encodings, right and wrong ---------------------------------------------------
STATIC_SIZES = {"uint64": 8, "address": 32, "byte[32]": 32, "byte[8]": 8}


@st.composite
def raw_arg(draw: st.DrawFn, typ: str, pool: list[bytes]) -> bytes:
    """One app argument of ABI type `typ`: usually well formed, often of a wrong length."""
    size = STATIC_SIZES.get(typ)
    mode = draw(st.sampled_from(["ok", "ok", "short", "long", "empty"]))
    if size is not None:
        if mode == "ok":
            if typ == "uint64":
                n = draw(
                    st.one_of(
                        st.integers(0, 40), st.integers(0, 2**64 - 1), st.sampled_from([1, 10**6])
                    )
                )
                return n.to_bytes(8, "big")
            if typ == "address" and pool:
                return draw(st.sampled_from(pool))
            return draw(st.binary(min_size=size, max_size=size))
        if mode == "short":
            return draw(st.binary(min_size=1, max_size=size - 1))
        if mode == "long":
            # a longer value: a prefix of a real one, then anything (the box-overwrite shape)
            return draw(st.binary(min_size=size + 1, max_size=size + 300))
        return b""
    if typ in ("string", "byte[]"):
        body = draw(st.binary(max_size=80))
        n = len(body) if mode in ("ok", "empty") else draw(st.integers(0, 0xFFFF))
        return n.to_bytes(2, "big") + body
    # reference types: an index into the foreign arrays
    return bytes([draw(st.integers(0, 4))])


class Solvency(RuleBasedStateMachine):
    market: Market
    watcher: SolvencyWatcher

    def __init__(self) -> None:
        super().__init__()
        m = self.market
        people = m.accounts(7)
        self.clients = people[:2]
        self.providers = people[2:5]
        self.attacker = people[5]
        self.bystander = people[6]
        self.bidders = [*self.providers, self.attacker]
        self.jobs: list[JobRef] = []
        self.assets: list[int] = []  # every NFT of the example
        self.seen = len(self.watcher.findings)
        self.tmpl = program("MobTemplate")
        self.job_prog = program("MobJob")

    @initialize()
    def first_job(self) -> None:
        self.request(0, 5_000_000)

    # -- helpers ---------------------------------------------------------------------------
    @property
    def everyone(self) -> list[Signer]:
        return [*self.clients, *self.bidders, self.bystander]

    def info(self, j: JobRef) -> Any:
        try:
            return self.market.tc.job(j.job_id)
        except REFUSED:
            return None

    def jc(self, j: JobRef) -> JobClient | None:
        if not j.app:
            info = self.info(j)
            if info is None or not info.job_app:
                return None
            j.app = int(info.job_app)
        return JobClient(self.market.algod, j.app)

    def signer_of(self, address: str | None) -> Signer | None:
        return next((s for s in self.everyone if s.address == address), None)

    # -- honest parties ---------------------------------------------------------------------
    @precondition(lambda self: len(self.jobs) < MAX_JOBS)
    @rule(c=st.integers(0, 1), reserve=st.integers(2_000_000, 9_000_000))
    def request(self, c: int, reserve: int) -> None:
        client = self.clients[c]
        cell = fresh_cell()
        job = attempt(
            self.market.request,
            client,
            cell=cell,
            bid_window=BID_WINDOW,
            exec_window=EXEC_WINDOW,
            review_window=REVIEW,
            reserve=reserve,
        )
        if job is not None:
            self.jobs.append(JobRef(job.job_id, client, cell))

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), cut=st.floats(0.0, 0.5))
    def bid(self, data: st.DataObject, cut: float) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        who = data.draw(st.sampled_from(self.bidders))
        info = self.info(j)
        if info is None or info.status != Status.OPEN:
            return
        top = info.best_price if info.bid_count else info.reserve + 1
        price = max(getattr(info, "min_price", 1), int((top - 1) * (1 - cut)) - 20_000)
        attempt(self.market.tc.bid, who, j.job_id, price)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), by_client=st.booleans())
    def award(self, data: st.DataObject, by_client: bool) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        info = self.info(j)
        if info is None or info.status != Status.OPEN or not info.bid_count:
            return
        who = j.client if by_client else self.signer_of(info.best_bidder)
        if who is not None:
            res = attempt(self.market.tc.award, who, j.job_id)
            if res is not None:
                j.app = int(res[0])

    @precondition(lambda self: self.jobs)
    @rule(data=st.data())
    def fund(self, data: st.DataObject) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        jc = self.jc(j)
        if jc is None or j.escrow is not None:
            return
        escrow = self.market.empty_account()
        if attempt(jc.fund, j.client, escrow) is not None:
            j.escrow = escrow

    @precondition(lambda self: self.jobs)
    @rule(data=st.data())
    def deliver(self, data: st.DataObject) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        jc = self.jc(j)
        if jc is None:
            return
        s = attempt(jc.state)
        provider = self.signer_of(s.provider) if s is not None else None
        if s is None or provider is None or s.status != Status.FUNDED:
            return
        nft = attempt(self.market.mint, provider, j.cell)
        if nft:
            self.assets.append(nft)
            j.nfts.append(nft)
            attempt(jc.deliver, provider, nft)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), action=st.sampled_from(["confirm", "reject", "claim", "collect"]))
    def review(self, data: st.DataObject, action: str) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        jc = self.jc(j)
        if jc is None:
            return
        if action == "confirm":
            attempt(jc.confirm, j.client, data.draw(st.integers(1, 5)))
        elif action == "reject":
            attempt(jc.reject, j.client, "not the map I asked for")
        elif action == "claim":
            s = attempt(jc.state)
            who = self.signer_of(s.provider) if s is not None else None
            if who is not None:
                attempt(jc.claim, who)
        else:
            attempt(jc.collect_nft, j.client)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), action=st.sampled_from(["cancel", "expire", "liquidate", "close"]))
    def exit(self, data: st.DataObject, action: str) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        who = data.draw(st.sampled_from([j.client, self.bystander]))
        tc = self.market.tc
        if action == "cancel":
            attempt(tc.cancel, j.client, j.job_id)
        elif action == "expire":
            attempt(tc.expire, who, j.job_id)
        elif action == "liquidate":
            jc = self.jc(j)
            if jc is not None:
                attempt(jc.liquidate, who)
        else:
            attempt(tc.close_job, who, j.job_id)

    @rule(i=st.integers(0, 6))
    def withdraw(self, i: int) -> None:
        attempt(self.market.tc.withdraw, self.everyone[i])

    @rule(seconds=st.sampled_from([3, 11, 25, 45]))
    def tick(self, seconds: int) -> None:
        self.market.ln.advance_time(seconds)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), choices=st.lists(st.integers(0, 5), min_size=1, max_size=4))
    def progress(self, data: st.DataObject, choices: list[int]) -> None:
        """The honest next steps of jobs, whatever their states (deeper states, fewer steps)."""
        for choice in choices:
            self._progress(data, choice)

    def _progress(self, data: st.DataObject, choice: int) -> None:
        j = data.draw(st.sampled_from(self.jobs))
        info = self.info(j)
        if info is None:
            return
        if info.status == Status.OPEN:
            if info.bid_count and (choice > 3 or info.bid_deadline <= self.market.now()):
                self.market.ln.advance_time(max(0, info.bid_deadline - self.market.now()) + 1)
                self.award(data, by_client=choice % 2 == 0)
            else:
                self.bid(data, cut=0.1 * choice)
            return
        jc = self.jc(j)
        s = attempt(jc.state) if jc is not None else None
        if s is None:
            return
        if s.status == Status.AWARDED:
            self.fund(data)
        elif s.status == Status.FUNDED:
            self.deliver(data)
        elif s.status == Status.DELIVERED:
            self.review(data, ["confirm", "confirm", "reject", "claim", "claim", "confirm"][choice])
        else:
            self.review(data, "collect")
            self.exit(data, "close")

    # -- the attacker -----------------------------------------------------------------------
    def _refs(self, data: st.DataObject) -> tuple[list[tuple[int, bytes]], list[int], list[str]]:
        m = self.market
        counter = attempt(m.tc.job_counter) or 0
        names = [job_box_name(j.job_id) for j in self.jobs] + [job_box_name(counter + 1)]
        names += [rep_box_name(a.address) for a in (self.attacker, *self.providers[:1])]
        names += [pioneer_box_name(j.cell, 0) for j in self.jobs[:1]]
        boxes = data.draw(st.lists(st.sampled_from(names), max_size=3, unique=True))
        apps = [m.tc.app_id, *[j.app for j in self.jobs if j.app]][:2]
        accounts = data.draw(
            st.lists(st.sampled_from([p.address for p in self.everyone]), max_size=2)
        )
        return [(0, b) for b in boxes], apps, accounts

    @rule(data=st.data())
    def attack_raw_call(self, data: st.DataObject) -> None:
        """Any method of either app, raw arguments (right or wrong lengths), any group shape."""
        m = self.market
        a = self.attacker
        targets = [(m.tc.app_id, self.tmpl)] + [(j.app, self.job_prog) for j in self.jobs if j.app]
        app_id, prog = data.draw(st.sampled_from(targets))
        method = data.draw(st.sampled_from(prog.contract.methods))
        pool = [p.address for p in self.everyone]
        pool_b = [bytes(decode_address(x)) for x in pool]
        args = [method.get_selector()]
        txn_args = []
        for arg in method.args:
            typ = str(arg.type)
            if typ in ("pay", "axfer", "txn"):
                txn_args.append(typ)
            else:
                args.append(data.draw(raw_arg(typ, pool_b)))
        sp = suggested(m.algod, data.draw(st.integers(0, 6)))
        app_addr = get_application_address(app_id)
        pays = []
        for typ in txn_args:
            shape = data.draw(st.sampled_from(["ok", "ok", "missing", "double", "other"]))
            if shape == "missing":
                continue
            amount = data.draw(st.sampled_from([0, 1, 100_000, 2_500_000, 10_000_000]))
            if typ == "axfer" and self.assets:
                t: transaction.Transaction = transaction.AssetTransferTxn(
                    a.address,
                    suggested(m.algod),
                    app_addr,
                    1,
                    data.draw(st.sampled_from(self.assets)),
                )
            else:
                rcv = app_addr if shape != "other" else self.bystander.address
                t = transaction.PaymentTxn(a.address, suggested(m.algod), rcv, amount)
            pays.append(t)
            if shape == "double":
                pays.append(
                    transaction.PaymentTxn(
                        a.address, suggested(m.algod), app_addr, amount, note=b"2"
                    )
                )
        boxes, apps, accounts = self._refs(data)
        call = transaction.ApplicationCallTxn(
            a.address,
            sp,
            app_id,
            transaction.OnComplete.NoOpOC,
            app_args=args,
            accounts=accounts,
            foreign_apps=[x for x in apps if x != app_id],
            foreign_assets=self.assets[-1:],  # <= 8 references in all
            boxes=boxes,
        )
        group: list[transaction.Transaction] = [*pays, call]
        after: bool = data.draw(st.booleans())
        if pays and after:
            group = [call, *pays]  # payment after the call
        self._send(group, a)

    def _send(self, txns: list[transaction.Transaction], who: Signer) -> None:
        atc = AtomicTransactionComposer()
        for t in txns:
            atc.add_transaction(twsig(t, who))
        attempt(execute, self.market.algod, atc)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data(), extra=st.integers(1, 200))
    def attack_forge_job_box(self, data: st.DataObject, extra: int) -> None:
        """Issue 12 finding 1: a spec_hash longer than 32 bytes overwrites the job box fields
        after it (forged best bidder = attacker, collateral = the Template's free balance)."""
        m = self.market
        a = self.attacker
        counter = attempt(m.tc.job_counter) or 0
        cell = fresh_cell()
        now = m.now()
        forged = bytearray(JOB_BOX.fixed_size - JOB_BOX.offset("spec_hash"))
        # fields after spec_hash as the attacker wants them, shifted into the hash
        fields = {f.name: f for f in JOB_BOX.fields.values()}
        base = fields["spec_hash"].offset

        def put(name: str, value: bytes) -> None:
            off = fields[name].offset - base
            forged[off : off + len(value)] = value

        put("spec_hash", hashlib.sha256(b"x").digest())
        put("best_bidder", bytes(decode_address(a.address)))
        put("best_collateral", (m.tc.balance() // 2).to_bytes(8, "big"))
        put("best_price", (1).to_bytes(8, "big"))
        put("bid_count", (1).to_bytes(8, "big"))
        put("reserve", (10**6).to_bytes(8, "big"))
        spec = bytes(forged[: 32 + extra]) if extra < len(forged) - 32 else bytes(forged)
        sel = self.tmpl.method("request_job")
        args: list[bytes] = [sel.get_selector()]
        values = {
            "kind": (0).to_bytes(8, "big"),
            "cell": cell.to_bytes(8, "big"),
            "spec_hash": spec,
            "spec_cid": len(b"QmForged").to_bytes(2, "big") + b"QmForged",
            "unit_name": b"XXXXXXXX",
            "reserve": (10**6).to_bytes(8, "big"),
            "min_price": (1).to_bytes(8, "big"),
            "bid_deadline": (now + BID_WINDOW).to_bytes(8, "big"),
            "exec_deadline": (now + BID_WINDOW + EXEC_WINDOW).to_bytes(8, "big"),
            "review_window": (REVIEW).to_bytes(8, "big"),
            "params_version": m.tc.params_version().to_bytes(8, "big"),
            "excluded": bytes(32 * EXCLUDED_SLOTS),
            "invited": bytes(32),
        }
        for arg in sel.args:
            if str(arg.type) != "pay":
                args.append(values.get(str(arg.name), (0).to_bytes(8, "big")))
        sp = suggested(m.algod)
        pay = transaction.PaymentTxn(a.address, sp, m.tc.address, 2_000_000)
        call = transaction.ApplicationCallTxn(
            a.address,
            sp,
            m.tc.app_id,
            transaction.OnComplete.NoOpOC,
            app_args=args,
            boxes=[
                (0, job_box_name(counter + 1)),
                (0, job_box_name(counter + 2)),
                (0, rep_box_name(a.address)),
                (0, pioneer_box_name(cell, 0)),
            ],
        )
        self._send([pay, call], a)

    @rule(data=st.data())
    def attack_assets(self, data: st.DataObject) -> None:
        """Destroy an own asset, opt out of an NFT held (close to its creator), or mint one."""
        m = self.market
        who = data.draw(st.sampled_from([self.attacker, *self.providers]))
        action = data.draw(st.sampled_from(["mint", "destroy", "opt_out"]))
        sp = suggested(m.algod)
        if action == "mint" or not self.assets:
            cell = data.draw(st.sampled_from([j.cell for j in self.jobs] or [fresh_cell()]))
            nft = attempt(m.mint, who, cell)
            if nft:
                self.assets.append(nft)
            return
        asset = data.draw(st.sampled_from(self.assets))
        if action == "destroy":
            t: transaction.Transaction = transaction.AssetDestroyTxn(who.address, sp, asset)
        else:
            info: Any = attempt(m.algod.asset_info, asset)
            creator = info["params"]["creator"] if info else None
            if not creator:
                return
            t = transaction.AssetTransferTxn(
                who.address, sp, creator, 0, asset, close_assets_to=creator
            )
        self._send([t], who)

    @rule(close=st.booleans())
    def attack_account(self, close: bool) -> None:
        """The attacker closes its account (it may be a best bidder or a provider) or comes
        back with fresh funds."""
        m = self.market
        a = self.attacker
        if close:
            t = transaction.PaymentTxn(
                a.address,
                suggested(m.algod),
                m.ln.dispenser_address,
                0,
                close_remainder_to=m.ln.dispenser_address,
            )
            self._send([t], a)
        elif m.balance(a.address) < 1_000_000:
            attempt(m.ln.fund, a.address, 50_000_000)

    @precondition(lambda self: self.jobs)
    @rule(data=st.data())
    def attack_wrong_state(self, data: st.DataObject) -> None:
        """Well-typed calls by the wrong party or in the wrong state."""
        j = data.draw(st.sampled_from(self.jobs))
        jc = self.jc(j)
        a = self.attacker
        action = data.draw(
            st.sampled_from(
                ["confirm", "reject", "claim", "liquidate", "collect", "award", "cancel", "return"]
            )
        )
        if action == "award":
            attempt(self.market.tc.award, a, j.job_id)
        elif action == "cancel":
            attempt(self.market.tc.cancel, a, j.job_id)
        elif jc is not None:
            fn = {
                "confirm": lambda: jc.confirm(a, 5),
                "reject": lambda: jc.reject(a, "x"),
                "claim": lambda: jc.claim(a),
                "liquidate": lambda: jc.liquidate(a),
                "collect": lambda: jc.collect_nft(a),
                "return": lambda: jc.return_nft(a) if hasattr(jc, "return_nft") else None,
            }[action]
            attempt(fn)

    # -- the invariant ----------------------------------------------------------------------
    @invariant()
    def solvent(self) -> None:
        self.watcher.check()  # blocks the hook did not see (time steps, fixtures)
        new = self.watcher.findings[self.seen :]
        self.seen = len(self.watcher.findings)
        assert not new, "solvency invariant broken:\n  " + "\n  ".join(map(str, new))

    def teardown(self) -> None:
        """Liveness: every job of the example reaches a final state through its parties' own
        exits, its Job is closed, and all credited refunds are withdrawn."""
        m = self.market
        tc = m.tc
        m.ln.advance_time(BID_WINDOW + EXEC_WINDOW + 2 * REVIEW + 30)
        stuck: list[str] = []
        for j in self.jobs:
            for _ in range(8):
                info = self.info(j)
                if info is None:  # box gone: cancelled, expired or closed
                    break
                if info.status == Status.OPEN:
                    winner = self.signer_of(info.best_bidder)
                    if (
                        info.bid_count
                        and winner is not None
                        and attempt(tc.award, winner, j.job_id) is not None
                    ):
                        continue
                    if info.bid_count and attempt(tc.award, j.client, j.job_id) is not None:
                        continue
                    attempt(tc.expire, j.client, j.job_id)
                    continue
                jc = self.jc(j)
                s = attempt(jc.state) if jc is not None else None
                if s is None:
                    break
                if s.status in (Status.AWARDED, Status.FUNDED):
                    attempt(jc.liquidate, self.bystander)  # type: ignore[union-attr]
                elif s.status == Status.DELIVERED:
                    provider = self.signer_of(s.provider) or self.bystander
                    if attempt(jc.claim, provider) is None:  # type: ignore[union-attr]
                        attempt(jc.claim, self.bystander)  # type: ignore[union-attr]
                elif attempt(tc.close_job, self.bystander, j.job_id) is None and (
                    attempt(jc.collect_nft, j.client) is None  # type: ignore[union-attr]
                ):
                    # the NFT still waits in the Job and the client does not collect it: it
                    # goes back after the collection window
                    m.ln.advance_time(REVIEW + 5)
                    if hasattr(jc, "return_nft"):
                        attempt(jc.return_nft, self.bystander)  # type: ignore[union-attr]
            if self.info(j) is not None:
                stuck.append(f"job {j.job_id}: {self.info(j)}")
        for who in self.everyone:
            if m.balance(who.address) < 200_000:
                attempt(m.ln.fund, who.address, 1_000_000)
            rep = attempt(tc.reputation, who.address)
            if rep is not None and rep.refundable:
                attempt(tc.withdraw, who)
                rep = attempt(tc.reputation, who.address)
                if rep is not None and rep.refundable:
                    stuck.append(f"{who.address}: {rep.refundable} not withdrawable")
        self.solvent()
        assert not stuck, "no way to a final state with all funds returned:\n  " + "\n  ".join(
            stuck
        )


def test_solvency_stateful(market: Market, solvency_invariant: SolvencyWatcher) -> None:
    assert solvency_invariant is not None
    Solvency.market = market
    Solvency.watcher = solvency_invariant
    run_state_machine_as_test(
        Solvency,
        settings=settings(
            max_examples=EXAMPLES,
            stateful_step_count=STEPS,
            deadline=None,
            derandomize=not SLOW,
            suppress_health_check=list(HealthCheck),
            database=None,
        ),
    )
    if os.environ.get("MOB_SOLVENCY_STATS"):
        for k, v in sorted(OUTCOMES.items()):
            print(f"{v:5d}  {k}")
        w = solvency_invariant
        print(f"rescans {w.rescans} groups {w.groups_checked} s {w.seconds:.1f}")
