"""IPFS for mob: the embedded node (js-ipfs serving the Kubo RPC), an RPC client, and a local
UnixFS DAG builder that recomputes CIDs so nothing a node says has to be trusted."""

from mob.robot_client.ipfs.client import AddResult, IpfsClient, connect, resolve_api
from mob.robot_client.ipfs.node import NodeStatus, default_data_dir, start, status, stop
from mob.robot_client.ipfs.unixfs import AddParams, build_dag, compute_cid, verify_block

__all__ = [
    "AddParams",
    "AddResult",
    "IpfsClient",
    "NodeStatus",
    "build_dag",
    "compute_cid",
    "connect",
    "default_data_dir",
    "resolve_api",
    "start",
    "status",
    "stop",
    "verify_block",
]
