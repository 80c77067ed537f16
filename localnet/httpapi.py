"""The HTTP plumbing shared by the three services (algod, KMD, indexer): routing, token check,
error bodies, JSON/msgpack answers. Each service brings its route table and its error shape;
`localnet.http_server` carries the bytes."""

from __future__ import annotations

import base64
import hmac
import json
import logging
import re
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from http import HTTPStatus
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
#: runs a blocking callable on the server's worker threads and awaits its result
RunSync = Callable[[Callable[[], Any]], Awaitable[Any]]
#: a route served on the event loop itself: it must not block, and awaits instead (a batched
#: submission waiting for its block, a long poll waiting for the next round)
AsyncHandler = Callable[["Request", RunSync], Awaitable[Any]]


class Request:
    def __init__(self, target: str, match: re.Match[str], body: bytes, method: str) -> None:
        path, query = split_target(target)
        # most requests carry no query: parse_qs was a tenth of a submission's server time
        self.multi = parse_qs(query) if query else {}
        self.query = {k: v[-1] for k, v in self.multi.items()}
        self.params = match.groupdict()
        self.body = body
        self.method = method
        self.path = path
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


@dataclass(frozen=True)
class Reply:
    """One HTTP answer: status, content type and body."""

    status: int
    ctype: str
    payload: bytes


@dataclass(frozen=True)
class Route:
    method: str
    regex: re.Pattern[str]
    pattern: str
    fn: Handler | None = None
    async_fn: AsyncHandler | None = None


class Routes:
    def __init__(self) -> None:
        self.table: list[Route] = []

    def add(self, method: str, pattern: str, fn: Handler) -> None:
        """A route whose handler may block: it runs on a worker thread."""
        self.table.append(Route(method, _compile(pattern), pattern, fn=fn))

    def add_async(self, method: str, pattern: str, fn: AsyncHandler) -> None:
        """A route served on the event loop (see `AsyncHandler`)."""
        self.table.append(Route(method, _compile(pattern), pattern, async_fn=fn))

    def refuse(self, method: str, pattern: str, status: int, message: str) -> None:
        """Answer a route of the real service that this node does not serve, explicitly."""
        answer = Answer(status, message)

        def fn(q: Request) -> Any:
            return answer

        self.add(method, pattern, fn)

    def find(self, method: str, path: str) -> tuple[Route | None, re.Match[str] | None, bool]:
        path_known = False
        for route in self.table:
            match = route.regex.match(path)
            if match:
                path_known = True
                if route.method == method:
                    return route, match, True
        return None, None, path_known

    def patterns(self) -> list[tuple[str, str]]:
        return [(r.method, r.pattern) for r in self.table]


def split_target(target: str) -> tuple[str, str]:
    """(path, query) of a request target, as urlparse would split an origin-form target."""
    if "://" in target or ";" in target or target.startswith("//"):  # rare forms: urlparse's
        parsed = urlparse(target)
        return parsed.path, parsed.query
    rest = target.partition("#")[0]
    path, _, query = rest.partition("?")
    return path, query


def _compile(pattern: str) -> re.Pattern[str]:
    regex = "^" + re.sub(r"\{([\w-]+)\}", lambda m: f"(?P<{_group(m[1])}>[^/]+)", pattern)
    return re.compile(regex + "$")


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


class Service:
    """One service's rules over its routes: which paths need the token, how errors and answers
    are encoded. Transport-free: `http_server.EventHTTPServer` feeds it parsed requests."""

    def __init__(
        self,
        routes: Routes,
        *,
        token: str,
        token_header: str,
        open_paths: frozenset[str] = frozenset(),
        error_body: ErrorBody = algod_error,
        unauthorized: str = "Invalid API Token",
        server_name: str = "mob-localnet",
        to_msgpack: Callable[[Any], Any] = lambda x: x,
    ) -> None:
        self.routes = routes
        self.token = token.encode()
        self.token_header = token_header.lower()
        self.open_paths = open_paths
        self.error_body = error_body
        self.unauthorized = unauthorized
        self.server_name = server_name
        self.to_msgpack = to_msgpack

    def route(
        self, method: str, target: str, headers: Mapping[str, str], body: bytes
    ) -> Reply | tuple[Route, Request]:
        """The route and request of one HTTP request, or the answer that refuses it (token,
        unknown path or method). `headers`: names in lower case."""
        raw_path = split_target(target)[0]
        path = (unquote(raw_path) if "%" in raw_path else raw_path).rstrip("/") or "/"
        if path not in self.open_paths:
            given = headers.get(self.token_header, "").encode("latin-1", "replace")
            if not hmac.compare_digest(given, self.token):
                return self.error(HTTPStatus.UNAUTHORIZED, self.unauthorized)
        route, match, known = self.routes.find(method, path)
        if route is None or match is None:
            if known:
                return self.error(HTTPStatus.METHOD_NOT_ALLOWED, "Method Not Allowed")
            return self.error(HTTPStatus.NOT_FOUND, "Not Found")
        return route, Request(target, match, body, method)

    def failure(self, exc: BaseException, method: str, path: str) -> Reply:
        """The answer to a handler's exception (one status per error of `localnet.errors`)."""
        if isinstance(exc, RejectedError):
            return self.error(HTTPStatus.BAD_REQUEST, exc.message)
        if isinstance(exc, BadRequestError):
            return self.error(HTTPStatus.BAD_REQUEST, str(exc))
        if isinstance(exc, UnauthorizedError):
            return self.error(HTTPStatus.UNAUTHORIZED, str(exc))
        if isinstance(exc, NotFoundError):
            return self.error(HTTPStatus.NOT_FOUND, str(exc))
        if isinstance(exc, LocalnetError):
            return self.error(HTTPStatus.INTERNAL_SERVER_ERROR, str(exc))
        # keep serving whatever a request does
        log.error("unhandled error on %s %s", method, path, exc_info=exc)
        return self.error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {exc}")

    def reply(self, result: Any, fmt: str) -> Reply:
        """A handler's result as an answer, in the request's `format` (json or msgpack)."""
        if isinstance(result, Answer):
            return self.error(result.status, result.message)
        if isinstance(result, Raw):
            return Reply(200, "application/msgpack", bytes(result))
        if isinstance(result, Text):
            return Reply(200, "text/plain; version=0.0.4", result.encode())
        if result is NULL:
            return Reply(200, "application/json", b"null\n")
        if result is None or result is EMPTY:
            return Reply(200, "application/json", b"")
        if fmt == "msgpack":
            return Reply(200, "application/msgpack", msgpack.packb(self.to_msgpack(result)))
        return Reply(200, "application/json", json.dumps(result).encode())

    def error(self, status: int, message: str) -> Reply:
        return Reply(int(status), "application/json", self.error_body(int(status), message))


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
