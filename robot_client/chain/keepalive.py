"""An `AlgodClient` that keeps its HTTP connections open.

algosdk opens a new TCP connection per request (`urllib.request.urlopen`). Across the Earth-Moon
link (2.5 s each way) that is a handshake round trip - 5 s - before every request's own 5 s.
This client sends the same requests over a pool of kept-alive HTTP/1.1 connections (the
embedded localnet's algod speaks HTTP/1.1), so a request costs one round trip. Errors come out
as algosdk's would: an HTTP error status is an `AlgodHTTPError` with its code; a connection
that cannot be made or times out is a `urllib.error.URLError`, which the failure policy reads
as an algod outage.

The pool (`mob.core.http_pool`) is the standard library's `http.client`, not httpx: at a
hundred agents in one fleet the client's own CPU per request matters, and httpx took about 1 ms
more per request
(`GET /v2/status` against the localnet, 2 000 requests: 1.36 ms vs 0.39 ms of CPU, server
included).
"""

from __future__ import annotations

import http.client
import json
import urllib.error
from typing import Any
from urllib import parse

from algosdk import constants, error
from algosdk.v2client.algod import AlgodClient, api_version_path_prefix

from mob.core.http_pool import HttpPool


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
        self._pool = HttpPool(algod_address, timeout_s)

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
