"""Off-chain clients: the only place that composes transaction groups for the apps."""

from __future__ import annotations

import importlib
from typing import Any

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "CallResult": "mob.contracts.clients.client_base",
    "JobClient": "mob.contracts.clients.job_client",
    "JobInfo": "mob.contracts.clients.template_client",
    "JobRequest": "mob.contracts.clients.template_client",
    "JobState": "mob.contracts.clients.job_client",
    "TemplateClient": "mob.contracts.clients.template_client",
    "TemplateParams": "mob.contracts.clients.template_client",
    "deploy": "mob.contracts.clients.deploy",
    "deployed_app_id": "mob.contracts.clients.deploy",
    "execute": "mob.contracts.clients.client_base",
    "load_deployment": "mob.contracts.clients.deploy",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
