"""The localnet's HTTP/1.1 server (`localnet.http_server`) over raw sockets: keep-alive,
pipelining, 100-continue, chunked bodies, one answer for every malformed request, waits that
hold no thread, graceful shutdown - and, against the real node, batched submissions and long
polls that cost no thread each."""

from __future__ import annotations

import asyncio
import base64
import json
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from algosdk import account, encoding, transaction
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mob.localnet.http_server import MAX_HEADERS, EventHTTPServer
from mob.localnet.httpapi import MAX_REQUEST_BYTES, Request, Routes, RunSync, Service
from mob.localnet.testing import embedded

TOKEN = "t" * 16


def _routes(release: threading.Event, waiting: list[int]) -> Routes:
    r = Routes()
    r.add("POST", "/echo", lambda q: {"body": q.body.decode("latin-1"), "q": q.query})
    r.add("GET", "/thread", lambda q: {"name": threading.current_thread().name})

    async def wait(q: Request, run_sync: RunSync) -> object:
        waiting.append(1)
        while not release.is_set():
            await asyncio.sleep(0.01)
        return {"waited": True}

    r.add_async("GET", "/wait", wait)

    def boom(q: Request) -> object:
        raise RuntimeError("handler bug")

    r.add("GET", "/boom", boom)
    return r


@contextmanager
def served() -> Iterator[tuple[EventHTTPServer, threading.Event, list[int]]]:
    release, waiting = threading.Event(), []
    svc = Service(
        _routes(release, waiting),
        token=TOKEN,
        token_header="X-Token",
        open_paths=frozenset({"/thread"}),
        server_name="test-svc",
    )
    server = EventHTTPServer("127.0.0.1", 0, svc)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield server, release, waiting
    finally:
        release.set()
        server.shutdown()
        server.server_close()
        t.join(10)


def _connect(server: EventHTTPServer) -> socket.socket:
    s = socket.create_connection(server.server_address, timeout=10)
    return s


def _read_answer(s: socket.socket, buf: bytearray) -> tuple[int, dict[str, str], bytes]:
    """One answer from `s` (bytes beyond it stay in `buf`)."""
    while b"\r\n\r\n" not in buf:
        chunk = s.recv(65536)
        if not chunk:
            raise ConnectionError(f"closed after {bytes(buf)!r}")
        buf += chunk
    head, _, rest = bytes(buf).partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
    n = int(headers.get("content-length", "0"))
    body = bytearray(rest)
    while len(body) < n:
        chunk = s.recv(65536)
        if not chunk:
            raise ConnectionError("closed mid-body")
        body += chunk
    buf[:] = body[n:]
    return status, headers, bytes(body[:n])


def _closed(s: socket.socket) -> bool:
    s.settimeout(5)
    try:
        return s.recv(1) == b""
    except ConnectionResetError:
        return True


def _post(path: str, body: bytes, extra: str = "", version: str = "HTTP/1.1") -> bytes:
    return (
        f"POST {path} {version}\r\nHost: x\r\nX-Token: {TOKEN}\r\n"
        f"Content-Length: {len(body)}\r\n{extra}\r\n"
    ).encode() + body


def test_keep_alive_and_pipelined_requests_are_answered_in_order() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(_post("/echo?a=1&a=2", b"one") + _post("/echo", b"two"))  # pipelined
        first, second = _read_answer(s, buf), _read_answer(s, buf)
        assert first[0] == second[0] == 200
        assert json.loads(first[2]) == {"body": "one", "q": {"a": "2"}}
        assert json.loads(second[2])["body"] == "two"
        assert "connection" not in first[1] and first[1]["server"].startswith("test-svc")
        s.sendall(_post("/echo", b"three"))  # the same connection, later
        assert json.loads(_read_answer(s, buf)[2])["body"] == "three"
        s.sendall(_post("/echo", b"last", "Connection: close\r\n"))
        status, headers, _ = _read_answer(s, buf)
        assert status == 200 and headers["connection"] == "close" and _closed(s)


def test_http_1_0_closes_unless_asked_to_keep_alive() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(_post("/echo", b"x", version="HTTP/1.0"))
        assert _read_answer(s, buf)[0] == 200 and _closed(s)
        s, buf = _connect(server), bytearray()
        s.sendall(_post("/echo", b"x", "Connection: keep-alive\r\n", "HTTP/1.0"))
        s.sendall(_post("/echo", b"y", "Connection: keep-alive\r\n", "HTTP/1.0"))
        assert [json.loads(_read_answer(s, buf)[2])["body"] for _ in range(2)] == ["x", "y"]


def test_expect_100_continue_then_the_answer() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(_post("/echo", b"", "Expect: 100-continue\r\n").replace(
            b"Content-Length: 0", b"Content-Length: 4"))  # fmt: skip
        assert _read_answer(s, buf)[0] == 100  # before the body is sent
        s.sendall(b"body")
        status, _, body = _read_answer(s, buf)
        assert status == 200 and json.loads(body)["body"] == "body"


def test_a_chunked_body_is_read_whole() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(
            f"POST /echo HTTP/1.1\r\nX-Token: {TOKEN}\r\nTransfer-Encoding: chunked\r\n\r\n"
            "3\r\nabc\r\n5;ext=1\r\ndefgh\r\n0\r\nTrailer: x\r\n\r\n".encode()
        )
        status, _, body = _read_answer(s, buf)
        assert status == 200 and json.loads(body)["body"] == "abcdefgh"


@pytest.mark.parametrize(
    ("raw", "status"),
    [
        (b"GARBAGE\r\n\r\n", 400),
        (b"GET /echo HTTP/2.0\r\n\r\n", 400),
        (b"GET /x HTTP/1.1\r\nno colon here\r\n\r\n", 400),
        (b"GET /x HTTP/1.1\r\n" + b"".join(b"H%d: v\r\n" % i for i in range(MAX_HEADERS + 1)), 431),
        (b"GET /x HTTP/1.1\r\nX: " + b"v" * 70_000 + b"\r\n\r\n", 431),
        (b"GET /" + b"a" * 70_000 + b" HTTP/1.1\r\n\r\n", 414),
        (b"POST /echo HTTP/1.1\r\nContent-Length: -5\r\n\r\n", 400),
        (b"POST /echo HTTP/1.1\r\nContent-Length: 5x\r\n\r\n", 400),
        (b"POST /echo HTTP/1.1\r\nTransfer-Encoding: gzip\r\n\r\n", 501),
        (b"POST /echo HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n", 400),
        (b"PATCH /echo HTTP/1.1\r\n\r\n", 501),
        (b"HEAD /echo HTTP/1.1\r\n\r\n", 501),
    ],
)
def test_a_malformed_request_gets_one_answer_and_the_connection_closes(
    raw: bytes, status: int
) -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(raw)
        got, headers, body = _read_answer(s, buf)
        assert got == status and headers["connection"] == "close"
        assert "message" in json.loads(body)  # the service's error shape
        assert _closed(s)


def test_oversized_body_is_refused_with_413() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(
            f"POST /echo HTTP/1.1\r\nContent-Length: {MAX_REQUEST_BYTES + 1}\r\n\r\n".encode()
        )
        s.sendall(b"x" * (MAX_REQUEST_BYTES + 1))  # drained, then answered
        assert _read_answer(s, buf)[0] == 413 and _closed(s)


def test_token_routes_and_handler_errors_keep_their_answers() -> None:
    with served() as (server, _, _):
        s, buf = _connect(server), bytearray()
        s.sendall(b"POST /echo HTTP/1.1\r\nContent-Length: 0\r\n\r\n")  # no token
        assert _read_answer(s, buf)[0] == 401
        s.sendall(f"GET /nowhere HTTP/1.1\r\nX-Token: {TOKEN}\r\n\r\n".encode())
        assert _read_answer(s, buf)[0] == 404
        s.sendall(f"GET /echo HTTP/1.1\r\nX-Token: {TOKEN}\r\n\r\n".encode())
        assert _read_answer(s, buf)[0] == 405
        s.sendall(f"GET /boom HTTP/1.1\r\nX-Token: {TOKEN}\r\n\r\n".encode())
        status, _, body = _read_answer(s, buf)
        assert status == 500 and "handler bug" in json.loads(body)["message"]
        s.sendall(b"GET /thread HTTP/1.1\r\n\r\n")  # open path; blocking routes run on workers
        status, _, body = _read_answer(s, buf)
        assert status == 200 and json.loads(body)["name"].startswith("test-svc")


def test_waiting_requests_hold_no_thread_and_shutdown_lets_them_answer() -> None:
    with served() as (server, release, waiting):
        before = threading.active_count()
        socks = [_connect(server) for _ in range(200)]
        for s in socks:
            s.sendall(f"GET /wait HTTP/1.1\r\nX-Token: {TOKEN}\r\n\r\n".encode())
        deadline = time.monotonic() + 20
        while len(waiting) < 200 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(waiting) == 200
        assert threading.active_count() <= before + 2  # 200 waits, no thread each
        stopper = threading.Thread(target=server.shutdown)
        stopper.start()
        time.sleep(0.3)
        with pytest.raises(OSError):  # the listening socket is closed at once
            socket.create_connection(server.server_address, timeout=2)
        release.set()  # the requests being answered still get their answers
        for s in socks:
            buf = bytearray()
            assert _read_answer(s, buf)[0] == 200
        stopper.join(10)
        assert not stopper.is_alive()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=st.binary(max_size=300))
def test_hostile_bytes_never_take_the_server_down(raw: bytes) -> None:
    with served() as (server, _, _):
        s = _connect(server)
        s.sendall(raw)
        s.shutdown(socket.SHUT_WR)
        s.settimeout(5)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
        # either nothing (an incomplete request, then EOF) or well-formed answers
        for part in data.split(b"HTTP/1.1 ")[1:]:
            assert part[:3].isdigit()
        s2, buf = _connect(server), bytearray()
        s2.sendall(_post("/echo", b"ok"))
        assert _read_answer(s2, buf)[0] == 200


# -- against the real node ------------------------------------------------------------------


@pytest.mark.integration
def test_batched_submissions_and_long_polls_hold_no_thread(tmp_path: Path) -> None:
    with embedded(tmp_path, block_interval_s=2.0) as h:
        client = h.algod()
        sk, addr = account.generate_account()
        h.fund(addr, 10_000_000)
        rnd = int(client.status()["last-round"])
        host, port = h.algod_server.removeprefix("http://").split(":")
        before = threading.active_count()

        def request(raw: bytes) -> socket.socket:
            s = socket.create_connection((host, int(port)), timeout=30)
            s.sendall(raw)
            return s

        head = f"X-Algo-API-Token: {h.token}\r\n"
        polls = [
            request(f"GET /v2/status/wait-for-block-after/{rnd} HTTP/1.1\r\n{head}\r\n".encode())
            for _ in range(100)
        ]
        sp = client.suggested_params()
        signed = [
            transaction.PaymentTxn(addr, sp, addr, 0, note=b"%d" % i).sign(sk)  # type: ignore[no-untyped-call]
            for i in range(50)
        ]
        posts = []
        for stx in signed:
            body = base64.b64decode(encoding.msgpack_encode(stx))  # type: ignore[no-untyped-call]
            raw = f"POST /v2/transactions HTTP/1.1\r\n{head}Content-Length: {len(body)}\r\n\r\n"
            posts.append((request(raw.encode() + body), stx.get_txid()))
        time.sleep(0.5)
        # 100 long polls and 50 groups waiting for their block, and no thread for any of them
        assert threading.active_count() <= before + 2
        for s, txid in posts:
            status, _, body = _read_answer(s, bytearray())
            assert status == 200 and json.loads(body) == {"txId": txid}
            assert client.pending_transaction_info(txid)["confirmed-round"] > rnd
        answers = [_read_answer(s, bytearray()) for s in polls]
        assert all(a[0] == 200 and json.loads(a[2])["last-round"] > rnd for a in answers)
