"""Publish a map: pin artefact + preview + metadata on IPFS, mint the ARC-3 ASA, once.

Order of work (each step journalled before it is taken, see publish_journal):
1. compute every CID locally (the node is never trusted) and fix the metadata bytes;
2. pin the four files through the Kubo RPC, checking the node's CIDs against ours;
3. sign the asset-create transaction, journal it, send it, wait for confirmation through
   /v2/transactions/pending.

ASA parameters: total 1, decimals 0, not frozen by default, unit name and asset name from the
grid's cell encoding (goldberg), URL `ipfs://<metadata CID>#arc3`, metadata hash `am` = sha256 of
the metadata bytes. Policy: manager, reserve, freeze and clawback are empty by default, so the
NFT is immutable, can never be frozen in the client's account and never be taken back; pass
addresses explicitly only for a deliberate custody scheme (documented in docs/ipfs-and-nfts.md).
"""

from __future__ import annotations

import base64
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from typing import Any

from algosdk import account, encoding, transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, ConfigDict

from mob.robot_client.errors import Arc3Error, NftError, PublishError
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.errors import IpfsError
from mob.robot_client.ipfs.unixfs import AddParams, compute_cid
from mob.robot_client.maps.arc3 import (
    MAX_FILE_BYTES,
    Arc3Metadata,
    FileRef,
    MapProperties,
    asset_url,
    integrity,
    ipfs_uri,
    metadata_bytes,
    metadata_hash,
    parse_metadata,
)
from mob.robot_client.maps.artifact import MapArtifact
from mob.robot_client.maps.publish_journal import PublishJournal, PublishRecord, intent_key

log = logging.getLogger(__name__)

CONFIRM_TIMEOUT_S = 30.0
#: Without a journal record, the provider's latest same-cell NFTs checked for this map.
EXISTING_SCAN = 16


class MintOptions(BaseModel):
    """Who holds the ASA's roles; all empty by default (immutable, no freeze, no clawback)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    manager: str = ""
    reserve: str = ""
    freeze: str = ""
    clawback: str = ""


class PublishResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    asset_id: int
    metadata_cid: str
    map_cid: str
    sidecar_cid: str
    preview_cid: str
    url: str
    metadata_hash: str  # hex of `am`
    unit_name: str
    asset_name: str
    txid: str
    confirmed_round: int
    reused: bool  # True: this map was already minted, nothing new was created
    timings_s: dict[str, float]


def asset_names(cell: str, kind: str) -> tuple[str, str]:
    """(unit name, asset name) of the map NFT of `cell` from goldberg's cell encoding."""
    from mob.goldberg import cell_asset_name, cell_unit_name
    from mob.goldberg.errors import GoldbergError

    try:
        return cell_unit_name(cell), cell_asset_name(cell, kind)
    except GoldbergError as exc:
        raise NftError(f"cell: {exc}") from exc


def build_metadata(
    art: MapArtifact,
    *,
    provider: str,
    cids: dict[str, str],
    params: AddParams,
    job_app_id: int = 0,
    created_round: int = 0,
    created_time: str | None = None,
    price_microalgos: int = 0,
    pioneer: bool = False,
) -> Arc3Metadata:
    """ARC-3 metadata of `art` whose files have `cids` (computed with `params`); the job, the
    surveying robot and the survey time come from the artefact's request when it names them."""
    req = art.request
    if req.job_app_id and job_app_id and req.job_app_id != job_app_id:
        raise NftError(f"job_app_id: {job_app_id} but the artefact was made for {req.job_app_id}")
    if req.provider and req.provider != provider:
        raise NftError(f"provider: {provider} but the artefact names {req.provider}")
    job_app_id = job_app_id or req.job_app_id
    files: dict[Any, FileRef] = {
        key: FileRef(
            name=f.name,
            cid=cids[key],
            mimetype=f.mimetype,
            size=len(f.data),
            integrity=integrity(f.data),
        )
        for key, f in art.files().items()
    }
    _, asset_name = asset_names(req.cell, req.kind)
    props = MapProperties(
        cell=req.cell.lower(),
        h3_resolution=art.h3_resolution,
        kind=req.kind,
        layer=req.layer,
        sensors=list(req.sensors),
        algorithm=req.algorithm,
        metres_per_pixel=art.metres_per_pixel,
        width_px=art.width_px,
        height_px=art.height_px,
        bounds=art.bounds,
        frame_origin=art.frame_origin,
        provider=provider,
        job_app_id=job_app_id,
        created_round=created_round,
        created_time=created_time or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
        survey_time=req.survey_time,
        price_microalgos=price_microalgos,
        pioneer=pioneer,
        add_params=params,
        files=files,
    )
    return Arc3Metadata(
        name=asset_name,
        description=(
            f"{req.layer} {req.kind} of Moon cell {req.cell} (H3 res {art.h3_resolution}) at "
            f"{art.metres_per_pixel:g} m/px, by {provider}"
        ),
        image=ipfs_uri(cids["preview"]),
        image_integrity=integrity(art.preview.data),
        properties=props,
    )


def _genesis_hash(algod: AlgodClient) -> str:
    sp = algod.suggested_params()
    return str(sp.gh)


def _check_role(name: str, addr: str) -> None:
    if addr and not encoding.is_valid_address(addr):
        raise NftError(f"{name}: {addr!r} is not an Algorand address")


def publish_map(
    art: MapArtifact,
    *,
    ipfs: IpfsClient,
    algod: AlgodClient,
    private_key: str,
    journal: PublishJournal,
    params: AddParams | None = None,
    job_app_id: int = 0,
    price_microalgos: int = 0,
    pioneer: bool = False,
    options: MintOptions | None = None,
    confirm_timeout_s: float = CONFIRM_TIMEOUT_S,
) -> PublishResult:
    """Pin `art` and mint its NFT; idempotent per (network, provider, cell, kind, job, map CID):
    a rerun for the same job resumes or returns its asset, another job of the same cell gets its
    own NFT (never the one an earlier job delivered)."""
    p = params or AddParams()
    opts = options or MintOptions()
    for role in ("manager", "reserve", "freeze", "clawback"):
        _check_role(role, getattr(opts, role))
    t0 = time.perf_counter()
    try:
        provider = str(account.address_from_private_key(private_key))  # type: ignore[no-untyped-call]
    except Exception as exc:  # algosdk raises binascii/ValueError/TypeError
        raise NftError(f"private_key: not an Algorand private key ({exc})") from exc
    if not encoding.is_valid_address(provider):
        raise NftError("private_key: not an Algorand private key (no address derives from it)")
    unit_name, asset_name = asset_names(art.request.cell, art.request.kind)
    files = art.files()
    for key, f in files.items():
        if len(f.data) > MAX_FILE_BYTES:
            raise Arc3Error(
                f"{key}: {len(f.data)} bytes exceeds the {MAX_FILE_BYTES}-byte file limit"
            )
    local = {k: compute_cid(f.data, p) for k, f in files.items()}
    gh = _genesis_hash(algod)
    job_app_id = job_app_id or art.request.job_app_id
    key = intent_key(
        gh, provider, art.request.cell.lower(), art.request.kind, local["map"], job_app_id
    )
    rec = journal.get(key)
    timings: dict[str, float] = {"cids": time.perf_counter() - t0}

    if rec is not None and rec.stage == "minted":
        log.info("map %s already minted as asset %d", local["map"], rec.asset_id)
        return _result(rec, unit_name, asset_name, reused=True, timings=timings)

    if rec is None or not rec.metadata_b64:
        found = _find_existing(algod, ipfs, provider, asset_name, local, job_app_id)
        status: Any = algod.status()
        meta = build_metadata(
            art,
            provider=provider,
            cids=local,
            params=p,
            job_app_id=job_app_id,
            created_round=int(status.get("last-round", 0)),
            price_microalgos=price_microalgos,
            pioneer=pioneer,
        )
        mbytes = metadata_bytes(meta)
        cids = {**local, "metadata": compute_cid(mbytes, p)}
        rec = journal.write(
            PublishRecord(
                key=key,
                stage="intent",
                genesis_hash=gh,
                provider=provider,
                cell=art.request.cell.lower(),
                kind=art.request.kind,
                map_cid=local["map"],
                job_app_id=job_app_id,
                cids=cids,
                metadata_b64=base64.b64encode(mbytes).decode(),
            )
        )
        if found is not None:
            # Minted before, but the journal was lost: adopt the asset instead of minting again.
            rec = journal.advance(rec, "minted", asset_id=found)
            return _result(rec, unit_name, asset_name, reused=True, timings=timings)
    mbytes = base64.b64decode(rec.metadata_b64)
    parse_metadata(mbytes)  # never pin or mint metadata we could not verify ourselves
    timings["metadata"] = time.perf_counter() - t0 - sum(timings.values())

    # Pin: the journal already names every CID, so a crash here leaves no unrecorded pin.
    t1 = time.perf_counter()
    blobs = {**{k: f.data for k, f in files.items()}, "metadata": mbytes}
    names = {**{k: f.name for k, f in files.items()}, "metadata": "metadata.json"}
    if rec.stage == "intent":
        # The four adds are independent: send them concurrently (each one fsyncs on the node).
        with ThreadPoolExecutor(max_workers=len(blobs)) as pool:
            futures = {k: pool.submit(ipfs.add, blob, p, names[k]) for k, blob in blobs.items()}
            for k, fut in futures.items():
                try:
                    got = fut.result()
                except IpfsError as exc:
                    journal.advance(rec, "intent", error=f"pin {k}: {exc}")
                    raise PublishError(f"pin {k}: {exc} (journalled; rerun to resume)") from exc
                if got.cid != rec.cids[k]:
                    raise PublishError(
                        f"pin {k}: node returned CID {got.cid}, local DAG gives {rec.cids[k]}; "
                        "refusing to mint"
                    )
        rec = journal.advance(rec, "pinned", error="")
    timings["pin"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    rec = _mint(
        algod, rec, private_key, unit_name, asset_name, mbytes, opts, journal, confirm_timeout_s
    )
    timings["mint"] = time.perf_counter() - t2
    timings["total"] = time.perf_counter() - t0
    return _result(rec, unit_name, asset_name, reused=False, timings=timings)


def _mint(
    algod: AlgodClient,
    rec: PublishRecord,
    sk: str,
    unit_name: str,
    asset_name: str,
    mbytes: bytes,
    opts: MintOptions,
    journal: PublishJournal,
    timeout_s: float,
) -> PublishRecord:
    if rec.stage == "signed":
        asset_id, rnd = _confirmed(algod, rec.txid)
        if asset_id:
            return journal.advance(rec, "minted", asset_id=asset_id, confirmed_round=rnd)
        now: Any = algod.status()
        if int(now.get("last-round", 0)) <= rec.last_valid:
            # Still valid: resend the very same signed bytes (a duplicate can never mint twice).
            signed_b64 = rec.signed_txn_b64
        else:
            signed_b64 = ""  # expired unconfirmed: it can never confirm now, sign afresh
    else:
        signed_b64 = ""
    if not signed_b64:
        sp = algod.suggested_params()
        txn = transaction.AssetCreateTxn(
            sender=rec.provider,
            sp=sp,
            total=1,
            decimals=0,
            default_frozen=False,
            manager=opts.manager or None,
            reserve=opts.reserve or None,
            freeze=opts.freeze or None,
            clawback=opts.clawback or None,
            unit_name=unit_name,
            asset_name=asset_name,
            url=asset_url(rec.cids["metadata"]),
            metadata_hash=metadata_hash(mbytes),
        )
        stx = txn.sign(sk)  # type: ignore[no-untyped-call]
        signed_b64 = str(encoding.msgpack_encode(stx))
        rec = journal.advance(
            rec,
            "signed",
            signed_txn_b64=signed_b64,
            txid=str(stx.get_txid()),  # type: ignore[no-untyped-call]
            last_valid=int(sp.last),
        )
    raw = base64.b64decode(signed_b64)
    try:
        algod.send_raw_transaction(base64.b64encode(raw))  # type: ignore[no-untyped-call]
    except AlgodHTTPError as exc:
        if "already in ledger" not in str(exc):
            journal.advance(rec, "signed", error=str(exc))
            raise PublishError(f"mint: algod refused the asset creation: {exc}") from exc
    asset_id, rnd = _wait(algod, rec.txid, timeout_s)
    return journal.advance(rec, "minted", asset_id=asset_id, confirmed_round=rnd, error="")


def _confirmed(algod: AlgodClient, txid: str) -> tuple[int, int]:
    try:
        info: Any = algod.pending_transaction_info(txid)
    except AlgodHTTPError:
        return 0, 0
    rnd = int(info.get("confirmed-round", 0) or 0)
    return (int(info.get("asset-index", 0) or 0), rnd) if rnd else (0, 0)


def _wait(algod: AlgodClient, txid: str, timeout_s: float) -> tuple[int, int]:
    """Poll /v2/transactions/pending/{txid} until confirmed (bounded)."""
    start = time.monotonic()
    deadline = start + timeout_s
    while True:
        try:
            info: Any = algod.pending_transaction_info(txid)
        except AlgodHTTPError as exc:
            raise PublishError(f"mint: cannot follow txn {txid}: {exc}") from exc
        if info.get("pool-error"):
            raise PublishError(f"mint: txn {txid} rejected: {info['pool-error']}")
        rnd = int(info.get("confirmed-round", 0) or 0)
        if rnd:
            asset_id = int(info.get("asset-index", 0) or 0)
            if not asset_id:
                raise PublishError(f"mint: txn {txid} confirmed without an asset id")
            return asset_id, rnd
        if time.monotonic() > deadline:
            raise PublishError(f"mint: txn {txid} not confirmed within {timeout_s:g}s (journalled)")
        # A local algod answers in ~1 ms: poll finely at first, then back off.
        time.sleep(0.01 if time.monotonic() - start < 2.0 else 0.1)


def _find_existing(
    algod: AlgodClient,
    ipfs: IpfsClient,
    provider: str,
    asset_name: str,
    local: dict[str, str],
    job_app_id: int,
) -> int | None:
    """An asset this provider already created for the same map of the same job (guards a lost
    journal): same map and sidecar CIDs (the sidecar names the job, robot and survey time) and
    the same job app id in the metadata."""
    from mob.robot_client.maps.arc3 import cid_from_url

    try:
        info: Any = algod.account_info(provider)
    except AlgodHTTPError:
        return None
    same = [
        a
        for a in info.get("created-assets", []) or []
        if a.get("params", {}).get("name") == asset_name
        and str(a.get("params", {}).get("url", "")).endswith("#arc3")
    ][-EXISTING_SCAN:]

    want = (local["map"], local["sidecar"], job_app_id)

    def identity_of(a: dict[str, Any]) -> tuple[str, str, int] | None:
        try:
            raw = ipfs.cat(cid_from_url(a["params"]["url"]), timeout=2.0)
            p = parse_metadata(raw).properties
            return p.files["map"].cid, p.files["sidecar"].cid, p.job_app_id
        except Exception:  # unreadable metadata is not "the same map"
            return None

    if not same:
        return None
    with ThreadPoolExecutor(max_workers=min(8, len(same))) as pool:
        for a, ident in zip(same, pool.map(identity_of, same), strict=True):
            if ident == want:
                return int(a["index"])
    return None


def _result(
    rec: PublishRecord,
    unit_name: str,
    asset_name: str,
    *,
    reused: bool,
    timings: dict[str, float],
) -> PublishResult:
    from mob.robot_client.maps.arc3 import asset_url as url_of

    mbytes = base64.b64decode(rec.metadata_b64)
    return PublishResult(
        asset_id=rec.asset_id,
        metadata_cid=rec.cids["metadata"],
        map_cid=rec.cids["map"],
        sidecar_cid=rec.cids["sidecar"],
        preview_cid=rec.cids["preview"],
        url=url_of(rec.cids["metadata"]),
        metadata_hash=metadata_hash(mbytes).hex(),
        unit_name=unit_name,
        asset_name=asset_name,
        txid=rec.txid,
        confirmed_round=rec.confirmed_round,
        reused=reused,
        timings_s={k: round(v, 6) for k, v in timings.items()},
    )
