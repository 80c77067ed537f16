"""Crash-safe journal of map publishing intents, so a map is never minted twice.

One JSON line per state change, appended and fsync'ed before the action it announces:
`intent` (metadata fixed, nothing pinned yet) -> `pinned` (all four CIDs pinned) -> `signed`
(the exact signed asset-create transaction, before it is sent) -> `minted` (asset id). A rerun
for the same map of the same job (same network, provider, cell, kind, Job app id and map CID)
replays the journal and resumes
from the last state: re-pins the same bytes, re-sends the same signed transaction (Algorand
refuses a duplicate txid, so it can never create a second asset), or returns the asset id.
Another job of the same cell is another key: it gets its own NFT, never the one an earlier job
already delivered to its client.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mob.robot_client.errors import PublishError

log = logging.getLogger(__name__)

Stage = Literal["intent", "pinned", "signed", "minted", "failed"]
JOURNAL_FILE = "publish-journal.jsonl"


class PublishRecord(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    key: str
    stage: Stage
    genesis_hash: str
    provider: str
    cell: str
    kind: str
    map_cid: str
    job_app_id: int = 0  # the Job app the map was made for (0: published outside a job)
    cids: dict[str, str] = Field(default_factory=dict)  # map, sidecar, preview, metadata
    metadata_b64: str = ""  # the exact metadata bytes, reused by reruns
    signed_txn_b64: str = ""
    txid: str = ""
    last_valid: int = 0
    asset_id: int = 0
    confirmed_round: int = 0
    error: str = ""
    updated_at: float = Field(default_factory=time.time)


def intent_key(
    genesis_hash: str, provider: str, cell: str, kind: str, map_cid: str, job_app_id: int = 0
) -> str:
    """Identity of "this map published by this provider on this network for this job"
    (`job_app_id` 0, a map published outside a job, keeps the key it always had)."""
    parts = [genesis_hash, provider, cell, kind, map_cid]
    if job_app_id:
        parts.append(f"job:{job_app_id}")
    raw = "\n".join(parts).encode()
    return hashlib.sha256(raw).hexdigest()


def default_journal_path() -> Path:
    from mob.core.settings import mob_home

    return mob_home() / JOURNAL_FILE


class PublishJournal:
    """Append-only JSONL file; the latest record per key wins."""

    def __init__(self, path: Path | str | None = None) -> None:
        self.path = Path(path) if path is not None else default_journal_path()
        self._latest: dict[str, PublishRecord] = {}
        self._load()

    def _load(self) -> None:
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return
        except OSError as exc:
            raise PublishError(f"journal: cannot read {self.path}: {exc}") from exc
        lines = text.splitlines()
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                rec = PublishRecord.model_validate_json(line)
            except ValidationError:
                # A torn last line (a crash mid-write: a record begun, no newline yet) is
                # skipped; anything else - another file given as the journal - is refused, so
                # nothing is ever appended to it
                torn = n == len(lines) and not text.endswith("\n") and line.startswith("{")
                if torn:
                    log.warning("journal %s: ignoring torn last line", self.path)
                    continue
                raise PublishError(
                    f"journal: {self.path} line {n} is not a publish record (not a journal?)"
                ) from None
            self._latest[rec.key] = rec

    def _drop_torn_tail(self) -> None:
        """Cut a torn last line (a record a crash left half written, never durable) so the
        next record starts a line of its own (`_load` refused the file if the tail was not
        the start of a record)."""
        try:
            with self.path.open("rb") as f:
                f.seek(0, os.SEEK_END)
                if f.tell() == 0:
                    return
                f.seek(-1, os.SEEK_END)
                if f.read(1) == b"\n":
                    return  # the usual case: one byte read
                f.seek(0)
                data = f.read()  # a crash left a tail: rare, read it all once
        except FileNotFoundError:
            return
        os.truncate(self.path, data.rfind(b"\n") + 1)

    def get(self, key: str) -> PublishRecord | None:
        return self._latest.get(key)

    def records(self) -> list[PublishRecord]:
        return list(self._latest.values())

    def write(self, rec: PublishRecord) -> PublishRecord:
        """Append `rec` durably (fsync) and make it the key's current state."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = rec.model_dump_json() + "\n"
        self._drop_torn_tail()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        try:
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        self._latest[rec.key] = rec
        log.debug("journal %s: %s %s", self.path.name, rec.key[:12], rec.stage)
        return rec

    def advance(self, rec: PublishRecord, stage: Stage, **changes: object) -> PublishRecord:
        return self.write(
            rec.model_copy(update={"stage": stage, "updated_at": time.time(), **changes})
        )


def dump(rec: PublishRecord) -> str:
    return json.dumps(rec.model_dump(mode="json"), indent=2)
