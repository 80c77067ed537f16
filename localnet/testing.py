"""A handle on a running algod for tests and tools: the embedded localnet or an external node.

`embedded()` starts a `LocalnetServer` in this process on a free loopback port; `external()`
wraps `ALGOD_SERVER`/`ALGOD_TOKEN` (e.g. AlgoKit LocalNet) with a dispenser mnemonic from
`ALGOD_DISPENSER_MNEMONIC`, so the same tests run against both.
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

from algosdk import account, encoding, mnemonic, transaction
from algosdk.v2client.algod import AlgodClient

from localnet.errors import NodeStateError


@dataclass
class LocalnetHandle:
    """Where an algod is and how to fund accounts and move time on it."""

    algod_server: str
    token: str
    dispenser_key: str
    data_dir: Path | None = None
    embedded: bool = True
    _offset: int = field(default=0, init=False)

    @property
    def dispenser_address(self) -> str:
        return str(account.address_from_private_key(self.dispenser_key))

    def algod(self) -> AlgodClient:
        return AlgodClient(self.token, self.algod_server)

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
    from localnet.server import LocalnetServer

    with tempfile.TemporaryDirectory(prefix="mob-localnet-") as tmp:
        path = Path(data_dir) if data_dir else Path(tmp)
        server = LocalnetServer(path, port=0, **node_kw)  # type: ignore[arg-type]
        server.serve_in_thread()
        try:
            yield LocalnetHandle(
                algod_server=server.url,
                token=server.node.config.token,
                dispenser_key=server.node.dispenser.private_key,
                data_dir=path,
            )
        finally:
            server.shutdown()


def external() -> LocalnetHandle:
    """A handle on `ALGOD_SERVER` using `ALGOD_DISPENSER_MNEMONIC` as the funding account."""
    server = os.environ.get("ALGOD_SERVER")
    if not server:
        raise NodeStateError("ALGOD_SERVER is not set")
    words = os.environ.get("ALGOD_DISPENSER_MNEMONIC")
    if not words:
        raise NodeStateError(
            "ALGOD_DISPENSER_MNEMONIC is required to fund accounts on an external algod"
        )
    return LocalnetHandle(
        algod_server=server,
        token=os.environ.get("ALGOD_TOKEN", ""),
        dispenser_key=str(mnemonic.to_private_key(words)),
        embedded=False,
    )


def signed_bytes(stxn: transaction.SignedTransaction) -> bytes:
    return base64.b64decode(encoding.msgpack_encode(stxn))
