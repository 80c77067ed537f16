"""The box-reference carrier: box references pool across a group, so a request may reference
more job ids than its own call holds; the carrier itself can be neither changed nor removed."""

from __future__ import annotations

import base64
import hashlib
from typing import Any

import pytest
from algosdk import transaction
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.box_carrier import (
    CARRIER_APPROVAL,
    CARRIER_CLEAR,
    CARRIER_CLEAR_TEAL,
    CARRIER_TEAL,
    IDS_PER_CARRIER,
    ensure_carrier,
    find_carrier,
)
from mob.contracts.clients.client_base import Signer, execute
from mob.contracts.clients.template_client import REQUEST_ID_WINDOW, JobRequest
from mob.contracts.constants import TaskKind
from mob.contracts.errors import ContractsError, TransactionRejected
from tests.contracts.conftest import BID_WINDOW, EXEC_WINDOW, REVIEW, Market, fresh_cell

MIN_TXN_FEE = 1_000  # the localnet's (and algod's) minimum fee


def _req(market: Market, cell: int | None = None) -> JobRequest:
    now = market.now()
    cell = cell or fresh_cell()
    return JobRequest(
        kind=TaskKind.MAP,
        cell=cell,
        spec_hash=hashlib.sha256(f"spec {cell}".encode()).digest(),
        spec_cid="QmSpec" + "x" * 40,
        reserve=10_000_000,
        bid_deadline=now + BID_WINDOW,
        exec_deadline=now + BID_WINDOW + EXEC_WINDOW,
        review_window=REVIEW,
    )


def test_the_carrier_bytes_are_its_teal_and_one_per_creator(market: Market) -> None:
    for teal, code in ((CARRIER_TEAL, CARRIER_APPROVAL), (CARRIER_CLEAR_TEAL, CARRIER_CLEAR)):
        assert base64.b64decode(market.algod.compile(teal)["result"]) == code
    (who,) = market.accounts(1, 1_000_000)
    assert find_carrier(market.algod, who.address) is None
    app = ensure_carrier(market.algod, who)
    assert ensure_carrier(market.algod, who) == app == find_carrier(market.algod, who.address)
    info: Any = market.algod.account_info(who.address)
    assert len(info["created-apps"]) == 1  # found, not created twice
    assert info["amount"] == 1_000_000 - MIN_TXN_FEE  # one fee; 0.1 Algo held as its MBR


@pytest.mark.parametrize(
    "oc",
    [
        transaction.OnComplete.UpdateApplicationOC,
        transaction.OnComplete.DeleteApplicationOC,
        transaction.OnComplete.OptInOC,
        transaction.OnComplete.CloseOutOC,
    ],
)
def test_fail_carrier_only_noop(market: Market, oc: transaction.OnComplete) -> None:
    """Nobody - its creator included - can update, delete, opt in to or close out of it."""
    (who,) = market.accounts(1, 2_000_000)
    app = ensure_carrier(market.algod, who)
    sp = market.algod.suggested_params()
    code = {"approval_program": b"\x08\x81\x01", "clear_program": b"\x08\x81\x01"}
    txn = transaction.ApplicationCallTxn(
        who.address,
        sp,
        app,
        oc,
        **(code if oc == transaction.OnComplete.UpdateApplicationOC else {}),
    )
    with pytest.raises(AlgodHTTPError, match="rejected"):
        market.algod.send_transaction(txn.sign(who.private_key))
    assert find_carrier(market.algod, who.address) == app


def test_pass_a_request_lands_on_an_id_only_its_carrier_call_references(market: Market) -> None:
    (client,) = market.accounts(1)
    carrier = ensure_carrier(market.algod, client)
    tc = market.tc
    while tc.job_counter() < REQUEST_ID_WINDOW:  # ids to reference below counter + 1
        market.request(client)
    counter = tc.job_counter()
    # the call's own 6 references name ids counter-5..counter (all taken); the one carrier call
    # names counter+1..counter+7: only the pooled reference can make the request land
    first = counter - REQUEST_ID_WINDOW + 1
    window = REQUEST_ID_WINDOW + IDS_PER_CARRIER
    req = _req(market)
    mbr = tc.request_mbr(client.address, req, counter + 1)
    before = market.balance(client.address)
    res = execute(
        market.algod,
        tc.request_job_group(client, req, first_id=first, carrier=carrier, window=window),
    )
    assert tc.job_counter() == counter + 1 and tc.job(counter + 1).client == client.address
    assert len(res.txids) == 3  # pay, request_job, one carrier call
    # the client paid the box MBR and three fees, nothing else
    assert before - market.balance(client.address) == mbr + 3 * MIN_TXN_FEE


def test_concurrent_requests_beyond_six_land_with_a_wider_window(market: Market) -> None:
    """Requests built at one counter reading and landing one after the other: with the call's
    own window the seventh is refused (its ids taken); with a carrier call all ten land."""
    tc = market.tc
    clients = market.accounts(10)
    carriers = [ensure_carrier(market.algod, c) for c in clients]
    start = tc.job_counter() + 1
    narrow = [tc.request_job_group(c, _req(market), first_id=start) for c in clients[:7]]
    for atc in narrow[:6]:
        execute(market.algod, atc)
    with pytest.raises(TransactionRejected):
        execute(market.algod, narrow[6])
    start = tc.job_counter() + 1
    wide = [
        tc.request_job_group(
            c, _req(market), first_id=start, carrier=k, window=REQUEST_ID_WINDOW + IDS_PER_CARRIER
        )
        for c, k in zip(clients, carriers, strict=True)
    ]
    for atc in wide:
        execute(market.algod, atc)
    assert tc.job_counter() == start + 9
    assert [tc.job(start + i).client for i in range(10)] == [c.address for c in clients]


def test_a_window_beyond_six_needs_a_carrier(market: Market) -> None:
    (client,) = market.accounts(1)
    with pytest.raises(ContractsError, match="window"):
        market.tc.request_job_group(client, _req(market), window=REQUEST_ID_WINDOW + 1)


def test_a_buyer_refuses_a_window_it_cannot_build(market: Market) -> None:
    from mob.robot_client.customer.buyer import MAX_REQUEST_WINDOW, Buyer
    from mob.robot_client.errors import OrderError

    who = Signer(market.admin.address, market.admin.private_key)
    for bad in (REQUEST_ID_WINDOW - 1, MAX_REQUEST_WINDOW + 1):
        with pytest.raises(OrderError, match="request_window"):
            Buyer(market.algod, market.tc.app_id, who, request_window=bad)
