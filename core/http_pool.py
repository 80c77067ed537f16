"""Kept-alive HTTP/1.1 connections to one server, shared by threads (standard library only).

The algod client (`mob.robot_client.chain.keepalive`) and the Kubo RPC client
(`mob.robot_client.ipfs.client`) send every request over one of these: no TCP handshake per
request (a round trip of the Earth-Moon link), and less of the client's own CPU and memory than
a general HTTP library (httpx cost ~1 ms more CPU per request and ~15 MB of RSS per process,
which a robot daemon's 100 MB budget cannot carry).
"""

from __future__ import annotations

import http.client
import threading
from urllib import parse

#: connections kept open for reuse (more may be open at once; the extra ones close after use)
KEPT_CONNECTIONS = 8
# A kept-alive connection the server has meanwhile closed fails on first use like this; the
# request then goes once more on a fresh connection. Every request mob sends may go twice:
# algod refuses a duplicate signed group as already in the ledger, and Kubo's add or pin of
# the same bytes gives the same CID.
_STALE = (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError)


class HttpPool:
    """Kept-alive `http.client` connections to one server, shared by threads."""

    def __init__(self, address: str, timeout_s: float) -> None:
        u = parse.urlsplit(address)
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ValueError(f"address {address!r} is not an http(s) URL")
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
