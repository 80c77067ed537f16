"""Smart contracts (PyTeal + Beaker) of the mob market and their typed clients."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "ContractsError": "mob.contracts.errors",
    "JobClient": "mob.contracts.clients.job_client",
    "RuleViolation": "mob.contracts.errors",
    "Status": "mob.contracts.constants",
    "TaskKind": "mob.contracts.constants",
    "TemplateClient": "mob.contracts.clients.template_client",
    "TransactionRejected": "mob.contracts.errors",
    "decode_event": "mob.contracts.events",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
