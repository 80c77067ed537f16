"""The localnet's HTTP/1.1 server: one asyncio event loop per service, worker threads for the
routes that block.

Why not the standard library's ThreadingHTTPServer (which this replaced, issue 19): it holds one
thread per connection, and a batched submission holds its thread until its block. With 1024
groups in flight the node ran 1024 threads that all woke at each block and fought for the GIL:
1.4-3.6 ms of server CPU per request (most of it in the kernel), against ~0.25 ms of actual
work, and that capped the node at ~460 tx/s. Here the connections, the HTTP parsing, a batched
submission's wait for its block and a long poll's wait for the next round cost no thread; the
other routes run on a bounded pool (`POOL_THREADS`), as they did on their connection's thread.

HTTP/1.1 as clients use it: keep-alive (HTTP/1.0 only on request), `Content-Length` or chunked
bodies, `Expect: 100-continue`, pipelined requests answered in order. Every malformed request
gets one answer in the service's error shape and the connection is closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from email.utils import formatdate
from http import HTTPStatus
from typing import Any

from mob.localnet.httpapi import MAX_REQUEST_BYTES, Reply, Service

log = logging.getLogger(__name__)

MAX_LINE = 64 * 1024  # request line and each header line
MAX_HEADERS = 100
POOL_THREADS = 64  # blocking routes at once, per service (the rest wait their turn)
BACKLOG = 1024
GRACE_S = 5.0  # how long a shutdown lets the requests being answered finish
METHODS = frozenset({"GET", "POST", "PUT", "DELETE"})
_PHRASES = {s.value: s.phrase for s in HTTPStatus}


class _Refused(Exception):
    """A request the server answers itself, then closes the connection."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class EventHTTPServer:
    """Serves one `Service` on (host, port). The socket is bound and listening from the
    constructor (port 0 picks one: `server_address`); `serve_forever` runs the loop in the
    calling thread until `shutdown`; `server_close` releases the socket and the workers."""

    def __init__(
        self, host: str, port: int, service: Service, *, threads: int = POOL_THREADS
    ) -> None:
        self.service = service
        self._sock = socket.create_server((host, port), backlog=BACKLOG)
        self.server_address: tuple[str, int] = self._sock.getsockname()[:2]
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix=service.server_name)
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stopping = False
        self._done = threading.Event()
        self._tasks: set[asyncio.Task[None]] = set()
        self._busy: set[asyncio.Task[None]] = set()  # reading or answering a request
        self._server_header = f"{service.server_name} Python/{sys.version.split()[0]}"
        self._date = (0, "")

    # -- lifecycle -----------------------------------------------------------------------------
    def serve_forever(self) -> None:
        with self._lock:
            if self._stopping:
                return
            self._loop = asyncio.new_event_loop()
            self._stop = asyncio.Event()
            self._done.clear()
        try:
            self._loop.run_until_complete(self._serve())
        finally:
            self._loop.close()
            self._done.set()

    def shutdown(self) -> None:
        """Stop serving (from any thread) and wait until the loop has ended."""
        with self._lock:
            self._stopping = True
            loop, stop = self._loop, self._stop
        if loop is None or stop is None:
            return
        with contextlib.suppress(RuntimeError):  # the loop already closed
            loop.call_soon_threadsafe(stop.set)
        self._done.wait()

    def server_close(self) -> None:
        self._sock.close()
        self._pool.shutdown(wait=False, cancel_futures=True)

    async def _serve(self) -> None:
        assert self._stop is not None
        server = await asyncio.start_server(self._connection, sock=self._sock, limit=MAX_LINE)
        try:
            await self._stop.wait()
        finally:
            server.close()  # closes the listening socket: new connections are refused at once
            # Requests being answered finish (up to GRACE_S: the answer to POST /v2/shutdown
            # itself is one); connections waiting for their next request close now.
            for task in self._tasks - self._busy:
                task.cancel()
            busy = list(self._busy)
            if busy:
                await asyncio.wait(busy, timeout=GRACE_S)
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            await server.wait_closed()

    # -- one connection ------------------------------------------------------------------------
    async def _connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            # headers and body leave in one write; without NODELAY a small answer can still
            # wait for the client's ACK of the previous one (5 s across the Earth link)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            while await self._one_request(reader, writer, task):
                self._busy.discard(task)
        except (ConnectionError, asyncio.IncompleteReadError, asyncio.CancelledError):
            pass
        except Exception:  # a bug here must not take the loop down with it
            log.exception("connection failed")
        finally:
            self._tasks.discard(task)
            self._busy.discard(task)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    async def _one_request(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, task: asyncio.Task[None]
    ) -> bool:
        """Read, answer and say whether the connection stays open."""
        try:
            line = await _line(reader, HTTPStatus.REQUEST_URI_TOO_LONG, "request line too long")
            if not line:
                return False
            self._busy.add(task)
            if line in (b"\r\n", b"\n"):
                return True  # a stray empty line between requests (RFC 9112 2.2)
            parts = line.decode("latin-1").split()
            if len(parts) != 3 or parts[2] not in ("HTTP/1.1", "HTTP/1.0"):
                raise _Refused(HTTPStatus.BAD_REQUEST, f"bad request line {line[:100]!r}")
            method, target, version = parts
            headers = await _headers(reader)
            if headers is None:
                return False  # the client left mid-request
            conn = headers.get("connection", "").lower()
            keep = "close" not in conn if version == "HTTP/1.1" else "keep-alive" in conn
            if method not in METHODS:
                raise _Refused(HTTPStatus.NOT_IMPLEMENTED, f"Unsupported method ({method!r})")
            body = await self._body(reader, writer, headers, version)
        except _Refused as exc:
            await self._send(writer, self.service.error(exc.status, exc.message), close=True)
            return False
        reply = await self._respond(method, target, headers, body)
        keep = keep and not (self._stop is not None and self._stop.is_set())  # shutting down
        await self._send(writer, reply, close=not keep)
        return keep

    async def _body(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        headers: dict[str, str],
        version: str,
    ) -> bytes:
        expect = version == "HTTP/1.1" and headers.get("expect", "").lower() == "100-continue"
        coding = headers.get("transfer-encoding", "").lower()
        if coding:
            if coding != "chunked":
                raise _Refused(
                    HTTPStatus.NOT_IMPLEMENTED, f"Transfer-Encoding {coding!r} not supported"
                )
            if expect:
                writer.write(b"HTTP/1.1 100 Continue\r\n\r\n")
            return await _chunked(reader)
        value = headers.get("content-length", "0").strip() or "0"
        if not value.isdigit():
            raise _Refused(HTTPStatus.BAD_REQUEST, f"invalid Content-Length {value[:40]!r}")
        length = int(value)
        if length > MAX_REQUEST_BYTES:
            if not expect and length <= 4 * MAX_REQUEST_BYTES:
                # Drain a moderately oversized body so the client reads our answer instead of a
                # broken pipe; past 4x the limit just hang up after answering.
                left = length
                while left > 0:
                    chunk = await reader.read(min(left, 1 << 20))
                    if not chunk:
                        break
                    left -= len(chunk)
            raise _Refused(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                f"request body of {length} bytes exceeds the limit of {MAX_REQUEST_BYTES}",
            )
        if not length:
            return b""
        if expect:
            writer.write(b"HTTP/1.1 100 Continue\r\n\r\n")
        return await reader.readexactly(length)

    async def _respond(
        self, method: str, target: str, headers: dict[str, str], body: bytes
    ) -> Reply:
        svc = self.service
        routed = svc.route(method, target, headers, body)
        if isinstance(routed, Reply):
            return routed
        route, req = routed
        try:
            if route.async_fn is not None:
                return svc.reply(await route.async_fn(req, self._run_sync), req.format)
            fn = route.fn
            assert fn is not None
            # the answer is encoded on the worker too (a block's JSON is not free)
            reply: Reply = await self._run_sync(lambda: svc.reply(fn(req), req.format))
            return reply
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            return svc.failure(exc, method, req.path)

    async def _run_sync(self, fn: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._pool, fn)

    async def _send(self, writer: asyncio.StreamWriter, reply: Reply, *, close: bool) -> None:
        now = int(time.time())
        if self._date[0] != now:
            self._date = (now, formatdate(now, usegmt=True))
        head = (
            f"HTTP/1.1 {reply.status} {_PHRASES.get(reply.status, '')}\r\n"
            f"Server: {self._server_header}\r\nDate: {self._date[1]}\r\n"
            f"Content-Type: {reply.ctype}\r\nContent-Length: {len(reply.payload)}\r\n"
            + ("Connection: close\r\n" if close else "")
            + "\r\n"
        )
        writer.write(head.encode("latin-1") + reply.payload)
        await writer.drain()


async def _line(reader: asyncio.StreamReader, status: int, message: str) -> bytes:
    try:
        return await reader.readline()
    except ValueError:  # longer than MAX_LINE (asyncio's LimitOverrunError is a ValueError)
        raise _Refused(status, message) from None


async def _headers(reader: asyncio.StreamReader) -> dict[str, str] | None:
    """Header fields by lower-case name (the first of repeated ones), or None at EOF."""
    headers: dict[str, str] = {}
    for _ in range(MAX_HEADERS):
        line = await _line(
            reader, HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE, "header line too long"
        )
        if not line:
            return None
        if line in (b"\r\n", b"\n"):
            return headers
        name, sep, value = line.decode("latin-1").partition(":")
        if not sep or not name or name != name.strip():
            raise _Refused(HTTPStatus.BAD_REQUEST, f"malformed header line {line[:100]!r}")
        headers.setdefault(name.lower(), value.strip())
    raise _Refused(HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE, f"more than {MAX_HEADERS} headers")


async def _chunked(reader: asyncio.StreamReader) -> bytes:
    parts: list[bytes] = []
    total = 0
    while True:
        line = await _line(reader, HTTPStatus.BAD_REQUEST, "chunk size line too long")
        size_field = line.split(b";", 1)[0].strip()
        try:
            size = int(size_field, 16)
        except ValueError:
            raise _Refused(HTTPStatus.BAD_REQUEST, f"bad chunk size {size_field[:40]!r}") from None
        if size < 0:
            raise _Refused(HTTPStatus.BAD_REQUEST, f"bad chunk size {size_field[:40]!r}")
        if size == 0:
            break
        total += size
        if total > MAX_REQUEST_BYTES:
            raise _Refused(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                f"request body exceeds the limit of {MAX_REQUEST_BYTES} bytes",
            )
        parts.append(await reader.readexactly(size))
        if await reader.readexactly(2) != b"\r\n":
            raise _Refused(HTTPStatus.BAD_REQUEST, "chunk not followed by CRLF")
    while (await _line(reader, HTTPStatus.BAD_REQUEST, "trailer line too long")) not in (
        b"\r\n",
        b"\n",
        b"",
    ):
        pass  # trailers carry nothing we use
    return b"".join(parts)
