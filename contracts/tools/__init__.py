"""Contract tools: build, ABI argument audit, opcode budget, benchmarks, solvency, tealer."""

from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
