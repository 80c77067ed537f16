"""ARC-3 metadata: canonical bytes, `am`, URL form, schema and limits."""

from __future__ import annotations

import hashlib
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mob.robot_client.errors import Arc3Error
from mob.robot_client.ipfs.unixfs import AddParams, compute_cid
from mob.robot_client.maps.arc3 import (
    MAX_METADATA_BYTES,
    Arc3Metadata,
    asset_url,
    canonical_json,
    cid_from_url,
    integrity,
    metadata_bytes,
    metadata_hash,
    parse_metadata,
)
from mob.robot_client.maps.artifact import MapRequest, build_map
from mob.robot_client.maps.publish import build_metadata

PROVIDER = "KF22ZNXXETF7KGD4TDZDWP575QCFB3W6L7QJK3LTKXJBGUE7CGEDV47Y64"


@pytest.fixture(scope="module")
def meta() -> Arc3Metadata:
    art = build_map(MapRequest(cell="8c754e649929dff", metres_per_pixel=0.1))
    cids = {k: compute_cid(f.data) for k, f in art.files().items()}
    return build_metadata(
        art,
        provider=PROVIDER,
        cids=cids,
        params=AddParams(),
        job_app_id=1234,
        created_round=7,
        created_time="2026-12-13T05:00:00.000000Z",
        price_microalgos=5000,
        pioneer=True,
    )


def test_round_trip_and_am(meta: Arc3Metadata) -> None:
    raw = metadata_bytes(meta)
    assert parse_metadata(raw) == meta
    assert metadata_hash(raw) == hashlib.sha256(raw).digest()
    assert b" " not in raw.replace(b"Moon cell", b"").split(b'"description"')[0]
    p = meta.properties
    assert meta.image == f"ipfs://{p.files['preview'].cid}"
    assert meta.name == "mob-map-8c754e649929dff" and meta.decimals == 0
    assert p.pioneer and p.price_microalgos == 5000 and p.job_app_id == 1234


def test_non_canonical_or_malformed_is_refused(meta: Arc3Metadata) -> None:
    obj = json.loads(metadata_bytes(meta))
    pretty = json.dumps(obj, indent=1).encode()
    with pytest.raises(Arc3Error, match="canonical"):
        parse_metadata(pretty)
    assert parse_metadata(pretty, require_canonical=False) == meta
    with pytest.raises(Arc3Error, match="not UTF-8 JSON"):
        parse_metadata(b"{not json")
    with pytest.raises(Arc3Error, match="top level"):
        parse_metadata(b"[1,2]")
    bad = dict(obj, image="https://example.org/x.png")
    with pytest.raises(Arc3Error, match="image"):
        parse_metadata(canonical_json(bad))
    del obj["properties"]["files"]["map"]
    with pytest.raises(Arc3Error, match=r"properties\.files"):
        parse_metadata(canonical_json(obj))
    with pytest.raises(Arc3Error, match="limit"):
        parse_metadata(b" " * (MAX_METADATA_BYTES + 1))
    with pytest.raises(Arc3Error, match="NaN"):
        canonical_json({"x": float("nan")})


def test_url_form() -> None:
    cid = compute_cid(b"{}")
    url = asset_url(cid)
    assert url == f"ipfs://{cid}#arc3" and cid_from_url(url) == cid
    for bad in (f"ipfs://{cid}", f"https://{cid}#arc3", "ipfs://#arc3", f"ipfs://{cid}/x#arc3"):
        with pytest.raises(Arc3Error, match="url"):
            cid_from_url(bad)


def test_integrity_form() -> None:
    assert integrity(b"") == "sha256-47DEQpj8HBSa+/TImW+5JCeuQeRkm5NMpJWZG3hSuFU="


@given(st.dictionaries(st.text(max_size=5), st.integers() | st.text(max_size=5), max_size=6))
def test_canonical_is_order_independent(d: dict[str, object]) -> None:
    rev = dict(reversed(list(d.items())))
    assert canonical_json(d) == canonical_json(rev)
    assert json.loads(canonical_json(d)) == d
