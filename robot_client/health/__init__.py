"""What a participant does when a service it depends on fails (docs/faults.md): one policy for
the robot daemon and the order client - retry a transient outage with bounded backoff and show
it, exit with a one-line reason on what cannot heal."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

_EXPORTS = {
    "EXIT_UNHEALABLE": "mob.robot_client.health.failure_policy",
    "Fault": "mob.robot_client.health.failure_policy",
    "Outages": "mob.robot_client.health.failure_policy",
    "Service": "mob.robot_client.health.failure_policy",
    "ServiceWait": "mob.robot_client.health.failure_policy",
    "Unhealable": "mob.robot_client.health.failure_policy",
    "classify": "mob.robot_client.health.failure_policy",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
