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

#: Under `make test` (pytest-xdist, two workers, `--dist loadgroup`) every module's tests run
#: on one worker, in order (some build on their module fixture's market: a map made, then
#: bought), and these modules all on the same one, one after another: each emulated mesh runs
#: ns-3 in real time on a core and the fault matrix runs three market cells side by side, so
#: two of them at once would starve each other's clocks.
SERIAL_MODULES = frozenset(
    {
        "tests/simulation/emulation/test_mesh_emulation.py",
        "tests/simulation/emulation/test_mesh_market.py",
        "tests/robot_client/tools/test_mesh_demo.py",
        "tests/robot_client/tools/test_fault_matrix.py",
    }
)


@pytest.hookimpl(tryfirst=True)  # before xdist reads the groups into the node ids
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that needs a service `integration`, so that `pytest -m "not
    integration"` is the fast lane (modules that open Zenoh sessions or run daemons and CLIs
    as subprocesses mark themselves); one xdist group per module, the SERIAL_MODULES in one."""
    root = config.rootpath
    for item in items:
        module = item.path.relative_to(root).as_posix()
        if module in SERIAL_MODULES:
            group = "serial"
        elif module.startswith("tests/contracts/"):
            group = "contracts"  # one solvency watcher follows their markets block by block
        else:
            group = module
        item.add_marker(pytest.mark.xdist_group(group))
        if SERVICE_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)
