"""Contract tools: build, ABI argument audit, opcode budget, benchmarks, solvency, tealer."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "assemble": "mob.contracts.tools.build",
    "audit": "mob.contracts.tools.arg_audit",
    "bench_embedded": "mob.contracts.tools.bench",
    "build_all": "mob.contracts.tools.build",
    "check_market": "mob.contracts.tools.solvency",
    "findings": "mob.contracts.tools.static_analysis",
    "stale": "mob.contracts.tools.build",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
