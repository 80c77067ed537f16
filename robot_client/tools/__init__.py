"""Tools over the whole market: the demo, market and pricing benchmarks, the allocation chain bridge."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
