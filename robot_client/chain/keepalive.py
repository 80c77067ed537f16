"""An `AlgodClient` that keeps its HTTP connections open.

algosdk opens a new TCP connection per request (`urllib.request.urlopen`). Across the Earth-Moon
link (2.5 s each way) that is a handshake round trip - 5 s - before every request's own 5 s.
This client sends the same requests over a pool of kept-alive HTTP/1.1 connections (the
embedded localnet's algod speaks HTTP/1.1), so a request costs one round trip. Errors come out
as algosdk's would: an HTTP error status is an `AlgodHTTPError` with its code; a connection
that cannot be made or times out is a `urllib.error.URLError`, which the failure policy reads
as an algod outage.

The pool is the standard library's `http.client`, not httpx: at a hundred agents in one fleet
the client's own CPU per request matters, and httpx took about 1 ms more per request
(`GET /v2/status` against the localnet, 2 000 requests: 1.36 ms vs 0.39 ms of CPU, server
included).
"""

from __future__ import annotations

import http.client
import json
import threading
import urllib.error
from typing import Any
from urllib import parse

from algosdk import constants, error
from algosdk.v2client.algod import AlgodClient, api_version_path_prefix

#: connections kept open for reuse (more may be open at once; the extra ones close after use)
KEPT_CONNECTIONS = 8
# A kept-alive connection the server has meanwhile closed fails on first use like this; the
# request then goes once more on a fresh connection (algod's POST of a signed group is
# idempotent: a duplicate is refused as already in the ledger).
_STALE = (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError)


class _Pool:
    """Kept-alive `http.client` connections to one server, shared by threads."""

    def __init__(self, address: str, timeout_s: float) -> None:
        u = parse.urlsplit(address)
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ValueError(f"algod address {address!r} is not an http(s) URL")
        self.https = u.scheme == "https"
        self.host = u.hostname
        self.port = u.port or (443 if self.https else 80)
        self.base = u.path.rstrip("/")
        self.timeout_s = timeout_s
        self._idle: list[http.client.HTTPConnection] = []
        self._lock = threading.Lock()
        self.opened = 0  # connections made so far (tests: reuse)

    def _new(self) -> http.client.HTTPConnection:
        self.opened += 1
        cls = http.client.HTTPSConnection if self.https else http.client.HTTPConnection
        return cls(self.host, self.port, timeout=self.timeout_s)

    def request(
        self, method: str, path: str, body: bytes | None, headers: dict[str, str], timeout: float
    ) -> tuple[int, bytes]:
        with self._lock:
            idle = self._idle.pop() if self._idle else None
        if idle is not None:
            try:
                return self._exchange(idle, method, path, body, headers, timeout)
            except _STALE:
                pass  # closed by the server while idle: once more on a fresh connection
        return self._exchange(self._new(), method, path, body, headers, timeout)

    def _exchange(
        self,
        conn: http.client.HTTPConnection,
        method: str,
        path: str,
        body: bytes | None,
        headers: dict[str, str],
        timeout: float,
    ) -> tuple[int, bytes]:
        try:
            conn.timeout = timeout
            if conn.sock is not None:
                conn.sock.settimeout(timeout)
            conn.request(method, self.base + path, body=body, headers=headers)
            resp = conn.getresponse()
            data = resp.read()
        except BaseException:
            conn.close()
            raise
        with self._lock:
            keep = not resp.will_close and len(self._idle) < KEPT_CONNECTIONS
            if keep:
                self._idle.append(conn)
        if not keep:
            conn.close()
        return resp.status, data

    def close(self) -> None:
        with self._lock:
            idle, self._idle = self._idle, []
        for conn in idle:
            conn.close()


class KeepAliveAlgodClient(AlgodClient):
    def __init__(
        self,
        algod_token: str,
        algod_address: str,
        headers: dict[str, str] | None = None,
        timeout_s: float = 30.0,
    ) -> None:
        super().__init__(algod_token, algod_address, headers)
        self.timeout_s = timeout_s
        self._pool = _Pool(algod_address, timeout_s)

    def close(self) -> None:
        self._pool.close()

    def algod_request(  # type: ignore[override]
        self,
        method: str,
        requrl: str,
        params: Any = None,
        data: bytes | None = None,
        headers: dict[str, str] | None = None,
        response_format: str | None = "json",
        timeout: int | None = None,
    ) -> Any:
        header = {"User-Agent": "py-algorand-sdk"}
        if self.headers:
            header.update(self.headers)
        if headers:
            header.update(headers)
        if requrl not in constants.no_auth:
            header[constants.algod_auth_header] = self.algod_token
        if requrl not in constants.unversioned_paths:
            requrl = api_version_path_prefix + requrl
        if params:
            requrl = requrl + "?" + parse.urlencode(params)
        try:
            status, content = self._pool.request(
                method, requrl, data, header, max(float(timeout or 0), self.timeout_s)
            )
        except (OSError, http.client.HTTPException) as exc:  # refused, reset, timed out
            raise urllib.error.URLError(f"{type(exc).__name__}: {exc}") from exc
        if status >= 400:
            message: Any = content.decode("utf-8", errors="replace")
            body: dict[str, Any] = {}
            try:
                parsed = json.loads(content)
                if isinstance(parsed, dict):
                    body = parsed
                    message = body.get("message", message)
            except ValueError:
                pass
            raise error.AlgodHTTPError(message, status, body.get("data"))
        if response_format == "json":
            if not content:
                return {}
            try:
                return json.loads(content)
            except ValueError as exc:
                raise error.AlgodResponseError("Failed to parse JSON response from algod") from exc
        return content
