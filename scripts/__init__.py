"""Entry points of the `mob` command; no logic lives here."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "app": "mob.scripts.cli",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
