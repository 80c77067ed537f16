"""Off-chain clients: the only place that composes transaction groups for the apps."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
