"""Constants shared by the Template and Job contracts and their Python clients.

Keeping the numbers and box layouts in one module means the PyTeal code and the typed clients
cannot drift apart: both read offsets from the same `BoxLayout` objects.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import IntEnum

from mob.core import kinds

AVM_VERSION = 8  # the embedded evaluator is go-algorand v3.17: no v9/v10 opcodes

BPS = 10_000  # basis points in one
# Upper bound on any price (reserve, bid, listing) in µAlgo. With ratios <= BPS this keeps
# price * ratio + BPS below 2**64, so the collateral and commission arithmetic cannot overflow.
MAX_PRICE = 10**15
MAX_CID_LEN = 64  # CIDv0 is 46 chars, CIDv1 base32 sha256 59
MAX_UNIT_NAME = 8  # ASA unit name limit
# references one app call may carry: accounts + apps + assets + boxes (MaxAppTotalTxnReferences)
MAX_CALL_REFS = 8
MAX_RATING = 5
# bidders a request can refuse (`request_job(excluded)`): the robots that failed earlier
# attempts of the same task (`mob order run --retries`)
EXCLUDED_SLOTS = 4
MAX_REASON_LEN = 256
# Upper bound on the Template's max_duration parameter, s (30 days). The bid, execution and
# review windows are each at most max_duration, so the deadlines a request can set stay within
# a few max_durations of now: an unbounded value would let a funding deadline sit near 2**64
# and lock a bidder's collateral indefinitely (rule `param_max_duration`).
MAX_DURATION = 30 * 86_400
# outer fee bound per app call, in min fees: a settlement issues <= 6 inner txns
MAX_FEE_MULTIPLE = 16


class TaskKind(IntEnum):
    """On-chain codes of the task kinds (`mob.core.kinds.TaskKind`: same names, same order,
    checked below at import)."""

    MAP = 0
    IMAGE = 1
    PROCESS = 2
    RELAY = 3


if [k.name for k in TaskKind] != [k.name for k in kinds.TaskKind]:  # pragma: no cover
    raise ImportError("contracts.constants.TaskKind drifted from mob.core.kinds.TaskKind")


class Status(IntEnum):
    """Life cycle of a job. The Template's job box and the Job app share these codes."""

    OPEN = 0  # Template: accepting bids
    AWARDED = 1  # Job created, waiting for the client's rekeyed escrow
    FUNDED = 2  # escrow rekeyed to the Job app and funded: the provider may start
    DELIVERED = 3  # NFT held by the Job, review window running
    SETTLED = 4  # provider paid (confirm or claim)
    REJECTED = 5  # client rejected the delivery, collateral to the client
    LIQUIDATED = 6  # no delivery before the execution deadline, collateral to the client
    LAPSED = 7  # client never funded the escrow: collateral back to the provider


FINAL_STATUSES = (Status.SETTLED, Status.REJECTED, Status.LIQUIDATED, Status.LAPSED)


@dataclass(frozen=True)
class Field:
    name: str
    offset: int
    size: int
    kind: str  # "u64" | "addr" | "bytes"


class BoxLayout:
    """Fixed-offset layout of a box value (cheaper on chain than ABI tuples: one extract/replace
    per field). A variable-length tail (the CID of a job box) may follow the fixed part."""

    def __init__(self, prefix: bytes, fields: list[tuple[str, int, str]], tail: str | None = None):
        self.prefix = prefix
        self.fields: dict[str, Field] = {}
        off = 0
        for name, size, kind in fields:
            self.fields[name] = Field(name, off, size, kind)
            off += size
        self.fixed_size = off
        self.tail = tail

    def offset(self, name: str) -> int:
        return self.fields[name].offset

    def size(self, name: str) -> int:
        return self.fields[name].size

    def decode(self, raw: bytes) -> dict[str, int | bytes | str]:
        if len(raw) < self.fixed_size:
            raise ValueError(f"box value too short: {len(raw)} < {self.fixed_size}")
        out: dict[str, int | bytes | str] = {}
        for f in self.fields.values():
            chunk = raw[f.offset : f.offset + f.size]
            if f.kind == "u64":
                out[f.name] = int.from_bytes(chunk, "big")
            elif f.kind == "addr":
                out[f.name] = _address(bytes(chunk))
            else:
                out[f.name] = chunk
        if self.tail is not None:
            out[self.tail] = raw[self.fixed_size :].decode()
        return out


@functools.lru_cache(maxsize=8192)
def _address(public_key: bytes) -> str:
    """The address of a 32-byte key (its checksum is a SHA-512/256, slow in pure Python):
    a fleet's agents decode the same job boxes every tick, naming the same few accounts."""
    from algosdk.encoding import encode_address

    return str(encode_address(public_key))


U, A, B = "u64", "addr", "bytes"

# Template boxes ------------------------------------------------------------------------------
JOB_BOX = BoxLayout(
    b"j",
    [
        ("client", 32, A),
        ("kind", 8, U),
        ("cell", 8, U),
        ("spec_hash", 32, B),
        ("reserve", 8, U),
        ("min_price", 8, U),  # lowest admissible bid (dust-bid DoS, issue 12 finding 3)
        ("bid_deadline", 8, U),
        ("exec_deadline", 8, U),
        ("review_window", 8, U),
        # auction parameters are snapshotted per job so an admin change cannot alter a live auction
        ("step_bps", 8, U),
        ("step_floor", 8, U),
        ("collateral_bps", 8, U),
        ("best_bidder", 32, A),
        ("best_price", 8, U),
        ("best_collateral", 8, U),
        ("best_round", 8, U),
        ("bid_count", 8, U),
        ("status", 8, U),
        ("job_app", 8, U),
        ("unit_name", 8, B),  # right-padded with zero bytes
        # bidders the client refuses (re-auction of a failed job): EXCLUDED_SLOTS addresses,
        # unused slots zero
        ("excluded", 32 * EXCLUDED_SLOTS, B),
        # the one robot that may bid (a sub-job a robot awards to the robot that quoted it,
        # issue 17 item 3); zero: an open auction
        ("invited", 32, A),
    ],
    tail="spec_cid",
)

REP_BOX = BoxLayout(
    b"r",
    [
        ("completed", 8, U),
        ("failed", 8, U),
        ("rejected_as_provider", 8, U),
        ("rejections_as_client", 8, U),
        ("earned", 8, U),
        ("refundable", 8, U),
        ("rating_sum", 8, U),
        ("rating_count", 8, U),
    ],
)

# the compiled Job approval program, written once by the admin (`install_job`) and checked
# against the sha256 compiled into the Template before every inner create
JOB_CODE_BOX = b"c"

PIONEER_BOX = BoxLayout(
    b"p",
    [
        ("provider", 32, A),
        ("asset", 8, U),
        ("round", 8, U),
        ("job_id", 8, U),
        # the last buyer of the registered map on the resale market: the only provider besides
        # the pioneer that may deliver it (a map passed on off the market earns the pioneer no
        # commission, so it is refused: rule `map_bought_by_provider`)
        ("buyer", 32, A),
    ],
)

LISTING_BOX = BoxLayout(
    b"l",
    [
        ("seller", 32, A),
        ("price", 8, U),
        ("cell", 8, U),
        ("kind", 8, U),
        ("active", 8, U),
        # snapshot at listing: an admin change of the market's commission cannot take a live
        # listing's proceeds (issue 12, re-audit F3)
        ("commission_bps", 8, U),
    ],
)


def job_box_name(job_id: int) -> bytes:
    return JOB_BOX.prefix + job_id.to_bytes(8, "big")


def rep_box_name(address: str) -> bytes:
    from algosdk.encoding import decode_address

    return REP_BOX.prefix + decode_address(address)


def pioneer_box_name(cell: int, kind: int) -> bytes:
    return PIONEER_BOX.prefix + cell.to_bytes(8, "big") + kind.to_bytes(8, "big")


def listing_box_name(asset_id: int) -> bytes:
    return LISTING_BOX.prefix + asset_id.to_bytes(8, "big")


def box_mbr(name: bytes, size: int) -> int:
    """Protocol box minimum balance (2500 + 400 per byte of name and value). Used only by the
    clients to size a payment; the contracts measure the real delta on chain."""
    return 2500 + 400 * (len(name) + size)


def unit_name_bytes(unit_name: str) -> bytes:
    raw = unit_name.encode()
    if not 1 <= len(raw) <= MAX_UNIT_NAME:
        raise ValueError(f"unit_name must be 1..{MAX_UNIT_NAME} bytes, got {len(raw)}")
    return raw.ljust(MAX_UNIT_NAME, b"\x00")
