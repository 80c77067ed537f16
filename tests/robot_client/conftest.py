"""IPFS fixtures: two real js-ipfs nodes for the session (robot and client), on free loopback
ports, in temporary directories, stopped at the end."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.ipfs.testing import running_node


@pytest.fixture(scope="session")
def ipfs_node(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NodeStatus]:
    """The robot's node."""
    with running_node(tmp_path_factory.mktemp("ipfs-robot")) as st:
        yield st


@pytest.fixture(scope="session")
def ipfs_peer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NodeStatus]:
    """A second node (the client's), not connected to the first until a test dials it."""
    with running_node(tmp_path_factory.mktemp("ipfs-client")) as st:
        yield st


@pytest.fixture
def ipfs(ipfs_node: NodeStatus) -> Iterator[IpfsClient]:
    assert ipfs_node.api
    with IpfsClient(ipfs_node.api) as c:
        yield c


@pytest.fixture
def journal_path(tmp_path: Path) -> Path:
    return tmp_path / "publish-journal.jsonl"
