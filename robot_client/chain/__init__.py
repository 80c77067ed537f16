"""Chain plumbing of a participant: crash-safe journal and block follower."""

from __future__ import annotations

import importlib
from typing import Any

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "EventFollower": "mob.robot_client.chain.follower",
    "Intent": "mob.robot_client.chain.journal",
    "Market": "mob.robot_client.chain.market",
    "TxnJournal": "mob.robot_client.chain.journal",
    "chain_now": "mob.robot_client.chain.market",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
