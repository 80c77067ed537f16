"""Map NFT shape the Job contract accepts, and a minimal minter for tests and benchmarks.

The real minter is `mob.robot_client.maps.publish` (IPFS + ARC-3 metadata); this one only creates an
ASA with the same on-chain parameters: total 1, decimals 0, URL `ipfs://<cid>#arc3`, metadata
hash = sha256 of the metadata JSON, no clawback/freeze, unit name naming the cell.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig


def cell_unit_name(cell: int) -> str:
    """Unit name of the map NFT of H3 cell `cell` (uint64): goldberg's 8-char base-62 code."""
    import h3

    from mob.goldberg import cell_unit_name as goldberg_name

    return str(goldberg_name(h3.int_to_str(cell)))


def metadata_hash(metadata: dict[str, Any]) -> bytes:
    """sha256 of the canonical JSON (sorted keys, compact): the ASA metadata hash."""
    raw = json.dumps(metadata, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(raw).digest()


def mint_map_nft(
    algod: AlgodClient,
    creator: Signer,
    *,
    cid: str,
    unit_name: str,
    metadata: dict[str, Any] | None = None,
    total: int = 1,
    decimals: int = 0,
    url: str | None = None,
    mhash: bytes | None = None,
    clawback: str | None = None,
) -> int:
    """Create a map NFT; the keyword overrides let tests build malformed ones."""
    meta = metadata or {"name": f"map {unit_name}", "image": f"ipfs://{cid}"}
    sp = suggested(algod)
    txn = transaction.AssetConfigTxn(
        sender=creator.address,
        sp=sp,
        total=total,
        decimals=decimals,
        default_frozen=False,
        unit_name=unit_name,
        asset_name=f"mob map {unit_name}",
        manager=creator.address,
        reserve=None,
        freeze=None,
        clawback=clawback,
        url=url if url is not None else f"ipfs://{cid}#arc3",
        metadata_hash=mhash if mhash is not None else metadata_hash(meta),
        strict_empty_address_check=False,
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, creator))
    res = execute(algod, atc)
    info = algod.pending_transaction_info(res.txids[0])
    return int(info["asset-index"])  # type: ignore[index, call-overload]
