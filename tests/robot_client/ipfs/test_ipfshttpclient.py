"""`ipfshttpclient` against the embedded node: it fetches what mob publishes and publishes with
the CIDs mob computes locally (robot_client/ipfs/compat.py)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from multiformats import CID

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.ipfs import compat
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.ipfs.unixfs import compute_cid
from mob.robot_client.maps.arc3 import parse_metadata
from mob.robot_client.maps.artifact import MapRequest, build_map
from mob.robot_client.maps.publish import publish_map
from mob.robot_client.maps.publish_journal import PublishJournal

pytestmark = pytest.mark.integration

CELL = "8c754e649929dff"


@pytest.fixture
def py_ipfs(ipfs_node: NodeStatus):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # urllib3's `strict` deprecation
        c = compat.client(ipfs_node.api)
        yield c
        c.close()


def test_multiaddr_forms() -> None:
    assert compat.multiaddr("http://127.0.0.1:5001") == "/ip4/127.0.0.1/tcp/5001/http"
    assert compat.multiaddr("/ip4/10.0.0.2/tcp/5002") == "/ip4/10.0.0.2/tcp/5002/http"
    assert compat.multiaddr("https://ipfs.example:8443") == "/dns/ipfs.example/tcp/8443/https"


def test_fetches_a_published_map(
    py_ipfs, localnet: LocalnetHandle, ipfs: IpfsClient, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    art = build_map(MapRequest(cell=CELL, metres_per_pixel=0.2))
    sk, _addr = localnet.new_account(2_000_000)
    res = publish_map(
        art,
        ipfs=ipfs,
        algod=localnet.algod(),
        private_key=sk,
        journal=PublishJournal(tmp_path / "publish.jsonl"),
        job_app_id=7,
        price_microalgos=1,
    )
    meta = parse_metadata(py_ipfs.cat(res.metadata_cid))
    assert meta.properties.files["map"].cid == res.map_cid
    for key, f in art.files().items():
        got = py_ipfs.cat(meta.properties.files[key].cid)
        assert got == f.data
        assert compute_cid(got) == meta.properties.files[key].cid


@pytest.mark.parametrize("size", [0, 350, 262_144, 700_001])  # empty, one leaf, edge, 3 chunks
def test_publishes_with_mobs_cids(py_ipfs, ipfs: IpfsClient, tmp_path: Path, size: int) -> None:  # type: ignore[no-untyped-def]
    art = build_map(MapRequest(cell=CELL, metres_per_pixel=0.2))
    data = (art.files()["map"].data * (size // 350 + 1))[:size]
    path = tmp_path / "map.bin"
    path.write_bytes(data)
    added = py_ipfs.add(str(path), **compat.add_kwargs())
    # js-ipfs answers CIDv1 in base58btc, mob prints base32: compare the CIDs, not the strings
    assert CID.decode(added["Hash"]) == CID.decode(compute_cid(data))
    assert ipfs.cat(compute_cid(data)) == data
