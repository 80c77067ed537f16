"""Template.install_job: the Job program written into box `c` by the admin, frozen once it
hashes to the committed Job.

The Job program lives in the Template's box `c` (the 8 KB program limit left no room to
embed it after the issue 12 rules): written once by the admin with `install_job`, frozen as
soon as it hashes to the sha256 compiled into the Template, and re-checked before every inner
create (`job_code_hash`). The code a winner's collateral is locked into is still fixed by the
Template's own approval hash. Attacks are raw algosdk groups."""

from __future__ import annotations

import base64
import hashlib
import re

from mob.contracts.clients.client_base import program
from mob.contracts.clients.template_client import CODE_CHUNK, TemplateClient
from mob.contracts.constants import JOB_CODE_BOX, box_mbr
from tests.contracts.conftest import Market
from tests.contracts.helpers import (
    FRESH_TEMPLATE,
    JOB,
    MIN_FEE,
    _bare_template,
    _install_raw,
    fails,
)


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


def test_template_size_with_code_box() -> None:
    """Measured: the Template no longer embeds the Job (4 pages would not hold it)."""
    t, j = program("MobTemplate"), program("MobJob")
    assert len(t.approval) + len(t.clear) <= 4 * 2048
    assert len(j.approval) <= 4096  # one stack value: the inner create's ApprovalProgram
    assert JOB not in t.approval
    assert hashlib.sha256(JOB).digest() in t.approval
    assert re.search(rb"\x63", t.approval)  # the code box name "c" is a constant
