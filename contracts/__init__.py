"""Smart contracts (PyTeal + Beaker) of the mob market and their typed clients."""

from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
