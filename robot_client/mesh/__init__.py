"""Mesh transport: signed Zenoh messages between the market's participants."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "BidNotice": "mob.robot_client.mesh.transport",
    "Envelope": "mob.robot_client.mesh.transport",
    "JobAnnouncement": "mob.robot_client.mesh.transport",
    "MeshConfig": "mob.robot_client.mesh.transport",
    "MeshTransport": "mob.robot_client.mesh.transport",
    "RobotStatus": "mob.robot_client.mesh.transport",
    "Verifier": "mob.robot_client.mesh.transport",
    "key_expr": "mob.robot_client.mesh.transport",
    "run_router": "mob.robot_client.mesh.transport",
    "sign_message": "mob.robot_client.mesh.transport",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
