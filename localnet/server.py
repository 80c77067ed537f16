"""algod v2 REST facade over a `LocalnetNode`, served with the standard library's HTTP server.

Only what algod itself serves, with algod's paths, status codes, error bodies and formats, so an
unmodified `algosdk.v2client.algod.AlgodClient` cannot tell the difference for these routes.
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import os
import re
import signal
import sys
import threading
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlparse

import msgpack

from localnet.errors import BadRequestError, LocalnetError, NotFoundError, RejectedError
from localnet.node import MAX_REQUEST_BYTES, LocalnetNode

log = logging.getLogger(__name__)

TOKEN_HEADER = "X-Algo-API-Token"
PID_FILE = "localnet.pid"
PORT_FILE = "localnet.port"

Handler = Callable[["_Request"], Any]


class _Request:
    def __init__(self, handler: BaseHTTPRequestHandler, match: re.Match[str], body: bytes) -> None:
        parsed = urlparse(handler.path)
        self.query = {k: v[-1] for k, v in parse_qs(parsed.query).items()}
        self.params = match.groupdict()
        self.body = body
        self.format = self.query.get("format", "json")


class _Routes:
    def __init__(self) -> None:
        self.table: list[tuple[str, re.Pattern[str], Handler]] = []

    def add(self, method: str, pattern: str, fn: Handler) -> None:
        regex = "^" + re.sub(r"\{(\w+)\}", r"(?P<\1>[^/]+)", pattern) + "$"
        self.table.append((method, re.compile(regex), fn))

    def find(self, method: str, path: str) -> tuple[Handler | None, re.Match[str] | None, bool]:
        path_known = False
        for m, regex, fn in self.table:
            match = regex.match(path)
            if match:
                path_known = True
                if m == method:
                    return fn, match, True
        return None, None, path_known


def _uint(value: str, name: str) -> int:
    if not value.isdigit():
        raise BadRequestError(f"invalid {name}: {value!r} is not an unsigned integer")
    n = int(value)
    if n >= 2**64:
        raise BadRequestError(f"invalid {name}: {value} overflows uint64")
    return n


def _box_name(encoded: str) -> bytes:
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
            return _uint(value, "box name").to_bytes(8, "big")
        if kind == "addr":
            from algosdk import encoding

            return bytes(encoding.decode_address(value))
    except (ValueError, Exception) as exc:
        if isinstance(exc, BadRequestError):
            raise
        raise BadRequestError(f"could not decode box name {encoded!r}: {exc}") from None
    raise BadRequestError(f"unknown box name encoding {kind!r}")


def build_routes(node: LocalnetNode) -> _Routes:
    r = _Routes()
    r.add("GET", "/health", lambda q: None)
    r.add("GET", "/ready", lambda q: None)
    r.add("GET", "/versions", lambda q: _versions())
    r.add("GET", "/v2/status", lambda q: node.status())
    r.add(
        "GET",
        "/v2/status/wait-for-block-after/{round}",
        lambda q: (node.wait_for_block_after(_uint(q.params["round"], "round")), node.status())[1],
    )
    r.add("GET", "/v2/transactions/params", lambda q: node.params())
    r.add("POST", "/v2/transactions", lambda q: {"txId": node.submit(q.body)})
    r.add(
        "GET",
        "/v2/transactions/pending/{txid}",
        lambda q: (
            _Raw(node.pending_msgpack(q.params["txid"]))
            if q.format == "msgpack"
            else node.pending(q.params["txid"])
        ),
    )
    r.add(
        "GET",
        "/v2/transactions/pending",
        lambda q: {"top-transactions": [], "total-transactions": 0},
    )
    r.add(
        "GET",
        "/v2/accounts/{address}",
        lambda q: node.account(q.params["address"], q.query.get("exclude", "")),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/assets/{asset}",
        lambda q: node.account_asset(q.params["address"], _uint(q.params["asset"], "asset-id")),
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/applications/{app}",
        lambda q: node.account_application(
            q.params["address"], _uint(q.params["app"], "application-id")
        ),
    )
    r.add(
        "GET",
        "/v2/applications/{app}",
        lambda q: node.application(_uint(q.params["app"], "application-id")),
    )
    r.add(
        "GET",
        "/v2/applications/{app}/boxes",
        lambda q: node.boxes(
            _uint(q.params["app"], "application-id"),
            _uint(q.query["max"], "max") if "max" in q.query else None,
        ),
    )
    r.add(
        "GET",
        "/v2/applications/{app}/box",
        lambda q: _box_response(
            node.box(_uint(q.params["app"], "application-id"), _box_name(q.query.get("name", ""))),
            q.format,
        ),
    )
    r.add("GET", "/v2/assets/{asset}", lambda q: node.asset(_uint(q.params["asset"], "asset-id")))
    r.add("GET", "/v2/blocks/{round}", lambda q: _block(node, q))
    r.add("POST", "/v2/teal/compile", lambda q: node.compile(q.body))
    r.add("POST", "/v2/transactions/simulate", lambda q: _simulate(node, q))
    r.add(
        "POST",
        "/v2/devmode/blocks/offset/{offset}",
        lambda q: node.set_offset(_uint(q.params["offset"], "offset")),
    )
    r.add("GET", "/v2/devmode/blocks/offset", lambda q: {"offset": node.offset_s})
    return r


def _versions() -> dict[str, Any]:
    from localnet.evaluator import GENESIS_HASH, GENESIS_ID

    return {
        "build": {
            "major": 3,
            "minor": 17,
            "build_number": 0,
            "branch": "mob-localnet",
            "channel": "dev",
            "commit_hash": "",
        },
        "genesis_hash_b64": base64.b64encode(GENESIS_HASH).decode(),
        "genesis_id": GENESIS_ID,
        "versions": ["v2"],
    }


class _Raw(bytes):
    """A response body that is already msgpack."""


def _box_response(box: dict[str, Any], fmt: str) -> Any:
    if fmt != "msgpack":
        return box
    raw = {
        "name": base64.b64decode(box["name"]),
        "value": base64.b64decode(box["value"]),
        "round": box["round"],
    }
    return _Raw(msgpack.packb(raw))


def _block(node: LocalnetNode, q: _Request) -> Any:
    rnd = _uint(q.params["round"], "round")
    if q.format == "msgpack":
        return _Raw(node.block_msgpack(rnd))
    from localnet.convert import block_to_json

    return {"block": block_to_json(node.block(rnd)), "cert": {}}


def _simulate(node: LocalnetNode, q: _Request) -> Any:
    from localnet.simulate import simulate

    request = _decode_body(q)
    return simulate(node, request)


def _decode_body(q: _Request) -> dict[str, Any]:
    if q.format == "msgpack" or (q.body[:1] and q.body[:1] not in (b"{", b" ", b"\n")):
        try:
            data = msgpack.unpackb(q.body, raw=False, strict_map_key=False)
        except Exception as exc:
            raise BadRequestError(f"malformed msgpack body: {exc}") from None
    else:
        try:
            data = json.loads(q.body or b"{}")
        except json.JSONDecodeError as exc:
            raise BadRequestError(f"malformed JSON body: {exc}") from None
    if not isinstance(data, dict):
        raise BadRequestError("request body must be an object")
    return data


def make_handler(node: LocalnetNode, token: str) -> type[BaseHTTPRequestHandler]:
    routes = build_routes(node)

    class AlgodHandler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        server_version = "mob-localnet"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("%s - %s", self.address_string(), format % args)

        def do_GET(self) -> None:
            self._dispatch("GET")

        def do_POST(self) -> None:
            self._dispatch("POST")

        def do_DELETE(self) -> None:
            self._dispatch("DELETE")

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
            if path not in ("/health", "/ready", "/versions"):
                given = self.headers.get(TOKEN_HEADER) or ""
                if not _constant_time_eq(given, token):
                    self._error(HTTPStatus.UNAUTHORIZED, "Invalid API Token")
                    return
            fn, match, known = routes.find(method, path)
            if fn is None or match is None:
                if known:
                    self._error(HTTPStatus.METHOD_NOT_ALLOWED, "Method Not Allowed")
                else:
                    self._error(HTTPStatus.NOT_FOUND, "Not Found")
                return
            req = _Request(self, match, body)
            try:
                result = fn(req)
            except RejectedError as exc:
                self._error(HTTPStatus.BAD_REQUEST, exc.message)
            except BadRequestError as exc:
                self._error(HTTPStatus.BAD_REQUEST, str(exc))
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
            if isinstance(result, _Raw):
                self._send(200, bytes(result), "application/msgpack")
            elif result is None:
                self._send(200, b"", "application/json")
            elif fmt == "msgpack":
                self._send(200, msgpack.packb(_b64_to_bytes(result)), "application/msgpack")
            else:
                self._send(200, json.dumps(result).encode(), "application/json")

        def _error(self, status: int, message: str) -> None:
            self._send(int(status), json.dumps({"message": message}).encode(), "application/json")

        def _send(self, status: int, payload: bytes, ctype: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)

    return AlgodHandler


# JSON fields that are `[]byte` in algod's models: base64 in JSON, bin in msgpack.
_BYTES_KEYS = {
    "key",
    "bytes",
    "logs",
    "approval-program",
    "clear-state-program",
    "metadata-hash",
    "name-b64",
    "unit-name-b64",
    "url-b64",
    "value",
}


def _b64_to_bytes(obj: Any, key: str = "") -> Any:
    """Our JSON shapes carry bytes as base64; msgpack clients expect them as bin."""
    if isinstance(obj, dict):
        return {k: _b64_to_bytes(v, k) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_b64_to_bytes(v, key) for v in obj]
    if key in _BYTES_KEYS and isinstance(obj, str):
        return base64.b64decode(obj)
    return obj


def _constant_time_eq(a: str, b: str) -> bool:
    import hmac

    return hmac.compare_digest(a.encode(), b.encode())


class LocalnetServer:
    """A node plus its HTTP server, for a background process or an in-process test fixture."""

    def __init__(self, data_dir: Path, host: str = "127.0.0.1", port: int = 4001, **node_kw: Any):
        self.node = LocalnetNode(data_dir, **node_kw)
        handler = make_handler(self.node, self.node.config.token)
        ThreadingHTTPServer.request_queue_size = 256  # many concurrent senders in batching mode
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self.host, self.port = self.httpd.server_address[0], int(self.httpd.server_address[1])
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = self.host.decode() if isinstance(self.host, bytes) else str(self.host)
        return f"http://{host}:{self.port}"

    def serve_in_thread(self) -> None:
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()

    def shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.node.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="mob embedded Algorand localnet (algod v2 REST)")
    parser.add_argument("--data-dir", required=True, type=Path)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=4001)
    parser.add_argument("--seed", default=None, help="genesis seed (only used on first start)")
    parser.add_argument("--block-interval", type=float, default=0.0, help="batching mode, seconds")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    server = LocalnetServer(
        args.data_dir, args.host, args.port, seed=args.seed, block_interval_s=args.block_interval
    )
    data_dir: Path = args.data_dir
    (data_dir / PORT_FILE).write_text(str(server.port))
    (data_dir / PID_FILE).write_text(str(os.getpid()))

    def _term(signum: int, frame: Any) -> None:
        threading.Thread(target=server.httpd.shutdown, daemon=True).start()

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    log.info(
        "localnet serving %s (data dir %s, round %d)",
        server.url,
        data_dir,
        server.node.latest_round(),
    )
    try:
        server.httpd.serve_forever()
    finally:
        server.httpd.server_close()
        server.node.close()
        for name in (PID_FILE, PORT_FILE):
            try:
                p = data_dir / name
                if p.read_text().strip() in (str(os.getpid()), str(server.port)):
                    p.unlink()
            except FileNotFoundError:
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
