"""algod v2 REST facade over a `LocalnetNode`, served by `localnet.http_server`.

Only what algod itself serves, with algod's paths, status codes, error bodies and formats, so an
unmodified `algosdk.v2client.algod.AlgodClient` cannot tell the difference for these routes.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from http import HTTPStatus
from pathlib import Path
from typing import Any

import msgpack

from mob.localnet import httpapi
from mob.localnet.convert import b64_to_bytes
from mob.localnet.disassemble import disassemble
from mob.localnet.errors import BadRequestError
from mob.localnet.http_server import EventHTTPServer
from mob.localnet.httpapi import EMPTY, NULL, Raw, Request, Routes, RunSync, Text, box_name, uint
from mob.localnet.node import SUBMIT_TIMEOUT_S, LocalnetNode, stalled

log = logging.getLogger(__name__)

TOKEN_HEADER = "X-Algo-API-Token"
PID_FILE = "localnet.pid"
PORT_FILE = "localnet.port"
KMD_PORT_FILE = "kmd.port"
INDEXER_PORT_FILE = "indexer.port"
DEFAULT_KMD_PORT = 4002  # AlgoKit LocalNet's ports
DEFAULT_INDEXER_PORT = 8980

# Old names, kept for callers of this module.
_Request = Request
_Raw = Raw
_uint = uint

NOT_SERVED = "not served by the embedded localnet (see docs/localnet.md)"
LONG_POLL_S = 60.0  # algod's wait-for-block-after gives up after a minute too


def build_routes(node: LocalnetNode, shutdown: Callable[[], None] | None = None) -> Routes:
    r = Routes()
    r.add("GET", "/health", lambda q: NULL)  # algod encodes a nil body: `null`
    r.add("GET", "/ready", lambda q: EMPTY)
    r.add("GET", "/versions", lambda q: _versions())
    r.add("GET", "/genesis", lambda q: node.genesis_json())
    r.add("GET", "/metrics", lambda q: _metrics(node))
    r.add("GET", "/swagger.json", lambda q: _swagger(r))
    r.add("GET", "/v2/status", lambda q: node.status())
    r.add_async("GET", "/v2/status/wait-for-block-after/{round}", _waiter(node))
    r.add("GET", "/v2/transactions/params", lambda q: node.params())
    r.add_async("POST", "/v2/transactions", _submitter(node))
    r.add(
        "GET",
        "/v2/transactions/pending/{txid}",
        lambda q: (
            _Raw(node.pending_msgpack(q.params["txid"]))
            if q.format == "msgpack"
            else node.pending(q.params["txid"])
        ),
    )
    # Every group is committed before its POST returns, so the pool is always empty.
    r.add(
        "GET",
        "/v2/transactions/pending",
        lambda q: {"top-transactions": [], "total-transactions": 0},
    )
    r.add(
        "GET",
        "/v2/accounts/{address}/transactions/pending",
        lambda q: (
            node.account(q.params["address"], "all"),
            {"top-transactions": [], "total-transactions": 0},
        )[1],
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
            node.box(_uint(q.params["app"], "application-id"), box_name(q.query.get("name", ""))),
            q.format,
        ),
    )
    r.add("GET", "/v2/assets/{asset}", lambda q: node.asset(_uint(q.params["asset"], "asset-id")))
    r.add("GET", "/v2/blocks/{round}", lambda q: _block(node, q))
    r.add(
        "GET",
        "/v2/blocks/{round}/hash",
        lambda q: node.block_hash(uint(q.params["round"], "round")),
    )
    r.add("GET", "/v2/ledger/supply", lambda q: node.supply())
    r.add("POST", "/v2/teal/compile", lambda q: node.compile(q.body))
    r.add("POST", "/v2/teal/disassemble", lambda q: {"result": disassemble(q.body)})
    r.add("POST", "/v2/transactions/simulate", lambda q: _simulate(node, q))
    r.add(
        "POST",
        "/v2/devmode/blocks/offset/{offset}",
        lambda q: node.set_offset(_uint(q.params["offset"], "offset")),
    )
    r.add("GET", "/v2/devmode/blocks/offset", lambda q: {"offset": node.offset_s})
    if shutdown is not None:
        r.add("POST", "/v2/shutdown", lambda q: (shutdown(), {})[1])
    _refuse_unserved(r)
    return r


def _submitter(node: LocalnetNode) -> Callable[[Request, RunSync], Any]:
    async def submit(q: Request, run_sync: RunSync) -> Any:
        if node.block_interval_s <= 0:  # dev mode: one block per group, evaluated right here
            return await run_sync(lambda: {"txId": node.submit(q.body)})
        # Batching mode: validated on the loop (refusals answer at once), then the request
        # waits for its block without holding a thread.
        pending = node.submit_deferred(q.body)
        try:
            txid = await asyncio.wait_for(asyncio.wrap_future(pending), SUBMIT_TIMEOUT_S)
        except TimeoutError:
            raise stalled() from None
        return {"txId": txid}

    return submit


def _waiter(node: LocalnetNode) -> Callable[[Request, RunSync], Any]:
    async def wait_for_block_after(q: Request, run_sync: RunSync) -> Any:
        rnd = _uint(q.params["round"], "round")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.wrap_future(node.block_after(rnd)), LONG_POLL_S)
        return await run_sync(node.status)

    return wait_for_block_after


def _refuse_unserved(r: Routes) -> None:
    """Routes of algod v3.17's API this node does not serve, answered explicitly (and listed in
    docs/localnet.md) rather than with a bare 404."""
    nf = HTTPStatus.NOT_FOUND
    for method, pattern, why in [
        ("POST", "/v2/teal/dryrun", "dryrun is " + NOT_SERVED + "; use /v2/transactions/simulate"),
        (
            "GET",
            "/v2/blocks/{round}/transactions/{txid}/proof",
            "transaction proofs are " + NOT_SERVED,
        ),
        (
            "GET",
            "/v2/blocks/{round}/lightheader/proof",
            "light block header proofs are " + NOT_SERVED,
        ),
        ("GET", "/v2/stateproofs/{round}", "state proofs are " + NOT_SERVED),
        ("GET", "/v2/deltas/{round}", "ledger state deltas are " + NOT_SERVED),
        ("GET", "/v2/deltas/{round}/txn/group", "ledger state deltas are " + NOT_SERVED),
        ("GET", "/v2/deltas/txn/group/{id}", "ledger state deltas are " + NOT_SERVED),
        ("GET", "/v2/ledger/sync", "follow mode (sync round) is " + NOT_SERVED),
        ("POST", "/v2/ledger/sync/{round}", "follow mode (sync round) is " + NOT_SERVED),
        ("DELETE", "/v2/ledger/sync", "follow mode (sync round) is " + NOT_SERVED),
        ("GET", "/v2/participation", "participation keys are " + NOT_SERVED),
        ("POST", "/v2/participation", "participation keys are " + NOT_SERVED),
        ("POST", "/v2/participation/generate/{address}", "participation keys are " + NOT_SERVED),
        ("GET", "/v2/participation/{id}", "participation keys are " + NOT_SERVED),
        ("POST", "/v2/participation/{id}", "participation keys are " + NOT_SERVED),
        ("DELETE", "/v2/participation/{id}", "participation keys are " + NOT_SERVED),
        (
            "POST",
            "/v2/register-participation-keys/{address}",
            "participation keys are " + NOT_SERVED,
        ),
        ("POST", "/v2/catchup/{catchpoint}", "catchup is " + NOT_SERVED),
        ("DELETE", "/v2/catchup/{catchpoint}", "catchup is " + NOT_SERVED),
        # algod without EnableExperimentalAPI answers these with 404, as here.
        ("GET", "/v2/experimental", "experimental API not enabled"),
        ("POST", "/v2/transactions/async", "experimental API not enabled"),
    ]:
        r.refuse(method, pattern, nf, why)


def _metrics(node: LocalnetNode) -> Text:
    """A few of algod's Prometheus metrics, in the text exposition format."""
    rnd = node.latest_round()
    lines = [
        "# HELP algod_ledger_round Last round in the ledger",
        "# TYPE algod_ledger_round gauge",
        f"algod_ledger_round {rnd}",
        "# HELP algod_ledger_transactions_total Total number of transactions in the index",
        "# TYPE algod_ledger_transactions_total counter",
        f"algod_ledger_transactions_total {node.index.txn_count()}",
        *node.phases.prometheus(),
    ]
    return Text("\n".join(lines) + "\n")


def _swagger(r: Routes) -> dict[str, Any]:
    """A Swagger 2.0 document of the routes this node answers (not algod's full spec)."""
    paths: dict[str, dict[str, Any]] = {}
    for method, pattern in r.patterns():
        paths.setdefault(pattern, {})[method.lower()] = {
            "responses": {"200": {"description": "OK"}},
        }
    return {
        "swagger": "2.0",
        "info": {"title": "Algod REST API (mob embedded localnet)", "version": "0.0.1"},
        "basePath": "/",
        "schemes": ["http"],
        "paths": paths,
    }


def _versions() -> dict[str, Any]:
    from mob.localnet.evaluator import GENESIS_HASH, GENESIS_ID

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
    from mob.localnet.convert import block_to_json

    return {"block": block_to_json(node.block(rnd)), "cert": {}}


def _simulate(node: LocalnetNode, q: _Request) -> Any:
    from mob.localnet.simulate import simulate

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


def algod_service(
    node: LocalnetNode, token: str, shutdown: Callable[[], None] | None = None
) -> httpapi.Service:
    return httpapi.Service(
        build_routes(node, shutdown),
        token=token,
        token_header=TOKEN_HEADER,
        open_paths=frozenset(
            {"/health", "/ready", "/versions", "/genesis", "/metrics", "/swagger.json"}
        ),
        to_msgpack=b64_to_bytes,
    )


# JSON fields that are `[]byte` in algod's models: base64 in JSON, bin in msgpack.
class LocalnetServer:
    """A node plus its HTTP servers (algod, and KMD and the indexer unless their port is None),
    for a background process or an in-process test fixture."""

    def __init__(
        self,
        data_dir: Path,
        host: str = "127.0.0.1",
        port: int = 4001,
        *,
        kmd_port: int | None = None,
        indexer_port: int | None = None,
        **node_kw: Any,
    ):
        self.node = LocalnetNode(data_dir, **node_kw)
        token = self.node.config.token
        self.httpd = EventHTTPServer(
            host, port, algod_service(self.node, token, self._shutdown_soon)
        )
        self.kmd_httpd: EventHTTPServer | None = None
        self.indexer_httpd: EventHTTPServer | None = None
        if kmd_port is not None:
            from mob.localnet.kmd import Kmd, kmd_service

            self.kmd = Kmd(self.node.data_dir / "kmd", self.node.genesis)
            self.kmd_httpd = EventHTTPServer(host, kmd_port, kmd_service(self.kmd, token))
        if indexer_port is not None:
            from mob.localnet.indexer_api import IndexerService, indexer_service

            self.indexer = IndexerService(self.node)
            self.indexer_httpd = EventHTTPServer(
                host, indexer_port, indexer_service(self.indexer, token)
            )
        self.host, self.port = self.httpd.server_address[0], int(self.httpd.server_address[1])
        self._threads: list[threading.Thread] = []
        self._serving: set[int] = set()
        self.stopped = threading.Event()

    def _url(self, httpd: EventHTTPServer | None) -> str:
        if httpd is None:
            return ""
        host = self.host.decode() if isinstance(self.host, bytes) else str(self.host)
        return f"http://{host}:{int(httpd.server_address[1])}"

    @property
    def url(self) -> str:
        return self._url(self.httpd)

    @property
    def kmd_url(self) -> str:
        return self._url(self.kmd_httpd)

    @property
    def indexer_url(self) -> str:
        return self._url(self.indexer_httpd)

    def _servers(self) -> list[EventHTTPServer]:
        return [h for h in (self.httpd, self.kmd_httpd, self.indexer_httpd) if h is not None]

    def serve_in_thread(self) -> None:
        for httpd in self._servers():
            self._serve_thread(httpd)

    def _serve_thread(self, httpd: EventHTTPServer) -> None:
        self._serving.add(id(httpd))
        t = threading.Thread(target=httpd.serve_forever, daemon=True)
        t.start()
        self._threads.append(t)

    def serve_forever(self) -> None:
        """Serve KMD and the indexer in threads and algod in this thread until shut down."""
        for httpd in self._servers()[1:]:
            self._serve_thread(httpd)
        self._serving.add(id(self.httpd))
        self.httpd.serve_forever()

    def _shutdown_soon(self) -> None:
        """algod's `POST /v2/shutdown`: answer first, then stop serving."""
        threading.Thread(target=self.stop_serving, daemon=True).start()

    def stop_serving(self) -> None:
        """Stop every service and close its socket (new connections are refused at once)."""
        for httpd in self._servers():
            if id(httpd) in self._serving:  # shutdown() waits for a serve_forever loop
                httpd.shutdown()
            httpd.server_close()
        self.stopped.set()

    def shutdown(self) -> None:
        if not self.stopped.is_set():
            self.stop_serving()
        self.node.close()


def _raise_open_files_limit() -> None:
    """Every client connection is a file descriptor: take the hard limit, not the usual soft 1024
    (the throughput benchmark keeps 2048 connections open)."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return
    target = 65536 if hard == resource.RLIM_INFINITY else hard
    if soft < target:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="mob embedded Algorand localnet (algod v2 REST)")
    parser.add_argument("--data-dir", required=True, type=Path)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=4001)
    parser.add_argument("--kmd-port", type=int, default=DEFAULT_KMD_PORT, help="-1: no KMD")
    parser.add_argument("--indexer-port", type=int, default=DEFAULT_INDEXER_PORT, help="-1: none")
    parser.add_argument("--seed", default=None, help="genesis seed (only used on first start)")
    parser.add_argument("--block-interval", type=float, default=0.0, help="batching mode, seconds")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    _raise_open_files_limit()
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    server = LocalnetServer(
        args.data_dir,
        args.host,
        args.port,
        kmd_port=None if args.kmd_port < 0 else args.kmd_port,
        indexer_port=None if args.indexer_port < 0 else args.indexer_port,
        seed=args.seed,
        block_interval_s=args.block_interval,
    )
    data_dir: Path = args.data_dir
    port_files = {PORT_FILE: server.httpd}
    if server.kmd_httpd is not None:
        port_files[KMD_PORT_FILE] = server.kmd_httpd
    if server.indexer_httpd is not None:
        port_files[INDEXER_PORT_FILE] = server.indexer_httpd
    for name in (KMD_PORT_FILE, INDEXER_PORT_FILE):
        (data_dir / name).unlink(missing_ok=True)
    # The pid file last: readers take it as "all ports are written".
    for name, httpd in port_files.items():
        (data_dir / name).write_text(str(int(httpd.server_address[1])))
    (data_dir / PID_FILE).write_text(str(os.getpid()))

    def _term(signum: int, frame: Any) -> None:
        threading.Thread(target=server.stop_serving, daemon=True).start()

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    log.info(
        "localnet serving algod %s, kmd %s, indexer %s (data dir %s, round %d)",
        server.url,
        server.kmd_url or "-",
        server.indexer_url or "-",
        data_dir,
        server.node.latest_round(),
    )
    try:
        server.serve_forever()
    finally:
        for httpd in server._servers():
            httpd.server_close()
        server.node.close()
        if (data_dir / PID_FILE).exists() and (data_dir / PID_FILE).read_text().strip() == str(
            os.getpid()
        ):
            for name in (PID_FILE, *port_files):
                (data_dir / name).unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
