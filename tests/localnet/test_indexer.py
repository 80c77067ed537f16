"""The Indexer v2 API beside the embedded algod, driven by the SDK's own `IndexerClient`.

Conformance-marked tests use the Indexer's REST API only (they run against AlgoKit LocalNet's
indexer with INDEXER_SERVER/INDEXER_PORT/INDEXER_TOKEN; the real Indexer trails algod by a moment,
so they wait for it to reach the round of interest).
"""

from __future__ import annotations

import base64
import time
from datetime import UTC, datetime
from typing import Any

import pytest
from algosdk import transaction
from algosdk.error import IndexerHTTPError
from algosdk.v2client.algod import AlgodClient
from algosdk.v2client.indexer import IndexerClient

from mob.localnet.testing import LocalnetHandle
from tests.localnet.conftest import send
from tests.localnet.test_conformance import APPROVAL, CLEAR

pytestmark = pytest.mark.conformance


@pytest.fixture
def indexer(localnet: LocalnetHandle) -> IndexerClient:
    if not localnet.indexer_server:
        pytest.skip("no indexer (set INDEXER_SERVER)")
    return localnet.indexer()


def _caught_up(indexer: IndexerClient, rnd: int) -> None:
    deadline = time.monotonic() + 30
    while int(indexer.health()["round"]) < rnd:
        if time.monotonic() > deadline:
            raise AssertionError(f"indexer did not reach round {rnd}")
        time.sleep(0.2)


@pytest.fixture(scope="module")
def world(localnet: LocalnetHandle) -> dict[str, Any]:
    """Two accounts, payments with notes, an asset (opt-in, transfer, freeze) and an app with
    logs and a box, made once for the module."""
    algod = localnet.algod()
    a_sk, a = localnet.new_account(20_000_000)
    b_sk, b = localnet.new_account(20_000_000)
    sp = algod.suggested_params()
    pays = []
    for i in range(5):
        res = send(
            algod,
            transaction.PaymentTxn(a, sp, b, 1000 + i, note=f"mob-idx:{i}".encode()).sign(a_sk),
        )
        pays.append(res)
    aid = int(
        send(
            algod,
            transaction.AssetConfigTxn(
                a,
                sp,
                total=100,
                decimals=0,
                default_frozen=False,
                unit_name="IDX",
                asset_name="indexed",
                manager=a,
                freeze=a,
                clawback=a,
                strict_empty_address_check=False,
            ).sign(a_sk),
        )["asset-index"]
    )
    send(algod, transaction.AssetOptInTxn(b, sp, aid).sign(b_sk))
    send(algod, transaction.AssetTransferTxn(a, sp, b, 7, aid).sign(a_sk))
    send(algod, transaction.AssetFreezeTxn(a, sp, aid, b, True).sign(a_sk))
    approval = base64.b64decode(algod.compile(APPROVAL)["result"])
    clear = base64.b64decode(algod.compile(CLEAR)["result"])
    created = send(
        algod,
        transaction.ApplicationCreateTxn(
            a,
            sp,
            transaction.OnComplete.NoOpOC,
            approval,
            clear,
            transaction.StateSchema(1, 0),
            transaction.StateSchema(1, 0),
        ).sign(a_sk),
    )
    app = int(created["application-index"])
    from algosdk import logic

    localnet.fund(logic.get_application_address(app), 1_000_000)
    send(algod, transaction.ApplicationOptInTxn(b, sp, app).sign(b_sk))
    call = send(algod, transaction.ApplicationNoOpTxn(b, sp, app, [b"inc"], accounts=[]).sign(b_sk))
    box = send(
        algod,
        transaction.ApplicationNoOpTxn(a, sp, app, [b"box", b"box"], boxes=[(0, b"box")]).sign(
            a_sk
        ),
    )
    last = int(algod.status()["last-round"])
    return {
        "a": a,
        "b": b,
        "asset": aid,
        "app": app,
        "pays": pays,
        "created": created,
        "call": call,
        "box": box,
        "last": last,
    }


def test_health(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    h = indexer.health()
    assert h["db-available"] is True and h["round"] >= world["last"]


def test_search_by_address_role_and_note_prefix(
    indexer: IndexerClient, world: dict[str, Any]
) -> None:
    _caught_up(indexer, world["last"])
    a, b = world["a"], world["b"]
    sent = indexer.search_transactions(address=a, address_role="sender", txn_type="pay")[
        "transactions"
    ]
    assert len(sent) == 5 and all(t["sender"] == a for t in sent)
    # An account's history reads newest first.
    rounds = [t["confirmed-round"] for t in sent]
    assert rounds == sorted(rounds, reverse=True)
    received = indexer.search_transactions(address=b, address_role="receiver", txn_type="pay")
    assert {t["payment-transaction"]["amount"] for t in received["transactions"]} >= {1000, 1004}
    noted = indexer.search_transactions(note_prefix=b"mob-idx:3")["transactions"]
    assert [base64.b64decode(t["note"]) for t in noted] == [b"mob-idx:3"]
    frozen = indexer.search_transactions(address=b, address_role="freeze-target")["transactions"]
    assert [t["tx-type"] for t in frozen] == ["afrz"]
    assert frozen[0]["asset-freeze-transaction"]["new-freeze-status"] is True


def test_search_pagination_with_next_tokens(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    seen: list[str] = []
    token = None
    while True:
        page = indexer.search_transactions(
            address=world["a"], address_role="sender", txn_type="pay", limit=2, next_page=token
        )
        seen += [t["id"] for t in page["transactions"]]
        token = page.get("next-token")
        if not token or not page["transactions"]:
            break
    assert len(seen) == 5 == len(set(seen))
    everything = indexer.search_transactions(address=world["a"], txn_type="pay")["transactions"]
    assert {p["txn"]["txn"]["note"] for p in world["pays"]} <= {t.get("note") for t in everything}


def test_search_by_rounds_time_asset_and_app(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    first = world["pays"][0]["confirmed-round"]
    last = world["pays"][-1]["confirmed-round"]
    ranged = indexer.search_transactions(
        min_round=first, max_round=last, txn_type="pay", address=world["a"]
    )
    assert len(ranged["transactions"]) == 5

    # Times are the chain's (other tests move it forward with the dev-mode offset).
    def iso(ts: int) -> str:
        return datetime.fromtimestamp(ts, tz=UTC).isoformat()

    t0 = indexer.block_info(first)["timestamp"]
    t1 = indexer.block_info(last)["timestamp"]
    window = indexer.search_transactions(
        start_time=iso(t0 - 1),
        end_time=iso(t1 + 1),
        address=world["a"],
        txn_type="pay",
        address_role="sender",
    )
    assert len(window["transactions"]) == 5
    tip = indexer.block_info(int(indexer.health()["round"]))["timestamp"]
    assert indexer.search_transactions(start_time=iso(tip + 1))["transactions"] == []
    assert indexer.search_transactions(end_time=iso(0))["transactions"] == []
    by_asset = indexer.search_transactions(asset_id=world["asset"])["transactions"]
    assert {t["tx-type"] for t in by_asset} == {"acfg", "axfer", "afrz"}
    by_app = indexer.search_transactions(application_id=world["app"], txn_type="appl")[
        "transactions"
    ]
    kinds = {t["application-transaction"]["on-completion"] for t in by_app}
    assert kinds == {"noop", "optin"}
    creation = next(t for t in by_app if t["application-transaction"]["application-id"] == 0)
    assert creation["created-application-index"] == world["app"]
    one = indexer.transaction(by_app[-1]["id"])["transaction"]
    assert one["id"] == by_app[-1]["id"] and one["confirmed-round"] == by_app[-1]["confirmed-round"]


def test_accounts(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    acct = indexer.account_info(world["b"])["account"]
    assert acct["address"] == world["b"]
    assert {h["asset-id"]: h["is-frozen"] for h in acct["assets"]}[world["asset"]] is True
    assert [s["id"] for s in acct["apps-local-state"]] == [world["app"]]
    holdings = indexer.lookup_account_assets(world["b"])["assets"]
    assert [(h["asset-id"], h["amount"]) for h in holdings] == [(world["asset"], 7)]
    created = indexer.lookup_account_asset_by_creator(world["a"])["assets"]
    assert [a["index"] for a in created] == [world["asset"]]
    apps = indexer.lookup_account_application_by_creator(world["a"])["applications"]
    assert [a["id"] for a in apps] == [world["app"]]
    assert apps[0]["created-at-round"] == world["created"]["confirmed-round"]
    local = indexer.lookup_account_application_local_state(world["b"])["apps-local-states"]
    assert local[0]["id"] == world["app"]
    with pytest.raises(IndexerHTTPError):
        indexer.account_info("A" * 58)


def test_applications(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    app = world["app"]
    info = indexer.applications(app)["application"]
    assert info["id"] == app and info["params"]["creator"] == world["a"]
    assert app in [a["id"] for a in indexer.search_applications(creator=world["a"])["applications"]]
    logs = indexer.application_logs(app)["log-data"]
    assert logs and all(entry["logs"] for entry in logs)
    boxes = indexer.application_boxes(app)["boxes"]
    assert [base64.b64decode(b["name"]) for b in boxes] == [b"box"]
    box = indexer.application_box_by_name(app, b"box")
    assert base64.b64decode(box["name"]) == b"box"
    with pytest.raises(IndexerHTTPError):
        indexer.applications(app + 100_000)


def test_assets(indexer: IndexerClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    aid = world["asset"]
    asset = indexer.asset_info(aid)["asset"]
    assert asset["index"] == aid and asset["params"]["unit-name"] == "IDX"
    assert aid in [a["index"] for a in indexer.search_assets(unit="idx")["assets"]]
    balances = {x["address"]: x for x in indexer.asset_balances(aid)["balances"]}
    assert balances[world["b"]]["amount"] == 7 and balances[world["b"]]["is-frozen"] is True
    assert balances[world["a"]]["amount"] == 93
    txns = indexer.search_asset_transactions(aid, txn_type="axfer")["transactions"]
    assert {t["asset-transfer-transaction"]["amount"] for t in txns} == {0, 7}


def test_block(indexer: IndexerClient, algod: AlgodClient, world: dict[str, Any]) -> None:
    _caught_up(indexer, world["last"])
    rnd = world["call"]["confirmed-round"]
    block = indexer.block_info(rnd)
    assert block["round"] == rnd
    assert block["genesis-id"] == algod.suggested_params().gen
    assert any(t["tx-type"] == "appl" for t in block["transactions"])
    assert block["timestamp"] == algod.block_info(rnd)["block"]["ts"]


def test_the_indexer_serves_the_audit_schema(
    localnet: LocalnetHandle, world: dict[str, Any]
) -> None:
    """One follower, one schema: the indexer's block index opens as `mob audit`'s index."""
    if not localnet.embedded or localnet.data_dir is None:
        pytest.skip("looks at the embedded node's data directory")
    localnet.indexer().health()
    from mob.robot_client.audit.indexer import AuditIndex

    index = AuditIndex(localnet.data_dir / "blocks.sqlite")
    try:
        assert index.last_round >= world["last"]
        rows = index.rows("SELECT COUNT(*) AS n FROM txns WHERE sender = ?", [world["a"]])
        assert rows[0]["n"] >= 5
    finally:
        index.close()
