"""The Job program lives in the Template's box `c` (the 8 KB program limit left no room to
embed it after the issue 12 rules): written once by the admin with `install_job`, frozen as
soon as it hashes to the sha256 compiled into the Template, and re-checked before every inner
create (`job_code_hash`). The code a winner's collateral is locked into is still fixed by the
Template's own approval hash. Attacks are raw algosdk groups."""

from __future__ import annotations

import base64
import hashlib
import re

import pytest
from algosdk import transaction
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import Signer, program, suggested
from mob.contracts.clients.template_client import ACCOUNT_MBR, CODE_CHUNK, TemplateClient
from mob.contracts.constants import JOB_CODE_BOX, box_mbr
from tests.contracts.conftest import PARAMS, Market
from tests.contracts.helpers import MIN_FEE, fails

JOB = program("MobJob").approval
# a just-created Template has a 0 balance until its creator funds it in the next group (an
# app address is known only after the create): the solvency watcher reports that window
FRESH_TEMPLATE = pytest.mark.solvency_known("mbr_explained", "template_solvent")


def _bare_template(market: Market, admin: Signer) -> TemplateClient:
    """Create + fund a Template, without installing the Job code."""
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, twsig

    prog = program("MobTemplate")
    uints, byts = prog.global_schema
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=0,
        method=prog.method("create"),
        sender=admin.address,
        sp=suggested(market.algod),
        signer=admin.signer,
        method_args=PARAMS.args(),  # type: ignore[arg-type]
        approval_program=prog.approval,
        clear_program=prog.clear,
        global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
        local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=prog.extra_pages,
    )
    app_id = int(execute(market.algod, atc).tx_info["application-index"])
    tc = TemplateClient(market.algod, app_id)
    pay = transaction.PaymentTxn(admin.address, suggested(market.algod), tc.address, ACCOUNT_MBR)
    atc2 = AtomicTransactionComposer()
    atc2.add_transaction(twsig(pay, admin))
    execute(market.algod, atc2)
    return tc


def _install_raw(
    market: Market, tc: TemplateClient, who: Signer, offset: int, chunk: bytes, pay: int
) -> None:
    """[pay who->Template, appl install_job(offset, chunk)] built by hand."""
    from algosdk import abi

    sp = suggested(market.algod)
    method = tc.prog.method("install_job")
    call = transaction.ApplicationCallTxn(
        who.address,
        sp,
        tc.app_id,
        transaction.OnComplete.NoOpOC,
        app_args=[
            method.get_selector(),
            offset.to_bytes(8, "big"),
            abi.ABIType.from_string("byte[]").encode(chunk),
        ],
        boxes=tc.code_refs(),
    )
    txns = [transaction.PaymentTxn(who.address, sp, tc.address, pay), call]
    transaction.assign_group_id(txns)
    try:
        txid = market.algod.send_transactions([t.sign(who.private_key) for t in txns])  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(market.algod, txid, 4)
    except AlgodHTTPError as exc:
        from mob.contracts.clients.client_base import map_error

        raise map_error(market.algod, exc, {"x": tc.app_id}) from exc


def _code(market: Market, tc: TemplateClient) -> bytes:
    raw = market.algod.application_box_by_name(tc.app_id, JOB_CODE_BOX)
    return base64.b64decode(raw["value"])  # type: ignore[index, call-overload]


@FRESH_TEMPLATE
def test_pass_install_job(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """Two chunks by the admin: the box holds exactly the committed Job program, the first
    payment is exactly the measured box MBR, and the Template can award."""
    (admin,) = market.accounts(1)
    tc = _bare_template(market, admin)
    mbr = box_mbr(JOB_CODE_BOX, len(JOB))
    d = deltas(admin.address, tc.address)
    tc.install_job(admin)
    chunks = -(-len(JOB) // CODE_CHUNK)
    assert d() == {admin.address: -mbr - 2 * chunks * MIN_FEE, tc.address: mbr}
    assert _code(market, tc) == JOB
    assert hashlib.sha256(_code(market, tc)).digest() == hashlib.sha256(JOB).digest()


def test_fail_job_code_open(market: Market) -> None:
    """Once the code hashes right it is frozen: the admin cannot swap the Job of future
    awards (not even by rewriting a byte with its own value)."""
    tc = market.tc
    with fails("job_code_open"):
        _install_raw(market, tc, market.admin, 0, JOB[:16], 0)
    assert _code(market, tc) == JOB


@FRESH_TEMPLATE
def test_fail_chunk_range(market: Market) -> None:
    (admin,) = market.accounts(1)
    tc = _bare_template(market, admin)
    with fails("chunk_range"):
        _install_raw(market, tc, admin, len(JOB) - 3, b"\x00" * 4, box_mbr(JOB_CODE_BOX, len(JOB)))


@FRESH_TEMPLATE
def test_fail_install_admin_only(market: Market) -> None:
    """A stranger cannot write the code box of a fresh Template (it could only make its
    awards fail, but the box is the admin's)."""
    admin, mallory = market.accounts(2)
    tc = _bare_template(market, admin)
    with fails("admin_only"):
        _install_raw(market, tc, mallory, 0, JOB[:100], box_mbr(JOB_CODE_BOX, len(JOB)))


@FRESH_TEMPLATE
def test_fail_job_code_hash(market: Market) -> None:
    """A Template whose code box is missing or incomplete (or anything but the committed Job)
    creates no Job: award refuses it, the winner's collateral stays in the Template."""
    admin, client, robot = market.accounts(3)
    tc = _bare_template(market, admin)
    # half the program only: anything but the committed code is refused
    _install_raw(market, tc, admin, 0, JOB[:CODE_CHUNK], box_mbr(JOB_CODE_BOX, len(JOB)))
    saved = market.tc
    market.tc = tc
    try:
        job = market.request(client)
        tc.bid(robot, job.job_id, 5_000_000)
        market.past_bid_deadline()
        with fails("job_code_hash"):
            tc.award(client, job.job_id)
        assert tc.job(job.job_id).status == 0 and tc.job(job.job_id).job_app == 0
    finally:
        market.tc = saved


def test_template_size_with_code_box() -> None:
    """Measured: the Template no longer embeds the Job (4 pages would not hold it)."""
    t, j = program("MobTemplate"), program("MobJob")
    assert len(t.approval) + len(t.clear) <= 4 * 2048
    assert len(j.approval) <= 4096  # one stack value: the inner create's ApprovalProgram
    assert JOB not in t.approval
    assert hashlib.sha256(JOB).digest() in t.approval
    assert re.search(rb"\x63", t.approval)  # the code box name "c" is a constant
