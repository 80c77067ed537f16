"""ARC-28 style events: `log(selector(signature) + abi_encode(args))`.

The same table serves the contracts (to emit) and the clients / `mob audit` (to decode logs).
"""

from __future__ import annotations

import functools
from typing import Any

from algosdk import abi
from algosdk.encoding import checksum

EVENTS: dict[str, str] = {
    # Template
    "JobRequested": "JobRequested(uint64,address,uint64,uint64,byte[32],uint64,uint64,uint64)",
    "JobCancelled": "JobCancelled(uint64)",
    "JobExpired": "JobExpired(uint64)",
    "BidPlaced": "BidPlaced(uint64,address,uint64,uint64,uint64)",
    "RefundCredited": "RefundCredited(address,uint64)",
    "Withdrawn": "Withdrawn(address,uint64)",
    "JobAwarded": "JobAwarded(uint64,uint64,address,uint64,uint64)",
    "JobReported": "JobReported(uint64,uint64,uint64)",
    "PioneerRecorded": "PioneerRecorded(uint64,uint64,address,uint64)",
    "JobClosed": "JobClosed(uint64)",
    "Listed": "Listed(uint64,address,uint64)",
    "Delisted": "Delisted(uint64)",
    "Sold": "Sold(uint64,address,address,uint64,uint64)",
    # Job
    "Funded": "Funded(uint64,address,uint64)",
    "Delivered": "Delivered(uint64,uint64,string)",
    "Settled": "Settled(uint64,uint64,uint64)",
    "Rejected": "Rejected(uint64,string)",
    "Liquidated": "Liquidated(uint64,uint64)",
}

ARG_NAMES: dict[str, list[str]] = {
    "JobRequested": [
        "job_id",
        "client",
        "kind",
        "cell",
        "spec_hash",
        "reserve",
        "bid_deadline",
        "exec_deadline",
    ],
    "JobCancelled": ["job_id"],
    "JobExpired": ["job_id"],
    "BidPlaced": ["job_id", "bidder", "price", "collateral", "round"],
    "RefundCredited": ["account", "amount"],
    "Withdrawn": ["account", "amount"],
    "JobAwarded": ["job_id", "job_app", "provider", "price", "collateral"],
    "JobReported": ["job_id", "outcome", "rating"],
    "PioneerRecorded": ["cell", "kind", "provider", "asset"],
    "JobClosed": ["job_id"],
    "Listed": ["asset", "seller", "price"],
    "Delisted": ["asset"],
    "Sold": ["asset", "seller", "buyer", "price", "commission"],
    "Funded": ["job_id", "escrow", "amount"],
    "Delivered": ["job_id", "asset", "cid"],
    "Settled": ["job_id", "outcome", "rating"],
    "Rejected": ["job_id", "reason"],
    "Liquidated": ["job_id", "outcome"],
}


def selector(name: str) -> bytes:
    # ARC-28: first 4 bytes of sha512/256 of the event signature (no return type)
    return checksum(EVENTS[name].encode())[:4]


_BY_SELECTOR = {selector(n): n for n in EVENTS}
_ARG_TYPES = {n: abi.ABIType.from_string(sig[sig.index("(") :]) for n, sig in EVENTS.items()}


def decode_event(log: bytes) -> dict[str, Any] | None:
    """Decode one log line into `{"event": name, **args}`, or None when it is not an event."""
    ev = _decode_cached(bytes(log))
    return None if ev is None else dict(ev)  # the caller's own copy: callers add keys


@functools.lru_cache(maxsize=8192)
def _decode_cached(log: bytes) -> dict[str, Any] | None:
    # a pure function of the bytes: a fleet's agents all read the same blocks, so each log
    # line is decoded once per process, not once per agent (values are ints, str and bytes)
    name = _BY_SELECTOR.get(log[:4])
    if name is None:
        return None
    values = _ARG_TYPES[name].decode(log[4:])
    out: dict[str, Any] = {"event": name}
    for key, value in zip(ARG_NAMES[name], values, strict=True):
        out[key] = bytes(value) if isinstance(value, list) else value
    return out
