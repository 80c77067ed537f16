"""The foundation demo: a real localnet process, two funded accounts, a payment, a tiny app.

`mob demo` runs this until the market demo (robots, auctions, maps) replaces it.
"""

from __future__ import annotations

import base64
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from algosdk import account, logic, transaction
from algosdk.v2client.algod import AlgodClient

from mob.localnet import process
from mob.localnet.funding import dispenser_key

COUNTER_APPROVAL = """#pragma version 8
txn ApplicationID
bz create
txn OnCompletion
int NoOp
==
assert
byte "count"
byte "count"
app_global_get
int 1
+
app_global_put
byte "last_caller"
txn Sender
app_global_put
int 1
return
create:
byte "count"
int 0
app_global_put
int 1
return
"""
CLEAR = "#pragma version 8\nint 1\n"


def _d(x: object) -> dict[str, Any]:
    return cast(dict[str, Any], x)


def run_foundation_demo(data_dir: Path, say: Callable[[str], None]) -> dict[str, Any]:
    """Start a fresh localnet in `data_dir`, exercise it, stop it; returns what happened."""
    shutil.rmtree(data_dir, ignore_errors=True)
    st = process.start(data_dir, port=0, seed="mob-demo")
    say(f"localnet started: {st.algod_server} (pid {st.pid}, data dir {data_dir})")
    out: dict[str, Any] = {"algod_server": st.algod_server}
    try:
        client = AlgodClient(st.token, st.algod_server)
        disp_sk = dispenser_key(data_dir)
        disp = account.address_from_private_key(disp_sk)
        alice_sk, alice = account.generate_account()
        _, bob = account.generate_account()

        def send(stxn: transaction.SignedTransaction) -> dict[str, Any]:
            txid = client.send_transaction(stxn)
            return _d(transaction.wait_for_confirmation(client, txid, 10))

        rounds: dict[str, int] = {}
        for name, addr, amount in (("fund alice", alice, 10_000_000), ("fund bob", bob, 1_000_000)):
            txn = transaction.PaymentTxn(disp, client.suggested_params(), addr, amount)
            rounds[name] = send(txn.sign(disp_sk))["confirmed-round"]
            say(f"{name}: {amount} µAlgo in round {rounds[name]}")
        pay = transaction.PaymentTxn(
            alice, client.suggested_params(), bob, 2_500_000, note=b"hello moon"
        )
        rounds["alice pays bob"] = send(pay.sign(alice_sk))["confirmed-round"]
        say(f"alice pays bob 2.5 Algo in round {rounds['alice pays bob']}")

        approval = base64.b64decode(_d(client.compile(COUNTER_APPROVAL))["result"])
        clear = base64.b64decode(_d(client.compile(CLEAR))["result"])
        create = transaction.ApplicationCreateTxn(
            alice,
            client.suggested_params(),
            transaction.OnComplete.NoOpOC,
            approval,
            clear,
            transaction.StateSchema(num_uints=1, num_byte_slices=1),
            transaction.StateSchema(0, 0),
        )
        res = send(create.sign(alice_sk))
        app_id = int(res["application-index"])
        rounds["create app"] = res["confirmed-round"]
        say(
            f"app {app_id} created in round {rounds['create app']} (address {logic.get_application_address(app_id)})"
        )
        for i in range(2):
            call = transaction.ApplicationNoOpTxn(
                alice, client.suggested_params(), app_id, note=bytes([i])
            )
            rounds[f"call app #{i + 1}"] = send(call.sign(alice_sk))["confirmed-round"]
        say(f"app called twice, rounds {rounds['call app #1']} and {rounds['call app #2']}")

        state = {}
        for kv in _d(client.application_info(app_id))["params"].get("global-state", []):
            key = base64.b64decode(kv["key"]).decode()
            v = kv["value"]
            if v["type"] == 2:
                state[key] = v["uint"]
            else:
                from algosdk import encoding

                state[key] = encoding.encode_address(base64.b64decode(v["bytes"]))
        balances = {
            name: _d(client.account_info(addr))["amount"]
            for name, addr in (("dispenser", disp), ("alice", alice), ("bob", bob))
        }
        out.update(
            rounds=rounds,
            last_round=_d(client.status())["last-round"],
            balances_microalgo=balances,
            app_id=app_id,
            app_global_state=state,
            accounts={"alice": alice, "bob": bob, "dispenser": disp},
        )
        assert state["count"] == 2 and state["last_caller"] == alice
        assert balances["bob"] == 1_000_000 + 2_500_000
    finally:
        process.stop(data_dir)
        say("localnet stopped")
    return out
