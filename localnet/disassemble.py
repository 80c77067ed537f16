"""TEAL disassembler for `POST /v2/teal/disassemble`, in the text form go-algorand v3.17 prints.

The evaluator binary has no disassemble command, so the opcode map lives here. It covers every
opcode the embedded assembler knows (AVM up to version 10, whose `future` consensus adds the
`bn256_*` ops), and `tests/localnet/test_disassemble.py` checks each entry and each field name
against that real assembler, both ways. The output follows algod's conventions so tools reading
it get what they expect from a real node:

- `#pragma version N` first; `// unsupported version N` for a version above 10;
- branch targets named `label1`, `label2`... in the order they are first referenced (a second
  pass names targets that are jumped to backwards), each printed on its own line before its
  opcode;
- `intc_0 // 7` and `bytec_1 // "name"` annotate constants from the program's own blocks;
  `pushbytes 0x.. // ..` shows the bytes as a string when printable, `addr ...` when 32 long.

Assembling the text again gives the same program bytes (the property the tests hold).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from algosdk.encoding import encode_address

from mob.localnet.errors import BadRequestError

MAX_VERSION: Final = 10

# -- immediate kinds ---------------------------------------------------------------------------
U8, I8, VARUINT, BYTES, LABEL, LABELS = "u8", "i8", "varuint", "bytes", "label", "labels"
INTCBLOCK, BYTECBLOCK, VARUINTS, BYTESS = "intcblock", "bytecblock", "varuints", "bytess"


def _words(text: str) -> tuple[str, ...]:
    return tuple(text.split())


# Field immediates: one byte indexing a name list (go-algorand's order, checked by the tests).
TXN_FIELDS: Final = _words(
    "Sender Fee FirstValid FirstValidTime LastValid Note Lease Receiver Amount CloseRemainderTo "
    "VotePK SelectionPK VoteFirst VoteLast VoteKeyDilution Type TypeEnum XferAsset AssetAmount "
    "AssetSender AssetReceiver AssetCloseTo GroupIndex TxID ApplicationID OnCompletion "
    "ApplicationArgs NumAppArgs Accounts NumAccounts ApprovalProgram ClearStateProgram RekeyTo "
    "ConfigAsset ConfigAssetTotal ConfigAssetDecimals ConfigAssetDefaultFrozen "
    "ConfigAssetUnitName ConfigAssetName ConfigAssetURL ConfigAssetMetadataHash "
    "ConfigAssetManager ConfigAssetReserve ConfigAssetFreeze ConfigAssetClawback FreezeAsset "
    "FreezeAssetAccount FreezeAssetFrozen Assets NumAssets Applications NumApplications "
    "GlobalNumUint GlobalNumByteSlice LocalNumUint LocalNumByteSlice ExtraProgramPages "
    "Nonparticipation Logs NumLogs CreatedAssetID CreatedApplicationID LastLog StateProofPK "
    "ApprovalProgramPages NumApprovalProgramPages ClearStateProgramPages "
    "NumClearStateProgramPages"
)
GLOBAL_FIELDS: Final = _words(
    "MinTxnFee MinBalance MaxTxnLife ZeroAddress GroupSize LogicSigVersion Round LatestTimestamp "
    "CurrentApplicationID CreatorAddress CurrentApplicationAddress GroupID OpcodeBudget "
    "CallerApplicationID CallerApplicationAddress"
)
ASSET_HOLDING_FIELDS: Final = ("AssetBalance", "AssetFrozen")
ASSET_PARAMS_FIELDS: Final = _words(
    "AssetTotal AssetDecimals AssetDefaultFrozen AssetUnitName AssetName AssetURL "
    "AssetMetadataHash AssetManager AssetReserve AssetFreeze AssetClawback AssetCreator"
)
APP_PARAMS_FIELDS: Final = _words(
    "AppApprovalProgram AppClearStateProgram AppGlobalNumUint AppGlobalNumByteSlice "
    "AppLocalNumUint AppLocalNumByteSlice AppExtraProgramPages AppCreator AppAddress"
)
ACCT_PARAMS_FIELDS: Final = _words(
    "AcctBalance AcctMinBalance AcctAuthAddr AcctTotalNumUint AcctTotalNumByteSlice "
    "AcctTotalExtraAppPages AcctTotalAppsCreated AcctTotalAppsOptedIn AcctTotalAssetsCreated "
    "AcctTotalAssets AcctTotalBoxes AcctTotalBoxBytes"
)
FIELDS: Final[dict[str, tuple[str, ...]]] = {
    "txn": TXN_FIELDS,
    "global": GLOBAL_FIELDS,
    "asset_holding": ASSET_HOLDING_FIELDS,
    "asset_params": ASSET_PARAMS_FIELDS,
    "app_params": APP_PARAMS_FIELDS,
    "acct_params": ACCT_PARAMS_FIELDS,
    "ecdsa": ("Secp256k1", "Secp256r1"),
    "base64": ("URLEncoding", "StdEncoding"),
    "json_ref": ("JSONString", "JSONUint64", "JSONObject"),
    "vrf": ("VrfAlgorand",),
    "block": ("BlkSeed", "BlkTimestamp"),
}
T = "txn"  # the most common field kind, short for the table below


@dataclass(frozen=True)
class OpSpec:
    code: int
    name: str
    version: int  # first program version that has the opcode
    immediates: tuple[str, ...] = ()


def _ops() -> dict[int, OpSpec]:
    plain: list[tuple[int, str, int]] = [
        (0x00, "err", 1), (0x01, "sha256", 1), (0x02, "keccak256", 1), (0x03, "sha512_256", 1),
        (0x04, "ed25519verify", 1), (0x08, "+", 1), (0x09, "-", 1), (0x0A, "/", 1),
        (0x0B, "*", 1), (0x0C, "<", 1), (0x0D, ">", 1), (0x0E, "<=", 1), (0x0F, ">=", 1),
        (0x10, "&&", 1), (0x11, "||", 1), (0x12, "==", 1), (0x13, "!=", 1), (0x14, "!", 1),
        (0x15, "len", 1), (0x16, "itob", 1), (0x17, "btoi", 1), (0x18, "%", 1), (0x19, "|", 1),
        (0x1A, "&", 1), (0x1B, "^", 1), (0x1C, "~", 1), (0x1D, "mulw", 1), (0x1E, "addw", 2),
        (0x1F, "divmodw", 4), (0x22, "intc_0", 1), (0x23, "intc_1", 1), (0x24, "intc_2", 1),
        (0x25, "intc_3", 1), (0x28, "bytec_0", 1), (0x29, "bytec_1", 1), (0x2A, "bytec_2", 1),
        (0x2B, "bytec_3", 1), (0x2D, "arg_0", 1), (0x2E, "arg_1", 1), (0x2F, "arg_2", 1),
        (0x30, "arg_3", 1), (0x3D, "gaids", 4), (0x3E, "loads", 5), (0x3F, "stores", 5),
        (0x43, "return", 2), (0x44, "assert", 3), (0x48, "pop", 1), (0x49, "dup", 1),
        (0x4A, "dup2", 2), (0x4C, "swap", 3), (0x4D, "select", 3), (0x50, "concat", 2),
        (0x52, "substring3", 2), (0x53, "getbit", 3), (0x54, "setbit", 3), (0x55, "getbyte", 3),
        (0x56, "setbyte", 3), (0x58, "extract3", 5), (0x59, "extract_uint16", 5),
        (0x5A, "extract_uint32", 5), (0x5B, "extract_uint64", 5), (0x5D, "replace3", 7),
        (0x60, "balance", 2), (0x61, "app_opted_in", 2), (0x62, "app_local_get", 2),
        (0x63, "app_local_get_ex", 2), (0x64, "app_global_get", 2),
        (0x65, "app_global_get_ex", 2), (0x66, "app_local_put", 2), (0x67, "app_global_put", 2),
        (0x68, "app_local_del", 2), (0x69, "app_global_del", 2), (0x78, "min_balance", 3),
        (0x84, "ed25519verify_bare", 7), (0x89, "retsub", 4), (0x90, "shl", 4),
        (0x91, "shr", 4), (0x92, "sqrt", 4), (0x93, "bitlen", 4), (0x94, "exp", 4),
        (0x95, "expw", 4), (0x96, "bsqrt", 6), (0x97, "divw", 6), (0x98, "sha3_256", 7),
        (0x99, "bn256_add", 10), (0x9A, "bn256_scalar_mul", 10), (0x9B, "bn256_pairing", 10),
        (0xA0, "b+", 4), (0xA1, "b-", 4), (0xA2, "b/", 4), (0xA3, "b*", 4), (0xA4, "b<", 4),
        (0xA5, "b>", 4), (0xA6, "b<=", 4), (0xA7, "b>=", 4), (0xA8, "b==", 4), (0xA9, "b!=", 4),
        (0xAA, "b%", 4), (0xAB, "b|", 4), (0xAC, "b&", 4), (0xAD, "b^", 4), (0xAE, "b~", 4),
        (0xAF, "bzero", 4), (0xB0, "log", 5), (0xB1, "itxn_begin", 5), (0xB3, "itxn_submit", 5),
        (0xB6, "itxn_next", 6), (0xB9, "box_create", 8), (0xBA, "box_extract", 8),
        (0xBB, "box_replace", 8), (0xBC, "box_del", 8), (0xBD, "box_len", 8),
        (0xBE, "box_get", 8), (0xBF, "box_put", 8), (0xC3, "args", 5), (0xC4, "gloadss", 6),
    ]  # fmt: skip
    with_immediates: list[tuple[int, str, int, tuple[str, ...]]] = [
        (0x05, "ecdsa_verify", 5, ("ecdsa",)), (0x06, "ecdsa_pk_decompress", 5, ("ecdsa",)),
        (0x07, "ecdsa_pk_recover", 5, ("ecdsa",)), (0x20, "intcblock", 1, (INTCBLOCK,)),
        (0x21, "intc", 1, (U8,)), (0x26, "bytecblock", 1, (BYTECBLOCK,)),
        (0x27, "bytec", 1, (U8,)), (0x2C, "arg", 1, (U8,)), (0x31, "txn", 1, (T,)),
        (0x32, "global", 1, ("global",)), (0x33, "gtxn", 1, (U8, T)), (0x34, "load", 1, (U8,)),
        (0x35, "store", 1, (U8,)), (0x36, "txna", 2, (T, U8)), (0x37, "gtxna", 2, (U8, T, U8)),
        (0x38, "gtxns", 3, (T,)), (0x39, "gtxnsa", 3, (T, U8)), (0x3A, "gload", 4, (U8, U8)),
        (0x3B, "gloads", 4, (U8,)), (0x3C, "gaid", 4, (U8,)), (0x40, "bnz", 1, (LABEL,)),
        (0x41, "bz", 2, (LABEL,)), (0x42, "b", 2, (LABEL,)), (0x45, "bury", 8, (U8,)),
        (0x46, "popn", 8, (U8,)), (0x47, "dupn", 8, (U8,)), (0x4B, "dig", 3, (U8,)),
        (0x4E, "cover", 5, (U8,)), (0x4F, "uncover", 5, (U8,)),
        (0x51, "substring", 2, (U8, U8)), (0x57, "extract", 5, (U8, U8)),
        (0x5C, "replace2", 7, (U8,)), (0x5E, "base64_decode", 7, ("base64",)),
        (0x5F, "json_ref", 7, ("json_ref",)), (0x70, "asset_holding_get", 2, ("asset_holding",)),
        (0x71, "asset_params_get", 2, ("asset_params",)),
        (0x72, "app_params_get", 5, ("app_params",)),
        (0x73, "acct_params_get", 6, ("acct_params",)), (0x80, "pushbytes", 3, (BYTES,)),
        (0x81, "pushint", 3, (VARUINT,)), (0x82, "pushbytess", 8, (BYTESS,)),
        (0x83, "pushints", 8, (VARUINTS,)), (0x88, "callsub", 4, (LABEL,)),
        (0x8A, "proto", 8, (U8, U8)), (0x8B, "frame_dig", 8, (I8,)),
        (0x8C, "frame_bury", 8, (I8,)), (0x8D, "switch", 8, (LABELS,)),
        (0x8E, "match", 8, (LABELS,)), (0xB2, "itxn_field", 5, (T,)), (0xB4, "itxn", 5, (T,)),
        (0xB5, "itxna", 5, (T, U8)), (0xB7, "gitxn", 6, (U8, T)),
        (0xB8, "gitxna", 6, (U8, T, U8)), (0xC0, "txnas", 5, (T,)),
        (0xC1, "gtxnas", 5, (U8, T)), (0xC2, "gtxnsas", 5, (T,)), (0xC5, "itxnas", 6, (T,)),
        (0xC6, "gitxnas", 6, (U8, T)), (0xD0, "vrf_verify", 7, ("vrf",)),
        (0xD1, "block", 7, ("block",)),
    ]  # fmt: skip
    ops = {code: OpSpec(code, name, version) for code, name, version in plain}
    ops.update({c: OpSpec(c, n, v, imm) for c, n, v, imm in with_immediates})
    return ops


OPS: Final[dict[int, OpSpec]] = _ops()


class _Truncated(Exception):
    pass


class _Reader:
    def __init__(self, program: bytes, pc: int) -> None:
        self.program, self.pc = program, pc

    def byte(self) -> int:
        if self.pc >= len(self.program):
            raise _Truncated
        b = self.program[self.pc]
        self.pc += 1
        return b

    def varuint(self) -> int:
        value = shift = 0
        for _ in range(10):  # a uint64 takes at most 10 bytes (Go's binary.Uvarint)
            b = self.byte()
            value |= (b & 0x7F) << shift
            if b < 0x80:
                if value >= 1 << 64:
                    break
                return value
            shift += 7
        raise BadRequestError(f"could not decode varuint at pc={self.pc}")

    def take(self, n: int) -> bytes:
        if self.pc + n > len(self.program):
            raise _Truncated
        out = self.program[self.pc : self.pc + n]
        self.pc += n
        return out

    def int16(self) -> int:
        hi, lo = self.byte(), self.byte()
        v = (hi << 8) | lo
        return v - 0x10000 if v >= 0x8000 else v


def _guess(data: bytes) -> str:
    """How algod comments a constant: an address, a printable string, or hex."""
    if len(data) == 32:
        return "addr " + encode_address(data)
    if all(32 <= b <= 126 for b in data):
        text = data.decode("ascii").replace("\\", "\\\\").replace('"', '\\"')
        return f'"{text}"'
    return "0x" + data.hex()


class _Pass:
    """One pass over the program; `labels` maps a target pc to its name."""

    def __init__(self, program: bytes, labels: dict[int, str]) -> None:
        self.program = program
        self.labels = labels
        self.count = len(labels)
        self.backward = False  # a new label named an already-printed pc: run again
        self.intc: list[int] = []
        self.bytec: list[bytes] = []

    def label(self, pc: int, target: int) -> str:
        if target not in self.labels:
            self.count += 1
            self.labels[target] = f"label{self.count}"
            if target <= pc:
                self.backward = True
        return self.labels[target]

    def line(self, spec: OpSpec, r: _Reader, pc: int) -> str:
        parts = [spec.name]
        for kind in spec.immediates:
            parts.append(self.immediate(kind, r, pc, spec))
        text = " ".join(p for p in parts if p != "")
        if spec.code in (0x21, 0x22, 0x23, 0x24, 0x25):
            i = int(parts[1]) if spec.code == 0x21 else spec.code - 0x22
            if i < len(self.intc):
                text += f" // {self.intc[i]}"
        elif spec.code in (0x27, 0x28, 0x29, 0x2A, 0x2B):
            i = int(parts[1]) if spec.code == 0x27 else spec.code - 0x28
            if i < len(self.bytec):
                text += f" // {_guess(self.bytec[i])}"
        elif spec.code == 0x80:
            text += f" // {_guess(bytes.fromhex(parts[1][2:]))}"
        return text

    def immediate(self, kind: str, r: _Reader, pc: int, spec: OpSpec) -> str:
        if kind == U8:
            return str(r.byte())
        if kind == I8:
            b = r.byte()
            return str(b - 256 if b >= 128 else b)
        if kind == VARUINT:
            return str(r.varuint())
        if kind == BYTES:
            return "0x" + r.take(r.varuint()).hex()
        if kind == LABEL:
            offset = r.int16()
            return self.label(pc, r.pc + offset)
        if kind == LABELS:
            n = r.byte()
            offsets = [r.int16() for _ in range(n)]
            return " ".join(self.label(pc, r.pc + off) for off in offsets)
        if kind == INTCBLOCK:
            values = [r.varuint() for _ in range(self._count(r))]
            self.intc.extend(values)
            return " ".join(str(v) for v in values)
        if kind == BYTECBLOCK:
            items = [r.take(r.varuint()) for _ in range(self._count(r))]
            self.bytec.extend(items)
            return " ".join("0x" + b.hex() for b in items)
        if kind == VARUINTS:
            return " ".join(str(r.varuint()) for _ in range(self._count(r)))
        if kind == BYTESS:
            return " ".join("0x" + r.take(r.varuint()).hex() for _ in range(self._count(r)))
        names = FIELDS[kind]
        index = r.byte()
        if index >= len(names):
            raise BadRequestError(f"invalid immediate {kind} for {spec.name}: {index} at pc={pc}")
        return names[index]

    def _count(self, r: _Reader) -> int:
        n = r.varuint()
        if n > len(self.program):  # every item takes at least a byte
            raise BadRequestError(f"too many items in a constant list at pc={r.pc}")
        return n

    def run(self) -> str:
        r = _Reader(self.program, 0)
        try:
            version = r.varuint()
        except (_Truncated, BadRequestError):
            return "// invalid version\n"
        if version > MAX_VERSION:
            return f"// unsupported version {version}\n"
        out = [f"#pragma version {version}"]
        while r.pc < len(self.program):
            pc = r.pc
            if pc in self.labels:
                out.append(f"{self.labels[pc]}:")
            spec = OPS.get(self.program[pc])
            if spec is None or spec.version > version:
                raise BadRequestError(f"invalid opcode {self.program[pc]:02x} at pc={pc}")
            r.pc += 1
            try:
                out.append(self.line(spec, r, pc))
            except _Truncated:
                raise BadRequestError(f"unexpected {spec.name} opcode end at pc={pc}") from None
        if r.pc in self.labels:
            out.append(f"{self.labels[r.pc]}:")
        return "\n".join(out) + "\n"


def disassemble(program: bytes) -> str:
    """Text of `program` (AVM bytecode) that assembles back to the same bytes.

    Raises `BadRequestError` (algod's 400) for an unknown opcode or a truncated immediate.
    """
    first = _Pass(program, {})
    text = first.run()
    if first.backward:
        text = _Pass(program, dict(first.labels)).run()
    return text
