"""Local UnixFS DAG builder: recompute a file's CID exactly as `ipfs add` would.

The verifier never trusts a node's word for a CID: it rebuilds the DAG from the bytes it
fetched, with the same add parameters the publisher used (CID version, raw leaves, fixed-size
chunker, balanced layout with 174 links per node, sha2-256), and compares the root CID. The
encodings below are the canonical DAG-PB and UnixFS protobuf forms that Kubo and js-ipfs emit
(links before data, an empty link name, `filesize` always written).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from multiformats import CID, multihash
from pydantic import BaseModel, ConfigDict, Field

from mob.robot_client.ipfs.errors import IpfsParamError

# multiformats keeps its Multihash objects in a WeakValueDictionary and reads it as
# `if name in cache: cache[name]`: with no strong reference left, another thread can drop the
# entry between the two, and building or decoding a CID raises KeyError (seen once at 100 agents
# of one fleet: an agent crashed publishing its map and its job was liquidated). Holding the
# hash functions IPFS CIDs use keeps their entries alive for the process.
PINNED_HASHES = tuple(
    multihash.get(name) for name in ("identity", "sha2-256", "sha2-512", "sha3-256", "blake2b-256")
)

log = logging.getLogger(__name__)

#: Kubo's default chunk size and links per node (go-unixfs balanced builder).
DEFAULT_CHUNK_SIZE = 262_144
MAX_LINKS = 174
#: Bitswap refuses blocks larger than 2 MiB (and Kubo's chunker caps at 1 MiB).
MAX_CHUNK_SIZE = 1_048_576

_UNIXFS_FILE = 2  # UnixFS Data.Type enum value for a file


class AddParams(BaseModel):
    """The `ipfs add` parameters that decide a file's CID; publisher and verifier share them."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cid_version: int = Field(default=1, ge=0, le=1)
    raw_leaves: bool = True
    chunk_size: int = Field(default=DEFAULT_CHUNK_SIZE, ge=1, le=MAX_CHUNK_SIZE)

    @property
    def chunker(self) -> str:
        """The chunker argument as the RPC spells it."""
        return f"size-{self.chunk_size}"

    def rpc_args(self) -> dict[str, str]:
        """Query arguments for POST /api/v0/add (explicit, so node defaults never matter)."""
        return {
            "cid-version": str(self.cid_version),
            "raw-leaves": "true" if self.raw_leaves else "false",
            "chunker": self.chunker,
            "hash": "sha2-256",
            "pin": "true",
        }

    @classmethod
    def from_chunker(cls, cid_version: int, raw_leaves: bool, chunker: str) -> AddParams:
        """Parse a `size-N` chunker string (the only chunker we rebuild locally)."""
        if not chunker.startswith("size-"):
            raise IpfsParamError(f"chunker: only 'size-N' is supported, got {chunker!r}")
        try:
            size = int(chunker.removeprefix("size-"))
        except ValueError as exc:
            raise IpfsParamError(f"chunker: bad size in {chunker!r}") from exc
        return cls(cid_version=cid_version, raw_leaves=raw_leaves, chunk_size=size)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(num: int, payload: bytes) -> bytes:
    return _varint(num << 3 | 2) + _varint(len(payload)) + payload


def _field_varint(num: int, value: int) -> bytes:
    return _varint(num << 3) + _varint(value)


def unixfs_data(filesize: int, data: bytes = b"", blocksizes: tuple[int, ...] = ()) -> bytes:
    """UnixFS `Data` message of a file node (Type, Data, filesize, blocksizes in field order)."""
    out = _field_varint(1, _UNIXFS_FILE)
    if data:
        out += _field_bytes(2, data)
    out += _field_varint(3, filesize)
    for size in blocksizes:
        out += _field_varint(4, size)
    return out


def dagpb_node(data: bytes, links: list[tuple[bytes, int]]) -> bytes:
    """DAG-PB `PBNode`: links (hash, empty name, tsize) first, then the data field."""
    out = b""
    for cid_bytes, tsize in links:
        link = _field_bytes(1, cid_bytes) + _field_bytes(2, b"") + _field_varint(3, tsize)
        out += _field_bytes(2, link)
    return out + _field_bytes(1, data)


@dataclass(frozen=True)
class _Built:
    cid: CID
    block: bytes
    filesize: int  # file bytes under this node
    tsize: int  # serialised bytes of this block and all descendants


@dataclass
class DagResult:
    """Root CID plus every block of the DAG (CID string -> bytes), for checks and block walks."""

    root: CID
    blocks: dict[str, bytes] = field(default_factory=dict)

    @property
    def cid(self) -> str:
        return str(self.root)


def make_cid(version: int, codec: str, block: bytes) -> CID:
    """CID of one block (sha2-256); v0 only exists for dag-pb."""
    digest = multihash.wrap(hashlib.sha256(block).digest(), "sha2-256")
    if version == 0:
        return CID("base58btc", 0, "dag-pb", digest)
    return CID("base32", 1, codec, digest)


class _Builder:
    def __init__(self, params: AddParams) -> None:
        self.p = params
        self.blocks: dict[str, bytes] = {}

    def _emit(self, codec: str, block: bytes) -> CID:
        cid = make_cid(self.p.cid_version, codec, block)
        self.blocks[str(cid)] = block
        return cid

    def leaf(self, chunk: bytes) -> _Built:
        if self.p.raw_leaves:
            block = chunk
            cid = self._emit("raw", block)
        else:
            block = dagpb_node(unixfs_data(len(chunk), chunk), [])
            cid = self._emit("dag-pb", block)
        return _Built(cid, block, len(chunk), len(block))

    def parent(self, children: list[_Built]) -> _Built:
        filesize = sum(c.filesize for c in children)
        data = unixfs_data(filesize, b"", tuple(c.filesize for c in children))
        block = dagpb_node(data, [(bytes(c.cid), c.tsize) for c in children])
        cid = self._emit("dag-pb", block)
        return _Built(cid, block, filesize, len(block) + sum(c.tsize for c in children))

    def subtree(self, chunks: Iterator[bytes], depth: int, first: _Built | None) -> _Built | None:
        """A node of `depth` over up to MAX_LINKS**depth leaves (go-unixfs balanced layout)."""
        children: list[_Built] = [first] if first is not None else []
        while len(children) < MAX_LINKS:
            if depth == 1:
                chunk = next(chunks, None)
                if chunk is None:
                    break
                children.append(self.leaf(chunk))
            else:
                child = self.subtree(chunks, depth - 1, None)
                if child is None:
                    break
                children.append(child)
        if not children:
            return None
        return self.parent(children)


def _chunks(data: bytes, size: int) -> Iterator[bytes]:
    for i in range(0, len(data), size):
        yield data[i : i + size]


def build_dag(data: bytes, params: AddParams | None = None) -> DagResult:
    """Build the UnixFS file DAG of `data` exactly as `ipfs add` with `params` does."""
    p = params or AddParams()
    if p.cid_version == 0 and p.raw_leaves:
        raise IpfsParamError("raw_leaves: CIDv0 cannot address raw leaves, use cid_version 1")
    b = _Builder(p)
    chunks = _chunks(data, p.chunk_size)
    first_chunk = next(chunks, None)
    if first_chunk is None:
        # An empty file is one empty leaf (a raw block of no bytes with raw leaves).
        return DagResult(b.leaf(b"").cid, b.blocks)
    root = b.leaf(first_chunk)
    depth = 0
    # Grow the tree one level at a time, the old root becoming the first child of the new one;
    # a single leaf stays the root ("reduce single leaf to self").
    while True:
        peek = next(chunks, None)
        if peek is None:
            break
        depth += 1
        rest = _prepend(peek, chunks)
        grown = b.subtree(rest, depth, root)
        assert grown is not None
        root = grown
        chunks = rest
    log.debug("built DAG %s over %d bytes (%d blocks)", root.cid, len(data), len(b.blocks))
    return DagResult(root.cid, b.blocks)


class _prepend(Iterator[bytes]):
    def __init__(self, head: bytes, tail: Iterator[bytes]) -> None:
        self._head: bytes | None = head
        self._tail = tail

    def __next__(self) -> bytes:
        if self._head is not None:
            h, self._head = self._head, None
            return h
        return next(self._tail)


def compute_cid(data: bytes, params: AddParams | None = None) -> str:
    """The CID `ipfs add` with `params` gives `data` (string form)."""
    return build_dag(data, params).cid


def verify_block(cid: str | CID, block: bytes) -> bool:
    """True when `block` hashes to the multihash inside `cid` (any supported hash function)."""
    c = CID.decode(cid) if isinstance(cid, str) else cid
    return bool(c.hashfun.digest(block) == c.digest)


# --- block walk: the other way to check content without trusting the node --------------------


def _read_varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        if i >= len(buf) or shift > 63:
            raise IpfsParamError("block: truncated or overlong varint")
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, i
        shift += 7


def _fields(buf: bytes) -> Iterator[tuple[int, int, bytes | int]]:
    """(field number, wire type, value) of a protobuf message (varint and bytes fields only)."""
    i = 0
    while i < len(buf):
        key, i = _read_varint(buf, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _read_varint(buf, i)
            yield num, wt, v
        elif wt == 2:
            n, i = _read_varint(buf, i)
            if i + n > len(buf):
                raise IpfsParamError("block: field runs past the end")
            yield num, wt, buf[i : i + n]
            i += n
        else:
            raise IpfsParamError(f"block: unsupported protobuf wire type {wt}")


def decode_file_node(block: bytes) -> tuple[bytes, list[CID], int, list[int]]:
    """(inline data, child CIDs, filesize, blocksizes) of a UnixFS file node in DAG-PB."""
    links: list[CID] = []
    unixfs = b""
    for num, _, val in _fields(block):
        if num == 2 and isinstance(val, bytes):
            for lnum, _, lval in _fields(val):
                if lnum == 1 and isinstance(lval, bytes):
                    links.append(CID.decode(lval))
        elif num == 1 and isinstance(val, bytes):
            unixfs = val
    kind, data, filesize, sizes = -1, b"", 0, []
    for num, _, val in _fields(unixfs):
        if num == 1 and isinstance(val, int):
            kind = val
        elif num == 2 and isinstance(val, bytes):
            data = val
        elif num == 3 and isinstance(val, int):
            filesize = val
        elif num == 4 and isinstance(val, int):
            sizes.append(val)
    if kind not in (0, _UNIXFS_FILE):  # Raw (legacy leaves) or File
        raise IpfsParamError(f"block: UnixFS type {kind} is not a file")
    if len(sizes) != len(links):
        raise IpfsParamError("block: blocksizes and links disagree")
    return data, links, filesize, sizes


def walk_file(
    get_block: Callable[[str], bytes], root: str, *, max_bytes: int, max_blocks: int = 100_000
) -> bytes:
    """Reassemble a UnixFS file block by block, checking every block's multihash and sizes.

    Independent of the add parameters (any chunker or layout): each block is fetched by CID,
    must hash to it, and each node's declared sizes must match what its children hold.
    """
    out = bytearray()
    count = 0

    def visit(cid: CID) -> int:
        nonlocal count
        count += 1
        if count > max_blocks:
            raise IpfsParamError(f"block: more than {max_blocks} blocks")
        block = get_block(str(cid.set(base="base32")) if cid.version == 1 else str(cid))
        if not verify_block(cid, block):
            raise IpfsParamError(f"block {cid}: bytes do not hash to the CID")
        if cid.codec.name == "raw":
            out.extend(block)
            if len(out) > max_bytes:
                raise IpfsParamError(f"block: file exceeds {max_bytes} bytes")
            return len(block)
        if cid.codec.name != "dag-pb":
            raise IpfsParamError(f"block {cid}: codec {cid.codec.name} is not a file")
        data, links, filesize, sizes = decode_file_node(block)
        out.extend(data)
        total = len(data)
        for child, size in zip(links, sizes, strict=True):
            got = visit(child)
            if got != size:
                raise IpfsParamError(f"block {child}: holds {got} bytes, parent says {size}")
            total += got
        if total != filesize:
            raise IpfsParamError(f"block {cid}: holds {total} bytes, filesize says {filesize}")
        return total

    visit(CID.decode(root))
    return bytes(out)
