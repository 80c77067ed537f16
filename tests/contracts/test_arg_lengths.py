"""Issue 12, finding 1 (critical): the ABI router does not check the encoded length of static
arguments, so `request_job` stored a `byte[32]` spec hash of any length and a longer one
overwrote every later field of the job box (best bidder, collateral, status, job app...).

Every application argument of every method of both apps now has a size rule `<arg>_len`
(`mob.contracts.programs.pyteal_lib.sized`). These tests send hand-built `ApplicationCallTxn`s with raw
`app_args` bytes - the typed clients cannot encode a wrong length - and read the refusing rule
from the source map of the program that was called. The cases are the arguments of the
committed ARC-4 specs (`mob.contracts.tools.arg_audit`), so a new argument is attacked automatically;
`test_rule_coverage` counts the `<arg>_len` rules as covered by `test_fail_arg_len`."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest
from algosdk import abi, transaction
from algosdk.error import AlgodHTTPError
from typer.testing import CliRunner

from mob.contracts.clients.client_base import BUILD_DIR, Signer, program, suggested
from mob.contracts.clients.nft import cell_unit_name
from mob.contracts.constants import (
    EXCLUDED_SLOTS,
    JOB_BOX,
    Status,
    job_box_name,
    pioneer_box_name,
    rep_box_name,
)
from mob.contracts.tools.arg_audit import ArgCheck, audit, audit_app, static_size
from tests.contracts.conftest import BID_WINDOW, EXEC_WINDOW, REVIEW, Job, Market, fresh_cell

CASES: list[ArgCheck] = [c for c in audit() if c.app_arg_index is not None]


def _id(c: ArgCheck) -> str:
    return f"{c.app}.{c.method}.{c.arg}"


def good_encoding(abi_type: str) -> bytes:
    """A well-formed encoding of `abi_type` (value irrelevant: the size rules come first)."""
    size = static_size(abi_type)
    if size is None:  # string / byte[]: uint16 length prefix + bytes
        return b"\x00\x01x"
    if abi_type in ("account", "asset", "application"):
        return b"\x00"
    return b"\x01".rjust(size, b"\x00")


def bad_encodings(abi_type: str) -> list[bytes]:
    """Encodings of the wrong size that reach the method body (a uint64 longer than 8 bytes
    is already refused, unnamed, by `btoi`; see test_uint64_too_long_refused_by_btoi)."""
    size = static_size(abi_type)
    if size is None:
        return [b"\x00\x02x", b"\x00\x00x"]  # prefix says 2 (or 0) bytes, 1 follows
    if abi_type in ("account", "asset", "application"):
        return [b"\x00\x00"]
    if abi_type.startswith("uint"):
        return [b"\x01", b"\x00" * (size - 1)]
    return [b"\x01" * (size + 1), b"\x01" * (size - 1), b"\x01" * (size + 64)]


class Sent(Exception):
    """The group was accepted (a size rule did not fire)."""


def rule_of(app: str, exc: AlgodHTTPError) -> str | None:
    """The rule at the failing pc of the program `app` (the one that was called)."""
    m = re.findall(r"pc=(\d+)", str(exc))
    if not m:
        return None
    rule, _line = program(app).rule_at(int(m[0]))
    return rule


@pytest.fixture(scope="module")
def who(market: Market) -> Signer:
    return market.accounts(1)[0]


@pytest.fixture(scope="module")
def own_asset(market: Market, who: Signer) -> int:
    """An asset `who` holds, for dummy axfer arguments (0-amount self transfers)."""
    return market.mint(who, fresh_cell())


@pytest.fixture(scope="module")
def job_app(market: Market) -> int:
    job = market.awarded_job(exec_window=10 * 86_400)
    assert job.app is not None
    return job.app.app_id


def send_raw(
    market: Market,
    who: Signer,
    c: ArgCheck,
    args: list[bytes],
    own_asset: int,
    job_app: int,
) -> None:
    """[one dummy txn per transaction argument (router type checks pass), the app call with
    raw `args`] - the method's own selector first."""
    spec = program(c.app).contract
    method = next(m for m in spec.methods if m.name == c.method)
    sp = suggested(market.algod)
    txns: list[transaction.Transaction] = []
    for a in method.args:
        if str(a.type) == "pay":
            txns.append(transaction.PaymentTxn(who.address, sp, who.address, 0))
        elif str(a.type) == "axfer":
            txns.append(transaction.AssetTransferTxn(who.address, sp, who.address, 0, own_asset))
    app_args = [method.get_selector(), *args]
    if c.method == "create":
        prog = program(c.app)
        uints, byts = prog.global_schema
        call = transaction.ApplicationCallTxn(
            who.address,
            sp,
            0,
            transaction.OnComplete.NoOpOC,
            approval_program=prog.approval,
            clear_program=prog.clear,
            global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
            local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
            extra_pages=prog.extra_pages,
            app_args=app_args,
        )
    else:
        app_id = market.tc.app_id if c.app == "MobTemplate" else job_app
        call = transaction.ApplicationCallTxn(
            who.address, sp, app_id, transaction.OnComplete.NoOpOC, app_args=app_args
        )
    txns.append(call)
    if len(txns) > 1:
        transaction.assign_group_id(txns)
    signed = [t.sign(who.private_key) for t in txns]  # type: ignore[no-untyped-call]
    txid = market.algod.send_transactions(signed)
    transaction.wait_for_confirmation(market.algod, txid, 4)
    raise Sent(txid)


def raw_args(c: ArgCheck, replace: bytes | None = None) -> list[bytes]:
    out = []
    for other in CASES:
        if (other.app, other.method) == (c.app, c.method):
            enc = good_encoding(other.type)
            out.append(replace if (other.arg == c.arg and replace is not None) else enc)
    return out


@pytest.mark.parametrize("c", CASES, ids=_id)
def test_fail_arg_len(  # type: ignore[no-untyped-def]
    market: Market, who: Signer, own_asset: int, job_app: int, c: ArgCheck
) -> None:
    """Each application argument of each method, encoded one byte short, one byte (or 64
    bytes) long, or with a lying length prefix: refused by `<arg>_len` in the called app."""
    for bad in bad_encodings(c.type):
        with pytest.raises(AlgodHTTPError) as info:
            send_raw(market, who, c, raw_args(c, bad), own_asset, job_app)
        assert rule_of(c.app, info.value) == f"{c.arg}_len", (bad, str(info.value))


@pytest.mark.parametrize(
    "c", [c for c in CASES if c.method in ("set_admin", "set_params", "confirm", "reject")], ids=_id
)
def test_pass_arg_len_exact_sizes_reach_the_body(  # type: ignore[no-untyped-def]
    market: Market, who: Signer, own_asset: int, job_app: int, c: ArgCheck
) -> None:
    """The same raw groups with every argument of its exact size pass every size rule and
    are refused later, by the method's own first rule (not the admin / not the client)."""
    with pytest.raises(AlgodHTTPError) as info:
        send_raw(market, who, c, raw_args(c), own_asset, job_app)
    rule = rule_of(c.app, info.value)
    assert rule is not None and not rule.endswith("_len"), rule


def test_uint64_too_long_refused_by_btoi(market: Market, who: Signer, own_asset: int) -> None:
    """A 9-byte uint64 never reaches the body: the router's `btoi` panics (unnamed)."""
    c = next(x for x in CASES if (x.app, x.method, x.arg) == ("MobTemplate", "cancel", "job_id"))
    with pytest.raises(AlgodHTTPError, match="btoi arg too long"):
        send_raw(market, who, c, [b"\x01" * 9], own_asset, 0)


# -- the audit's attack: a 32 + 168-byte spec hash forging the rest of the job box ------------


def _request_args(market: Market, who: Signer, cell: int, spec_hash: bytes) -> list[bytes]:
    now = market.now()
    u64 = abi.UintType(64)
    cid = abi.StringType().encode("QmSpec" + "x" * 40)
    return [
        u64.encode(0),
        u64.encode(cell),
        spec_hash,
        cid,
        cell_unit_name(cell).encode().ljust(8, b"\x00"),
        u64.encode(10_000_000),
        u64.encode(500_000),
        u64.encode(now + BID_WINDOW),
        u64.encode(now + BID_WINDOW + EXEC_WINDOW),
        u64.encode(REVIEW),
        u64.encode(market.tc.params_version()),
        bytes(32 * EXCLUDED_SLOTS),
        bytes(32),  # invited: none
    ]


def _raw_request(market: Market, who: Signer, cell: int, spec_hash: bytes, pay: int) -> str:
    tc = market.tc
    method = tc.prog.method("request_job")
    sp = suggested(market.algod)
    first = tc.job_counter() + 1
    boxes = [
        transaction.BoxReference(0, job_box_name(first)),
        transaction.BoxReference(0, rep_box_name(who.address)),
        transaction.BoxReference(0, pioneer_box_name(cell, 0)),
    ]
    txns = [
        transaction.PaymentTxn(who.address, sp, tc.address, pay),
        transaction.ApplicationCallTxn(
            who.address,
            sp,
            tc.app_id,
            transaction.OnComplete.NoOpOC,
            app_args=[method.get_selector(), *_request_args(market, who, cell, spec_hash)],
            boxes=[(b.app_index, b.name) for b in boxes],
        ),
    ]
    transaction.assign_group_id(txns)
    txid = market.algod.send_transactions([t.sign(who.private_key) for t in txns])  # type: ignore[no-untyped-call]
    transaction.wait_for_confirmation(market.algod, txid, 4)
    return str(txid)


def test_fail_spec_hash_len(market: Market, who: Signer) -> None:
    """The audit's cash-out: a spec hash whose tail writes the attacker as best bidder with a
    best collateral of the Template's whole balance, bid_count 1, status AWARDED and an
    attacker's job app. Refused by `spec_hash_len`; no job id is taken."""
    tc = market.tc
    f = JOB_BOX.fields
    forged = bytearray(JOB_BOX.fixed_size - f["spec_hash"].offset)
    rel = f["spec_hash"].offset

    def put(name: str, value: bytes) -> None:
        forged[f[name].offset - rel : f[name].offset - rel + len(value)] = value

    put("spec_hash", hashlib.sha256(b"spec").digest())
    from algosdk.encoding import decode_address

    put("best_bidder", decode_address(who.address))
    put("best_collateral", market.balance(tc.address).to_bytes(8, "big"))
    put("bid_count", (1).to_bytes(8, "big"))
    put("status", int(Status.AWARDED).to_bytes(8, "big"))
    put("job_app", (999_999).to_bytes(8, "big"))
    counter = tc.job_counter()
    cell = fresh_cell()
    with pytest.raises(AlgodHTTPError) as info:
        _raw_request(market, who, cell, bytes(forged), 1_000_000)
    assert rule_of("MobTemplate", info.value) == "spec_hash_len"
    assert tc.job_counter() == counter and not tc.job_exists(counter + 1)


def test_pass_request_job_raw_exact_sizes(market: Market, who: Signer, deltas) -> None:  # type: ignore[no-untyped-def]
    """The same raw group with a 32-byte hash: the job box is exactly the fixed layout + CID,
    each field where the layout says, best bidder zero, status OPEN; the payment is the
    measured MBR (nothing credited)."""
    tc = market.tc
    cell = fresh_cell()
    h = hashlib.sha256(b"honest").digest()
    job_id = tc.job_counter() + 1
    from mob.contracts.clients.template_client import JobRequest

    req = JobRequest(
        kind=0,
        cell=cell,
        spec_hash=h,
        spec_cid="QmSpec" + "x" * 40,
        reserve=10_000_000,
        min_price=500_000,
        bid_deadline=market.now() + BID_WINDOW,
        exec_deadline=market.now() + BID_WINDOW + EXEC_WINDOW,
        review_window=REVIEW,
    )
    mbr = tc.request_mbr(who.address, req, job_id)
    d = deltas(who.address, tc.address)
    _raw_request(market, who, cell, h, mbr)
    raw = market.algod.application_box_by_name(tc.app_id, job_box_name(job_id))
    import base64

    value = base64.b64decode(raw["value"])  # type: ignore[index, call-overload]
    assert len(value) == JOB_BOX.fixed_size + len(req.spec_cid)
    info = tc.job(job_id)
    assert (info.spec_hash, info.cell, info.reserve, info.min_price) == (
        h,
        cell,
        10_000_000,
        500_000,
    )
    assert info.best_bidder is None and info.bid_count == 0 and info.status == Status.OPEN
    assert info.job_app == 0 and info.spec_cid == req.spec_cid
    rep = tc.reputation(who.address)
    assert rep is not None and rep.refundable == 0
    assert d() == {who.address: -mbr - 2_000, tc.address: mbr}


# -- mob contracts audit ---------------------------------------------------------------------


def test_audit_cli_no_unchecked_argument() -> None:
    """The CI gate: every argument of both apps has its size rule in the committed TEAL."""
    from mob.scripts.cli import app

    res = CliRunner().invoke(app, ["contracts", "audit", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["ok"] and out["unchecked"] == []
    names = {(a["app"], a["method"], a["arg"]) for a in out["arguments"]}
    assert ("MobTemplate", "request_job", "spec_hash") in names
    assert ("MobJob", "create", "unit_name") in names
    by = {(a["app"], a["method"], a["arg"]): a for a in out["arguments"]}
    assert by[("MobTemplate", "request_job", "spec_hash")]["size_rule"] == "spec_hash_len"
    assert by[("MobTemplate", "request_job", "spec_hash")]["expected_size"] == "32"
    assert "min_price_range" in by[("MobTemplate", "request_job", "min_price")]["range_rules"]
    assert by[("MobTemplate", "bid", "collateral")]["size_rule"].startswith("router")
    # every method of both ARC-4 specs is listed, argument by argument
    for app_name in ("MobTemplate", "MobJob"):
        spec = json.loads((BUILD_DIR / app_name / "contract.json").read_text())
        for m in spec["methods"]:
            for a in m["args"]:
                assert (app_name, m["name"], a["name"]) in names


def _broken_build(tmp_path: Path, edit: tuple[str, str]) -> Path:
    d = tmp_path / "build"
    shutil.copytree(BUILD_DIR, d)
    teal = d / "MobTemplate" / "approval.teal"
    src = teal.read_text()
    assert edit[0] in src
    teal.write_text(src.replace(edit[0], edit[1], 1))
    return d


@pytest.mark.parametrize(
    "edit",
    [
        ("// spec_hash_len\n", "// spec_hash_set\n"),  # the rule is gone
        # the rule reads the wrong argument (unit_name's index instead of spec_hash's)
        ("txna ApplicationArgs 3\nlen\nintc_3 // 32", "txna ApplicationArgs 5\nlen\nintc_3 // 32"),
        # the rule compares with the wrong size
        ("txna ApplicationArgs 3\nlen\nintc_3 // 32", "txna ApplicationArgs 3\nlen\npushint 33"),
    ],
    ids=["missing", "wrong-index", "wrong-size"],
)
def test_audit_fails_when_a_check_is_missing(tmp_path: Path, edit: tuple[str, str]) -> None:
    from mob.scripts.cli import app

    d = _broken_build(tmp_path, edit)
    checks = audit_app("MobTemplate", d)
    bad = [c for c in checks if not c.checked]
    assert [(c.method, c.arg) for c in bad] == [("request_job", "spec_hash")]
    res = CliRunner().invoke(app, ["contracts", "audit", "--json", "--build-dir", str(d)])
    assert res.exit_code == 1
    assert json.loads(res.stdout)["unchecked"] == ["MobTemplate.request_job.spec_hash"]


def test_every_job_field_written_at_a_fixed_size() -> None:
    """Box writes use fixed sizes: the job box value is the concatenation of the layout's
    fields, each from an argument whose size rule is asserted, or a fixed-size value."""
    sized_args = {c.arg for c in CASES if c.app == "MobTemplate" and c.method == "request_job"}
    for name in ("kind", "cell", "spec_hash", "reserve", "min_price", "bid_deadline"):
        assert name in sized_args and name in JOB_BOX.fields
    assert JOB_BOX.size("spec_hash") == 32 and JOB_BOX.size("unit_name") == 8


def test_job_is_a_job_only_through_the_template(market: Market, job_app: int) -> None:
    """Finding 5: any app can create an app with the Job's bytecode, so off-chain code
    identifies a Job by the app id the Template recorded in its job box (`JobClient.of_job`),
    never by bytecode; an unrecorded job id has no Job."""
    from mob.contracts.clients.job_client import JobClient
    from mob.contracts.errors import NotFoundError

    st = JobClient(market.algod, job_app).state()
    jc = JobClient.of_job(market.tc, st.job_id)
    assert jc.app_id == job_app
    open_job: Job = market.open_job([])
    with pytest.raises(NotFoundError):
        JobClient.of_job(market.tc, open_job.job_id)


def test_follower_learns_jobs_only_from_the_template() -> None:
    """Finding 5, the event follower: a `JobAwarded` logged by any other app (a look-alike
    Job, an attacker's app) does not make it follow that app; the Template's own does."""
    from algosdk.encoding import decode_address

    from mob.contracts.events import selector
    from mob.robot_client.chain.follower import EventFollower

    template, forged_app, real_job = 5001, 6001, 7001

    def awarded(job_app: int) -> bytes:
        addr = decode_address("AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAY5HFKQ")
        return (
            selector("JobAwarded")
            + (1).to_bytes(8, "big")
            + job_app.to_bytes(8, "big")
            + addr
            + (5).to_bytes(8, "big")
            + (1).to_bytes(8, "big")
        )

    f = EventFollower(None, template, next_round=1)  # type: ignore[arg-type]
    out: list[dict[str, object]] = []
    f._walk(
        {"txn": {"type": "appl", "apid": forged_app}, "dt": {"lg": [awarded(9)]}}, 1, out, False
    )
    f.apps.add(forged_app)  # even an app the follower already watches cannot name a Job
    f._walk(
        {"txn": {"type": "appl", "apid": forged_app}, "dt": {"lg": [awarded(9)]}}, 1, out, False
    )
    assert 9 not in f.apps
    f._walk(
        {"txn": {"type": "appl", "apid": template}, "dt": {"lg": [awarded(real_job)]}},
        2,
        out,
        False,
    )
    assert real_job in f.apps


# -- finding 5 on chain: a foreign app creates an app with the Job's bytecode ------------------

FORGER = """#pragma version 8
txn ApplicationID
bz ok
txn NumAppArgs
int {n_app_args}
==
bnz create
byte "p"
int {size}
box_create
pop
byte "p"
txna ApplicationArgs 0
btoi
txna ApplicationArgs 1
box_replace
b ok
create:
itxn_begin
int appl
itxn_field TypeEnum
byte "p"
int 0
int {size}
box_extract
itxn_field ApprovalProgram
byte 0x{clear}
itxn_field ClearStateProgram
int {uints}
itxn_field GlobalNumUint
int {byts}
itxn_field GlobalNumByteSlice
int {extra}
itxn_field ExtraProgramPages
{args}
int 0
itxn_field Fee
itxn_submit
ok:
int 1
return
"""


def test_foreign_app_creates_a_job_lookalike(market: Market, job_app: int) -> None:
    """Finding 5 reproduced: an attacker's app writes the Job program into its own box and
    inner-creates an app from it - same bytecode as a real Job, `template` = the attacker.
    Bytecode identification (`program_of_app`) is fooled; `JobClient.of_job` (the Template's
    job box) is not, and the Template refuses the look-alike's report (`report_by_job`)."""
    from algosdk.logic import get_application_address

    from mob.contracts.clients.client_base import program_of_app
    from mob.contracts.clients.job_client import JobClient
    from mob.contracts.constants import Status
    from mob.contracts.tools.build import assemble
    from tests.contracts.helpers import fails

    job = program("MobJob")
    uints, byts = job.global_schema
    n_args = len(job.method("create").args)  # forwarded as they come, with the selector
    args = "\n".join(
        f"txna ApplicationArgs {i}\nitxn_field ApplicationArgs" for i in range(1, n_args + 2)
    )
    teal = FORGER.format(
        size=len(job.approval),
        clear=job.clear.hex(),
        uints=uints,
        byts=byts,
        extra=job.extra_pages,
        args=args,
        n_app_args=n_args + 2,  # our tag, the selector and the Job's arguments
    )
    forger_prog = assemble(teal).program
    clear = assemble("#pragma version 8\nint 1\n").program
    (mallory,) = market.accounts(1, 20_000_000)
    sp = suggested(market.algod)

    def send(*txns: transaction.Transaction) -> dict[str, object]:
        if len(txns) > 1:
            transaction.assign_group_id(list(txns))
        txid = market.algod.send_transactions([t.sign(mallory.private_key) for t in txns])  # type: ignore[no-untyped-call]
        return transaction.wait_for_confirmation(market.algod, txid, 4)  # type: ignore[no-any-return]

    created = send(
        transaction.ApplicationCreateTxn(
            mallory.address,
            sp,
            transaction.OnComplete.NoOpOC,
            forger_prog,
            clear,
            transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
            transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        )
    )
    forger = int(created["application-index"])  # type: ignore[call-overload]
    send(transaction.PaymentTxn(mallory.address, sp, get_application_address(forger), 5_000_000))
    refs = [(0, b"p"), (0, b""), (0, b""), (0, b"")]
    for off in range(0, len(job.approval), 1_500):
        send(
            transaction.ApplicationCallTxn(
                mallory.address,
                sp,
                forger,
                transaction.OnComplete.NoOpOC,
                app_args=[off.to_bytes(8, "big"), job.approval[off : off + 1_500]],
                boxes=refs,
            )
        )
    real = JobClient(market.algod, job_app).state()
    from algosdk.encoding import decode_address

    u64 = abi.UintType(64)
    create_args = [
        job.method("create").get_selector(),
        u64.encode(real.job_id),  # the id of a real job of the market
        decode_address(mallory.address),
        decode_address(mallory.address),
        decode_address(mallory.address),
        u64.encode(1),
        u64.encode(0),
        bytes(32),
        u64.encode(real.cell),
        u64.encode(real.kind),
        u64.encode(2**63),  # exec (funding) deadline
        u64.encode(60),  # execution window
        u64.encode(60),  # review window
        bytes(8),
    ]
    sp_inner = suggested(market.algod, 1)
    res = send(
        transaction.ApplicationCallTxn(
            mallory.address,
            sp_inner,
            forger,
            transaction.OnComplete.NoOpOC,
            app_args=[b"x", *create_args],
            boxes=refs,
        )
    )
    fake = int(res["inner-txns"][0]["application-index"])  # type: ignore[index, call-overload]
    fake_prog = program_of_app(market.algod, fake)
    assert fake_prog is not None and fake_prog.name == "MobJob"  # the bytecode is the Job's
    look = JobClient(market.algod, fake).state()
    assert look.template == forger and look.job_id == real.job_id
    assert JobClient.of_job(market.tc, real.job_id).app_id == job_app != fake
    assert market.tc.job(real.job_id).job_app == job_app
    assert real.status == Status.AWARDED
    with fails("report_by_job"):  # the Template never takes a report from it
        market.tc.call(
            mallory,
            "report",
            [real.job_id, int(Status.SETTLED), 5, 0],
            boxes=[job_box_name(real.job_id)],
        )
