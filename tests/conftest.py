"""Session fixtures shared by every test suite: one real localnet for the whole run.

Set ALGOD_SERVER (and ALGOD_TOKEN, ALGOD_DISPENSER_MNEMONIC) to run the same tests against an
external algod such as AlgoKit LocalNet instead of the embedded node.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from mob.localnet.testing import LocalnetHandle, embedded, external


@pytest.fixture(scope="session")
def localnet() -> Iterator[LocalnetHandle]:
    """A running algod: the embedded localnet, or ALGOD_SERVER when that is set."""
    if os.environ.get("ALGOD_SERVER"):
        yield external()
        return
    with embedded() as handle:
        yield handle


@pytest.fixture(scope="session")
def algod(localnet: LocalnetHandle):  # type: ignore[no-untyped-def]
    return localnet.algod()
