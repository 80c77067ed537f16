"""Errors raised by the `contracts` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations


class ContractsError(Exception):
    """Base class of every error the `contracts` package raises on purpose."""
