"""Template.request_job: a client posts a job (job, client rep and pioneer boxes, measured MBR)."""

from __future__ import annotations

import hashlib
from typing import Any

import pytest
from algosdk import abi, transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import Signer, execute, map_error, suggested
from mob.contracts.clients.nft import cell_unit_name
from mob.contracts.clients.template_client import ZERO_ADDRESS, JobRequest
from mob.contracts.constants import (
    JOB_BOX,
    MAX_PRICE,
    PIONEER_BOX,
    REP_BOX,
    Status,
    box_mbr,
    job_box_name,
    pioneer_box_name,
    rep_box_name,
)
from tests.contracts.conftest import BID_WINDOW, EXEC_WINDOW, REVIEW, Market, fresh_cell
from tests.contracts.helpers import MIN_FEE, _request, _request_args, fails


def test_pass_request_job(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    (client,) = market.accounts(1)
    tc = market.tc
    d = deltas(client.address, tc.address)
    job = market.request(client, reserve=7_000_000)
    info = tc.job(job.job_id)
    job_mbr = box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len(info.spec_cid))
    rep_mbr = box_mbr(rep_box_name(client.address), REP_BOX.fixed_size)
    pio_mbr = box_mbr(pioneer_box_name(job.cell, 0), PIONEER_BOX.fixed_size)
    mbr = job_mbr + rep_mbr + pio_mbr
    assert d() == {client.address: -mbr - 2 * MIN_FEE, tc.address: mbr}
    assert info.client == client.address and info.reserve == 7_000_000
    assert info.status == Status.OPEN and info.bid_count == 0 and info.best_bidder is None
    assert info.excluded == ()  # nobody refused
    assert (info.step_bps, info.step_floor, info.collateral_bps) == (100, 1_000, 2_000)
    rep = tc.reputation(client.address)
    assert rep is not None and rep.refundable == 0  # the payment matched the measured MBR
    assert tc.pioneer(job.cell, 0) is None  # box exists, no pioneer yet


def test_pass_request_event(market: Market) -> None:
    (client,) = market.accounts(1)

    now = market.now()
    req = JobRequest(
        kind=1,
        cell=market.request(client).cell,
        spec_hash=b"\x01" * 32,
        spec_cid="QmEvent",
        reserve=1_000_000,
        bid_deadline=now + 100,
        exec_deadline=now + 200,
        review_window=50,
    )
    job_id, res = market.tc.request_job(client, req)
    (ev,) = [e for e in res.events if e["event"] == "JobRequested"]
    assert ev == {
        "event": "JobRequested",
        "job_id": job_id,
        "client": client.address,
        "kind": 1,
        "cell": req.cell,
        "spec_hash": b"\x01" * 32,
        "reserve": 1_000_000,
        "bid_deadline": now + 100,
        "exec_deadline": now + 200,
    }


def _raw_request(market: Market, c, *, pay: int = 1_000_000, reserve: int = 1_000_000) -> None:  # type: ignore[no-untyped-def]
    """request_job bypassing the client-side validation (the contract must refuse alone)."""
    now = market.now()
    tc = market.tc
    tc.call(
        c,
        "request_job",
        [
            tc.payment(c, pay),
            0,
            7,
            b"\x01" * 32,
            "QmX",
            b"ABCDEFGH",
            reserve,
            1,  # min_price
            now + BID_WINDOW,
            now + 2 * BID_WINDOW,
            BID_WINDOW,
            tc.params_version(),
            bytes(128),  # excluded: nobody
            ZERO_ADDRESS,  # invited: anyone
        ],
        boxes=[job_box_name(tc.job_counter() + 1), rep_box_name(c.address), pioneer_box_name(7, 0)],
    )


def test_fail_request_rules(market: Market) -> None:
    (c,) = market.accounts(1)
    now = market.now()
    with fails("reserve_range"):
        _raw_request(market, c, reserve=MAX_PRICE + 1)
    with fails("bid_window"):
        market.request(c, bid_deadline=now + 1)
    with fails("exec_window"):
        market.request(c, exec_deadline=now + BID_WINDOW - 1)
    with fails("review_window"):
        market.request(c, review_window=1)


def test_fail_pay_covers_mbr(market: Market) -> None:
    (c,) = market.accounts(1)
    with fails("pay_covers_mbr"):
        _raw_request(market, c, pay=1_000)


@pytest.fixture
def requester(market: Market) -> Signer:
    return market.accounts(1)[0]


def test_fail_kind_valid(market: Market, requester: Signer) -> None:
    """Only the four task kinds exist (TaskKind 0..3)."""
    pay = market.tc.payment(requester, 1_000_000)
    with fails("kind_valid"):
        _request(market, requester, pay, kind=4)


def test_fail_cid_length(market: Market, requester: Signer) -> None:
    """The spec CID is required and bounded (the job box has a variable tail)."""
    tc = market.tc
    with fails("cid_length"):
        _request(market, requester, tc.payment(requester, 1_000_000), spec_cid="")
    with fails("cid_length"):
        _request(market, requester, tc.payment(requester, 1_000_000), spec_cid="Q" * 65)


def test_fail_spec_hash_set(market: Market, requester: Signer) -> None:
    """A zero spec hash commits the client to no spec: any map could be rejected."""
    with fails("spec_hash_set"):
        _request(market, requester, market.tc.payment(requester, 1_000_000), spec_hash=bytes(32))


def test_fail_unit_name_set(market: Market, requester: Signer) -> None:
    """A job recording an empty unit name could never be delivered (the delivery check needs a
    non-empty NFT unit name equal to it): the winner would forfeit its collateral to the
    client at liquidation."""
    with fails("unit_name_set"):
        _request(market, requester, market.tc.payment(requester, 1_000_000), unit_name=bytes(8))


def _raw_request_min_price(market: Market, who: Signer, **over: Any) -> None:
    """request_job built by hand (the client's JobRequest refuses these values itself)."""
    tc = market.tc
    now = market.now()
    cell = fresh_cell()
    u64 = abi.UintType(64)
    fields: dict[str, Any] = {
        "kind": 0,
        "cell": cell,
        "reserve": 10_000_000,
        "min_price": 500_000,
    }
    fields.update(over)
    args = [
        u64.encode(fields["kind"]),
        u64.encode(cell),
        hashlib.sha256(b"spec").digest(),
        abi.StringType().encode("QmSpec" + "x" * 40),
        cell_unit_name(cell).encode().ljust(8, b"\x00"),
        u64.encode(fields["reserve"]),
        u64.encode(fields["min_price"]),
        u64.encode(now + BID_WINDOW),
        u64.encode(now + BID_WINDOW + EXEC_WINDOW),
        u64.encode(REVIEW),
        u64.encode(fields.get("params_version", tc.params_version())),
        bytes(128),  # excluded: nobody
        bytes(32),  # invited: anyone
    ]
    sp = suggested(market.algod)
    first = tc.job_counter() + 1
    txns = [
        transaction.PaymentTxn(who.address, sp, tc.address, 1_000_000),
        transaction.ApplicationCallTxn(
            who.address,
            sp,
            tc.app_id,
            transaction.OnComplete.NoOpOC,
            app_args=[tc.prog.method("request_job").get_selector(), *args],
            boxes=[
                (0, job_box_name(first)),
                (0, rep_box_name(who.address)),
                (0, pioneer_box_name(cell, 0)),
            ],
        ),
    ]
    transaction.assign_group_id(txns)

    try:
        txid = market.algod.send_transactions([t.sign(who.private_key) for t in txns])  # type: ignore[no-untyped-call]
        transaction.wait_for_confirmation(market.algod, txid, 4)
    except AlgodHTTPError as exc:
        raise map_error(market.algod, exc, {"x": tc.app_id}) from exc


def test_fail_min_price_range(market: Market) -> None:
    """No floor (0: the dust bid again) or a floor above the reserve (no bid possible)."""
    (c,) = market.accounts(1)
    counter = market.tc.job_counter()
    for min_price in (0, 10_000_001):
        with fails("min_price_range"):
            _raw_request_min_price(market, c, min_price=min_price)
    assert market.tc.job_counter() == counter


def _front_run_params() -> Any:
    """The admin's front-running parameters of the second re-audit: no collateral and a
    10000 bps step (the first bid wins outright, a job without competition)."""
    from tests.contracts.conftest import PARAMS

    return PARAMS.model_copy(update={"collateral_bps": 0, "step_bps": 10_000})


def test_fail_params_current(market: Market, requester: Signer) -> None:
    """Second re-audit (Low): an admin `set_params` landing just before a request fixed what
    the client gets. One raw group [appl set_params by the admin, pay, appl request_job with
    the version the client read]: the request is refused (`params_current`) and the whole
    group with it; then the same with set_params committed first and a request pinned to
    the old version (the client's explicit `params_version=`)."""
    from tests.contracts.conftest import PARAMS

    tc = market.tc
    old = tc.params_version()
    counter = tc.job_counter()
    atc = AtomicTransactionComposer()
    tc.add_set_params(atc, market.admin, _front_run_params())
    args = _request_args(market, tc.payment(requester, 1_000_000), params_version=old)
    boxes = [
        job_box_name(counter + 1),
        rep_box_name(requester.address),
        pioneer_box_name(args[2], 0),
    ]
    tc.add_call(atc, requester, "request_job", args, boxes=boxes)
    with fails("params_current"):
        execute(market.algod, atc)
    assert tc.params_version() == old and tc.params() == PARAMS  # the group never committed
    assert tc.job_counter() == counter
    tc.set_params(market.admin, _front_run_params())
    try:
        assert tc.params_version() == old + 1
        with fails("params_current"):
            _request(market, requester, tc.payment(requester, 1_000_000), params_version=old)
        with fails("params_current"):  # raw algosdk group, no client in between
            _raw_request_min_price(market, requester, params_version=old)
        now = market.now()
        req = JobRequest(
            kind=0,
            cell=fresh_cell(),
            spec_hash=b"\x02" * 32,
            spec_cid="QmPinned",
            reserve=1_000_000,
            bid_deadline=now + BID_WINDOW,
            exec_deadline=now + BID_WINDOW + EXEC_WINDOW,
            review_window=REVIEW,
        )
        with fails("params_current"):
            tc.request_job(requester, req, params_version=old)
        assert tc.job_counter() == counter
    finally:
        tc.set_params(market.admin, PARAMS)


def test_pass_params_current_after_set_params(market: Market) -> None:
    """A request built with the current version after a set_params is accepted and
    snapshots the new parameters; every set_params bumps the version by one."""
    from tests.contracts.conftest import PARAMS

    (client,) = market.accounts(1)
    tc = market.tc
    old = tc.params_version()
    tc.set_params(market.admin, PARAMS.model_copy(update={"collateral_bps": 3_000}))
    try:
        assert tc.params_version() == old + 1
        job = market.request(client)
        assert tc.job(job.job_id).collateral_bps == 3_000
    finally:
        tc.set_params(market.admin, PARAMS)
    assert tc.params_version() == old + 2


def test_request_excluded_is_checked_before_sending() -> None:
    """At most EXCLUDED_SLOTS valid addresses (duplicates folded), zero-padded on the wire."""
    from algosdk.account import generate_account

    from mob.contracts.constants import EXCLUDED_SLOTS

    addrs = [generate_account()[1] for _ in range(EXCLUDED_SLOTS + 1)]  # type: ignore[no-untyped-call]
    base: dict[str, Any] = {
        "kind": 0,
        "cell": fresh_cell(),
        "spec_hash": b"\x01" * 32,
        "spec_cid": "QmX",
        "reserve": 1_000_000,
        "bid_deadline": 100,
        "exec_deadline": 200,
        "review_window": 60,
    }
    req = JobRequest(**base, excluded=(addrs[0], addrs[0], addrs[1]))
    assert req.excluded == (addrs[0], addrs[1])
    raw = req.excluded_bytes()
    assert len(raw) == 32 * EXCLUDED_SLOTS and raw[64:] == bytes(32 * (EXCLUDED_SLOTS - 2))
    with pytest.raises(ValueError, match="excluded"):
        JobRequest(**base, excluded=tuple(addrs))
    with pytest.raises(ValueError, match="not Algorand addresses"):
        JobRequest(**base, excluded=("NOTANADDRESS",))
    with pytest.raises(ValueError, match="invited"):
        JobRequest(**base, invited="NOTANADDRESS")
    assert JobRequest(**base, invited=addrs[0]).invited == addrs[0]
