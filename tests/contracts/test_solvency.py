"""The solvency checker itself: it flags what it must (views built by hand, no chain) and finds
nothing on the live market the contract tests built (the session chain)."""

from __future__ import annotations

import pytest
from algosdk.encoding import decode_address, encode_address
from algosdk.logic import get_application_address

from mob.contracts.constants import JOB_BOX, REP_BOX, BoxLayout, Status, job_box_name, rep_box_name
from mob.contracts.tools.solvency import (
    PROTOCOL,
    AccountView,
    JobView,
    Parties,
    TemplateView,
    awarded_collateral,
    check_group,
    check_market,
    claim_findings,
    claims,
    surplus_findings,
)
from tests.contracts.conftest import Market
from tests.contracts.solvency import SolvencyWatcher

T = 1001
T_ADDR = str(get_application_address(T))
ALICE, MALLORY, ESCROW, FEE_SINK = (encode_address(bytes([i]) * 32) for i in (1, 2, 3, 4))


def encode(layout: BoxLayout, values: dict[str, int | str | bytes], tail: bytes = b"") -> bytes:
    out = b""
    for f in layout.fields.values():
        v = values.get(f.name, 0)
        if f.kind == "addr":
            out += bytes(decode_address(v)) if isinstance(v, str) else bytes(32)
        elif f.kind == "u64":
            out += int(v).to_bytes(8, "big")  # type: ignore[arg-type]
        else:
            out += (v if isinstance(v, bytes) else b"").ljust(f.size, b"\0")
    return out + tail


def job_box(**over: int | str | bytes) -> bytes:
    values: dict[str, int | str | bytes] = {
        "client": ALICE,
        "reserve": 5_000_000,
        "collateral_bps": 2_000,
        "status": Status.OPEN,
        "spec_hash": b"h" * 32,
        "unit_name": b"abc",
    }
    values.update(over)
    return encode(JOB_BOX, values, b"QmSpec")


def template(
    boxes: dict[bytes, bytes], balance: int, jobs: dict[int, JobView] | None = None
) -> TemplateView:
    mbr = PROTOCOL.min_balance + sum(PROTOCOL.box_mbr(n, len(v)) for n, v in boxes.items())
    acct = AccountView(
        T_ADDR,
        balance=balance,
        min_balance=mbr,
        boxes=len(boxes),
        box_bytes=sum(len(n) + len(v) for n, v in boxes.items()),
    )
    return TemplateView(T, acct, boxes, jobs or {})


def rules(view: TemplateView) -> set[str]:
    return {f.rule for f in check_market(view).findings}


def test_honest_open_job_with_a_bid_is_solvent() -> None:
    boxes = {
        job_box_name(1): job_box(
            best_bidder=MALLORY, best_price=4_000_000, best_collateral=800_000, bid_count=1
        ),
        rep_box_name(MALLORY): encode(REP_BOX, {"refundable": 50_000}),
    }
    view = template(boxes, 0)
    need = view.account.min_balance + 800_000 + 50_000
    assert rules(template(boxes, need)) == set()
    ledger = check_market(template(boxes, need)).ledgers[f"template {T}"]
    assert ledger.owed == {"collateral": 800_000, "refundable": 50_000} and ledger.surplus == 0
    assert rules(template(boxes, need - 1)) == {"template_solvent"}


def test_forged_job_box_is_insolvent_and_inconsistent() -> None:
    """Issue 12 finding 1 as the checker sees it: a job box naming the attacker as best bidder
    with a collateral nobody paid (the Template's free balance)."""
    honest = {
        job_box_name(1): job_box(
            best_bidder=ALICE, best_price=4_000_000, best_collateral=800_000, bid_count=1
        )
    }
    balance = template(honest, 0).account.min_balance + 800_000
    forged = dict(honest)
    forged[job_box_name(2)] = job_box(
        best_bidder=MALLORY, best_price=1, best_collateral=800_000, bid_count=1
    )
    view = template(
        forged, balance + PROTOCOL.box_mbr(job_box_name(2), len(forged[job_box_name(2)]))
    )
    assert {"template_solvent", "job_box_consistent"} <= rules(view)


def test_unknown_or_missized_boxes_and_unexplained_mbr() -> None:
    boxes = {b"zz": b"?", rep_box_name(ALICE): b"\0" * (REP_BOX.fixed_size + 1)}
    view = template(boxes, 10**9)
    assert {"box_unknown", "box_size"} <= rules(view)
    acct = AccountView(T_ADDR, balance=10**9, min_balance=view.account.min_balance + 1)
    assert "mbr_explained" in rules(TemplateView(T, acct, {}, {}))


def _job(
    status: Status,
    *,
    balance: int,
    holdings: dict[int, int],
    nft: int = 0,
    escrow: AccountView | None = None,
) -> tuple[TemplateView, int]:
    app = 2002
    box = job_box(
        best_bidder=MALLORY,
        best_price=4_000_000,
        best_collateral=800_000,
        bid_count=1,
        status=Status.AWARDED if status < Status.SETTLED else status,
        job_app=app,
    )
    state: dict[str, int | bytes] = {
        "template": T,
        "price": 4_000_000,
        "collateral": 800_000,
        "status": int(status),
        "client": bytes(decode_address(ALICE)),
        "provider": bytes(decode_address(MALLORY)),
        "sponsor": bytes(decode_address(ALICE)),
        "nft": nft,
        "held_mbr": PROTOCOL.min_balance if holdings else 0,
        "escrow": bytes(decode_address(escrow.address)) if escrow else bytes(32),
    }
    addr = str(get_application_address(app))
    mbr = PROTOCOL.min_balance * (1 + len(holdings))
    j = JobView(app, True, T_ADDR, state, AccountView(addr, balance, mbr, assets=holdings), escrow)
    boxes = {job_box_name(1): box}
    t = template(boxes, 10**9)
    # the created Job app is part of the Template's min balance
    acct = AccountView(
        T_ADDR,
        10**9,
        t.account.min_balance + PROTOCOL.created_apps_mbr(1, 0, 0, 0),
        created_apps=1,
        boxes=1,
        box_bytes=t.account.box_bytes,
    )
    return TemplateView(T, acct, boxes, {app: j}), app


def test_job_ledger_escrow_and_nft() -> None:
    base = PROTOCOL.min_balance
    escrow = AccountView(
        ESCROW, 4_000_000 + base, base, auth_addr=str(get_application_address(2002))
    )
    ok, _ = _job(
        Status.DELIVERED, balance=800_000 + 2 * base, holdings={7: 1}, nft=7, escrow=escrow
    )
    assert rules(ok) == set()
    short, _ = _job(
        Status.DELIVERED, balance=800_000 + 2 * base - 1, holdings={7: 1}, nft=7, escrow=escrow
    )
    assert rules(short) == {"job_solvent"}
    no_nft, _ = _job(
        Status.DELIVERED, balance=800_000 + 2 * base, holdings={7: 0}, nft=7, escrow=escrow
    )
    assert "job_nft_held" in rules(no_nft)
    unkeyed = AccountView(ESCROW, 4_000_000 + base, base, auth_addr=None)
    stolen, _ = _job(Status.FUNDED, balance=800_000 + base, holdings={}, escrow=unkeyed)
    assert "escrow_rekeyed" in rules(stolen)
    thin = AccountView(ESCROW, 4_000_000, base, auth_addr=str(get_application_address(2002)))
    underfunded, _ = _job(Status.FUNDED, balance=800_000 + base, holdings={}, escrow=thin)
    assert "escrow_covers_price" in rules(underfunded)


def test_a_credit_cannot_be_taken_from_its_owner() -> None:
    """`claims_kept`: a refund credit or held collateral only shrinks when paid to its owner
    or moved to its Job (a write that zeroes someone's credit raises the surplus, so the
    surplus rule alone would not see it)."""
    bid = job_box(best_bidder=MALLORY, best_price=4_000_000, best_collateral=800_000, bid_count=1)
    before = template(
        {job_box_name(1): bid, rep_box_name(ALICE): encode(REP_BOX, {"refundable": 7})}, 0
    )
    assert claims(before) == {ALICE: 7, MALLORY: 800_000}
    zeroed = template({job_box_name(1): bid, rep_box_name(ALICE): encode(REP_BOX, {})}, 0)
    assert [f.rule for f in claim_findings(claims(before), claims(zeroed), {}, {}, "g")] == [
        "claims_kept"
    ]
    assert claim_findings(claims(before), claims(zeroed), {ALICE: 7}, {}, "g") == []  # withdraw
    awarded = template(
        {
            job_box_name(1): job_box(
                best_bidder=MALLORY,
                best_price=4_000_000,
                best_collateral=800_000,
                bid_count=1,
                status=Status.AWARDED,
                job_app=5,
            )
        }
        | {rep_box_name(ALICE): encode(REP_BOX, {"refundable": 7})},
        0,
    )
    moved = awarded_collateral(before, awarded)
    assert moved == {MALLORY: 800_000}
    assert claim_findings(claims(before), claims(awarded), {}, moved, "g") == []


def test_surplus_may_only_grow() -> None:
    assert surplus_findings({"template 1": 5}, {"template 1": 5}, "g") == []
    assert [f.rule for f in surplus_findings({"template 1": 5}, {"template 1": 4}, "g")] == [
        "surplus_kept"
    ]


def _inner_pay(
    app: int, snd: str, rcv: str, amt: int, close: str | None = None
) -> dict[str, object]:
    t: dict[str, object] = {
        "type": "pay",
        "snd": bytes(decode_address(snd)),
        "rcv": bytes(decode_address(rcv)),
        "amt": amt,
    }
    if close:
        t["close"] = bytes(decode_address(close))
    return {"txn": t, "ca": 1 if close else 0}


def test_contract_payment_to_a_non_party_is_flagged() -> None:
    job = 2002
    job_addr = str(get_application_address(job))
    parties = Parties(templates={T: {job_addr}}, jobs={job: (ALICE, ALICE, ALICE)})

    def group(receiver: str) -> list[dict[str, object]]:
        call = {
            "txn": {
                "type": "appl",
                "snd": bytes(decode_address(MALLORY)),
                "apid": job,
                "fee": 2000,
            },
            "dt": {"itx": [_inner_pay(job, job_addr, receiver, 800_000)]},
        }
        return [call]

    ok = check_group(group(ALICE), parties, FEE_SINK, "g")  # type: ignore[arg-type]
    assert ok.findings == [] and ok.classes[ALICE] == "party" and ok.classes[FEE_SINK] == "fee_sink"
    bad = check_group(group(MALLORY), parties, FEE_SINK, "g")  # type: ignore[arg-type]
    assert [f.rule for f in bad.findings] == ["party_paid"]


def test_live_market_is_solvent(market: Market, solvency_invariant: SolvencyWatcher) -> None:
    """After the contract tests so far (and a fresh job with bids), the session market's books
    balance: every ledger has a surplus >= 0 and the state check finds nothing."""
    if solvency_invariant is None:
        pytest.skip("solvency checks off (MOB_SOLVENCY=0)")
    market.open_job([6_000_000, 5_000_000])
    solvency_invariant.check()
    assert solvency_invariant.state_findings() == []
    ledgers = solvency_invariant.ledgers()
    tmpl = ledgers[f"template {market.tc.app_id}"]
    assert tmpl.owed["collateral"] >= 1_000_000 and tmpl.surplus >= 0
    assert all(led.surplus >= 0 for led in ledgers.values())


def test_liveness_provider_closes_account_price_below_min_balance(market: Market) -> None:
    """Found by this work (not in issue 12), fixed by paying the collateral (>= the minimum
    balance) before the price in `settle`; was an xfail(strict) reproduction until then: the price payment of `settle` is a push to the provider.
    A provider that delivered a *bought* map (it is not the creator, so it may opt out and close
    its account) closes its account; with a price below the protocol minimum balance the
    inner payment fails, so after the review window DELIVERED has no exit and the client's
    escrow (price + min balance), the collateral and the sponsor's MBR are locked for good."""
    from algosdk import transaction
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute, suggested, twsig
    from mob.contracts.errors import ContractsError
    from tests.contracts.conftest import REVIEW

    first = market.delivered_job()
    assert first.app is not None and first.provider is not None
    first.app.confirm(first.client, 5)  # first.nft is now the registered map of the cell
    market.tc.list_nft(first.client, first.nft, first.cell, 0, 1_000_000)
    job = market.funded_job(cell=first.cell, prices=[80_000], reserve=90_000)
    assert job.app is not None and job.provider is not None
    market.tc.buy(job.provider, first.nft)
    job.app.deliver(job.provider, first.nft)
    # the provider (raw algosdk): out of the NFT it no longer holds, then closes its account
    p = job.provider
    sp = suggested(market.algod)
    creator = market.algod.asset_info(first.nft)["params"]["creator"]  # type: ignore[call-overload, index]
    atc = AtomicTransactionComposer()
    atc.add_transaction(
        twsig(
            transaction.AssetTransferTxn(
                p.address, sp, creator, 0, first.nft, close_assets_to=creator
            ),
            p,
        )
    )
    atc.add_transaction(
        twsig(
            transaction.PaymentTxn(
                p.address,
                sp,
                market.ln.dispenser_address,
                0,
                close_remainder_to=market.ln.dispenser_address,
            ),
            p,
        )
    )
    execute(market.algod, atc)
    assert market.balance(p.address) == 0
    market.ln.advance_time(REVIEW + 5)
    (anyone,) = market.accounts(1)
    try:  # failed before the fix: the inner `pay` of 80_000 µAlgo to an empty account
        job.app.claim(anyone)
    except ContractsError as exc:
        raise AssertionError(f"DELIVERED after the review window has no exit: {exc}") from exc
    assert job.app.state().status == Status.SETTLED


def test_unfunded_template_owes_nothing() -> None:
    """Deploy is two groups (create, then fund): in between the app account does not exist."""
    assert rules(template({}, 0)) == set()
