"""The embedded node's lifecycle and every RPC call mob uses, against a real js-ipfs."""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import pytest

from mob.robot_client.ipfs import node
from mob.robot_client.ipfs.client import IpfsClient, canonical_cid, normalise_api, resolve_api
from mob.robot_client.ipfs.errors import (
    IpfsNotFoundError,
    IpfsParamError,
    IpfsUnavailableError,
)
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.ipfs.paths import read_api_file
from mob.robot_client.ipfs.unixfs import AddParams, build_dag, compute_cid

pytestmark = pytest.mark.integration  # IPFS node processes


def test_lifecycle_start_status_stop(tmp_path: Path) -> None:
    d = tmp_path / "n"
    assert not node.status(d).running
    st = node.start(d, api_port=None, swarm_port=None)
    try:
        assert st.running and st.api and st.peer_id and st.pid
        assert (d / "node.pid").read_text().strip() == str(st.pid)
        assert read_api_file(d) == st.api
        again = node.start(d, api_port=None, swarm_port=None)  # idempotent
        assert again.pid == st.pid
        with IpfsClient(st.api) as c:
            assert c.id().peer_id == st.peer_id
    finally:
        stopped = node.stop(d)
    assert not stopped.running and not (d / "node.pid").exists()
    assert not node.status(d).running
    with pytest.raises(httpx.TransportError):
        httpx.post(f"{st.api}/api/v0/id", timeout=2)
    node.stop(d)  # stopping twice is fine


def test_stale_state_reads_as_stopped(tmp_path: Path) -> None:
    (tmp_path / "node.json").write_text(json.dumps({"pid": 2**22 + 7, "api": "http://x:1"}))
    assert not node.status(tmp_path).running


def test_port_in_use_is_refused(tmp_path: Path, ipfs_node: NodeStatus) -> None:
    from mob.robot_client.ipfs.errors import IpfsNodeError

    with pytest.raises(IpfsNodeError, match="--api-port"):
        node.start(tmp_path, api_port=ipfs_node.api_port, swarm_port=None)


def test_add_cat_block_pin(ipfs: IpfsClient) -> None:
    data = bytes(range(256)) * 2000  # 512000 bytes: 2 chunks + root
    params = AddParams()
    res = ipfs.add(data, params, name="x.bin")
    dag = build_dag(data, params)
    assert res.cid == dag.cid
    assert ipfs.cat(res.cid) == data
    assert ipfs.cat(res.cid, max_bytes=10) == data[:11]
    for cid, block in dag.blocks.items():
        assert ipfs.block_get(cid) == block
        assert ipfs.block_stat(cid).size == len(block)
    assert ipfs.pin_ls(res.cid) == {res.cid: "recursive"}
    assert res.cid in ipfs.pin_ls()
    ipfs.pin_rm(res.cid)
    assert ipfs.pin_ls(res.cid) == {}
    ipfs.pin_add(res.cid)
    assert ipfs.pin_ls(res.cid) == {res.cid: "recursive"}


def test_id_version_swarm(ipfs: IpfsClient, ipfs_node: NodeStatus) -> None:
    nid = ipfs.id()
    assert nid.peer_id == ipfs_node.peer_id
    assert "js-ipfs" in nid.agent_version
    assert ipfs.version()["Version"]
    assert isinstance(ipfs.swarm_peers(), list)


def test_missing_cid_is_a_bounded_wait(ipfs: IpfsClient) -> None:
    nobody = compute_cid(b"no node anywhere has these bytes " + str(time.time()).encode())
    t0 = time.monotonic()
    with pytest.raises(IpfsNotFoundError, match=r"not found within|no answer within"):
        ipfs.cat(nobody, timeout=1.0)
    assert time.monotonic() - t0 < 8.0


def test_bad_cid_and_unavailable_node() -> None:
    with IpfsClient("http://127.0.0.1:9") as c:
        with pytest.raises(IpfsParamError, match="cid: not a valid CID"):
            c.cat("not-a-cid")
        with pytest.raises(IpfsUnavailableError, match="IPFS_API"):
            c.id()


def test_api_address_forms(monkeypatch: pytest.MonkeyPatch) -> None:
    assert normalise_api("/ip4/127.0.0.1/tcp/5001") == "http://127.0.0.1:5001"
    assert normalise_api("127.0.0.1:5001/") == "http://127.0.0.1:5001"
    monkeypatch.setenv("IPFS_API", "http://10.0.0.1:5001")
    assert resolve_api() == "http://10.0.0.1:5001"
    assert canonical_cid("zb2rhfwkfq7UWMBcsjPymkLAsTkzNCEfZMctVq1GoTqh1yZ4S").startswith("bafkrei")


@pytest.mark.parametrize(
    "api", ["\u00e9\u221e", "localhost:99999", "http://:5001", "localhost:0", "http://a b:1"]
)
def test_an_endpoint_no_http_client_can_dial_is_refused_naming_it(api: str) -> None:
    from mob.robot_client.ipfs.errors import IpfsParamError

    with pytest.raises(IpfsParamError, match="IPFS_API"):
        normalise_api(api)
    assert normalise_api("localhost:5001") == "http://localhost:5001"
    assert normalise_api("https://[::1]:5001/api/v0") == "https://[::1]:5001"


@pytest.mark.parametrize(
    "name",
    ['a"b.png', "line\r\nbreak", "mond-\u00fc\u263e.bin", "back\\slash", "a/b", "x%2Fy", "/"],
)
def test_add_takes_any_file_name_and_keeps_one_connection(ipfs_node: NodeStatus, name: str) -> None:
    # the multipart body is ours (http.client, not httpx): a name that would end the quoted
    # filename or the header line, or that the node would read as directories, must not break
    # the request or change the content's CID
    data = name.encode() * 100
    with IpfsClient(ipfs_node.api) as c:
        res = c.add(data, AddParams(), name=name)
        assert res.cid == compute_cid(data, AddParams()) and res.name == name
        assert c.cat(res.cid) == data
        c.pin_rm(res.cid)
        assert c._pool.opened == 1  # every request on one kept-alive connection


def test_a_node_that_stops_reads_as_unavailable(tmp_path: Path) -> None:
    st = node.start(tmp_path / "n", api_port=None, swarm_port=None)
    c = IpfsClient(st.api)
    try:
        assert c.id().peer_id == st.peer_id  # a kept-alive connection is now open
        node.stop(tmp_path / "n")
        with pytest.raises(IpfsUnavailableError, match="IPFS_API: no IPFS RPC"):
            c.id()
    finally:
        c.close()
        node.stop(tmp_path / "n")
