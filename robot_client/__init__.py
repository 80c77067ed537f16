"""Market participants: IPFS, chain plumbing, the mesh transport, maps, the audit, the robot
daemon, the customer and the whole-market tools (docs/architecture.md)."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

#: the sub-packages, one concept each; imported on first use
_EXPORTS = {
    name: f"mob.robot_client.{name}"
    for name in (
        "audit",
        "chain",
        "customer",
        "errors",
        "health",
        "ipfs",
        "maps",
        "mesh",
        "robot",
        "tools",
    )
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
