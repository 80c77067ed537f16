"""Tools over the whole market: the demo, market and pricing benchmarks, the allocation chain bridge."""

from __future__ import annotations

import importlib
from typing import Any

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "DemoOptions": "mob.robot_client.tools.market_demo",
    "run_bench": "mob.robot_client.tools.ipfs_bench",
    "run_chain_check": "mob.robot_client.tools.allocation_chain",
    "run_market_bench": "mob.robot_client.tools.market_bench",
    "run_market_demo": "mob.robot_client.tools.market_demo",
    "run_pricing_bench": "mob.robot_client.tools.pricing_bench",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
