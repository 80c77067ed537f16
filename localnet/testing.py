"""A handle on a running algod for tests and tools: the embedded localnet or an external node.

`embedded()` starts a `LocalnetServer` (algod, KMD, indexer) in this process on free loopback
ports; `external()` wraps AlgoKit's environment variables (`ALGOD_SERVER`/`ALGOD_PORT`/
`ALGOD_TOKEN`, `KMD_*`, `INDEXER_*`, e.g. AlgoKit LocalNet) and takes the dispenser from
`ALGOD_DISPENSER_MNEMONIC` or, failing that, from KMD's default wallet, so the same tests run
against both.
"""

from __future__ import annotations

import base64
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast
from urllib.parse import urlparse

from algosdk import account, encoding, mnemonic, transaction
from algosdk.kmd import KMDClient
from algosdk.v2client.algod import AlgodClient
from algosdk.v2client.indexer import IndexerClient

from mob.localnet.errors import NodeStateError


@dataclass
class LocalnetHandle:
    """Where an algod is and how to fund accounts and move time on it."""

    algod_server: str
    token: str
    dispenser_key: str
    data_dir: Path | None = None
    embedded: bool = True
    kmd_server: str = ""
    kmd_token: str = ""
    indexer_server: str = ""
    indexer_token: str = ""
    _offset: int = field(default=0, init=False)

    @property
    def dispenser_address(self) -> str:
        return str(account.address_from_private_key(self.dispenser_key))

    def algod(self) -> AlgodClient:
        return AlgodClient(self.token, self.algod_server)

    def kmd(self) -> KMDClient:
        if not self.kmd_server:
            raise NodeStateError("no KMD configured (set KMD_SERVER)")
        return KMDClient(self.kmd_token, self.kmd_server)  # type: ignore[no-untyped-call]

    def indexer(self) -> IndexerClient:
        if not self.indexer_server:
            raise NodeStateError("no indexer configured (set INDEXER_SERVER)")
        return IndexerClient(self.indexer_token, self.indexer_server)  # type: ignore[no-untyped-call]

    def env(self) -> dict[str, str]:
        """AlgoKit's environment variables for this node (what algokit-utils reads)."""
        out: dict[str, str] = {}
        for prefix, server, token in (
            ("ALGOD", self.algod_server, self.token),
            ("KMD", self.kmd_server, self.kmd_token),
            ("INDEXER", self.indexer_server, self.indexer_token),
        ):
            if server:
                parsed = urlparse(server)
                out[f"{prefix}_SERVER"] = f"{parsed.scheme}://{parsed.hostname}"
                out[f"{prefix}_PORT"] = str(parsed.port or "")
                out[f"{prefix}_TOKEN"] = token
        return out

    def fund(self, address: str, microalgos: int) -> str:
        """Pay `microalgos` from the dispenser to `address` and wait for confirmation."""
        client = self.algod()
        txn = transaction.PaymentTxn(
            self.dispenser_address, client.suggested_params(), address, microalgos
        )
        txid = client.send_transaction(txn.sign(self.dispenser_key))  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(client, txid, 10)
        return str(txid)

    def new_account(self, microalgos: int = 10_000_000) -> tuple[str, str]:
        """A fresh (private key, address), funded with `microalgos` when > 0."""
        sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
        if microalgos > 0:
            self.fund(addr, microalgos)
        return str(sk), str(addr)

    def set_offset(self, seconds: int) -> None:
        """Dev-mode timestamp offset (seconds added to the wall clock for new blocks)."""
        self._offset = int(seconds)
        self.algod().algod_request("POST", f"/devmode/blocks/offset/{int(seconds)}")
        if not self.embedded:
            # algod applies the offset from the next block on; make one.
            self._tick()

    def advance_time(self, seconds: int) -> None:
        """Move `Global.latest_timestamp` forward by `seconds` for the next transactions."""
        self.set_offset(self._offset + int(seconds))

    def _tick(self) -> None:
        client = self.algod()
        txn = transaction.PaymentTxn(
            self.dispenser_address,
            client.suggested_params(),
            self.dispenser_address,
            0,
            note=os.urandom(8),
        )
        txid = client.send_transaction(txn.sign(self.dispenser_key))  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(client, txid, 10)

    def latest_timestamp(self) -> int:
        client = self.algod()
        status = cast(dict[str, Any], client.status())
        block = cast(dict[str, Any], client.block_info(int(status["last-round"])))
        return int(block["block"].get("ts", 0))


@contextmanager
def embedded(data_dir: Path | None = None, **node_kw: object) -> Iterator[LocalnetHandle]:
    """Run an embedded localnet in this process for the duration of the block."""
    from mob.localnet.server import LocalnetServer

    with tempfile.TemporaryDirectory(prefix="mob-localnet-") as tmp:
        path = Path(data_dir) if data_dir else Path(tmp)
        server = LocalnetServer(path, port=0, kmd_port=0, indexer_port=0, **node_kw)  # type: ignore[arg-type]
        server.serve_in_thread()
        token = server.node.config.token
        try:
            yield LocalnetHandle(
                algod_server=server.url,
                token=token,
                dispenser_key=server.node.dispenser.private_key,
                data_dir=path,
                kmd_server=server.kmd_url,
                kmd_token=token,
                indexer_server=server.indexer_url,
                indexer_token=token,
            )
        finally:
            server.shutdown()


def service_from_env(prefix: str) -> tuple[str, str]:
    """(server URL, token) from AlgoKit's `<PREFIX>_SERVER`, `<PREFIX>_PORT`, `<PREFIX>_TOKEN`
    (the port, when set, replaces the server URL's); ("", "") when the server is unset."""
    server = os.environ.get(f"{prefix}_SERVER", "")
    if not server:
        return "", ""
    port = os.environ.get(f"{prefix}_PORT")
    if port:
        parsed = urlparse(server)
        server = parsed._replace(netloc=f"{parsed.hostname}:{port}").geturl()
    return server.rstrip("/"), os.environ.get(f"{prefix}_TOKEN", "")


def external() -> LocalnetHandle:
    """A handle on `ALGOD_SERVER` (and `KMD_*`, `INDEXER_*` when set); the funding account is
    `ALGOD_DISPENSER_MNEMONIC`, else the richest account of KMD's default wallet."""
    server, token = service_from_env("ALGOD")
    if not server:
        raise NodeStateError("ALGOD_SERVER is not set")
    kmd_server, kmd_token = service_from_env("KMD")
    indexer_server, indexer_token = service_from_env("INDEXER")
    handle = LocalnetHandle(
        algod_server=server,
        token=token,
        dispenser_key="",
        embedded=False,
        kmd_server=kmd_server,
        kmd_token=kmd_token or token,
        indexer_server=indexer_server,
        indexer_token=indexer_token,
    )
    words = os.environ.get("ALGOD_DISPENSER_MNEMONIC")
    if words:
        handle.dispenser_key = str(mnemonic.to_private_key(words))
    elif kmd_server:
        handle.dispenser_key = _kmd_dispenser(handle)
    else:
        raise NodeStateError(
            "ALGOD_DISPENSER_MNEMONIC or KMD_SERVER is required to fund accounts on an external algod"
        )
    return handle


def _kmd_dispenser(handle: LocalnetHandle) -> str:
    """The private key of the richest account in KMD's `unencrypted-default-wallet`."""
    kmd = handle.kmd()
    wallet = next(
        (w for w in kmd.list_wallets() if w["name"] == "unencrypted-default-wallet"), None
    )
    if wallet is None:
        raise NodeStateError("KMD has no unencrypted-default-wallet")
    wh = kmd.init_wallet_handle(wallet["id"], "")
    try:
        algod = handle.algod()
        keys = kmd.list_keys(wh)
        richest = max(
            keys, key=lambda a: int(cast(dict[str, Any], algod.account_info(a))["amount"])
        )
        return str(kmd.export_key(wh, "", richest))
    finally:
        kmd.release_wallet_handle(wh)


def signed_bytes(stxn: transaction.SignedTransaction) -> bytes:
    return base64.b64decode(encoding.msgpack_encode(stxn))
