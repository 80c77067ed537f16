"""algod conformance: the same suite passes against the embedded localnet and a real algod.

Only `algosdk` is used, so nothing here depends on how the node is built. Run it against AlgoKit
LocalNet with ALGOD_SERVER/ALGOD_TOKEN/ALGOD_DISPENSER_MNEMONIC set.
"""

from __future__ import annotations

import base64

import pytest
from algosdk import account, encoding, logic, transaction
from algosdk.atomic_transaction_composer import (
    AccountTransactionSigner,
    AtomicTransactionComposer,
    TransactionWithSigner,
)
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.localnet.testing import LocalnetHandle
from tests.localnet.conftest import send

pytestmark = pytest.mark.conformance

# A counter app: global "n" += 1 per call, local "m" per caller, a box per "box" call,
# inner payment on "pay", inner asset creation on "mint", inner payment from a rekeyed
# account (Txn.accounts[1]) on "spend", logs every call.
APPROVAL = """#pragma version 8
txn ApplicationID
bz create
txn OnCompletion
int OptIn
==
bnz optin
txn OnCompletion
int NoOp
==
assert
txna ApplicationArgs 0
byte "inc"
==
bnz inc
txna ApplicationArgs 0
byte "box"
==
bnz box
txna ApplicationArgs 0
byte "pay"
==
bnz pay
txna ApplicationArgs 0
byte "mint"
==
bnz mint
txna ApplicationArgs 0
byte "spend"
==
bnz spend
txna ApplicationArgs 0
byte "fail"
==
bnz fail
err
create:
byte "n"
int 0
app_global_put
int 1
return
optin:
int 1
return
inc:
byte "n"
byte "n"
app_global_get
int 1
+
app_global_put
txn Sender
byte "m"
txn Sender
byte "m"
app_local_get
int 1
+
app_local_put
byte "counted"
log
int 1
return
box:
txna ApplicationArgs 1
int 8
box_create
assert
txna ApplicationArgs 1
int 0
byte 0x0102030405060708
box_replace
int 1
return
pay:
itxn_begin
int pay
itxn_field TypeEnum
txn Sender
itxn_field Receiver
int 12345
itxn_field Amount
int 0
itxn_field Fee
itxn_submit
int 1
return
mint:
itxn_begin
int acfg
itxn_field TypeEnum
int 1
itxn_field ConfigAssetTotal
byte "MAP"
itxn_field ConfigAssetUnitName
byte "inner map"
itxn_field ConfigAssetName
int 0
itxn_field Fee
itxn_submit
int 1
return
spend:
itxn_begin
int pay
itxn_field TypeEnum
txna Accounts 1
itxn_field Sender
txn Sender
itxn_field Receiver
int 777
itxn_field Amount
int 0
itxn_field Fee
itxn_submit
int 1
return
fail:
int 0
assert
int 1
return
"""
CLEAR = "#pragma version 8\nint 1\n"


@pytest.fixture(scope="module")
def app(localnet: LocalnetHandle) -> tuple[int, str, str]:
    algod = localnet.algod()
    creator_sk, creator = localnet.new_account(50_000_000)
    approval = base64.b64decode(algod.compile(APPROVAL)["result"])
    clear = base64.b64decode(algod.compile(CLEAR)["result"])
    txn = transaction.ApplicationCreateTxn(
        creator,
        algod.suggested_params(),
        transaction.OnComplete.NoOpOC,
        approval,
        clear,
        transaction.StateSchema(num_uints=1, num_byte_slices=0),
        transaction.StateSchema(num_uints=1, num_byte_slices=0),
    )
    result = send(algod, txn.sign(creator_sk))
    app_id = int(result["application-index"])
    app_addr = logic.get_application_address(app_id)
    localnet.fund(app_addr, 5_000_000)
    return app_id, creator_sk, creator


def _call(algod: AlgodClient, sk: str, sender: str, app_id: int, *args: bytes, **kw) -> dict:  # type: ignore[no-untyped-def, type-arg]
    sp = algod.suggested_params()
    sp.fee = kw.pop("fee", 2000)
    sp.flat_fee = True
    txn = transaction.ApplicationNoOpTxn(sender, sp, app_id, list(args), **kw)
    return send(algod, txn.sign(sk))


def test_payment_and_min_balance(algod: AlgodClient, localnet: LocalnetHandle, funded) -> None:  # type: ignore[no-untyped-def]
    sk, a = funded(1_000_000)
    _, b = account.generate_account()
    before = algod.account_info(a)["amount"]
    assert before == 1_000_000
    send(algod, transaction.PaymentTxn(a, algod.suggested_params(), b, 200_000).sign(sk))
    assert algod.account_info(a)["amount"] == 1_000_000 - 200_000 - 1000
    assert algod.account_info(b)["amount"] == 200_000
    assert algod.account_info(b)["min-balance"] == 100_000
    # Leaving less than the minimum balance is refused and changes nothing.
    with pytest.raises(AlgodHTTPError, match="below min"):
        send(algod, transaction.PaymentTxn(a, algod.suggested_params(), b, 750_000).sign(sk))
    assert algod.account_info(a)["amount"] == 799_000
    # An account that never existed reads as empty, like algod.
    _, nobody = account.generate_account()
    assert algod.account_info(nobody)["amount"] == 0


def test_app_global_local_state_and_logs(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, creator = app
    sk, user = funded(2_000_000)
    optin = transaction.ApplicationOptInTxn(user, algod.suggested_params(), app_id)
    send(algod, optin.sign(sk))
    n0 = _global(algod, app_id).get(b"n", 0)
    r = _call(algod, sk, user, app_id, b"inc")
    assert r["logs"] == [base64.b64encode(b"counted").decode()]
    assert r["global-state-delta"][0]["value"] == {"action": 2, "uint": n0 + 1}
    assert r["local-state-delta"][0]["address"] == user
    _call(algod, sk, user, app_id, b"inc")
    assert _global(algod, app_id)[b"n"] == n0 + 2
    local = algod.account_application_info(user, app_id)["app-local-state"]
    assert local["key-value"][0]["value"]["uint"] == 2
    info = algod.account_info(user)
    # opt-in (100 000) + one uint (25 000 + 3 500) on top of the base 100 000
    assert info["min-balance"] == 100_000 + 100_000 + 28_500
    assert algod.application_info(app_id)["params"]["creator"] == creator


def _global(algod: AlgodClient, app_id: int) -> dict[bytes, int]:
    gs = algod.application_info(app_id)["params"].get("global-state", [])
    return {base64.b64decode(kv["key"]): kv["value"]["uint"] for kv in gs}


def test_boxes(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    sk, user = funded(2_000_000)
    name = b"box-" + user.encode()[:8]
    _call(algod, sk, user, app_id, b"box", name, boxes=[(0, name)])
    names = [base64.b64decode(b["name"]) for b in algod.application_boxes(app_id)["boxes"]]
    assert name in names
    box = algod.application_box_by_name(app_id, name)
    assert base64.b64decode(box["value"]) == bytes(range(1, 9))
    app_acct = algod.account_info(logic.get_application_address(app_id))
    assert app_acct["total-boxes"] >= 1
    with pytest.raises(AlgodHTTPError):
        algod.application_box_by_name(app_id, b"no such box")


def test_inner_payment_and_inner_asset_creation(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    sk, user = funded(2_000_000)
    before = algod.account_info(user)["amount"]
    r = _call(algod, sk, user, app_id, b"pay", fee=2000)
    assert r["inner-txns"][0]["txn"]["txn"]["amt"] == 12345
    assert algod.account_info(user)["amount"] == before - 2000 + 12345
    r = _call(algod, sk, user, app_id, b"mint", fee=2000)
    asset_id = r["inner-txns"][0]["asset-index"]
    params = algod.asset_info(asset_id)["params"]
    assert params["creator"] == logic.get_application_address(app_id)
    assert params["total"] == 1 and params["unit-name"] == "MAP"


def test_asa_opt_in_and_transfer(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    csk, creator = funded(1_000_000)
    hsk, holder = funded(1_000_000)
    sp = algod.suggested_params()
    create = transaction.AssetConfigTxn(
        creator,
        sp,
        total=10,
        decimals=0,
        default_frozen=False,
        unit_name="T",
        asset_name="t",
        manager=creator,
        reserve=creator,
        freeze=creator,
        clawback=creator,
        strict_empty_address_check=False,
    )
    asset_id = send(algod, create.sign(csk))["asset-index"]
    # Transfer before opt-in is refused.
    with pytest.raises(AlgodHTTPError):
        send(algod, transaction.AssetTransferTxn(creator, sp, holder, 1, asset_id).sign(csk))
    send(algod, transaction.AssetOptInTxn(holder, sp, asset_id).sign(hsk))
    send(algod, transaction.AssetTransferTxn(creator, sp, holder, 3, asset_id).sign(csk))
    assert algod.account_asset_info(holder, asset_id)["asset-holding"]["amount"] == 3
    assert algod.account_asset_info(creator, asset_id)["asset-holding"]["amount"] == 7
    assert algod.account_info(holder)["min-balance"] == 200_000


def test_a_manager_who_is_not_the_creator_reconfigures_and_destroys_an_asset(
    algod: AlgodClient,
    funded,  # type: ignore[no-untyped-def]
) -> None:
    """The params live in the creator's account, which these transactions do not name."""
    csk, creator = funded(1_000_000)
    msk, manager = funded(1_000_000)
    _, reserve = account.generate_account()
    sp = algod.suggested_params()
    create = transaction.AssetConfigTxn(
        creator,
        sp,
        total=5,
        decimals=0,
        default_frozen=False,
        unit_name="M",
        asset_name="m",
        manager=manager,
        reserve=creator,  # an address left empty at creation can never be set
        strict_empty_address_check=False,
    )
    asset_id = send(algod, create.sign(csk))["asset-index"]
    assert algod.account_info(creator)["min-balance"] == 200_000
    reconfigure = transaction.AssetConfigTxn(
        manager, sp, index=asset_id, manager=manager, reserve=reserve,
        strict_empty_address_check=False,
    )  # fmt: skip
    send(algod, reconfigure.sign(msk))
    created = algod.account_info(creator)["created-assets"]
    assert [a["params"].get("reserve") for a in created] == [reserve]
    destroy = transaction.AssetDestroyTxn(manager, sp, asset_id)
    send(algod, destroy.sign(msk))
    after = algod.account_info(creator)
    assert after.get("created-assets", []) == []
    assert after["min-balance"] == 100_000
    with pytest.raises(AlgodHTTPError):
        algod.asset_info(asset_id)


def test_rekey_then_spend_through_inner_transaction(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    esk, escrow = funded(1_000_000)
    usk, user = funded(1_000_000)
    app_addr = logic.get_application_address(app_id)
    rekey = transaction.PaymentTxn(escrow, algod.suggested_params(), escrow, 0, rekey_to=app_addr)
    send(algod, rekey.sign(esk))
    assert algod.account_info(escrow)["auth-addr"] == app_addr
    # The old key no longer signs for the escrow.
    with pytest.raises(AlgodHTTPError):
        send(algod, transaction.PaymentTxn(escrow, algod.suggested_params(), user, 1).sign(esk))
    before = algod.account_info(user)["amount"]
    _call(algod, usk, user, app_id, b"spend", accounts=[escrow], fee=2000)
    assert algod.account_info(user)["amount"] == before - 2000 + 777
    assert algod.account_info(escrow)["amount"] == 1_000_000 - 1000 - 777


def test_atomic_group_one_failure_rejects_all(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    sk, a = funded(1_000_000)
    _, b = account.generate_account()
    atc = AtomicTransactionComposer()
    signer = AccountTransactionSigner(sk)
    sp = algod.suggested_params()
    atc.add_transaction(TransactionWithSigner(transaction.PaymentTxn(a, sp, b, 300_000), signer))
    atc.add_transaction(
        TransactionWithSigner(transaction.ApplicationNoOpTxn(a, sp, app_id, [b"fail"]), signer)
    )
    with pytest.raises(Exception, match="logic eval error"):
        atc.execute(algod, 4)
    assert algod.account_info(b)["amount"] == 0
    assert algod.account_info(a)["amount"] == 1_000_000


def test_atc_abi_like_group_commits(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    sk, a = funded(1_000_000)
    _, b = account.generate_account()
    atc = AtomicTransactionComposer()
    signer = AccountTransactionSigner(sk)
    sp = algod.suggested_params()
    for amount in (100_000, 200_000):
        atc.add_transaction(TransactionWithSigner(transaction.PaymentTxn(a, sp, b, amount), signer))
    res = atc.execute(algod, 4)
    assert len(res.tx_ids) == 2
    assert algod.account_info(b)["amount"] == 300_000


def test_duplicate_transaction_refused(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    sk, a = funded(1_000_000)
    stxn = transaction.PaymentTxn(a, algod.suggested_params(), a, 0).sign(sk)
    send(algod, stxn)
    with pytest.raises(AlgodHTTPError, match="already in ledger"):
        algod.send_transaction(stxn)


def test_expired_validity_refused(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    sk, a = funded(1_000_000)
    sp = algod.suggested_params()
    last = int(algod.status()["last-round"])
    sp.first, sp.last = max(1, last - 20), max(1, last - 10)
    with pytest.raises(AlgodHTTPError, match="dead"):
        algod.send_transaction(transaction.PaymentTxn(a, sp, a, 0).sign(sk))


def test_logic_rejection_message(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    sk, a = funded(1_000_000)
    with pytest.raises(AlgodHTTPError) as exc:
        _call(algod, sk, a, app_id, b"fail")
    msg = str(exc.value)
    assert "logic eval error" in msg and "assert failed pc=" in msg
    assert "transaction " in msg


def test_timestamp_offset(localnet: LocalnetHandle, algod: AlgodClient) -> None:
    before = localnet.latest_timestamp()
    localnet.advance_time(7200)
    after = localnet.latest_timestamp()
    assert after - before >= 7200
    assert algod.algod_request("GET", "/devmode/blocks/offset")["offset"] >= 7200


def test_wrong_token_refused(localnet: LocalnetHandle) -> None:
    bad = AlgodClient("x" * 64, localnet.algod_server)
    with pytest.raises(AlgodHTTPError) as exc:
        bad.status()
    assert exc.value.code == 401


def test_pending_unknown_txid_is_404(algod: AlgodClient) -> None:
    with pytest.raises(AlgodHTTPError) as exc:
        algod.pending_transaction_info("A" * 52)
    assert exc.value.code == 404


def test_blocks_msgpack_and_json(algod: AlgodClient, funded) -> None:  # type: ignore[no-untyped-def]
    sk, a = funded(1_000_000)
    r = send(algod, transaction.PaymentTxn(a, algod.suggested_params(), a, 0, note=b"hi").sign(sk))
    rnd = r["confirmed-round"]
    block = algod.block_info(rnd, response_format="msgpack")
    assert isinstance(block, bytes)
    decoded = encoding.msgpack.unpackb(block, raw=False, strict_map_key=False)["block"]
    ours = [t for t in decoded["txns"] if t["txn"].get("note") == b"hi"]
    assert len(ours) == 1 and encoding.encode_address(ours[0]["txn"]["snd"]) == a
    assert decoded["rnd"] == rnd
    as_json = algod.block_info(rnd)["block"]
    senders = [t["txn"]["snd"] for t in as_json["txns"]]
    assert a in senders


def test_simulate_read_only_call_changes_nothing(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    from algosdk.v2client import models

    app_id, _, _ = app
    sk, user = funded(1_000_000)
    send(algod, transaction.ApplicationOptInTxn(user, algod.suggested_params(), app_id).sign(sk))
    n0 = _global(algod, app_id).get(b"n", 0)
    round0 = int(algod.status()["last-round"])
    sp = algod.suggested_params()
    sp.fee, sp.flat_fee = 2000, True
    unsigned = transaction.ApplicationNoOpTxn(user, sp, app_id, [b"inc"])
    # Empty signature: simulate with allow-empty-signatures, like a read-only ABI call.
    empty = transaction.SignedTransaction(unsigned, None)
    req = models.SimulateRequest(
        txn_groups=[models.SimulateRequestTransactionGroup(txns=[empty])],
        allow_empty_signatures=True,
    )
    res = algod.simulate_transactions(req)
    group = res["txn-groups"][0]
    assert "failure-message" not in group
    result = group["txn-results"][0]["txn-result"]
    assert result["logs"] == [base64.b64encode(b"counted").decode()]
    assert result["global-state-delta"][0]["value"]["uint"] == n0 + 1
    # Nothing was committed.
    assert _global(algod, app_id).get(b"n", 0) == n0
    assert int(algod.status()["last-round"]) == round0
    # A failing call reports where and why.
    bad = transaction.SignedTransaction(
        transaction.ApplicationNoOpTxn(user, sp, app_id, [b"fail"]), None
    )
    req.txn_groups = [models.SimulateRequestTransactionGroup(txns=[bad])]
    res = algod.simulate_transactions(req)
    assert "assert failed" in res["txn-groups"][0]["failure-message"]
    assert res["txn-groups"][0]["failed-at"] == [0]


def test_msgpack_formats(algod: AlgodClient, app, funded) -> None:  # type: ignore[no-untyped-def]
    app_id, _, _ = app
    sk, user = funded(1_000_000)
    r = _call(algod, sk, user, app_id, b"pay", fee=2000)
    txid = r["txn"]["txn"]
    raw = algod.pending_transaction_info(
        _txid_of(algod, sk, user, app_id), response_format="msgpack"
    )
    decoded = encoding.msgpack.unpackb(raw, raw=False, strict_map_key=False)
    assert decoded["confirmed-round"] > 0
    assert decoded["txn"]["txn"]["snd"] == encoding.decode_address(user)
    assert decoded["inner-txns"][0]["txn"]["txn"]["amt"] == 12345
    assert txid["snd"] == user


def _txid_of(algod: AlgodClient, sk: str, user: str, app_id: int) -> str:
    sp = algod.suggested_params()
    sp.fee, sp.flat_fee = 2000, True
    txn = transaction.ApplicationNoOpTxn(user, sp, app_id, [b"pay"], note=b"msgpack")
    txid = algod.send_transaction(txn.sign(sk))
    transaction.wait_for_confirmation(algod, txid, 5)
    return str(txid)
