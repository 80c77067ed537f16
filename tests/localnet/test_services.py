"""The embedded node's own behaviour around the AlgoKit drop-in: settings from AlgoKit's
environment variables, old ledgers, shutdown, simulate options it refuses."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from algosdk import transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.models import SimulateRequest
from algosdk.v2client.models.simulate_request import SimulateRequestTransactionGroup

from mob.localnet.errors import NodeStateError
from mob.localnet.evaluator import BINARY_GENESIS_ID, GENESIS_ID
from mob.localnet.settings import AlgodSettings
from mob.localnet.testing import LocalnetHandle, embedded, service_from_env

pytestmark = pytest.mark.integration  # localnet processes


def test_algokit_environment_variables(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALGOD_SERVER", "http://localhost")
    monkeypatch.setenv("ALGOD_PORT", "4001")
    monkeypatch.setenv("ALGOD_TOKEN", "a" * 64)
    assert AlgodSettings().resolve() == ("http://localhost:4001", "a" * 64)
    monkeypatch.setenv("KMD_SERVER", "http://127.0.0.1:1234")
    monkeypatch.setenv("KMD_PORT", "4002")
    monkeypatch.setenv("KMD_TOKEN", "k")
    assert service_from_env("KMD") == ("http://127.0.0.1:4002", "k")
    monkeypatch.delenv("INDEXER_SERVER", raising=False)
    assert service_from_env("INDEXER") == ("", "")


def test_handle_env_round_trips(localnet: LocalnetHandle, monkeypatch: pytest.MonkeyPatch) -> None:
    if not localnet.embedded:
        pytest.skip("embedded node only")
    for key, value in localnet.env().items():
        monkeypatch.setenv(key, value)
    assert service_from_env("ALGOD") == (localnet.algod_server, localnet.token)
    assert service_from_env("KMD") == (localnet.kmd_server, localnet.kmd_token)
    assert service_from_env("INDEXER") == (localnet.indexer_server, localnet.indexer_token)


def test_ledger_from_before_the_genesis_id_change_is_refused(tmp_path: Path) -> None:
    with embedded(tmp_path) as h:
        assert h.algod().suggested_params().gen == GENESIS_ID
    from mob.localnet.evaluator import Evaluator

    Evaluator(tmp_path)._patch_header(1, {"gen": BINARY_GENESIS_ID})
    with pytest.raises(NodeStateError, match="mob localnet reset"), embedded(tmp_path):
        pass


def test_shutdown_route_stops_the_node(tmp_path: Path) -> None:
    from mob.localnet.server import LocalnetServer

    server = LocalnetServer(tmp_path, port=0)
    server.serve_in_thread()
    try:
        req = urllib.request.Request(
            server.url + "/v2/shutdown",
            method="POST",
            data=b"",
            headers={"X-Algo-API-Token": server.node.config.token},
        )
        with urllib.request.urlopen(req, timeout=10) as resp:
            assert resp.status == 200 and json.loads(resp.read()) == {}
        assert server.stopped.wait(10)
        with pytest.raises(urllib.error.URLError):
            urllib.request.urlopen(server.url + "/health", timeout=2)
    finally:
        server.shutdown()


def test_simulate_refuses_what_it_cannot_do(localnet: LocalnetHandle) -> None:
    if not localnet.embedded:
        pytest.skip("real algod serves these")
    algod = localnet.algod()
    sk, addr = localnet.new_account(1_000_000)
    txn = transaction.PaymentTxn(addr, algod.suggested_params(), addr, 0).sign(sk)
    group = [SimulateRequestTransactionGroup(txns=[txn])]
    for kw, field in (
        ({"allow_unnamed_resources": True}, "allow-unnamed-resources"),
        ({"extra_opcode_budget": 700}, "extra-opcode-budget"),
        ({"round": 1}, "past round"),
    ):
        with pytest.raises(AlgodHTTPError, match=field) as err:
            algod.simulate_transactions(SimulateRequest(txn_groups=group, **kw))  # type: ignore[arg-type]
        assert err.value.code == 400
    # Traces: program hashes only (no per-opcode steps), echoed config.
    resp = algod.simulate_raw_transactions([txn])
    assert "exec-trace-config" not in resp
