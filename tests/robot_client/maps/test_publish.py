"""Publishing: pin + mint against a real IPFS node and the localnet; idempotent via the journal."""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import pytest
from algosdk import encoding

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.errors import NftError, PublishError
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.maps.arc3 import metadata_hash, parse_metadata
from mob.robot_client.maps.artifact import MapRequest, build_map
from mob.robot_client.maps.publish import publish_map
from mob.robot_client.maps.publish_journal import PublishJournal

CELL = "8c754e649929dff"


@pytest.fixture(scope="module")
def art():  # type: ignore[no-untyped-def]
    return build_map(MapRequest(cell=CELL, metres_per_pixel=0.1))


def _created(localnet: LocalnetHandle, addr: str) -> list[dict[str, Any]]:
    info: Any = localnet.algod().account_info(addr)
    return list(info.get("created-assets", []) or [])


def test_publish_pins_and_mints_an_arc3_nft(
    art, localnet: LocalnetHandle, ipfs: IpfsClient, journal_path: Path
) -> None:  # type: ignore[no-untyped-def]
    sk, addr = localnet.new_account(2_000_000)
    res = publish_map(
        art,
        ipfs=ipfs,
        algod=localnet.algod(),
        private_key=sk,
        journal=PublishJournal(journal_path),
        job_app_id=42,
        price_microalgos=9,
    )
    info: Any = localnet.algod().asset_info(res.asset_id)
    prm = info["params"]
    assert prm["total"] == 1 and prm["decimals"] == 0 and prm["creator"] == addr
    assert prm["url"] == f"ipfs://{res.metadata_cid}#arc3"
    assert prm["unit-name"] == res.unit_name and prm["name"] == f"mob-map-{CELL}"
    for role in ("manager", "reserve", "freeze", "clawback"):
        assert not prm.get(role), role  # immutable by default
    raw = ipfs.cat(res.metadata_cid)
    assert base64.b64decode(prm["metadata-hash"]) == metadata_hash(raw)
    meta = parse_metadata(raw)
    assert meta.properties.files["map"].cid == res.map_cid
    assert meta.properties.job_app_id == 42 and meta.properties.provider == addr
    for cid in (res.map_cid, res.sidecar_cid, res.preview_cid, res.metadata_cid):
        assert ipfs.pin_ls(cid) == {cid: "recursive"}
    assert not res.reused


def test_second_run_never_mints_twice(
    art, localnet: LocalnetHandle, ipfs: IpfsClient, journal_path: Path
) -> None:  # type: ignore[no-untyped-def]
    sk, addr = localnet.new_account(2_000_000)
    first = publish_map(
        art, ipfs=ipfs, algod=localnet.algod(), private_key=sk, journal=PublishJournal(journal_path)
    )
    second = publish_map(
        art, ipfs=ipfs, algod=localnet.algod(), private_key=sk, journal=PublishJournal(journal_path)
    )
    assert second.reused and second.asset_id == first.asset_id
    assert second.metadata_cid == first.metadata_cid
    assert len(_created(localnet, addr)) == 1
    # Journal lost: the chain (creator's assets + their metadata) still prevents a second mint.
    third = publish_map(
        art,
        ipfs=ipfs,
        algod=localnet.algod(),
        private_key=sk,
        journal=PublishJournal(journal_path.with_name("other.jsonl")),
    )
    assert third.reused and third.asset_id == first.asset_id
    assert len(_created(localnet, addr)) == 1


def test_crash_after_signing_resumes_with_the_same_txn(
    art,
    localnet: LocalnetHandle,
    ipfs: IpfsClient,
    journal_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # type: ignore[no-untyped-def]
    sk, addr = localnet.new_account(2_000_000)
    algod = localnet.algod()

    def crash(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt("power cut between journal write and send")

    monkeypatch.setattr(algod, "send_raw_transaction", crash)
    with pytest.raises(KeyboardInterrupt):
        publish_map(
            art, ipfs=ipfs, algod=algod, private_key=sk, journal=PublishJournal(journal_path)
        )
    rec = PublishJournal(journal_path).records()[0]
    assert rec.stage == "signed" and rec.txid
    res = publish_map(
        art, ipfs=ipfs, algod=localnet.algod(), private_key=sk, journal=PublishJournal(journal_path)
    )
    assert res.txid == rec.txid  # the very same signed transaction was sent
    assert len(_created(localnet, addr)) == 1
    assert PublishJournal(journal_path).records()[0].stage == "minted"


def test_bad_inputs_mint_nothing(
    art, localnet: LocalnetHandle, ipfs: IpfsClient, journal_path: Path
) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(NftError, match="private_key"):
        publish_map(
            art,
            ipfs=ipfs,
            algod=localnet.algod(),
            private_key="nope",
            journal=PublishJournal(journal_path),
        )
    sk, addr = localnet.new_account(2_000_000)
    from mob.robot_client.maps.publish import MintOptions

    with pytest.raises(NftError, match="clawback"):
        publish_map(
            art,
            ipfs=ipfs,
            algod=localnet.algod(),
            private_key=sk,
            journal=PublishJournal(journal_path),
            options=MintOptions(clawback="X"),
        )
    from mob.robot_client.errors import Arc3Error
    from mob.robot_client.maps.arc3 import MAX_FILE_BYTES

    huge = art.model_copy(
        update={"raster": art.raster.model_copy(update={"data": bytes(MAX_FILE_BYTES + 1)})}
    )
    with pytest.raises(Arc3Error, match=r"map: .* exceeds"):
        publish_map(
            huge,
            ipfs=ipfs,
            algod=localnet.algod(),
            private_key=sk,
            journal=PublishJournal(journal_path),
        )
    assert not journal_path.exists()
    # Node down: the intent is journalled (CIDs named), nothing minted; a rerun resumes.
    with IpfsClient("http://127.0.0.1:9") as dead, pytest.raises(PublishError, match="pin"):
        publish_map(
            art,
            ipfs=dead,
            algod=localnet.algod(),
            private_key=sk,
            journal=PublishJournal(journal_path),
        )
    rec = PublishJournal(journal_path).records()[0]
    assert rec.stage == "intent" and set(rec.cids) == {"map", "sidecar", "preview", "metadata"}
    assert _created(localnet, addr) == []
    res = publish_map(
        art, ipfs=ipfs, algod=localnet.algod(), private_key=sk, journal=PublishJournal(journal_path)
    )
    assert res.metadata_cid == rec.cids["metadata"]
    # An unfunded account: algod refuses, nothing is created, the error is journalled.
    sk2, addr2 = localnet.new_account(0)
    with pytest.raises(PublishError, match="refused"):
        publish_map(
            art,
            ipfs=ipfs,
            algod=localnet.algod(),
            private_key=sk2,
            journal=PublishJournal(journal_path),
        )
    assert encoding.is_valid_address(addr2) and _created(localnet, addr2) == []


def test_each_job_of_a_cell_mints_its_own_nft_idempotently_per_job(
    localnet: LocalnetHandle, ipfs: IpfsClient, journal_path: Path
) -> None:
    """Issue 20: a second job for the same cell is a new NFT (the journal keys on the job),
    and a rerun of one job - even with the journal lost - reuses that job's NFT."""
    from mob.robot_client.maps.verify import verify_asset

    sk, addr = localnet.new_account(3_000_000)
    algod = localnet.algod()

    def job_art(app: int, t: str):  # type: ignore[no-untyped-def]
        return build_map(
            MapRequest(
                cell=CELL, metres_per_pixel=0.1, job_app_id=app, provider=addr, survey_time=t
            )
        )

    a1, a2 = job_art(501, "2026-12-18T12:00:00.000000Z"), job_art(502, "2026-12-18T13:00:00.000Z")
    j = PublishJournal(journal_path)
    r1 = publish_map(a1, ipfs=ipfs, algod=algod, private_key=sk, journal=j)
    r2 = publish_map(a2, ipfs=ipfs, algod=algod, private_key=sk, journal=j)
    assert not r1.reused and not r2.reused and r1.asset_id != r2.asset_id
    meta = parse_metadata(ipfs.cat(r2.metadata_cid)).properties
    assert (meta.job_app_id, meta.provider, meta.survey_time) == (
        502,
        addr,
        "2026-12-18T13:00:00.000Z",
    )
    rep = verify_asset(r2.asset_id, algod=algod, ipfs=ipfs)
    assert rep.ok, rep.failed
    # rerun of job 501 after a restart: the same bytes, the same NFT
    again = publish_map(
        job_art(501, "2026-12-18T12:00:00.000000Z"),
        ipfs=ipfs,
        algod=algod,
        private_key=sk,
        journal=PublishJournal(journal_path),
    )
    assert again.reused and again.asset_id == r1.asset_id
    lost = publish_map(
        a2,
        ipfs=ipfs,
        algod=algod,
        private_key=sk,
        journal=PublishJournal(journal_path.with_name("x")),
    )
    assert lost.reused and lost.asset_id == r2.asset_id
    assert len(_created(localnet, addr)) == 2
    with pytest.raises(NftError, match="job_app_id"):
        publish_map(a1, ipfs=ipfs, algod=algod, private_key=sk, journal=j, job_app_id=999)
