"""Glue for the audit CLI: where the index lives, which market, and a synced index."""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any, cast

from algosdk.v2client.algod import AlgodClient

from mob.robot_client.audit.indexer import AuditIndex, SyncReport
from mob.robot_client.errors import AuditError


def default_index_path(algod: AlgodClient) -> Path:
    """One index per network: `$MOB_HOME/audit/<genesis-hash>.sqlite`."""
    from mob.core.settings import mob_home

    gh = cast(dict[str, Any], algod.suggested_params().__dict__)["gh"]
    safe = base64.urlsafe_b64encode(base64.b64decode(gh)).decode().rstrip("=")[:16]
    return mob_home() / "audit" / f"{safe}.sqlite"


def resolve_template(algod: AlgodClient, app: int | None) -> int:
    if app:
        return app
    from mob.contracts.clients.deploy import deployed_app_id

    try:
        return deployed_app_id(algod)
    except Exception as exc:
        raise AuditError(
            f"no --app given and no recorded deployment for this network: {exc}"
        ) from exc


def open_synced(
    algod: AlgodClient, index_path: Path | None, sync: bool, progress: Any = None
) -> tuple[AuditIndex, SyncReport | None]:
    index = AuditIndex(index_path or default_index_path(algod))
    report = index.sync(algod, progress=progress) if sync else None
    return index, report
