"""A box-reference carrier: a stateless app that approves NoOp calls and nothing else.

A job request must reference the box of the job id it will get, which is `job_counter + 1` when
the request is evaluated. One app call holds 8 references, so a request alone covers
`REQUEST_ID_WINDOW` (6) ids. It is refused when more than that many requests land before it in
one block: at 10 concurrent clients that was the most common refusal after bids
(`mob bench market`). Box references are pooled across a group (AVM v8 on go-algorand 3.17;
`tests/contracts/test_box_carrier.py` checks it), so a NoOp call to a carrier widens the window
by `IDS_PER_CARRIER` ids, for one minimum fee. Each call names the Template among its foreign
apps and 7 more job boxes.

The carrier holds no state and no funds. It refuses update, delete, opt-in and close-out, so
nobody can change or remove it. Any client may create its own (`ensure_carrier`); the Template
need not know it, and its rules are unchanged: the request is checked exactly as before.
"""

from __future__ import annotations

import base64
import logging
from typing import Any, cast

from algosdk import transaction
from algosdk.atomic_transaction_composer import (
    AccountTransactionSigner,
    AtomicTransactionComposer,
    TransactionWithSigner,
)
from algosdk.v2client.algod import AlgodClient

from mob.core.keys import Signer

log = logging.getLogger(__name__)

#: `#pragma version 8; txn OnCompletion; pushint 0 (NoOp); ==`: approve NoOp calls only.
CARRIER_APPROVAL = bytes.fromhex("083119810012")
#: `#pragma version 8; pushint 1` (a clear-state call cannot be refused anyway).
CARRIER_CLEAR = bytes.fromhex("088101")
CARRIER_TEAL = "#pragma version 8\ntxn OnCompletion\npushint 0\n==\n"
CARRIER_CLEAR_TEAL = "#pragma version 8\npushint 1\n"
#: job boxes one carrier call adds (8 references, one of them the Template in foreign apps)
IDS_PER_CARRIER = 7


def find_carrier(algod: AlgodClient, creator: str) -> int | None:
    """A carrier app `creator` already made (the first, by id), or None."""
    info = cast(dict[str, Any], algod.account_info(creator))
    want = base64.b64encode(CARRIER_APPROVAL).decode()
    ids = [
        int(app["id"])
        for app in info.get("created-apps") or []
        if app.get("params", {}).get("approval-program") == want
    ]
    return min(ids) if ids else None


def ensure_carrier(algod: AlgodClient, who: Signer) -> int:
    """The id of `who`'s carrier app, created (0.1 Algo of minimum balance, one fee) when it
    has none yet."""
    found = find_carrier(algod, who.address)
    if found is not None:
        return found
    txn = transaction.ApplicationCreateTxn(
        who.address,
        algod.suggested_params(),
        transaction.OnComplete.NoOpOC,
        CARRIER_APPROVAL,
        CARRIER_CLEAR,
        transaction.StateSchema(0, 0),
        transaction.StateSchema(0, 0),
    )
    txid = algod.send_transaction(txn.sign(who.private_key))  # type: ignore[no-untyped-call]
    app = int(transaction.wait_for_confirmation(algod, txid, 10)["application-index"])
    log.info("created box-reference carrier app %d for %s", app, who.address)
    return app


def add_carrier_calls(
    atc: AtomicTransactionComposer,
    who: Signer,
    sp: transaction.SuggestedParams,
    carrier: int,
    app_id: int,
    box_names: list[bytes],
) -> None:
    """NoOp calls to `carrier` that reference `box_names` of app `app_id` for the group, 7 a
    call (each pays one minimum fee)."""
    signer = AccountTransactionSigner(who.private_key)
    for i in range(0, len(box_names), IDS_PER_CARRIER):
        chunk = box_names[i : i + IDS_PER_CARRIER]
        txn = transaction.ApplicationNoOpTxn(
            who.address,
            sp,
            carrier,
            foreign_apps=[app_id],
            boxes=[(app_id, name) for name in chunk],
        )
        atc.add_transaction(TransactionWithSigner(txn, signer))
