"""Errors raised by the make-or-buy engine: one base class, leaves mix in stdlib types."""

from __future__ import annotations

from mob.core.errors import MobError


class EngineError(MobError):
    """Base class of every error the engine raises on purpose."""


class DatasheetError(EngineError, ValueError):
    """A datasheet is unknown or its data is invalid."""


class UnknownDatasheetError(DatasheetError, KeyError):
    """No shipped datasheet has the requested name."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown datasheet"


class TaskError(EngineError, ValueError):
    """A task or job description is invalid."""


class CostModelError(EngineError, ValueError):
    """The cost model got parameters it cannot price with."""


class PricingError(EngineError, ValueError):
    """Vectorised pricing inputs are inconsistent."""


class ProcurementError(EngineError, RuntimeError):
    """The client-side procurement could not proceed."""
