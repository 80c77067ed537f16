"""Job update / delete: never updated; deleted only by the creating Template once final and
empty."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, program, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from mob.contracts.tools.build import assemble
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import _atc, _job_create_args, _parts, _pay, fails


def _rogue_teal() -> str:
    """A hostile 'template': creates Jobs from the committed program and deletes any app."""
    job = program("MobJob")
    uints, byts = job.global_schema
    n = len(job.method("create").args) + 1  # the selector and every argument, after our tag
    forward = "\n".join(
        f"txna ApplicationArgs {i}\nitxn_field ApplicationArgs" for i in range(1, n + 1)
    )
    return f"""#pragma version 8
txn ApplicationID
bz done
txn OnCompletion
int NoOp
==
assert
txna ApplicationArgs 0
byte "create"
==
bnz create
txna ApplicationArgs 0
byte "delete"
==
assert
itxn_begin
int appl
itxn_field TypeEnum
txna Applications 1
itxn_field ApplicationID
int DeleteApplication
itxn_field OnCompletion
int 0
itxn_field Fee
itxn_submit
b done
create:
itxn_begin
int appl
itxn_field TypeEnum
byte 0x{job.approval.hex()}
itxn_field ApprovalProgram
byte 0x{job.clear.hex()}
itxn_field ClearStateProgram
int {uints}
itxn_field GlobalNumUint
int {byts}
itxn_field GlobalNumByteSlice
int {job.extra_pages}
itxn_field ExtraProgramPages
{forward}
int 0
itxn_field Fee
itxn_submit
done:
int 1
return
"""


@dataclass
class Rogue:
    app_id: int
    owner: Signer
    job_app: int  # a Job the rogue app created (AWARDED, never funded)


@pytest.fixture(scope="module")
def rogue(market: Market, mallory: Signer) -> Rogue:
    from algosdk.logic import get_application_address

    approval = assemble(_rogue_teal()).program
    clear = assemble("#pragma version 8\nint 1\n").program
    txn = transaction.ApplicationCreateTxn(
        mallory.address,
        suggested(market.algod),
        transaction.OnComplete.NoOpOC,
        approval,
        clear,
        transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=(len(approval) + len(clear) - 1) // 2048,
    )
    res = execute(market.algod, _atc(twsig(txn, mallory)))
    app_id = int(market.algod.pending_transaction_info(res.txids[0])["application-index"])  # type: ignore[index, call-overload]
    execute(market.algod, _atc(_pay(market, mallory, get_application_address(app_id), 5_000_000)))
    # the rogue app creates a look-alike Job naming mallory as client and provider
    method = program("MobJob").method("create")
    values = _job_create_args(market, mallory, mallory)
    args = [b"create", method.get_selector()] + [
        a.type.encode(v)  # type: ignore[union-attr]
        for a, v in zip(method.args, values, strict=True)
    ]
    create = transaction.ApplicationNoOpTxn(
        mallory.address, suggested(market.algod, 1), app_id, app_args=args
    )
    res = execute(market.algod, _atc(twsig(create, mallory)))
    info = market.algod.pending_transaction_info(res.txids[0])
    job_app = int(info["inner-txns"][0]["application-index"])  # type: ignore[index, call-overload]
    return Rogue(app_id=app_id, owner=mallory, job_app=job_app)


def _rogue_delete(market: Market, rogue: Rogue, job_app: int) -> None:
    txn = transaction.ApplicationNoOpTxn(
        rogue.owner.address,
        suggested(market.algod, 2),
        rogue.app_id,
        app_args=[b"delete"],
        foreign_apps=[job_app],
    )
    execute(market.algod, _atc(twsig(txn, rogue.owner)))


def test_fail_delete_when_final(market: Market, rogue: Rogue) -> None:
    """Even its own creating app cannot delete a Job before it is final: a rogue app that
    created a Job (which `create_by_template` allows - any app is a creator) cannot take
    the Job's balance back mid-job. The real Template's close_job checks the job box first
    (`close_when_final`), so only a rogue creator reaches this rule."""
    with fails("delete_when_final"):
        _rogue_delete(market, rogue, rogue.job_app)
    assert JobClient(market.algod, rogue.job_app).state().status == Status.AWARDED


def test_fail_delete_by_template(market: Market, rogue: Rogue, settled_a: Job) -> None:
    """Another app cannot delete a real (final) Job of the Template and sweep its balance."""
    jc = settled_a.app
    assert jc is not None
    with fails("delete_by_template"):
        _rogue_delete(market, rogue, jc.app_id)
    assert jc.balance() > 0 and jc.state().status == Status.SETTLED


def test_fail_job_update_and_delete(market: Market) -> None:
    job = market.delivered_job()
    jc, client, _, _ = _parts(job)
    sp = suggested(market.algod)
    for txn, rule in (
        (
            transaction.ApplicationUpdateTxn(
                client.address, sp, jc.app_id, jc.prog.approval, jc.prog.clear
            ),
            "no_update",
        ),
        (transaction.ApplicationDeleteTxn(client.address, sp, jc.app_id), "delete_by_template"),
    ):
        atc = AtomicTransactionComposer()
        atc.add_transaction(twsig(txn, client))
        with fails(rule):
            execute(market.algod, atc)
    # the Template itself refuses to delete a Job that still holds funds
    with fails("close_when_final"):
        market.tc.close_job(client, job.job_id)
