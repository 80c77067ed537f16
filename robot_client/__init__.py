"""Market participants: IPFS, chain plumbing, the mesh transport, maps, the audit, the robot
daemon, the customer and the whole-market tools (docs/architecture.md)."""

from __future__ import annotations

import importlib
from typing import Any

#: the sub-packages, one concept each; imported on first use
__all__ = ["audit", "chain", "customer", "errors", "ipfs", "maps", "mesh", "robot", "tools"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
