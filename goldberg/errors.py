"""Errors raised by the `goldberg` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations


class GoldbergError(Exception):
    """Base class of every error the `goldberg` package raises on purpose."""
