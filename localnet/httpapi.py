"""The HTTP plumbing shared by the three services (algod, KMD, indexer): routing, token check,
error bodies, JSON/msgpack answers. Each service brings its route table and its error shape."""

from __future__ import annotations

import base64
import hmac
import json
import logging
import re
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from typing import Any
from urllib.parse import parse_qs, unquote, urlparse

import msgpack

from mob.localnet.errors import (
    BadRequestError,
    LocalnetError,
    NotFoundError,
    RejectedError,
    UnauthorizedError,
)

log = logging.getLogger(__name__)

MAX_REQUEST_BYTES = 5 * 1024 * 1024  # one group never comes near this; refuse larger bodies

Handler = Callable[["Request"], Any]


class Request:
    def __init__(
        self, handler: BaseHTTPRequestHandler, match: re.Match[str], body: bytes, method: str
    ) -> None:
        parsed = urlparse(handler.path)
        self.multi = parse_qs(parsed.query)
        self.query = {k: v[-1] for k, v in self.multi.items()}
        self.params = match.groupdict()
        self.body = body
        self.method = method
        self.format = self.query.get("format", "json")

    def json_body(self) -> dict[str, Any]:
        try:
            data = json.loads(self.body or b"{}")
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise BadRequestError(f"malformed JSON body: {exc}") from None
        if not isinstance(data, dict):
            raise BadRequestError("request body must be an object")
        return data


class Raw(bytes):
    """A response body that is already msgpack."""


class Text(str):
    """A plain-text response body (e.g. Prometheus metrics)."""


NULL: Any = object()  # answer the JSON literal `null` (algod's /health)
EMPTY: Any = object()  # answer 200 with no body (algod's NoContent)


@dataclass(frozen=True)
class Answer:
    """An explicit answer for a route we know but do not serve: status and message."""

    status: int
    message: str


class Routes:
    def __init__(self) -> None:
        self.table: list[tuple[str, re.Pattern[str], Handler, str]] = []

    def add(self, method: str, pattern: str, fn: Handler) -> None:
        regex = "^" + re.sub(r"\{([\w-]+)\}", lambda m: f"(?P<{_group(m[1])}>[^/]+)", pattern)
        self.table.append((method, re.compile(regex + "$"), fn, pattern))

    def refuse(self, method: str, pattern: str, status: int, message: str) -> None:
        """Answer a route of the real service that this node does not serve, explicitly."""
        answer = Answer(status, message)

        def fn(q: Request) -> Any:
            return answer

        self.add(method, pattern, fn)

    def find(self, method: str, path: str) -> tuple[Handler | None, re.Match[str] | None, bool]:
        path_known = False
        for m, regex, fn, _ in self.table:
            match = regex.match(path)
            if match:
                path_known = True
                if m == method:
                    return fn, match, True
        return None, None, path_known

    def patterns(self) -> list[tuple[str, str]]:
        return [(m, p) for m, _, _, p in self.table]


def _group(name: str) -> str:
    return name.replace("-", "_")


def uint(value: str, name: str) -> int:
    if not value.isdigit():
        raise BadRequestError(f"invalid {name}: {value!r} is not an unsigned integer")
    n = int(value)
    if n >= 2**64:
        raise BadRequestError(f"invalid {name}: {value} overflows uint64")
    return n


ErrorBody = Callable[[int, str], bytes]


def algod_error(status: int, message: str) -> bytes:
    return json.dumps({"message": message}).encode()


def make_handler(
    routes: Routes,
    *,
    token: str,
    token_header: str,
    open_paths: frozenset[str] = frozenset(),
    error_body: ErrorBody = algod_error,
    unauthorized: str = "Invalid API Token",
    server_name: str = "mob-localnet",
    to_msgpack: Callable[[Any], Any] = lambda x: x,
) -> type[BaseHTTPRequestHandler]:
    class ServiceHandler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        server_version = server_name
        # headers and body leave in two writes: with Nagle on, the body waits for the
        # client's ACK of the headers - one extra round trip, 5 s across the Earth link
        disable_nagle_algorithm = True

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("%s - %s", self.address_string(), format % args)

        def do_GET(self) -> None:
            self._dispatch("GET")

        def do_POST(self) -> None:
            self._dispatch("POST")

        def do_DELETE(self) -> None:
            self._dispatch("DELETE")

        def do_PUT(self) -> None:
            self._dispatch("PUT")

        def _dispatch(self, method: str) -> None:
            path = unquote(urlparse(self.path).path).rstrip("/") or "/"
            length = int(self.headers.get("Content-Length") or 0)
            if length > MAX_REQUEST_BYTES:
                # Drain a moderately oversized body so the client reads our answer instead of
                # a broken pipe; past 4x the limit just hang up after answering.
                if length <= 4 * MAX_REQUEST_BYTES:
                    left = length
                    while left > 0:
                        chunk = self.rfile.read(min(left, 1 << 20))
                        if not chunk:
                            break
                        left -= len(chunk)
                self._error(
                    HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                    f"request body of {length} bytes exceeds the limit of {MAX_REQUEST_BYTES}",
                )
                self.close_connection = True
                return
            body = self.rfile.read(length) if length else b""
            if path not in open_paths:
                given = self.headers.get(token_header) or ""
                if not hmac.compare_digest(given.encode(), token.encode()):
                    self._error(HTTPStatus.UNAUTHORIZED, unauthorized)
                    return
            fn, match, known = routes.find(method, path)
            if fn is None or match is None:
                if known:
                    self._error(HTTPStatus.METHOD_NOT_ALLOWED, "Method Not Allowed")
                else:
                    self._error(HTTPStatus.NOT_FOUND, "Not Found")
                return
            req = Request(self, match, body, method)
            try:
                result = fn(req)
            except RejectedError as exc:
                self._error(HTTPStatus.BAD_REQUEST, exc.message)
            except BadRequestError as exc:
                self._error(HTTPStatus.BAD_REQUEST, str(exc))
            except UnauthorizedError as exc:
                self._error(HTTPStatus.UNAUTHORIZED, str(exc))
            except NotFoundError as exc:
                self._error(HTTPStatus.NOT_FOUND, str(exc))
            except LocalnetError as exc:
                self._error(HTTPStatus.INTERNAL_SERVER_ERROR, str(exc))
            except Exception as exc:  # keep serving whatever a request does
                log.exception("unhandled error on %s %s", method, path)
                self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {exc}")
            else:
                self._ok(result, req.format)

        def _ok(self, result: Any, fmt: str) -> None:
            if isinstance(result, Answer):
                self._error(result.status, result.message)
            elif isinstance(result, Raw):
                self._send(200, bytes(result), "application/msgpack")
            elif isinstance(result, Text):
                self._send(200, result.encode(), "text/plain; version=0.0.4")
            elif result is NULL:
                self._send(200, b"null\n", "application/json")
            elif result is None or result is EMPTY:
                self._send(200, b"", "application/json")
            elif fmt == "msgpack":
                self._send(200, msgpack.packb(to_msgpack(result)), "application/msgpack")
            else:
                self._send(200, json.dumps(result).encode(), "application/json")

        def _error(self, status: int, message: str) -> None:
            self._send(int(status), error_body(int(status), message), "application/json")

        def _send(self, status: int, payload: bytes, ctype: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)

    return ServiceHandler


def box_name(encoded: str) -> bytes:
    """algod's box name encodings: `b64:`, `str:`, `int:` and `addr:`."""
    kind, sep, value = encoded.partition(":")
    if not sep:
        raise BadRequestError("box name must be prefixed with b64:, str:, int: or addr:")
    try:
        if kind == "b64":
            return base64.b64decode(value, validate=True)
        if kind == "str":
            return value.encode()
        if kind == "int":
            return uint(value, "box name").to_bytes(8, "big")
        if kind == "addr":
            from algosdk import encoding

            return bytes(encoding.decode_address(value))
    except (ValueError, Exception) as exc:
        if isinstance(exc, BadRequestError):
            raise
        raise BadRequestError(f"could not decode box name {encoded!r}: {exc}") from None
    raise BadRequestError(f"unknown box name encoding {kind!r}")
