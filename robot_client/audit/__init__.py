"""`mob audit`: rebuild every auction, payment and NFT lineage from chain data alone."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "AuditIndex": "mob.robot_client.audit.indexer",
    "BalanceReport": "mob.robot_client.audit.flows",
    "balance_report": "mob.robot_client.audit.flows",
    "cell_report": "mob.robot_client.audit.reports",
    "default_index_path": "mob.robot_client.audit.service",
    "delivered_assets": "mob.robot_client.audit.reports",
    "job_timeline": "mob.robot_client.audit.reports",
    "open_synced": "mob.robot_client.audit.service",
    "resolve_template": "mob.robot_client.audit.service",
    "robot_report": "mob.robot_client.audit.reports",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
