"""Trustless verification of a map NFT before the client pays (thesis 4.3.3, 4.5.1).

Nothing the IPFS node says is trusted: every file is fetched by CID through the RPC (bounded
wait, bounded size) and its CID is rebuilt locally from the bytes with the declared add
parameters (mob.robot_client.ipfs.unixfs), the metadata's `am` and every sha256 integrity field are
recomputed, the metadata is schema-checked and must be canonical, the ASA must be a proper NFT
named after the cell, and the map must meet the job spec (cell, kind, resolution, sensors; a
map made for the job must name its provider and Job app, and the sidecar's survey record - job,
robot, survey time - must agree with the metadata).
The typed report names every check and its outcome; `ok` is True only if none failed.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Literal

from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient
from multiformats import CID
from pydantic import AliasChoices, BaseModel, ConfigDict, Field

from mob.robot_client.errors import Arc3Error, MapArtifactError, NftError
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.errors import IpfsError, IpfsParamError, IpfsUnavailableError
from mob.robot_client.ipfs.unixfs import AddParams, compute_cid, walk_file
from mob.robot_client.maps.arc3 import (
    MAX_FILE_BYTES,
    MAX_METADATA_BYTES,
    Arc3Metadata,
    cid_from_url,
    integrity,
    ipfs_uri,
    parse_metadata,
)
from mob.robot_client.maps.artifact import png_size

log = logging.getLogger(__name__)

Status = Literal["pass", "fail", "skip"]
Method = Literal["rebuild", "blocks"]


class MapJobSpec(BaseModel):
    """What the client ordered (extra fields of a larger job spec are ignored)."""

    model_config = ConfigDict(extra="ignore", frozen=True, populate_by_name=True)

    cell: str = Field(min_length=15, max_length=15)
    kind: Literal["map", "image", "process", "relay"] = "map"
    metres_per_pixel: float | None = Field(
        default=None,
        gt=0,
        validation_alias=AliasChoices("metres_per_pixel", "resolution_m", "resolution"),
        description="coarsest acceptable pixel size, m",
    )
    sensors: list[str] = Field(default_factory=list)
    h3_resolution: int | None = Field(default=None, ge=0, le=15)
    layer: str | None = None
    provider: str | None = None
    job_app_id: int | None = Field(default=None, ge=0)


class Check(BaseModel):
    model_config = ConfigDict(frozen=True)

    name: str
    status: Status
    detail: str = ""


class VerifyReport(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    asset_id: int
    ok: bool
    failed: list[str]
    checks: list[Check]
    metadata_cid: str | None = None
    cell: str | None = None
    kind: str | None = None
    provider: str | None = None
    creator: str | None = None


class _Report:
    def __init__(self) -> None:
        self.checks: list[Check] = []

    def add(self, name: str, ok: bool, detail: str = "") -> bool:
        self.checks.append(Check(name=name, status="pass" if ok else "fail", detail=detail))
        return ok

    def skip(self, name: str, why: str) -> None:
        self.checks.append(Check(name=name, status="skip", detail=why))


def asset_params(algod: AlgodClient, asset_id: int) -> dict[str, Any]:
    """The ASA's params, or NftError naming the asset when it does not exist."""
    if asset_id <= 0:
        raise NftError(f"asset_id: must be a positive integer (got {asset_id})")
    try:
        info: Any = algod.asset_info(asset_id)
    except AlgodHTTPError as exc:
        if exc.code is not None and exc.code >= 500:
            raise  # algod is failing, not telling us the asset is missing
        raise NftError(f"asset_id: asset {asset_id} not found on this algod ({exc})") from exc
    return dict(info.get("params", {}))


def _same_cid(a: str, b: str) -> bool:
    try:
        return bool(CID.decode(a) == CID.decode(b))
    except Exception:
        return False


class _BlockMismatch(IpfsParamError):
    """A block walk found a block that does not hash to its CID (or inconsistent sizes)."""


def _fetch(
    ipfs: IpfsClient, cid: str, limit: int, timeout: float, method: Method = "rebuild"
) -> bytes:
    if method == "blocks":
        try:
            return walk_file(lambda c: ipfs.block_get(c, timeout=timeout), cid, max_bytes=limit)
        except IpfsParamError as exc:
            if "exceeds" in str(exc):
                raise Arc3Error(f"{cid}: more than the {limit}-byte limit") from exc
            raise _BlockMismatch(str(exc)) from exc
    data = ipfs.cat(cid, timeout=timeout, max_bytes=limit)
    if len(data) > limit:
        raise Arc3Error(f"{cid}: more than the {limit}-byte limit")
    return data


def _cid_check(
    r: _Report, name: str, method: Method, data: bytes, cid: str, params: AddParams | None
) -> None:
    if method == "blocks":
        r.add(name, True, "block walk: every block hashes to its CID, sizes consistent")
        return
    local = compute_cid(data, params) if params else ""
    r.add(name, bool(local) and _same_cid(local, cid), f"local {local or '?'} vs {cid}")


def verify_asset(
    asset_id: int,
    *,
    algod: AlgodClient,
    ipfs: IpfsClient,
    spec: MapJobSpec | None = None,
    timeout: float = 10.0,
    method: Method = "rebuild",
    keep: dict[str, bytes] | None = None,
) -> VerifyReport:
    """Verify map NFT `asset_id` end to end; never raises for a failed check. `keep` receives
    the bytes of every file fetched and checked (`map`, `sidecar`, `preview`), for callers
    that use the map they verified (the mosaic) without fetching it twice.

    `method` "rebuild" (default) fetches each file with `cat` and rebuilds its DAG locally with
    the declared add parameters; "blocks" fetches block by block (`block/get`) and checks every
    block's multihash and the sizes each node declares, whatever parameters built the DAG.
    """
    r = _Report()
    try:
        prm = asset_params(algod, asset_id)
    except NftError as exc:
        r.add("asset.exists", False, str(exc))
        return _finish(asset_id, r)
    r.add("asset.exists", True, f"creator {prm.get('creator')}")
    r.add("asset.total_one", prm.get("total") == 1, f"total={prm.get('total')}")
    r.add("asset.decimals_zero", prm.get("decimals") == 0, f"decimals={prm.get('decimals')}")
    r.add("asset.not_default_frozen", not prm.get("default-frozen", False))
    r.add("asset.no_clawback", not prm.get("clawback"), f"clawback={prm.get('clawback')!r}")
    r.add("asset.no_freeze", not prm.get("freeze"), f"freeze={prm.get('freeze')!r}")
    url = str(prm.get("url", ""))
    meta_cid: str | None = None
    try:
        meta_cid = cid_from_url(url)
        CID.decode(meta_cid)
        r.add("asset.url_arc3", True, url)
    except Exception as exc:
        r.add("asset.url_arc3", False, f"{url!r}: {exc}")
    am_b64 = prm.get("metadata-hash")
    am = base64.b64decode(am_b64) if am_b64 else b""
    r.add("asset.metadata_hash", len(am) == 32, f"{len(am)} bytes")
    creator = str(prm.get("creator", ""))
    unit, name = str(prm.get("unit-name", "")), str(prm.get("name", ""))

    meta: Arc3Metadata | None = None
    if meta_cid is None:
        r.skip("metadata.fetched", "no metadata CID in the asset URL")
    else:
        try:
            raw = _fetch(ipfs, meta_cid, MAX_METADATA_BYTES, timeout, method)
            r.add("metadata.fetched", True, f"{len(raw)} bytes")
        except _BlockMismatch as exc:
            raw = None
            r.add("metadata.fetched", True, "blocks fetched")
            r.add("metadata.cid", False, str(exc))
        except IpfsUnavailableError:
            raise  # our own node is down: an outage to wait out, not a failed check
        except (IpfsError, Arc3Error) as exc:
            raw = None
            r.add("metadata.fetched", False, str(exc))
        if raw is not None:
            r.add("metadata.am", hashlib.sha256(raw).digest() == am, "sha256(bytes) vs asset am")
            try:
                meta = parse_metadata(raw)
                r.add("metadata.schema", True, "ARC-3 + mob-map/1, canonical bytes")
            except Arc3Error as exc:
                r.add("metadata.schema", False, str(exc))
                params = _params_from_raw(raw)
            else:
                params = meta.properties.add_params
            _cid_check(r, "metadata.cid", method, raw, meta_cid, params)
    if meta is None:
        for n in ("asset.names", "files", "spec"):
            r.skip(n, "no valid metadata")
        return _finish(asset_id, r, metadata_cid=meta_cid, creator=creator)

    p = meta.properties
    _check_names(r, p.cell, p.kind, unit, name, meta.name)
    r.add("metadata.provider_is_creator", p.provider == creator, f"{p.provider} vs {creator}")
    blobs: dict[str, bytes] = {}
    # Fetch the files concurrently (each may travel through the swarm), check them in order.
    with ThreadPoolExecutor(max_workers=len(p.files)) as pool:
        futures = {
            key: pool.submit(_fetch, ipfs, ref.cid, min(ref.size, MAX_FILE_BYTES), timeout, method)
            for key, ref in p.files.items()
        }
    for key, ref in sorted(p.files.items()):
        try:
            data = futures[key].result()
            r.add(f"file.{key}.fetched", True, f"{len(data)} bytes")
        except _BlockMismatch as exc:
            r.add(f"file.{key}.fetched", True, "blocks fetched")
            r.add(f"file.{key}.cid", False, str(exc))
            continue
        except IpfsUnavailableError:
            raise  # our own node is down: an outage to wait out, not a failed check
        except (IpfsError, Arc3Error) as exc:
            r.add(f"file.{key}.fetched", False, str(exc))
            continue
        blobs[key] = data
        _cid_check(r, f"file.{key}.cid", method, data, ref.cid, p.add_params)
        r.add(f"file.{key}.integrity", integrity(data) == ref.integrity)
        r.add(f"file.{key}.size", len(data) == ref.size, f"{len(data)} vs {ref.size}")
    prev = p.files["preview"]
    r.add("image.uri", meta.image == ipfs_uri(prev.cid), meta.image)
    r.add("image.integrity", meta.image_integrity == prev.integrity)
    _check_sidecar(r, meta, blobs)
    if keep is not None:
        keep.update(blobs)
    if spec is not None:
        _check_spec(r, meta, spec)
    return _finish(
        asset_id,
        r,
        metadata_cid=meta_cid,
        cell=p.cell,
        kind=p.kind,
        provider=p.provider,
        creator=creator,
    )


def verify_delivered(
    asset_id: int,
    *,
    algod: AlgodClient,
    ipfs: IpfsClient,
    spec: MapJobSpec,
    provider: str,
    job_app_id: int,
    registered_asset: Callable[[], int | None],
    timeout: float = 10.0,
) -> VerifyReport:
    """Verify what a Job received: a map its provider *made* for this job (the metadata names
    the provider and the Job app), or one it *bought* - the cell's registered map, minted by
    the pioneer for an earlier job. A bought map is checked against the same spec, plus
    `lineage.registered`: the Template's pioneer registry records exactly this asset for the
    job's (cell, kind) (`registered_asset` reads it; the Job contract checks the same on chain
    for maps the provider did not mint, the client re-checks rather than trusts)."""
    # Made for this job: minted by the provider and not registered yet (the registry records a
    # pioneer at settlement). Anything else claims to be the cell's registered map - minted by
    # someone else, or by the provider for an earlier job and bought back - and must be it.
    registered = registered_asset()
    try:
        creator = str(asset_params(algod, asset_id).get("creator", ""))
    except NftError:
        creator = provider  # verify_asset reports the missing asset
    if creator == provider and registered != asset_id:
        made = spec.model_copy(update={"provider": provider, "job_app_id": job_app_id})
        return verify_asset(asset_id, algod=algod, ipfs=ipfs, spec=made, timeout=timeout)
    rep = verify_asset(asset_id, algod=algod, ipfs=ipfs, spec=spec, timeout=timeout)
    r = _Report()
    r.checks = list(rep.checks)
    r.add(
        "lineage.registered",
        registered == asset_id,
        f"bought map: registry records asset {registered} for {spec.cell} ({spec.kind})",
    )
    return _finish(
        asset_id,
        r,
        metadata_cid=rep.metadata_cid,
        cell=rep.cell,
        kind=rep.kind,
        provider=rep.provider,
        creator=rep.creator,
    )


def _params_from_raw(raw: bytes) -> AddParams | None:
    """Best effort: the add params of metadata that failed the schema (to still check its CID)."""
    try:
        obj = json.loads(raw)
        return AddParams.model_validate(obj["properties"]["add_params"])
    except Exception:
        return AddParams()


def _check_names(r: _Report, cell: str, kind: str, unit: str, name: str, meta_name: str) -> None:
    from mob.goldberg import cell_asset_name, cell_unit_name
    from mob.goldberg.errors import GoldbergError

    try:
        want_unit, want_name = cell_unit_name(cell), cell_asset_name(cell, kind)
    except GoldbergError as exc:
        r.add("asset.names", False, f"cell {cell}: {exc}")
        return
    r.add("asset.unit_name", unit == want_unit, f"{unit!r} vs {want_unit!r} for {cell}")
    r.add("asset.asset_name", name == want_name, f"{name!r} vs {want_name!r}")
    r.add("metadata.name", meta_name == name, f"{meta_name!r} vs asset name {name!r}")


def _check_sidecar(r: _Report, meta: Arc3Metadata, blobs: dict[str, bytes]) -> None:
    p = meta.properties
    side, raster = blobs.get("sidecar"), blobs.get("map")
    if side is None or raster is None:
        r.skip("sidecar.consistent", "sidecar or map not fetched")
        return
    try:
        sc = json.loads(side)
        w, h = png_size(raster)
    except (ValueError, MapArtifactError) as exc:
        r.add("sidecar.consistent", False, str(exc))
        return
    problems = [
        f"{k}: sidecar {sc.get(k)!r} vs metadata {v!r}"
        for k, v in (
            ("cell", p.cell),
            ("kind", p.kind),
            ("layer", p.layer),
            ("metres_per_pixel", p.metres_per_pixel),
            ("width_px", p.width_px),
            ("height_px", p.height_px),
            ("h3_resolution", p.h3_resolution),
        )
        if sc.get(k) != v
    ]
    if (w, h) != (p.width_px, p.height_px):
        problems.append(f"PNG is {w}x{h}, metadata says {p.width_px}x{p.height_px}")
    survey = sc.get("survey")
    if isinstance(survey, dict) and survey.get("job_app_id"):
        # a map made for a job: the sidecar and the metadata name the same job, robot and time
        problems += [
            f"survey.{k}: sidecar {survey.get(k)!r} vs metadata {v!r}"
            for k, v in (
                ("job_app_id", p.job_app_id),
                ("provider", p.provider),
                ("time", p.survey_time),
            )
            if survey.get(k) != v
        ]
    elif survey is not None and not isinstance(survey, dict):
        problems.append(f"survey: {survey!r} is not an object")
    r.add(
        "sidecar.consistent",
        not problems,
        "; ".join(problems) or "cell, layer, size (and job, robot, survey time) agree",
    )


def _check_spec(r: _Report, meta: Arc3Metadata, spec: MapJobSpec) -> None:
    p = meta.properties
    r.add("spec.cell", p.cell == spec.cell.lower(), f"map {p.cell} vs spec {spec.cell}")
    r.add("spec.kind", p.kind == spec.kind, f"map {p.kind} vs spec {spec.kind}")
    if spec.metres_per_pixel is not None:
        r.add(
            "spec.resolution",
            p.metres_per_pixel <= spec.metres_per_pixel + 1e-12,
            f"map {p.metres_per_pixel} m/px vs required <= {spec.metres_per_pixel}",
        )
    if spec.sensors:
        missing = sorted(set(spec.sensors) - set(p.sensors))
        r.add("spec.sensors", not missing, f"missing {missing}" if missing else "all present")
    if spec.h3_resolution is not None:
        r.add("spec.h3_resolution", p.h3_resolution == spec.h3_resolution)
    if spec.layer is not None:
        r.add("spec.layer", p.layer == spec.layer, f"map {p.layer} vs spec {spec.layer}")
    if spec.provider is not None:
        r.add("spec.provider", p.provider == spec.provider)
    if spec.job_app_id is not None:
        r.add("spec.job_app_id", p.job_app_id == spec.job_app_id)


def _finish(asset_id: int, r: _Report, **kw: Any) -> VerifyReport:
    failed = [c.name for c in r.checks if c.status == "fail"]
    return VerifyReport(asset_id=asset_id, ok=not failed, failed=failed, checks=r.checks, **kw)


def show_asset(
    asset_id: int, *, algod: AlgodClient, ipfs: IpfsClient | None = None, timeout: float = 5.0
) -> dict[str, Any]:
    """The ASA params and (when reachable) its ARC-3 metadata, for `mob nft show`."""
    prm = asset_params(algod, asset_id)
    out: dict[str, Any] = {"asset_id": asset_id, "params": prm}
    if ipfs is not None:
        try:
            cid = cid_from_url(str(prm.get("url", "")))
            raw = _fetch(ipfs, cid, MAX_METADATA_BYTES, timeout)
            out["metadata_cid"] = cid
            out["metadata"] = json.loads(raw)
        except (Arc3Error, IpfsError, ValueError) as exc:
            out["metadata_error"] = str(exc)
    return out
