"""Chain plumbing of a participant: crash-safe journal and block follower."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
