"""Allocation experiments: make-or-buy vs random vs centralised OR-Tools (thesis 4.5.2, 4.5.3).

Modules: `scenarios` (hexagon sets, task files, fleets), `approaches` (MB through the
make-or-buy engine, Random, OR-Tools with Euclidean or market cost), `experiment_mapping`
(4.5.2), `experiment_heterogeneous` (4.5.3, Table 4.8), `metrics` (bootstrap CIs, deviation
from MB), `optimality` and `scaling` (beyond the thesis), `plots`.
"""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "AllocationError": "mob.simulation.allocation.errors",
    "Allocator": "mob.simulation.allocation.approaches",
    "HeterogeneousConfig": "mob.simulation.allocation.experiment_heterogeneous",
    "MappingConfig": "mob.simulation.allocation.experiment_mapping",
    "MarketAllocator": "mob.simulation.allocation.approaches",
    "OptimalityConfig": "mob.simulation.allocation.optimality",
    "RandomAllocator": "mob.simulation.allocation.approaches",
    "RoutingAllocator": "mob.simulation.allocation.approaches",
    "ScalingConfig": "mob.simulation.allocation.scaling",
    "make_allocator": "mob.simulation.allocation.approaches",
    "run_heterogeneous": "mob.simulation.allocation.experiment_heterogeneous",
    "run_mapping": "mob.simulation.allocation.experiment_mapping",
    "run_optimality": "mob.simulation.allocation.optimality",
    "run_scaling": "mob.simulation.allocation.scaling",
    "solve_routes": "mob.simulation.allocation.routing",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
