"""Errors raised by the `goldberg` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations

from mob.core.errors import MobError


class GoldbergError(MobError):
    """Base class of every error the `goldberg` package raises on purpose."""


class GoldbergParameterError(GoldbergError, ValueError):
    """Goldberg parameters (l, m), a radius or a wanted edge are out of range."""


class CellError(GoldbergError, ValueError):
    """A cell id, resolution or coordinate is invalid."""


class GridNavigationError(GoldbergError, RuntimeError):
    """H3 cannot walk the grid here (usually across a pentagon's distortion)."""


class EncodingError(GoldbergError, ValueError):
    """A cell cannot be encoded into, or decoded from, an ASA unit or asset name."""
