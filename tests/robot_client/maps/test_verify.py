"""Trustless verification: an honest map passes; each kind of tampering is caught and named."""

from __future__ import annotations

import time
from typing import Any

import pytest
from algosdk import transaction
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.ipfs.unixfs import AddParams, compute_cid
from mob.robot_client.maps.arc3 import asset_url, canonical_json, metadata_bytes, metadata_hash
from mob.robot_client.maps.artifact import MapRequest, build_map
from mob.robot_client.maps.publish import PublishResult, asset_names, build_metadata, publish_map
from mob.robot_client.maps.publish_journal import PublishJournal
from mob.robot_client.maps.verify import MapJobSpec, VerifyReport, verify_asset

CELL = "8c754e649929dff"
OTHER_CELL = "8c754e649929bff"


class TamperingIpfs(IpfsClient):
    """A lying node: returns altered bytes for chosen CIDs."""

    def __init__(self, api: str, lies: dict[str, bytes]) -> None:
        super().__init__(api)
        self.lies = lies

    def cat(self, cid: str, **kw: Any) -> bytes:
        return self.lies[cid] if cid in self.lies else super().cat(cid, **kw)


@pytest.fixture(scope="module")
def published(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path_factory: pytest.TempPathFactory
) -> tuple[PublishResult, str]:
    sk, _ = localnet.new_account(5_000_000)
    art = build_map(MapRequest(cell=CELL, metres_per_pixel=0.1))
    with IpfsClient(ipfs_node.api) as ipfs:
        res = publish_map(
            art,
            ipfs=ipfs,
            algod=localnet.algod(),
            private_key=sk,
            journal=PublishJournal(tmp_path_factory.mktemp("j") / "j.jsonl"),
        )
    return res, sk


def _verify(localnet: LocalnetHandle, ipfs: IpfsClient, asset_id: int, **kw: Any) -> VerifyReport:
    return verify_asset(asset_id, algod=localnet.algod(), ipfs=ipfs, timeout=3.0, **kw)


def _mint(
    localnet: LocalnetHandle,
    sk: str,
    meta_raw: bytes,
    *,
    cell: str = CELL,
    total: int = 1,
    am: bytes | None = None,
    ipfs: IpfsClient,
) -> int:
    """Mint an ASA by hand (to build malformed NFTs)."""
    from algosdk import account

    cid = ipfs.add(meta_raw, AddParams()).cid
    unit, name = asset_names(cell, "map")
    algod = localnet.algod()
    txn = transaction.AssetCreateTxn(
        str(account.address_from_private_key(sk)),
        algod.suggested_params(),
        total,
        0,
        False,  # type: ignore[no-untyped-call]
        unit_name=unit,
        asset_name=name,
        url=asset_url(cid),
        metadata_hash=am if am is not None else metadata_hash(meta_raw),
    )
    txid = algod.send_transaction(txn.sign(sk))  # type: ignore[no-untyped-call]
    return int(transaction.wait_for_confirmation(algod, txid, 10)["asset-index"])


def test_honest_map_passes_with_spec(published, localnet: LocalnetHandle, ipfs: IpfsClient) -> None:  # type: ignore[no-untyped-def]
    res, _ = published
    spec = MapJobSpec(cell=CELL, kind="map", metres_per_pixel=0.1, sensors=["stereo-camera"])
    rep = _verify(localnet, ipfs, res.asset_id, spec=spec)
    assert rep.ok, rep.failed
    assert rep.metadata_cid == res.metadata_cid and rep.cell == CELL
    names = {c.name for c in rep.checks}
    assert {"metadata.cid", "metadata.am", "file.map.cid", "spec.cell", "spec.sensors"} <= names


def test_verify_through_a_second_node(
    published, localnet: LocalnetHandle, ipfs_node: NodeStatus, ipfs_peer: NodeStatus
) -> None:  # type: ignore[no-untyped-def]
    from mob.robot_client.ipfs.testing import connect_nodes

    res, _ = published
    connect_nodes(ipfs_peer, ipfs_node)
    with IpfsClient(ipfs_peer.api) as client_node:
        rep = verify_asset(res.asset_id, algod=localnet.algod(), ipfs=client_node, timeout=20)
    assert rep.ok, rep.failed


def test_changed_byte_in_the_map_is_caught(
    published, localnet: LocalnetHandle, ipfs_node: NodeStatus, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    res, _ = published
    good = ipfs.cat(res.map_cid)
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0x01
    with TamperingIpfs(str(ipfs_node.api), {res.map_cid: bytes(bad)}) as liar:
        rep = _verify(localnet, liar, res.asset_id)
    assert not rep.ok
    assert {"file.map.cid", "file.map.integrity"} <= set(rep.failed)
    assert "metadata.cid" not in rep.failed


def test_changed_metadata_is_caught(
    published, localnet: LocalnetHandle, ipfs_node: NodeStatus, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    res, sk = published
    raw = ipfs.cat(res.metadata_cid)
    forged = raw.replace(b'"pioneer":false', b'"pioneer":true')
    assert forged != raw
    # A node serving forged metadata under the real CID:
    with TamperingIpfs(str(ipfs_node.api), {res.metadata_cid: forged}) as liar:
        rep = _verify(localnet, liar, res.asset_id)
    assert {"metadata.cid", "metadata.am"} <= set(rep.failed)
    # An NFT minted with the original `am` but pointing at forged metadata:
    aid = _mint(localnet, sk, forged, am=metadata_hash(raw), ipfs=ipfs)
    rep2 = _verify(localnet, ipfs, aid)
    assert rep2.failed == ["metadata.am"]


def test_swapped_file_cid_is_caught(published, localnet: LocalnetHandle, ipfs: IpfsClient) -> None:  # type: ignore[no-untyped-def]
    res, sk = published
    import json

    from mob.robot_client.maps.arc3 import parse_metadata

    meta = parse_metadata(ipfs.cat(res.metadata_cid))
    other = build_map(MapRequest(cell=CELL, metres_per_pixel=0.1, terrain_seed=9))
    other_cid = ipfs.add(other.raster.data, AddParams()).cid
    obj = json.loads(metadata_bytes(meta))
    obj["properties"]["files"]["map"]["cid"] = other_cid  # integrity still of the original
    raw = canonical_json(obj)
    rep = _verify(localnet, ipfs, _mint(localnet, sk, raw, ipfs=ipfs))
    assert "file.map.integrity" in rep.failed and "metadata.am" not in rep.failed


def test_wrong_cell_is_caught(published, localnet: LocalnetHandle, ipfs: IpfsClient) -> None:  # type: ignore[no-untyped-def]
    res, sk = published
    rep = _verify(localnet, ipfs, res.asset_id, spec=MapJobSpec(cell=OTHER_CELL))
    assert rep.failed == ["spec.cell"]
    # Metadata of CELL on an asset named after another cell:
    raw = ipfs.cat(res.metadata_cid)
    rep2 = _verify(localnet, ipfs, _mint(localnet, sk, raw, cell=OTHER_CELL, ipfs=ipfs))
    assert {"asset.unit_name", "asset.asset_name"} <= set(rep2.failed)


def test_spec_resolution_and_sensors(published, localnet: LocalnetHandle, ipfs: IpfsClient) -> None:  # type: ignore[no-untyped-def]
    res, _ = published
    spec = MapJobSpec.model_validate(
        {"cell": CELL, "resolution_m": 0.05, "sensors": ["lidar"], "extra": "ignored"}
    )
    rep = _verify(localnet, ipfs, res.asset_id, spec=spec)
    assert set(rep.failed) == {"spec.resolution", "spec.sensors"}


def test_non_nft_and_missing_assets(published, localnet: LocalnetHandle, ipfs: IpfsClient) -> None:  # type: ignore[no-untyped-def]
    res, sk = published
    raw = ipfs.cat(res.metadata_cid)
    rep = _verify(localnet, ipfs, _mint(localnet, sk, raw, total=10, ipfs=ipfs))
    assert rep.failed == ["asset.total_one"]
    rep2 = _verify(localnet, ipfs, 987654321)
    assert rep2.failed == ["asset.exists"] and "not found" in rep2.checks[0].detail


def test_metadata_no_node_has_fails_in_bounded_time(
    published, localnet: LocalnetHandle, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    from algosdk import account

    _, sk = published
    ghost = compute_cid(b'{"ghost":' + str(time.time()).encode() + b"}")
    unit, name = asset_names(CELL, "map")
    algod = localnet.algod()
    txn = transaction.AssetCreateTxn(
        str(account.address_from_private_key(sk)),
        algod.suggested_params(),
        1,
        0,
        False,  # type: ignore[no-untyped-call]
        unit_name=unit,
        asset_name=name,
        url=asset_url(ghost),
        metadata_hash=metadata_hash(b"ghost"),
    )
    aid = int(
        transaction.wait_for_confirmation(algod, algod.send_transaction(txn.sign(sk)), 10)[
            "asset-index"
        ]
    )  # type: ignore[no-untyped-call]
    t0 = time.monotonic()
    rep = verify_asset(aid, algod=algod, ipfs=ipfs, timeout=1.0)
    assert time.monotonic() - t0 < 10
    assert rep.failed == ["metadata.fetched"]
    assert (
        "not found within"
        in rep.checks[[c.name for c in rep.checks].index("metadata.fetched")].detail
    )


def test_oversized_metadata_is_refused(
    published, localnet: LocalnetHandle, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    from mob.robot_client.maps.arc3 import MAX_METADATA_BYTES

    _, sk = published
    big = b'{"pad":"' + b"x" * MAX_METADATA_BYTES + b'"}'
    rep = _verify(localnet, ipfs, _mint(localnet, sk, big, ipfs=ipfs))
    assert "metadata.fetched" in rep.failed
    assert "limit" in next(c.detail for c in rep.checks if c.name == "metadata.fetched")


def test_build_metadata_is_pure() -> None:
    art = build_map(MapRequest(cell=CELL, metres_per_pixel=0.1))
    cids = {k: compute_cid(f.data) for k, f in art.files().items()}
    kw: dict[str, Any] = dict(
        provider="A" * 58, cids=cids, params=AddParams(), created_time="2026-12-13T05:00:00.000000Z"
    )
    assert metadata_bytes(build_metadata(art, **kw)) == metadata_bytes(build_metadata(art, **kw))


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    pos=st.integers(min_value=0),
    bit=st.integers(min_value=0, max_value=7),
    which=st.sampled_from(["map", "sidecar", "preview"]),
)
def test_any_flipped_bit_in_any_file_is_caught(
    published, localnet: LocalnetHandle, ipfs_node: NodeStatus, pos: int, bit: int, which: str
) -> None:  # type: ignore[no-untyped-def]
    res, _ = published
    cid = {"map": res.map_cid, "sidecar": res.sidecar_cid, "preview": res.preview_cid}[which]
    with IpfsClient(str(ipfs_node.api)) as honest:
        good = bytearray(honest.cat(cid))
    good[pos % len(good)] ^= 1 << bit
    with TamperingIpfs(str(ipfs_node.api), {cid: bytes(good)}) as liar:
        rep = _verify(localnet, liar, res.asset_id)
    assert f"file.{which}.cid" in rep.failed and f"file.{which}.integrity" in rep.failed


class TamperingBlocks(IpfsClient):
    """A lying node at the block level: flips a byte in one block."""

    def __init__(self, api: str, bad: str) -> None:
        super().__init__(api)
        self.bad = bad

    def block_get(self, cid: str, **kw: Any) -> bytes:
        data = super().block_get(cid, **kw)
        return bytes([data[0] ^ 1]) + data[1:] if cid == self.bad else data


def test_block_walk_mode(
    published, localnet: LocalnetHandle, ipfs_node: NodeStatus, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    res, _ = published
    rep = _verify(localnet, ipfs, res.asset_id, method="blocks")
    assert rep.ok, rep.failed
    assert "block walk" in next(c.detail for c in rep.checks if c.name == "file.map.cid")
    with TamperingBlocks(str(ipfs_node.api), res.preview_cid) as liar:
        bad = _verify(localnet, liar, res.asset_id, method="blocks")
    assert bad.failed == ["file.preview.cid"]


def test_delivered_map_made_or_bought(
    published, localnet: LocalnetHandle, ipfs: IpfsClient
) -> None:  # type: ignore[no-untyped-def]
    """`verify_delivered`: a map made for the job must name its provider and Job app; one the
    provider did not mint passes only as the registry's map of the cell (`lineage.registered`)."""
    from algosdk import account

    from mob.robot_client.maps.verify import verify_delivered

    res, sk = published
    minter = str(account.address_from_private_key(sk))
    _, someone = account.generate_account()  # type: ignore[no-untyped-call]
    spec = MapJobSpec(cell=CELL, kind="map", metres_per_pixel=0.1)
    algod = localnet.algod()

    def check(provider: str, registered: int | None) -> VerifyReport:
        return verify_delivered(
            res.asset_id,
            algod=algod,
            ipfs=ipfs,
            spec=spec,
            provider=provider,
            job_app_id=0,  # published outside a job
            registered_asset=lambda: registered,
            timeout=3.0,
        )

    made = check(minter, None)
    assert made.ok, made.failed
    assert "lineage.registered" not in {c.name for c in made.checks}
    bought = check(someone, res.asset_id)  # the registry names it: a bought map
    assert bought.ok, bought.failed
    assert "lineage.registered" in {c.name for c in bought.checks}
    stray = check(someone, res.asset_id + 1)  # someone else's map the registry does not name
    assert not stray.ok and stray.failed == ["lineage.registered"]
    own_again = check(minter, res.asset_id)  # the pioneer bought its own map back
    assert own_again.ok and "lineage.registered" in {c.name for c in own_again.checks}
