"""Assertion helpers for the contract tests."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from mob.contracts.errors import RuleViolation, TransactionRejected

MIN_FEE = 1_000


@contextmanager
def fails(rule: str) -> Iterator[None]:
    """The block must be refused by the contract rule `rule` (named from the TEAL source map)."""
    with pytest.raises(RuleViolation) as info:
        yield
    assert info.value.rule == rule, f"expected rule {rule!r}, got {info.value.rule!r}: {info.value}"


@contextmanager
def rejected(fragment: str) -> Iterator[None]:
    """The block must be refused (by the protocol or the router, not necessarily by a named
    rule) with a message containing `fragment`."""
    with pytest.raises(TransactionRejected) as info:
        yield
    assert fragment in info.value.message, info.value.message
