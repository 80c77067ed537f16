"""ARC-3 metadata of a map NFT: the model, its canonical JSON bytes and the on-chain `am`.

The metadata proves what was mapped (cell, H3 resolution, bounds, metres per pixel), how
(task kind, sensors, algorithm), by whom (provider address, job app id), when (survey time, mint round and time),
at what price, whether the provider was the cell's pioneer (thesis 4.2.3, 4.3.3, 4.5.1), and
which files hold the map (CIDs with the add parameters that rebuild them, sha256 integrity).

Canonical bytes: keys sorted, no insignificant whitespace, UTF-8, no NaN/Infinity, floats in
Python's shortest round-trip form. `am` (the ASA metadata hash) is sha256 of exactly those bytes
and the metadata CID is the UnixFS CID of exactly those bytes, so anyone can recompute both.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mob.robot_client.errors import Arc3Error
from mob.robot_client.ipfs.unixfs import AddParams

ARC3_SUFFIX = "#arc3"
#: Documented limits: metadata is small JSON; bigger documents are refused unread.
MAX_METADATA_BYTES = 64 * 1024
#: Largest single file of a map artefact (raster, sidecar or preview).
MAX_FILE_BYTES = 64 * 1024 * 1024
#: ASA `url` field limit.
MAX_URL_BYTES = 96
_INTEGRITY_RE = re.compile(r"^sha256-[A-Za-z0-9+/]{43}=$")
_ALGO_ADDR_RE = re.compile(r"^[A-Z2-7]{58}$")


def integrity(data: bytes) -> str:
    """Subresource-integrity string `sha256-<base64>` (ARC-3's `*_integrity` fields)."""
    return "sha256-" + base64.b64encode(hashlib.sha256(data).digest()).decode()


def ipfs_uri(cid: str) -> str:
    return f"ipfs://{cid}"


class FileRef(BaseModel):
    """One file of the artefact as stored on IPFS."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=100)
    cid: str = Field(min_length=10, max_length=100)
    mimetype: str = Field(min_length=3, max_length=100)
    size: int = Field(ge=0, le=MAX_FILE_BYTES)
    integrity: str

    @field_validator("integrity")
    @classmethod
    def _sri(cls, v: str) -> str:
        if not _INTEGRITY_RE.match(v):
            raise ValueError("must be 'sha256-' + base64 of a 32-byte digest")
        return v


class Bounds(BaseModel):
    """Extent of the raster: local-frame metres and the selenographic bounding box."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float
    lat_min: float = Field(ge=-90, le=90)
    lon_min: float = Field(ge=-180, le=180)
    lat_max: float = Field(ge=-90, le=90)
    lon_max: float = Field(ge=-180, le=180)


class MapProperties(BaseModel):
    """The `properties` object of a mob map NFT."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: Literal["mob-map/1"] = "mob-map/1"
    cell: str = Field(min_length=15, max_length=15)
    h3_resolution: int = Field(ge=0, le=15)
    kind: Literal["map", "image", "process", "relay"]
    layer: str = Field(min_length=1, max_length=32)
    sensors: list[str] = Field(min_length=1, max_length=16)
    algorithm: str = Field(min_length=1, max_length=200)
    metres_per_pixel: float = Field(gt=0, le=1000)
    width_px: int = Field(ge=1, le=20_000)
    height_px: int = Field(ge=1, le=20_000)
    bounds: Bounds
    frame_origin: tuple[float, float] = Field(description="(lat, lon) of the local frame origin")
    provider: str
    job_app_id: int = Field(ge=0)
    created_round: int = Field(ge=0)
    created_time: str = Field(min_length=20, max_length=32, description="ISO-8601 UTC")
    survey_time: str = Field(
        default="", max_length=32, description="ISO-8601 UTC end of the survey ('' if none)"
    )
    price_microalgos: int = Field(ge=0)
    pioneer: bool
    add_params: AddParams
    files: dict[Literal["map", "sidecar", "preview"], FileRef]

    @field_validator("provider")
    @classmethod
    def _addr(cls, v: str) -> str:
        if not _ALGO_ADDR_RE.match(v):
            raise ValueError("must be a 58-character Algorand address")
        return v

    @field_validator("files")
    @classmethod
    def _all_files(cls, v: dict[str, FileRef]) -> dict[str, FileRef]:
        missing = {"map", "sidecar", "preview"} - set(v)
        if missing:
            raise ValueError(f"missing file entries: {', '.join(sorted(missing))}")
        return v


class Arc3Metadata(BaseModel):
    """ARC-3 JSON metadata (fields used by mob; `decimals` matches the ASA)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=32)
    description: str = Field(max_length=1000)
    decimals: Literal[0] = 0
    image: str
    image_integrity: str
    image_mimetype: Literal["image/png"] = "image/png"
    properties: MapProperties

    @field_validator("image")
    @classmethod
    def _img(cls, v: str) -> str:
        if not v.startswith("ipfs://"):
            raise ValueError("must be an ipfs:// URI")
        return v

    @field_validator("image_integrity")
    @classmethod
    def _img_sri(cls, v: str) -> str:
        if not _INTEGRITY_RE.match(v):
            raise ValueError("must be 'sha256-' + base64 of a 32-byte digest")
        return v


def _check_finite(obj: Any, path: str = "") -> None:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise Arc3Error(f"{path or 'value'}: NaN/Infinity are not allowed in canonical JSON")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_finite(v, f"{path}.{k}" if path else str(k))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _check_finite(v, f"{path}[{i}]")


def canonical_json(obj: Any) -> bytes:
    """Canonical bytes of a JSON value (sorted keys, compact, UTF-8)."""
    if isinstance(obj, BaseModel):
        obj = obj.model_dump(mode="json")
    _check_finite(obj)
    return json.dumps(
        obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


def metadata_bytes(meta: Arc3Metadata) -> bytes:
    out = canonical_json(meta)
    if len(out) > MAX_METADATA_BYTES:
        raise Arc3Error(f"metadata: {len(out)} bytes exceeds the {MAX_METADATA_BYTES}-byte limit")
    return out


def metadata_hash(data: bytes) -> bytes:
    """ASA `am`: sha256 of exactly the published metadata bytes (no extra_metadata)."""
    return hashlib.sha256(data).digest()


def asset_url(metadata_cid: str) -> str:
    url = f"ipfs://{metadata_cid}{ARC3_SUFFIX}"
    if len(url.encode()) > MAX_URL_BYTES:
        raise Arc3Error(f"url: {len(url)} bytes exceeds the ASA limit of {MAX_URL_BYTES}")
    return url


def cid_from_url(url: str) -> str:
    """The metadata CID inside `ipfs://<cid>#arc3` (ARC-3 requires the #arc3 suffix here)."""
    if not url.startswith("ipfs://") or not url.endswith(ARC3_SUFFIX):
        raise Arc3Error(f"url: {url!r} is not 'ipfs://<cid>#arc3'")
    cid = url.removeprefix("ipfs://").removesuffix(ARC3_SUFFIX)
    if not cid or "/" in cid:
        raise Arc3Error(f"url: {url!r} has no bare CID")
    return cid


def parse_metadata(data: bytes, *, require_canonical: bool = True) -> Arc3Metadata:
    """Parse and validate metadata bytes; refuse oversize, bad UTF-8/JSON and non-canonical."""
    if len(data) > MAX_METADATA_BYTES:
        raise Arc3Error(f"metadata: {len(data)} bytes exceeds the {MAX_METADATA_BYTES}-byte limit")
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise Arc3Error(f"metadata: not UTF-8 JSON ({exc})") from exc
    if not isinstance(obj, dict):
        raise Arc3Error("metadata: top level must be a JSON object")
    try:
        meta = Arc3Metadata.model_validate(obj)
    except ValidationError as exc:
        parts = [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()]
        raise Arc3Error("metadata: " + "; ".join(parts)) from exc
    if require_canonical and canonical_json(obj) != data:
        raise Arc3Error("metadata: bytes are not in canonical form (sorted keys, compact)")
    return meta
