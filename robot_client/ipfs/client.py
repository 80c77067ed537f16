"""A small typed client over the Kubo RPC API (HTTP, POST /api/v0/...).

Everything in mob that touches IPFS goes through this client, so a real Kubo daemon on a robot
works unchanged: only the RPC endpoints every Kubo-compatible node serves are used, with the
`add` parameters passed explicitly (node defaults differ between implementations and versions).
`ipfshttpclient.Client(addr)` works against the same node; this client exists for typed errors,
bounded waits and NDJSON parsing. Requests go over kept-alive `http.client` connections
(`mob.core.http_pool`), not httpx: a robot daemon's memory budget (~15 MB less) and CPU.
"""

from __future__ import annotations

import http.client
import json
import logging
import os
import re
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from urllib import parse

from multiformats import CID
from pydantic import BaseModel, ConfigDict, Field

from mob.core.http_pool import HttpPool
from mob.robot_client.ipfs.errors import (
    IpfsNotFoundError,
    IpfsParamError,
    IpfsRpcError,
    IpfsUnavailableError,
)
from mob.robot_client.ipfs.paths import default_data_dir, read_api_file
from mob.robot_client.ipfs.unixfs import AddParams

log = logging.getLogger(__name__)

DEFAULT_API = "http://127.0.0.1:5001"
#: Default bounded wait for content lookups (cat / block get) in seconds.
DEFAULT_FETCH_TIMEOUT = 10.0


class AddResult(BaseModel):
    """One `add` answer line: the root of the added file."""

    model_config = ConfigDict(frozen=True)

    name: str
    cid: str
    size: int = Field(ge=0, description="Cumulative DAG size in bytes (Kubo's `Size`)")


class BlockStat(BaseModel):
    model_config = ConfigDict(frozen=True)

    cid: str
    size: int = Field(ge=0)


class NodeId(BaseModel):
    model_config = ConfigDict(frozen=True)

    peer_id: str
    addresses: list[str]
    agent_version: str = ""


def check_cid(cid: str, field: str = "cid") -> str:
    """Parse a CID string or raise an error naming `field`; returns it unchanged."""
    try:
        CID.decode(cid)
    except Exception as exc:  # multiformats raises several unrelated types
        raise IpfsParamError(f"{field}: not a valid CID: {cid!r} ({exc})") from exc
    return cid


def canonical_cid(cid: str) -> str:
    """CIDv1 in base32 (Kubo's default text form; js-ipfs answers base58btc), v0 unchanged."""
    c = CID.decode(check_cid(cid))
    return str(c.set(base="base32")) if c.version == 1 else str(c)


def resolve_api(api: str | None = None) -> str:
    """The RPC URL: explicit value, else `IPFS_API`, else the embedded node's api file."""
    if api:
        return normalise_api(api)
    env = os.environ.get("IPFS_API")
    if env:
        return normalise_api(env)
    found = read_api_file(default_data_dir())
    return found or DEFAULT_API


def normalise_api(api: str) -> str:
    """Accept `http://host:port`, `host:port` or a `/ip4/<ip>/tcp/<port>` multiaddr."""
    api = api.strip().rstrip("/")
    if api.startswith("/ip4/") or api.startswith("/dns"):
        parts = api.split("/")
        if len(parts) >= 5 and parts[3] == "tcp":
            return f"http://{parts[2]}:{parts[4]}"
        raise IpfsParamError(f"IPFS_API: cannot read multiaddr {api!r}")
    if not api.startswith(("http://", "https://")):
        api = "http://" + api
    api = api.removesuffix("/api/v0")
    _check_endpoint(api)
    return api


def _check_endpoint(api: str) -> None:
    """host[:port] that an HTTP client can dial: an ASCII host name or an IP, a number port."""
    from urllib.parse import urlparse

    try:
        u = urlparse(api)
        port = u.port  # raises on a port that is not a number in 0-65535
        host = u.hostname or ""
    except ValueError as exc:
        raise IpfsParamError(f"IPFS_API: {api!r} is not host:port ({exc})") from None
    if not host or not re.fullmatch(r"[A-Za-z0-9._:\-\[\]]+", host) or port == 0:
        raise IpfsParamError(f"IPFS_API: {api!r} is not an http://HOST:PORT endpoint")


class Response:
    """One RPC answer: status and body (what the methods below read of it)."""

    def __init__(self, status_code: int, content: bytes) -> None:
        self.status_code = status_code
        self.content = content

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", errors="replace")

    def json(self) -> Any:
        return json.loads(self.content)


def _multipart(name: str, data: bytes, content_type: str) -> tuple[bytes, str]:
    """One file as multipart/form-data (RFC 7578), the body `add` reads; its content type."""
    boundary = secrets.token_hex(16)
    # escape what would end the quoted file name or its header line, as browsers do (HTML's
    # form encoding; the node decodes them)
    quoted = name.replace('"', "%22").replace("\r", "%0D").replace("\n", "%0A")
    head = (
        f"--{boundary}\r\n"
        f'Content-Disposition: form-data; name="file"; filename="{quoted}"\r\n'
        f"Content-Type: {content_type}\r\n\r\n"
    ).encode()
    return head + data + f"\r\n--{boundary}--\r\n".encode(), (
        f"multipart/form-data; boundary={boundary}"
    )


class IpfsClient:
    """Kubo RPC client. Use as a context manager or call `close()`."""

    def __init__(self, api: str | None = None, *, timeout: float = 60.0) -> None:
        self.api = resolve_api(api)
        self._pool = HttpPool(self.api + "/api/v0", timeout)

    def close(self) -> None:
        self._pool.close()

    def __enter__(self) -> IpfsClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- transport -------------------------------------------------------------------------

    def _post(
        self,
        path: str,
        params: dict[str, Any] | None = None,
        *,
        files: tuple[str, bytes, str] | None = None,
        timeout: float | None = None,
        what: str = "",
    ) -> Response:
        query = dict(params or {})
        wait = self._pool.timeout_s
        if timeout is not None:
            # A server-side bound (Kubo's global `timeout` option) and a client-side one.
            query["timeout"] = f"{timeout:g}s"
            wait = timeout + 5.0
        body, headers = b"", {"Content-Length": "0"}
        if files is not None:
            body, ctype = _multipart(*files)
            headers = {"Content-Type": ctype, "Content-Length": str(len(body))}
        url = path + ("?" + parse.urlencode(query) if query else "")
        try:
            status, content = self._pool.request("POST", url, body, headers, wait)
        except TimeoutError as exc:
            raise IpfsNotFoundError(
                f"{what or path}: no answer within {timeout}s from {self.api}"
            ) from exc
        except (OSError, http.client.HTTPException) as exc:  # refused, reset, cut off
            raise IpfsUnavailableError(
                f"IPFS_API: no IPFS RPC at {self.api} ({exc}); start one with `mob ipfs start`"
            ) from exc
        resp = Response(status, content)
        if resp.status_code != 200:
            message = _error_message(resp)
            low = message.lower()
            if timeout is not None and (
                "timeout" in low
                or "timed out" in low
                or "deadline" in low
                or "aborted" in low
                or "not found" in low
            ):
                raise IpfsNotFoundError(
                    f"{what or path}: not found within {timeout:g}s (no reachable node has it:"
                    f" {message})"
                )
            raise IpfsRpcError(f"{path}: {message}")
        return resp

    # -- content ---------------------------------------------------------------------------

    def add(self, data: bytes, params: AddParams | None = None, name: str = "file") -> AddResult:
        """`ipfs add` one file with explicit CID version, raw leaves and chunker; pins it."""
        p = params or AddParams()
        # a node reads a file name's slash or backslash (also percent-escaped) as directories and
        # answers the wrapping directory's CID last: the name goes without them (it is not
        # part of a file's CID)
        wire = re.sub(r"[/\\]|%2[fF]|%5[cC]", "_", name) or "file"
        resp = self._post(
            "/add", p.rpc_args(), files=(wire, data, "application/octet-stream"), what="add"
        )
        last: dict[str, Any] | None = None
        for line in resp.text.splitlines():
            if line.strip():
                obj = json.loads(line)
                if "Hash" in obj:
                    last = obj
        if last is None:
            raise IpfsRpcError(f"add: no Hash in answer {resp.text[:200]!r}")
        cid = canonical_cid(str(last["Hash"]))
        return AddResult(name=name, cid=cid, size=int(last["Size"]))

    def cat(
        self, cid: str, *, timeout: float = DEFAULT_FETCH_TIMEOUT, max_bytes: int | None = None
    ) -> bytes:
        """The file bytes at `cid`, waiting at most `timeout` s (fetching through the swarm)."""
        check_cid(cid)
        params: dict[str, Any] = {"arg": cid}
        if max_bytes is not None:
            params["length"] = max_bytes + 1  # one more, so oversize is detectable
        data = self._post("/cat", params, timeout=timeout, what=f"cat {cid}").content
        return data

    def block_get(self, cid: str, *, timeout: float = DEFAULT_FETCH_TIMEOUT) -> bytes:
        check_cid(cid)
        return self._post("/block/get", {"arg": cid}, timeout=timeout, what=f"block {cid}").content

    def block_stat(self, cid: str, *, timeout: float = DEFAULT_FETCH_TIMEOUT) -> BlockStat:
        check_cid(cid)
        obj = self._post(
            "/block/stat", {"arg": cid}, timeout=timeout, what=f"block stat {cid}"
        ).json()
        return BlockStat(cid=canonical_cid(str(obj["Key"])), size=int(obj["Size"]))

    # -- pins ------------------------------------------------------------------------------

    def pin_add(self, cid: str, *, timeout: float = DEFAULT_FETCH_TIMEOUT) -> list[str]:
        check_cid(cid)
        obj = self._post("/pin/add", {"arg": cid}, timeout=timeout, what=f"pin {cid}").json()
        return [canonical_cid(str(p)) for p in obj.get("Pins", [])]

    def pin_ls(self, cid: str | None = None, pin_type: str = "recursive") -> dict[str, str]:
        """Pinned CIDs -> pin type. With `cid`, an unpinned CID gives an empty dict."""
        params: dict[str, Any] = {"type": pin_type}
        if cid is not None:
            params["arg"] = check_cid(cid)
        try:
            resp = self._post("/pin/ls", params)
        except IpfsRpcError as exc:
            if cid is not None and "not pinned" in str(exc).lower():
                return {}
            raise
        keys: dict[str, Any] = {}
        for line in resp.text.splitlines():  # one JSON object, or NDJSON with `stream`
            if line.strip():
                keys.update(json.loads(line).get("Keys", {}) or {})
        return {canonical_cid(k): str(v.get("Type", "")) for k, v in keys.items()}

    def pin_rm(self, cid: str) -> list[str]:
        check_cid(cid)
        obj = self._post("/pin/rm", {"arg": cid}).json()
        return [canonical_cid(str(p)) for p in obj.get("Pins", [])]

    # -- node ------------------------------------------------------------------------------

    def id(self) -> NodeId:
        obj = self._post("/id").json()
        return NodeId(
            peer_id=obj["ID"],
            addresses=list(obj.get("Addresses") or []),
            agent_version=obj.get("AgentVersion", ""),
        )

    def version(self) -> dict[str, str]:
        obj = self._post("/version").json()
        return {str(k): str(v) for k, v in obj.items()}

    def swarm_connect(self, multiaddr: str, *, timeout: float = 10.0) -> list[str]:
        obj = self._post(
            "/swarm/connect", {"arg": multiaddr}, timeout=timeout, what=f"connect {multiaddr}"
        ).json()
        return [str(s) for s in obj.get("Strings", [])]

    def swarm_peers(self) -> list[dict[str, str]]:
        obj = self._post("/swarm/peers").json()
        return [
            {"addr": p.get("Addr", ""), "peer": p.get("Peer", "")} for p in obj.get("Peers") or []
        ]


def _error_message(resp: Response) -> str:
    try:
        obj = resp.json()
        if isinstance(obj, dict) and "Message" in obj:
            return str(obj["Message"])
    except ValueError:
        pass
    return f"HTTP {resp.status_code}: {resp.text[:200]}"


@contextmanager
def connect(api: str | None = None) -> Iterator[IpfsClient]:
    """`with connect() as ipfs:` over `IPFS_API` or the embedded node."""
    client = IpfsClient(api)
    try:
        yield client
    finally:
        client.close()
