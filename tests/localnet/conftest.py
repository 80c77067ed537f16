"""Helpers for the conformance suite: only algosdk talks to the node."""

from __future__ import annotations

import base64
from collections.abc import Callable

import pytest
from algosdk import transaction
from algosdk.v2client.algod import AlgodClient

from mob.localnet.testing import LocalnetHandle


@pytest.fixture
def compile_teal(algod: AlgodClient) -> Callable[[str], bytes]:
    def _compile(src: str) -> bytes:
        return base64.b64decode(algod.compile(src)["result"])

    return _compile


@pytest.fixture
def funded(localnet: LocalnetHandle) -> Callable[..., tuple[str, str]]:
    def _make(microalgos: int = 10_000_000) -> tuple[str, str]:
        return localnet.new_account(microalgos)

    return _make


def send(algod: AlgodClient, *stxns: transaction.SignedTransaction) -> dict:  # type: ignore[type-arg]
    if len(stxns) == 1:
        txid = algod.send_transaction(stxns[0])
    else:
        txid = algod.send_transactions(list(stxns))
    return transaction.wait_for_confirmation(algod, txid, 10)
