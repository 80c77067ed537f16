"""Job create: only as an inner call of the Template's award."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, program, suggested
from tests.contracts.conftest import Market
from tests.contracts.helpers import _job_create_args, fails


def test_fail_create_by_template(market: Market, mallory: Signer) -> None:
    """An account creating a Job from the committed program (a fake job whose provider it
    names) is refused: a Job is only ever created by an app."""
    prog = program("MobJob")
    uints, byts = prog.global_schema
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=0,
        method=prog.method("create"),
        sender=mallory.address,
        sp=suggested(market.algod),
        signer=mallory.signer,
        method_args=_job_create_args(market, mallory, mallory),
        approval_program=prog.approval,
        clear_program=prog.clear,
        global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
        local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=prog.extra_pages,
    )
    with fails("create_by_template"):
        execute(market.algod, atc)
