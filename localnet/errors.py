"""Errors raised by the `localnet` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations


class LocalnetError(Exception):
    """Base class of every error the `localnet` package raises on purpose."""
