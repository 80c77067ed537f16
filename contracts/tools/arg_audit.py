"""ABI argument audit (`mob contracts audit`): every method argument of both apps, its
declared ARC-4 type and the on-chain check that enforces its encoded size, read back from the
committed build - never from a hand-kept list.

The ABI router of PyTeal/Beaker checks the *type* of transaction arguments (`gtxns TypeEnum`)
but not the encoded length of static arguments: a `byte[32]` of 64 bytes reaches the method
body as is (issue 12, finding 1). The contracts therefore assert every application argument's
size in the method body (`mob.contracts.programs.pyteal_lib.sized`, rule `<arg>_len`). This audit finds,
for each argument declared in `contract.json` (ARC-4):

* the method's subroutine in `approval.teal` (router: selector comment -> `bnz` label ->
  `callsub <caster>` -> the caster's `callsub <method>`);
* for an application argument: an `assert` named `<arg>_len` in that subroutine whose statement
  reads `txna ApplicationArgs <i>` (i = its position among the application arguments) and
  compares the length with the static size of the type (`len`, the size constant) or, for a
  dynamic `string` / `byte[]`, with its uint16 prefix + 2 (`extract_uint16`);
* for a transaction argument: the router's type assert in the caster (`gtxns TypeEnum`);
* the range rules: the other named asserts of the method whose statement reads the argument
  (`frame_dig` of its parameter slot) - what bounds its value, for the reader.

An argument with no size check is `unchecked`; `mob contracts audit` exits 1 when there is one.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mob.contracts.tools.build import BUILD_DIR

APPS = ("MobTemplate", "MobJob")
TXN_TYPES = {"txn", "pay", "keyreg", "acfg", "axfer", "afrz", "appl"}
REF_TYPES = {"account", "asset", "application"}
STATIC_SIZE = re.compile(r"^(?:byte\[(\d+)\]|uint(\d+)|address|bool)$")


@dataclass
class ArgCheck:
    app: str
    method: str
    arg: str
    type: str
    app_arg_index: int | None  # None for a transaction argument
    size_rule: str | None  # the rule enforcing its encoded size (or the router's type check)
    expected_size: str  # "8", "32", "prefix+2", "txn type"
    range_rules: list[str] = field(default_factory=list)

    @property
    def checked(self) -> bool:
        return self.size_rule is not None


def static_size(abi_type: str) -> int | None:
    """Encoded size of a static ARC-4 type used here (None: dynamic or a transaction)."""
    if abi_type in REF_TYPES:
        return 1
    if abi_type == "address":
        return 32
    if abi_type == "bool":
        return 1
    m = STATIC_SIZE.match(abi_type)
    if m and m.group(1):
        return int(m.group(1))
    if m and m.group(2):
        return int(m.group(2)) // 8
    return None


def _labels(lines: list[str]) -> dict[str, int]:
    return {ln[:-1]: i for i, ln in enumerate(lines) if re.fullmatch(r"[A-Za-z_]\w*:", ln)}


def _block(lines: list[str], start: int) -> list[str]:
    """Lines of the subroutine / block starting at label line `start`, up to the next label
    that is not one of its own (`<label>_l<N>`)."""
    name = lines[start][:-1]
    out: list[str] = []
    for ln in lines[start + 1 :]:
        if re.fullmatch(r"[A-Za-z_]\w*:", ln) and not ln.startswith(name + "_l"):
            break
        out.append(ln)
    return out


def _statements(body: list[str]) -> list[tuple[str, list[str]]]:
    """(rule, lines of the statement) for each named `assert` (comment line just above it);
    a statement runs from the previous assert (or any label/branch) to this one."""
    out: list[tuple[str, list[str]]] = []
    cur: list[str] = []
    for i, ln in enumerate(body):
        s = ln.strip()
        if s.startswith("assert"):
            m = re.fullmatch(r"//\s*(\S+)", body[i - 1].strip()) if i else None
            if m:
                out.append((m.group(1), cur))
            cur = []
        elif s.startswith(("b ", "bz ", "bnz ", "retsub", "callsub")) or s.endswith(":"):
            cur = [] if not s.startswith("callsub") else [*cur, s]
        else:
            cur.append(s)
    return out


def method_subroutines(teal: str) -> dict[str, tuple[list[str], list[str]]]:
    """method signature -> (caster lines, method subroutine lines) of an approval program."""
    lines = [ln.strip() for ln in teal.splitlines()]
    labels = _labels(lines)
    out: dict[str, tuple[list[str], list[str]]] = {}
    for i, ln in enumerate(lines):
        m = re.search(r'//\s*"([a-z_]\w*\(.*\).*)"$', ln)
        if not m or not lines[i - 1].startswith("txna ApplicationArgs 0"):
            continue
        sig = m.group(1)
        target = next((x.split()[1] for x in lines[i + 1 : i + 4] if x.startswith("bnz ")), None)
        if target is None or target not in labels:
            continue
        route = _block(lines, labels[target])
        caster = next((x.split()[1] for x in route if x.startswith("callsub ")), None)
        if caster is None:
            continue
        cbody = _block(lines, labels[caster])
        calls = [x.split()[1] for x in cbody if x.startswith("callsub ")]
        if not calls:
            continue
        out[sig] = (cbody, _block(lines, labels[calls[-1]]))
    return out


def _reads_app_arg(stmt: list[str], index: int) -> bool:
    return f"txna ApplicationArgs {index}" in stmt


def _size_matches(stmt: list[str], abi_type: str) -> bool:
    if "len" not in stmt:
        return False
    size = static_size(abi_type)
    if size is None:  # dynamic: uint16 prefix + 2
        return "extract_uint16" in stmt
    consts = set()
    for s in stmt:
        m = re.fullmatch(r"(?:intc_\d+|intc \d+|pushint \d+) // (\d+)", s) or re.fullmatch(
            r"pushint (\d+)", s
        )
        if m:
            consts.add(int(m.group(1)))
    return size in consts


def audit_app(app: str, build_dir: Path = BUILD_DIR, teal: str | None = None) -> list[ArgCheck]:
    spec = json.loads((build_dir / app / "contract.json").read_text())
    teal = teal if teal is not None else (build_dir / app / "approval.teal").read_text()
    subs = method_subroutines(teal)
    out: list[ArgCheck] = []
    for method in spec["methods"]:
        args = method["args"]
        sig = f"{method['name']}({','.join(a['type'] for a in args)}){method['returns']['type']}"
        caster, body = subs.get(sig, ([], []))
        stmts = _statements(body)
        proto = next((s for s in body if s.startswith("proto ")), "proto 0 0")
        n_params = int(proto.split()[1])
        index = 0
        for pos, a in enumerate(args):
            name, typ = a["name"], a["type"]
            slot = f"frame_dig -{n_params - pos}"
            ranges = sorted({r for r, st in stmts if slot in st and not r.endswith("_len")})
            if typ in TXN_TYPES:
                ok = any("gtxns TypeEnum" in s for s in caster)
                out.append(
                    ArgCheck(
                        app,
                        method["name"],
                        name,
                        typ,
                        None,
                        "router: gtxns TypeEnum" if ok else None,
                        "txn type",
                        ranges,
                    )
                )
                continue
            index += 1
            rule = f"{name}_len"
            found = any(
                r == rule and _reads_app_arg(st, index) and _size_matches(st, typ)
                for r, st in stmts
            )
            size = static_size(typ)
            out.append(
                ArgCheck(
                    app,
                    method["name"],
                    name,
                    typ,
                    index,
                    rule if found else None,
                    str(size) if size is not None else "prefix+2",
                    ranges,
                )
            )
    return out


def audit(build_dir: Path = BUILD_DIR) -> list[ArgCheck]:
    return [c for app in APPS for c in audit_app(app, build_dir)]


def report(checks: list[ArgCheck]) -> dict[str, object]:
    unchecked = [f"{c.app}.{c.method}.{c.arg}" for c in checks if not c.checked]
    return {
        "arguments": [asdict(c) | {"checked": c.checked} for c in checks],
        "unchecked": unchecked,
        "ok": not unchecked,
    }
