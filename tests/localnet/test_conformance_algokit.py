"""Conformance with algod where AlgoKit's clients read it (issue 16's seven deviations).

Like test_conformance.py these use only third-party clients over HTTP, so they run unchanged
against AlgoKit LocalNet: `eval "$(algokit localnet env)"`-style ALGOD_SERVER/ALGOD_PORT/
ALGOD_TOKEN plus KMD_* (the dispenser then comes from KMD's default wallet).
"""

from __future__ import annotations

import base64
import json
import re
import urllib.error
import urllib.request
from typing import Any

import algokit_utils
import pytest
from algosdk import account, encoding, transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient
from algosdk.v2client.models import SimulateRequest, SimulateTraceConfig
from algosdk.v2client.models.simulate_request import SimulateRequestTransactionGroup

from mob.localnet.testing import LocalnetHandle
from tests.localnet.conftest import send

pytestmark = pytest.mark.conformance


def _get(handle: LocalnetHandle, path: str, method: str = "GET") -> tuple[int, bytes, str]:
    req = urllib.request.Request(
        handle.algod_server + path, method=method, headers={"X-Algo-API-Token": handle.token}
    )
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:
            return resp.status, resp.read(), resp.headers.get("Content-Type", "")
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), exc.headers.get("Content-Type", "")


def _asset(algod: AlgodClient, creator: tuple[str, str], **kw: Any) -> int:
    sk, addr = creator
    txn = transaction.AssetConfigTxn(
        addr,
        algod.suggested_params(),
        total=1000,
        decimals=0,
        default_frozen=False,
        unit_name="T",
        asset_name="test",
        manager=addr,
        freeze=addr,
        clawback=addr,
        strict_empty_address_check=False,
        **kw,
    )
    return int(send(algod, txn.sign(sk))["asset-index"])


# -- 1: every account a transaction changes reads current -------------------------------------
def test_freeze_and_clawback_are_visible_at_once(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    creator, holder = funded(), funded()
    aid = _asset(algod, creator)
    sp = algod.suggested_params()
    send(algod, transaction.AssetOptInTxn(holder[1], sp, aid).sign(holder[0]))
    send(algod, transaction.AssetTransferTxn(creator[1], sp, holder[1], 10, aid).sign(creator[0]))
    send(algod, transaction.AssetFreezeTxn(creator[1], sp, aid, holder[1], True).sign(creator[0]))
    holding = algod.account_asset_info(holder[1], aid)["asset-holding"]
    assert holding["is-frozen"] is True
    listed = {a["asset-id"]: a for a in algod.account_info(holder[1])["assets"]}
    assert listed[aid]["is-frozen"] is True
    # The ledger agrees: the frozen holder cannot send.
    with pytest.raises(AlgodHTTPError, match="frozen"):
        send(algod, transaction.AssetTransferTxn(holder[1], sp, creator[1], 1, aid).sign(holder[0]))
    # Clawback: the revoked holder (named only as asset sender) reads its new amount at once.
    send(
        algod,
        transaction.AssetTransferTxn(
            creator[1], sp, creator[1], 4, aid, revocation_target=holder[1]
        ).sign(creator[0]),
    )
    assert algod.account_asset_info(holder[1], aid)["asset-holding"]["amount"] == 6


def test_close_to_target_reads_current(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    src = funded(2_000_000)
    _, target = account.generate_account()  # type: ignore[no-untyped-call]
    sp = algod.suggested_params()
    send(
        algod, transaction.PaymentTxn(src[1], sp, src[1], 0, close_remainder_to=target).sign(src[0])
    )
    assert algod.account_info(target)["amount"] == 2_000_000 - 1000
    assert algod.account_info(src[1])["amount"] == 0


# -- 2: min-balance of an unfunded account ---------------------------------------------------------
def test_min_balance_of_unfunded_account_is_protocol_minimum(algod: AlgodClient) -> None:
    _, addr = account.generate_account()  # type: ignore[no-untyped-call]
    info = algod.account_info(addr)
    assert info["amount"] == 0
    assert info["min-balance"] == 100_000


# -- 3: /health answers `null` ---------------------------------------------------------------------
def test_health_body_is_json_null(localnet: LocalnetHandle, algod: AlgodClient) -> None:
    status, body, _ = _get(localnet, "/health")
    assert status == 200
    assert json.loads(body) is None
    assert algod.health() is None


# -- 4: simulate's trace and budget fields are served or refused, never ignored ---------------------
def _simulate(algod: AlgodClient, funded, **kw: Any) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    sk, addr = funded()
    txn = transaction.PaymentTxn(addr, algod.suggested_params(), addr, 0)
    req = SimulateRequest(txn_groups=[SimulateRequestTransactionGroup(txns=[txn.sign(sk)])], **kw)
    return dict(algod.simulate_transactions(req))


def test_simulate_exec_trace_config_is_echoed_with_traces(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    cfg = SimulateTraceConfig(enable=True, stack_change=True)
    resp = _simulate(algod, funded, exec_trace_config=cfg)
    assert resp["exec-trace-config"]["enable"] is True
    for result in resp["txn-groups"][0]["txn-results"]:
        assert "exec-trace" in result


def test_simulate_extra_opcode_budget_is_applied_or_refused(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    try:
        resp = _simulate(algod, funded, extra_opcode_budget=1000)
    except AlgodHTTPError as exc:
        assert exc.code == 400 and "extra-opcode-budget" in str(exc)
    else:
        assert resp["eval-overrides"]["extra-opcode-budget"] == 1000


def test_simulate_defaults_are_accepted(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    # algosdk always sends exec-trace-config (disabled), extra-opcode-budget 0 and
    # allow-unnamed-resources false: those must not be refused.
    resp = _simulate(algod, funded)
    assert "failure-message" not in resp["txn-groups"][0]
    assert "exec-trace-config" not in resp


# -- 5: error texts clients match on --------------------------------------------------------------
def test_rejected_send_has_transaction_pool_prefix(algod: AlgodClient) -> None:
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    txn = transaction.PaymentTxn(addr, algod.suggested_params(), addr, 1)
    with pytest.raises(AlgodHTTPError) as err:
        algod.send_transaction(txn.sign(sk))
    assert err.value.code == 400
    assert str(err.value).startswith("TransactionPool.Remember: ")
    assert "overspend" in str(err.value)


def test_unknown_pending_txid_text(algod: AlgodClient) -> None:
    with pytest.raises(AlgodHTTPError) as err:
        algod.pending_transaction_info("A" * 52)
    assert err.value.code == 404
    assert str(err.value) == (
        "could not find the transaction in the transaction pool or in the last 1000 "
        "confirmed rounds"
    )


def test_compile_error_text(algod: AlgodClient) -> None:
    with pytest.raises(AlgodHTTPError) as err:
        algod.compile("#pragma version 8\nint 1\nnot_an_opcode 3\n")
    assert err.value.code == 400
    # v3.17 reports "line: msg"; later algod versions "line:column: msg".
    assert re.fullmatch(r"1 error: 3(:\d+)?: unknown opcode: not_an_opcode\n", str(err.value))


def test_block_past_the_tip_text(algod: AlgodClient) -> None:
    last = int(algod.status()["last-round"])
    with pytest.raises(AlgodHTTPError) as err:
        algod.block_info(last + 10_000)
    assert err.value.code == 404
    assert "failed to retrieve information from the ledger" in str(err.value)


# -- 6: the rest of algod v3.17's routes -----------------------------------------------------------
def test_genesis_metrics_swagger(localnet: LocalnetHandle, algod: AlgodClient) -> None:
    status, body, _ = _get(localnet, "/genesis")
    assert status == 200
    genesis = json.loads(body)
    assert f"{genesis['network']}-{genesis['id']}" == algod.suggested_params().gen
    assert genesis["alloc"]
    status, body, ctype = _get(localnet, "/metrics")
    assert status == 200 and ctype.startswith("text/plain")
    status, body, _ = _get(localnet, "/swagger.json")
    assert status == 200 and "paths" in json.loads(body)


def test_block_hash_matches_next_blocks_prev(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    funded()
    rnd = int(algod.status()["last-round"]) - 1
    got = algod.algod_request("GET", f"/blocks/{rnd}/hash")["blockHash"]
    nxt = algod.block_info(rnd + 1)["block"]["prev"]
    # algod's JSON writes block hashes with a "blk-" prefix; the raw digest is what must match.
    raw_prev = (
        base64.b32decode(nxt[4:] + "====") if nxt.startswith("blk-") else base64.b64decode(nxt)
    )
    assert base64.b32decode(got + "=" * (-len(got) % 8)) == raw_prev


def test_pending_for_account_and_supply(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    _, addr = funded()
    pending = algod.pending_transactions_by_address(addr)
    assert pending["total-transactions"] == 0 and pending["top-transactions"] == []
    supply = algod.ledger_supply()
    assert supply["total-money"] >= supply["online-money"] >= 0
    assert supply["current_round"] > 0


def test_disassemble_round_trips_through_compile(algod: AlgodClient) -> None:
    source = (
        '#pragma version 8\nint 7\nint 7\nbyte "hi"\nbyte "hi"\nconcat\npop\n'
        "loop:\nint 1\nbnz done\nb loop\ndone:\nint 7\nreturn\n"
    )
    program = base64.b64decode(algod.compile(source)["result"])
    text = algod.disassemble(program)["result"]
    # algod's conventions: constants annotated, labels numbered by first reference
    assert text.startswith("#pragma version 8\nintcblock 7\nbytecblock 0x6869\n")
    assert "intc_0 // 7\n" in text and 'bytec_0 // "hi"\n' in text
    assert re.search(r"\nlabel2:\n[^\n]+\nbnz label1\nb label2\nlabel1:\n", text)
    assert base64.b64decode(algod.compile(text)["result"]) == program
    with pytest.raises(AlgodHTTPError) as bad:
        algod.disassemble(bytes([8, 0xFF]))
    assert bad.value.code == 400


@pytest.mark.parametrize(
    "method,path",
    [
        ("POST", "/v2/teal/dryrun"),
        ("GET", "/v2/deltas/1"),
        ("GET", "/v2/stateproofs/1"),
        ("GET", "/v2/blocks/1/lightheader/proof"),
        ("GET", "/v2/experimental"),
        ("GET", "/v2/participation"),
    ],
)
def test_other_routes_are_answered(localnet: LocalnetHandle, method: str, path: str) -> None:
    status, body, _ = _get(localnet, path, method)
    assert status != 500
    if status >= 400 and localnet.embedded:
        # Explicitly answered, never a bare "Not Found": the message says what is missing.
        message = json.loads(body)["message"]
        assert message != "Not Found" and message


# -- 7: AlgoKit recognises the network ---------------------------------------------------------------
def test_algokit_is_localnet(algod: AlgodClient) -> None:
    assert algokit_utils.is_localnet(algod)
    assert not algokit_utils.is_mainnet(algod) and not algokit_utils.is_testnet(algod)


def test_algokit_default_account_is_funded_and_not_offline(
    localnet: LocalnetHandle, algod: AlgodClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    port = localnet.kmd_server.rsplit(":", 1)[-1]
    monkeypatch.setenv("KMD_PORT", port)
    acct = algokit_utils.get_localnet_default_account(algod)
    info = algod.account_info(acct.address)
    assert info["status"] != "Offline" and info["amount"] > 1_000_000_000
    assert encoding.is_valid_address(acct.address)
