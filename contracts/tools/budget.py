"""Opcode budget a group uses, measured where simulate does not report it.

The embedded evaluator's simulate gives no `app-budget-consumed`, so the budget is measured by
the pooled-budget rule itself: a "burner" app call appended to the group spends `a + 7 n` of
the group's pool (700 per app call, inner app calls add 700 each) and then fails on purpose
with `err`. Submitting the group with the burner therefore never commits anything (a rejected
group leaves the ledger unchanged); the error says whether the budget ran out ("budget") or the
burner reached its `err` (the group fits). A binary search on `n` gives the largest fitting `n`
and the group used `pool - a - 7 n`, within one loop iteration (< 7 opcodes). `a` is
calibrated the same way on the burner alone.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass
from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import TransactionWithSigner
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.errors import BuildError

log = logging.getLogger(__name__)

APP_BUDGET = 700
LOOP_COST = 7  # load, bz, load, int, -, store, b

# Spends LOOP_COST opcodes per unit of its first argument, then approves.
BURNER_TEAL = """#pragma version 8
txn ApplicationID
bz done
txna ApplicationArgs 0
btoi
store 0
loop:
load 0
bz done
load 0
int 1
-
store 0
b loop
done:
txn ApplicationID
bz created
err
created:
int 1
return
"""


@dataclass
class Burner:
    algod: AlgodClient
    app_id: int
    payer: Signer
    fixed: int = 0  # `a`: opcodes the burner spends besides its loop

    @classmethod
    def deploy(cls, algod: AlgodClient, payer: Signer) -> Burner:
        from mob.contracts.tools.build import assemble

        prog = assemble(BURNER_TEAL).program
        clear = assemble("#pragma version 8\nint 1\n").program
        txn = transaction.ApplicationCreateTxn(
            payer.address,
            suggested(algod),
            transaction.OnComplete.NoOpOC,
            prog,
            clear,
            transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
            transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        )
        from algosdk.atomic_transaction_composer import AtomicTransactionComposer

        atc = AtomicTransactionComposer()
        atc.add_transaction(twsig(txn, payer))
        res = execute(algod, atc)
        info = algod.pending_transaction_info(res.txids[0])
        b = cls(algod, int(info["application-index"]), payer)  # type: ignore[index, call-overload]
        b.fixed = APP_BUDGET - LOOP_COST * b._max_loops([], APP_BUDGET)
        return b

    def _call(self, n: int) -> TransactionWithSigner:
        sp = suggested(self.algod)
        txn = transaction.ApplicationNoOpTxn(
            self.payer.address, sp, self.app_id, [n.to_bytes(8, "big")], note=b"burner"
        )
        return twsig(txn, self.payer)

    def _submit(self, group: list[TransactionWithSigner], n: int) -> str:
        """Send group + burner(n); always rejected. Returns the rejection message."""
        txns = [copy.deepcopy(t.txn) for t in group] + [self._call(n).txn]
        signers = [t.signer for t in group] + [self.payer.signer]
        for t in txns:
            t.group = None
        if len(txns) > 1:
            transaction.assign_group_id(txns)
        signed: list[Any] = []
        for t, s in zip(txns, signers, strict=True):
            signed.extend(s.sign_transactions([t], [0]))
        try:
            self.algod.send_transactions(signed)
        except AlgodHTTPError as exc:
            return str(exc)
        raise BuildError("budget probe: a group with the burner was accepted")  # pragma: no cover

    def _passes(self, group: list[TransactionWithSigner], n: int) -> bool:
        msg = self._submit(group, n)
        if "err opcode" in msg:
            return True
        if "budget" in msg:
            return False
        raise BuildError(f"budget probe: group fails on its own: {msg[:300]}")

    def _max_loops(self, group: list[TransactionWithSigner], pool: int) -> int:
        lo, hi = 0, pool // LOOP_COST + 1  # passes(hi) is False
        if not self._passes(group, lo):
            raise BuildError("budget probe: the group alone exhausts its budget")
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._passes(group, mid):
                lo = mid
            else:
                hi = mid
        return lo

    def used(self, group: list[TransactionWithSigner]) -> int | None:
        """Opcodes the group's app calls use (None when it cannot be measured)."""
        calls = [t.txn for t in group if isinstance(t.txn, transaction.ApplicationCallTxn)]
        inner = sum(_inner_app_calls(t) for t in calls)
        pool = APP_BUDGET * (len(calls) + 1 + inner)  # +1: the burner
        try:
            n = self._max_loops(group, pool)
        except BuildError as exc:
            log.warning("%s", exc)
            return None
        return pool - self.fixed - LOOP_COST * n


# methods that issue one inner app call (Job -> Template.report, Template -> Job create/delete);
# prepare_delivery does when the map was bought (Job -> Template.check_map)
_INNER_APPL = ("award", "close_job", "confirm", "claim", "reject", "liquidate")


def _inner_app_calls(txn: transaction.ApplicationCallTxn) -> int:
    from mob.contracts.clients.client_base import program

    args = txn.app_args or []
    if not args:
        return 0
    for name in ("MobTemplate", "MobJob"):
        for m in program(name).contract.methods:
            if m.get_selector() != bytes(args[0]):
                continue
            if m.name in _INNER_APPL:
                return 1
            if m.name == "prepare_delivery":
                # opt-in inner axfer always; the registry check (inner appl) only for a bought
                # map, which the client pays one more inner fee for
                return 1 if txn.fee >= 3 * 1000 else 0
    return 0
