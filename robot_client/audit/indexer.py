"""`mob audit`'s view of the block index (localnet/blockindex.py): market events decoded, errors
as `AuditError`. The index itself lives below robot_client so the localnet's Indexer API can
serve from the very same schema and follower."""

from __future__ import annotations

from pathlib import Path

from mob.localnet.blockindex import (
    BlockIndex,
    BlockIndexError,
    SyncReport,
    block_txid,
    fetch_block,
)
from mob.robot_client.errors import AuditError


class AuditIndex(BlockIndex):
    """The block index with `mob.contracts.events` decoding; raises `AuditError`."""

    error = AuditError

    def __init__(self, path: Path | str) -> None:
        from mob.contracts.events import decode_event

        super().__init__(path, decode_event=decode_event)


__all__ = ["AuditIndex", "BlockIndex", "BlockIndexError", "SyncReport", "block_txid", "fetch_block"]
