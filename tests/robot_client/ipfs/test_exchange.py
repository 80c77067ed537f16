"""Two nodes on loopback: the robot's publishes, the client's fetches by CID via the swarm."""

from __future__ import annotations

import os

from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.ipfs.testing import connect_nodes
from mob.robot_client.ipfs.unixfs import AddParams, build_dag


def test_client_node_fetches_robot_content(ipfs_node: NodeStatus, ipfs_peer: NodeStatus) -> None:
    assert ipfs_node.api and ipfs_peer.api
    data = os.urandom(700_000)  # 3 chunks: the DAG travels block by block over bitswap
    with IpfsClient(ipfs_node.api) as robot, IpfsClient(ipfs_peer.api) as client:
        cid = robot.add(data, AddParams()).cid
        connect_nodes(ipfs_peer, ipfs_node)
        assert any(p["peer"] == ipfs_node.peer_id for p in client.swarm_peers())
        got = client.cat(cid, timeout=20)
        assert got == data
        # The client trusts nothing: its copy rebuilds to the same CID locally.
        assert build_dag(got, AddParams()).cid == cid
        # And the blocks are now in the client's own store.
        assert client.block_stat(cid).size > 0
