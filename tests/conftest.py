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


#: Fixtures that start or reach a live service (algod/KMD/indexer, an IPFS node): a test that
#: uses one, directly or through another fixture, is an integration test.
SERVICE_FIXTURES = frozenset({"localnet", "algod", "ipfs", "ipfs_node", "ipfs_peer"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that needs a service `integration`, so that `pytest -m "not
    integration"` is the fast lane (modules that open Zenoh sessions or run daemons and CLIs
    as subprocesses mark themselves)."""
    for item in items:
        if SERVICE_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)
