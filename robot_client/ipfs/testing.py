"""Test and benchmark helpers: real IPFS nodes on free loopback ports, stopped afterwards."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus, start, stop


@contextmanager
def running_node(data_dir: Path) -> Iterator[NodeStatus]:
    """A fresh node under `data_dir` on free ports; stopped (not left running) on exit."""
    st = start(data_dir, api_port=None, swarm_port=None)
    try:
        yield st
    finally:
        stop(data_dir)


def connect_nodes(a: NodeStatus, b: NodeStatus) -> None:
    """Dial node `b` from node `a` over the swarm (loopback)."""
    assert a.api and b.swarm
    with IpfsClient(a.api) as c:
        c.swarm_connect(b.swarm)
