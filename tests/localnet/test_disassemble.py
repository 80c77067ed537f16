"""The disassembler's opcode map checked against the real go-algorand assembler in the evaluator
binary: every opcode's byte, size, immediates and first version, every field name's index, and
the round trip (assemble(disassemble(p)) == p) on the project's contracts and on generated
programs. Hostile bytes get algod's 400, never a crash."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from algosdk.encoding import encode_address
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mob.localnet.disassemble import (
    BYTECBLOCK,
    BYTES,
    BYTESS,
    FIELDS,
    I8,
    INTCBLOCK,
    LABEL,
    LABELS,
    MAX_VERSION,
    OPS,
    U8,
    VARUINT,
    VARUINTS,
    OpSpec,
    disassemble,
)
from mob.localnet.errors import BadRequestError
from mob.localnet.evaluator import Evaluator

ROOT = Path(__file__).resolve().parents[2]
# Constants the sample lines may refer to (`intc 5`, `bytec 5`).
BLOCKS = "intcblock 5 6 7 8 9 10\nbytecblock 0x01 0x02 0x03 0x04 0x05 0x06"


@pytest.fixture(scope="module")
def asm(tmp_path_factory: pytest.TempPathFactory) -> Evaluator:
    return Evaluator(tmp_path_factory.mktemp("asm"))


def assemble(ev: Evaluator, text: str) -> bytes:
    return ev.compile(text.encode())[0]


# opcodes whose txn field must be an array field
ARRAY_OPS = {"txna", "gtxna", "gtxnsa", "itxna", "gitxna", "txnas", "gtxnas", "gtxnsas", "itxnas"}
ARRAY_OPS |= {"gitxnas"}


def sample(spec: OpSpec, field: int = -1) -> str:
    """A TEAL line for `spec` with immediates the assembler keeps as written."""
    args: list[str] = []
    for kind in spec.immediates:
        if kind == U8:
            args.append("5" if spec.name in ("intc", "bytec", "arg") else "3")
        elif kind == I8:
            args.append("-2")
        elif kind == VARUINT:
            args.append("300")
        elif kind == BYTES:
            args.append("0x68690a")
        elif kind in (LABEL, LABELS):
            args.append("l l" if kind == LABELS else "l")
        elif kind in (INTCBLOCK, VARUINTS):
            args.append("1 200 70000")
        elif kind in (BYTECBLOCK, BYTESS):
            args.append("0x 0xff 0x6869")
        elif kind == "txn" and spec.name in ARRAY_OPS:
            args.append("ApplicationArgs")
        elif kind == "txn" and spec.name == "itxn_field":
            args.append("Note" if field else "Sender")
        else:
            args.append(FIELDS[kind][field])
    return " ".join([spec.name, *args])


def _labelled(lines: list[str]) -> list[str]:
    """Each line behind its own label `l<i>`: the assembler knows no stack types after a label
    reached only by a jump, so every opcode type-checks, and `l` in a line names its own."""
    out = []
    for i, line in enumerate(lines):
        out += [f"b l{i}", f"l{i}:", line.replace(" l", f" l{i}")]
    return out


def _errors(ev: Evaluator, text: str) -> str:
    proc = ev._run("compile", "-", stdin=text.encode())  # every error, not algod's first 10
    return "" if proc.returncode == 0 else (proc.stdout + proc.stderr).decode()


def test_every_opcode_matches_the_assembler(asm: Evaluator) -> None:
    # One program holding every opcode: a wrong byte in the map would disassemble as another
    # opcode (or none), a wrong immediate layout would shift everything after it.
    # the constant blocks last: a second intcblock/bytecblock replaces the header's constants
    specs = sorted(OPS.values(), key=lambda s: s.name in ("intcblock", "bytecblock"))
    lines = [sample(spec) for spec in specs]
    program = assemble(
        asm, "\n".join([f"#pragma version {MAX_VERSION}", BLOCKS, *_labelled(lines)])
    )
    text = disassemble(program)
    got = [ln.split(" //")[0] for ln in text.splitlines()[3:]]  # after pragma and both blocks
    # labels are numbered by first reference: label<i+1> is the one before opcode i
    want = []
    for i, line in enumerate(lines):
        want += [f"b label{i + 1}", f"label{i + 1}:", line.replace(" l", f" label{i + 1}")]
    assert got == want
    assert assemble(asm, text) == program


def test_first_versions_match_the_assembler(asm: Evaluator) -> None:
    by_version: dict[int, list[OpSpec]] = {}
    for spec in OPS.values():
        by_version.setdefault(spec.version, []).append(spec)
    for version, specs in sorted(by_version.items()):
        lines = []
        for spec in specs:
            line = sample(spec, field=0)  # field 0 of every list is as old as its opcode
            if LABEL in spec.immediates or LABELS in spec.immediates:
                line = line.replace(" l", " m") + "\nm:"  # v1-3 branch forward only
            lines.append(line)
        # at its own version no opcode is refused as too new (v1 has no unconditional branch,
        # so stack errors may remain there); one version earlier every one of them is
        body = "\n".join(["int 1", "bnz l", "l:", *lines])
        assert "was introduced in" not in _errors(asm, f"#pragma version {version}\n{body}")
        if version > 1:
            errors = _errors(asm, f"#pragma version {version - 1}\n{body}")
            for spec in specs:
                # ("gtxns opcode with 1 immediate was introduced in v3": gtxn is older)
                assert re.search(
                    rf"\b{re.escape(spec.name)} opcode.* was introduced in v{version}", errors
                ), spec.name


ARRAY_TXN_FIELDS = {
    "ApplicationArgs", "Accounts", "Assets", "Applications", "Logs", "ApprovalProgramPages",
    "ClearStateProgramPages",
}  # fmt: skip
FIELD_OPS = {
    "txn": "txn", "global": "global", "asset_holding": "asset_holding_get",
    "asset_params": "asset_params_get", "app_params": "app_params_get",
    "acct_params": "acct_params_get", "ecdsa": "ecdsa_verify", "base64": "base64_decode",
    "json_ref": "json_ref", "vrf": "vrf_verify", "block": "block",
}  # fmt: skip


def test_field_indexes_match_the_assembler(asm: Evaluator) -> None:
    # Every field name through the real assembler, in list order: the disassembly names them
    # back from our lists, so one index out of place shows as another name.
    lines = []
    for kind, names in FIELDS.items():
        for name in names:
            lines.append(
                f"txna {name} 0" if name in ARRAY_TXN_FIELDS else f"{FIELD_OPS[kind]} {name}"
            )
    program = assemble(asm, "\n".join([f"#pragma version {MAX_VERSION}", *_labelled(lines)]))
    got = disassemble(program).splitlines()[3::3]
    assert got == lines
    # and the index after each list is no field
    for kind, names in FIELDS.items():
        op = next(s.code for s in OPS.values() if s.name == FIELD_OPS[kind])
        with pytest.raises(BadRequestError, match="invalid immediate"):
            disassemble(bytes([MAX_VERSION, op, len(names)]))


def test_the_contracts_round_trip(asm: Evaluator) -> None:
    sources = sorted((ROOT / "contracts").rglob("*.teal"))
    assert len(sources) >= 4
    for path in sources:
        program = assemble(asm, path.read_text())
        assert assemble(asm, disassemble(program)) == program, path.name


def test_algod_text_conventions(asm: Evaluator) -> None:
    addr = bytes(range(32))
    program = assemble(
        asm,
        '#pragma version 8\nint 7\nint 7\nint 9\nint 9\nbyte "hi"\nbyte "hi"\n'
        f'pushbytes 0x{addr.hex()}\npushbytes "q\\""\npushbytes 0x00\npopn 4\n'
        "back:\nint 1\nbnz fwd\nb back\nfwd:\nint 1\nreturn\n",
    )
    assert disassemble(program) == (
        "#pragma version 8\n"
        "intcblock 7 9 1\n"
        "bytecblock 0x6869\n"
        "intc_0 // 7\nintc_0 // 7\nintc_1 // 9\nintc_1 // 9\n"
        'bytec_0 // "hi"\nbytec_0 // "hi"\n'
        f"pushbytes 0x{addr.hex()} // addr {encode_address(addr)}\n"
        'pushbytes 0x7122 // "q\\""\n'
        "pushbytes 0x00 // 0x00\n"
        "popn 4\n"
        "label2:\nintc_2 // 1\nbnz label1\nb label2\nlabel1:\nintc_2 // 1\nreturn\n"
    )


def test_versions_and_truncation() -> None:
    assert disassemble(bytes([11, 0x08])) == "// unsupported version 11\n"
    assert disassemble(b"") == "// invalid version\n"
    assert disassemble(bytes([8])) == "#pragma version 8\n"
    with pytest.raises(BadRequestError, match="invalid opcode 99 at pc=1"):
        disassemble(bytes([8, 0x99]))  # bn256_add is version 10
    with pytest.raises(BadRequestError, match="invalid opcode ff"):
        disassemble(bytes([10, 0xFF]))
    with pytest.raises(BadRequestError, match="pushbytes opcode end"):
        disassemble(bytes([8, 0x80, 0x05, 0x01]))
    with pytest.raises(BadRequestError, match="varuint"):
        disassemble(bytes([8, 0x81]) + b"\xff" * 11)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=64))
def test_hostile_bytes_get_a_400_or_text(data: bytes) -> None:
    try:
        text = disassemble(data)
    except BadRequestError:
        return
    assert text.endswith("\n")


_ROUND_TRIP_OPS = [s for s in OPS.values() if s.name not in ("proto", "intcblock", "bytecblock")]


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.sampled_from(_ROUND_TRIP_OPS), min_size=1, max_size=12))
def test_generated_programs_round_trip(asm: Evaluator, ops: list[OpSpec]) -> None:
    lines = [f"#pragma version {MAX_VERSION}", BLOCKS, *_labelled([sample(s) for s in ops])]
    program = assemble(asm, "\n".join(lines) + "\n")
    assert assemble(asm, disassemble(program)) == program
