"""Errors raised by the `simulation` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations


class SimulationError(Exception):
    """Base class of every error the `simulation` package raises on purpose."""
