"""Job contract on the embedded localnet: fund, deliver, confirm / claim / reject / liquidate."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from mob.contracts.constants import Status
from tests.contracts.conftest import EXEC_WINDOW, REVIEW, Job, Market
from tests.contracts.helpers import MIN_FEE, fails, rejected

MBR = 100_000  # account / asset opt-in minimum balance on this chain (read back below)


def _parts(job: Job) -> tuple[JobClient, Signer, Signer, Signer]:
    assert job.app is not None and job.provider is not None and job.escrow is not None
    return job.app, job.client, job.provider, job.escrow


# -- pass paths -------------------------------------------------------------------------------


def test_pass_fund(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.empty_account()
    d = deltas(job.client.address)
    res = job.app.fund(job.client, escrow)
    st = job.app.state()
    amount = st.price + MBR + MIN_FEE
    assert d() == {job.client.address: -amount - 2 * MIN_FEE}
    assert market.balance(escrow.address) == st.price + MBR  # the rekey txn paid its fee
    info = market.algod.account_info(escrow.address)
    assert info["auth-addr"] == job.app.address  # type: ignore[index, call-overload]
    assert st.status == Status.FUNDED and st.escrow == escrow.address
    assert res.events == [
        {
            "event": "Funded",
            "job_id": job.job_id,
            "escrow": escrow.address,
            "amount": st.price + MBR,
        }
    ]


def test_pass_settle_by_confirm(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.delivered_job()
    jc, client, provider, escrow = _parts(job)
    st = jc.state()
    assert st.status == Status.DELIVERED and st.cid.startswith("QmMap") and st.held_mbr == MBR
    assert market.asset_amount(jc.address, job.nft) == 1
    tc = market.tc
    d = deltas(client.address, provider.address, escrow.address, jc.address, tc.address)
    res = jc.confirm(client, rating=4)
    assert d() == {
        client.address: MBR - MIN_FEE - 7 * MIN_FEE,  # escrow remainder; opt-in + call fees
        provider.address: st.price + st.collateral + MBR,  # price, collateral, opt-in MBR
        escrow.address: -(st.price + MBR),
        jc.address: -(st.collateral + MBR),
        tc.address: 0,
    }
    assert market.asset_amount(client.address, job.nft) == 1
    assert market.asset_amount(jc.address, job.nft) is None  # holding closed
    assert market.balance(escrow.address) == 0  # closed: auth address cleared
    kinds = [(t["type"], t.get("amt", t.get("aamt", 0))) for t in res.inner_txns]
    assert kinds == [
        ("pay", st.collateral),  # first: >= min balance, reaches even a closed provider
        ("pay", st.price),
        ("pay", 0),
        ("axfer", 1),
        ("pay", MBR),
        ("appl", 0),
    ]
    assert res.inner_txns[1]["snd"] == escrow.address
    assert res.inner_txns[2]["close"] == client.address
    assert all(t.get("fee", 0) == 0 for t in res.inner_txns)
    assert jc.state().status == Status.SETTLED and jc.state().rating == 4
    info = tc.job(job.job_id)
    assert info.status == Status.SETTLED
    rep = tc.reputation(provider.address)
    assert rep is not None
    assert (rep.completed, rep.earned, rep.rating_sum, rep.rating_count) == (1, st.price, 4, 1)
    pioneer = tc.pioneer(job.cell, 0)
    assert pioneer is not None and (pioneer.provider, pioneer.asset) == (provider.address, job.nft)
    assert sorted(e["event"] for e in res.events) == ["JobReported", "PioneerRecorded", "Settled"]

    # close the finished job: Job account back to the sponsor, MBRs credited (pull)
    (anyone,) = market.accounts(1)
    d = deltas(client.address, jc.address, tc.address, anyone.address)
    before = tc.reputation(client.address).refundable  # type: ignore[union-attr]
    res = tc.close_job(anyone, job.job_id)
    assert d() == {
        client.address: MBR,
        jc.address: -MBR,
        tc.address: 0,
        anyone.address: -3 * MIN_FEE,
    }
    credited = tc.reputation(client.address).refundable - before  # type: ignore[union-attr]
    assert credited == tc.award_mbr() - MBR + _job_box_mbr(market, job)
    assert not tc.job_exists(job.job_id)


def _job_box_mbr(market: Market, job: Job) -> int:
    from mob.contracts.constants import JOB_BOX, box_mbr, job_box_name

    return box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len("QmSpec" + "x" * 40))


def test_pass_settle_by_claim_then_collect(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.delivered_job()
    jc, client, provider, escrow = _parts(job)
    st = jc.state()
    market.ln.advance_time(REVIEW + 5)
    d = deltas(client.address, provider.address, escrow.address, jc.address)
    res = jc.claim(provider)
    # client never opted in: the NFT waits in the Job (pull), the provider is paid anyway
    assert d() == {
        client.address: MBR,
        provider.address: st.price + st.collateral - 7 * MIN_FEE,
        escrow.address: -(st.price + MBR),
        jc.address: -st.collateral,
    }
    assert [t["type"] for t in res.inner_txns] == ["pay", "pay", "pay", "appl"]
    assert market.tc.reputation(provider.address).completed == 1  # type: ignore[union-attr]
    assert market.tc.pioneer(job.cell, 0) is not None
    with fails("delete_when_empty"):  # the Job cannot be closed while it holds the NFT
        market.tc.close_job(provider, job.job_id)
    d = deltas(client.address, provider.address, jc.address)
    jc.collect_nft(client)
    assert d() == {client.address: -4 * MIN_FEE, provider.address: MBR, jc.address: -MBR}
    assert market.asset_amount(client.address, job.nft) == 1


def test_pass_reject(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.delivered_job()
    jc, client, provider, escrow = _parts(job)
    st = jc.state()
    d = deltas(client.address, provider.address, escrow.address, jc.address)
    res = jc.reject(client, "map misses the crater rim")
    assert d() == {
        client.address: st.price + MBR + st.collateral - 6 * MIN_FEE,
        provider.address: MBR,
        escrow.address: -(st.price + MBR),
        jc.address: -(st.collateral + MBR),
    }
    assert market.asset_amount(provider.address, job.nft) == 1  # NFT back to its creator
    assert jc.state().status == Status.REJECTED
    assert market.tc.reputation(provider.address).rejected_as_provider == 1  # type: ignore[union-attr]
    assert market.tc.reputation(client.address).rejections_as_client == 1  # type: ignore[union-attr]
    assert market.tc.pioneer(job.cell, 0) is None
    (ev,) = [e for e in res.events if e["event"] == "Rejected"]
    assert ev["reason"] == "map misses the crater rim"


def test_pass_liquidate(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.funded_job()
    jc, client, provider, escrow = _parts(job)
    st = jc.state()
    (anyone,) = market.accounts(1)
    market.ln.advance_time(EXEC_WINDOW + 5)
    d = deltas(client.address, provider.address, escrow.address, jc.address, anyone.address)
    res = jc.liquidate(anyone)
    assert d() == {
        client.address: st.price + MBR + st.collateral,
        provider.address: 0,
        escrow.address: -(st.price + MBR),
        jc.address: -st.collateral,
        anyone.address: -6 * MIN_FEE,
    }
    assert jc.state().status == Status.LIQUIDATED
    assert market.tc.reputation(provider.address).failed == 1  # type: ignore[union-attr]
    assert sorted(e["event"] for e in res.events) == ["JobReported", "Liquidated"]


def test_pass_lapse_when_never_funded(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    job = market.awarded_job()
    assert job.app is not None and job.provider is not None
    st = job.app.state()
    market.ln.advance_time(EXEC_WINDOW + 5)
    d = deltas(job.provider.address, job.app.address)
    job.app.liquidate(job.provider)
    assert d() == {
        job.provider.address: st.collateral - 6 * MIN_FEE,
        job.app.address: -st.collateral,
    }
    assert job.app.state().status == Status.LAPSED
    rep = market.tc.reputation(job.provider.address)
    assert rep is not None and rep.failed == 0


# -- failure paths ----------------------------------------------------------------------------


def test_fail_fund_by_client(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None and job.provider is not None
    with fails("fund_by_client"):
        job.app.fund(job.provider, market.empty_account())


def _fund_raw(market: Market, job: Job, escrow: Signer, rekey: transaction.Transaction) -> None:
    assert job.app is not None
    sp = suggested(market.algod)
    st = job.app.state()
    atc = AtomicTransactionComposer()
    atc.add_transaction(
        twsig(
            transaction.PaymentTxn(job.client.address, sp, escrow.address, st.price + 2 * MBR),
            job.client,
        )
    )
    job.app.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    atc.add_transaction(twsig(rekey, escrow))  # the rekey follows the call (checked before it)
    execute(market.algod, atc)


def test_fail_rekey_to_app(market: Market) -> None:
    """The escrow must be rekeyed to the Job, not to an attacker (or anyone else)."""
    job = market.awarded_job()
    escrow = market.empty_account()
    (attacker,) = market.accounts(1)
    rekey = transaction.PaymentTxn(
        escrow.address, suggested(market.algod), escrow.address, 0, rekey_to=attacker.address
    )
    with fails("rekey_to_app"):
        _fund_raw(market, job, escrow, rekey)


def test_fail_rekey_close_to_zero(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.empty_account()
    (attacker,) = market.accounts(1)
    rekey = transaction.PaymentTxn(
        escrow.address,
        suggested(market.algod),
        escrow.address,
        0,
        close_remainder_to=attacker.address,
        rekey_to=job.app.address,
    )
    with fails("rekey_close_to_zero"):
        _fund_raw(market, job, escrow, rekey)


def test_fail_escrow_balance(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    with fails("escrow_balance"):
        job.app.fund(job.client, market.empty_account(), amount=job.app.state().price)


def test_fail_escrow_fresh(market: Market) -> None:
    """The client's own account cannot be the escrow (its other holdings are not escrow)."""
    job = market.awarded_job()
    assert job.app is not None
    rekey = transaction.PaymentTxn(
        job.client.address, suggested(market.algod), job.client.address, 0, rekey_to=job.app.address
    )
    atc = AtomicTransactionComposer()
    job.app.add_call(atc, job.client, "fund", [], accounts=[job.client.address])
    atc.add_transaction(twsig(rekey, job.client))
    with fails("escrow_fresh"):
        execute(market.algod, atc)
    assert job.app.state().status == Status.AWARDED


def test_fail_escrow_cannot_be_moved_by_old_key(market: Market) -> None:
    """After funding, the client's key no longer controls the escrow: no attacker (nor the
    client) can drain, rekey or close it."""
    job = market.funded_job()
    escrow = _parts(job)[3]
    (attacker,) = market.accounts(1)
    sp = suggested(market.algod)
    for txn in (
        transaction.PaymentTxn(escrow.address, sp, attacker.address, 1_000),
        transaction.PaymentTxn(escrow.address, sp, escrow.address, 0, rekey_to=attacker.address),
        transaction.PaymentTxn(
            escrow.address, sp, attacker.address, 0, close_remainder_to=attacker.address
        ),
    ):
        atc = AtomicTransactionComposer()
        atc.add_transaction(twsig(txn, escrow))
        with rejected("authorized"):
            execute(market.algod, atc)
    assert market.balance(escrow.address) == job.app.state().price + MBR  # type: ignore[union-attr]


def test_fail_app_account_cannot_be_signed(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    (attacker,) = market.accounts(1)
    sp = suggested(market.algod)
    txn = transaction.PaymentTxn(
        job.app.address, sp, attacker.address, 0, close_remainder_to=attacker.address
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, attacker))
    with rejected(""):
        execute(market.algod, atc)
    assert job.app.balance() > 0


def _deliver_bad(market: Market, job: Job, rule: str, **mint: object) -> None:
    jc, _, provider, _ = _parts(job)
    nft = market.mint(provider, job.cell, **mint)  # type: ignore[arg-type]
    with fails(rule):
        jc.deliver(provider, nft)
    assert jc.state().status == Status.FUNDED


def test_fail_nft_total_one(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_total_one", total=2)


def test_fail_nft_decimals_zero(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_decimals_zero", decimals=1)


def test_fail_nft_url_arc3(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_url_arc3", url="ipfs://QmSomethingElse")


def test_fail_nft_url_ipfs(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_url_ipfs", url="https://example.org/m#arc3")


def test_fail_nft_metadata_hash(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_metadata_hash", mhash=b"")


def test_fail_nft_unit_name_cell(market: Market, shared_funded_job: Job) -> None:
    _deliver_bad(market, shared_funded_job, "nft_unit_name_cell", unit_name="WRONG")


def test_fail_nft_no_clawback(market: Market, shared_funded_job: Job) -> None:
    (c,) = market.accounts(1)
    _deliver_bad(market, shared_funded_job, "nft_no_clawback", clawback=c.address)


def test_fail_map_registered(market: Market, shared_funded_job: Job) -> None:
    """An NFT the provider did not mint passes only as the cell's registered (bought) map:
    someone else's unregistered token with the right shape and unit name is refused by the
    Template's registry check, called from the Job."""
    job = shared_funded_job
    jc, _, provider, _ = _parts(job)
    (other,) = market.accounts(1)
    nft = market.mint(other, job.cell)
    # give the provider the NFT so only the origin rule can object
    optin = transaction.AssetTransferTxn(
        provider.address, suggested(market.algod), provider.address, 0, nft
    )
    xfer = transaction.AssetTransferTxn(
        other.address, suggested(market.algod), provider.address, 1, nft
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(optin, provider))
    atc.add_transaction(twsig(xfer, other))
    execute(market.algod, atc)
    with fails("map_registered"):
        jc.deliver(provider, nft)
    assert jc.state().nft == 0 and jc.state().status == Status.FUNDED


def test_fail_deliver_before_deadline(market: Market) -> None:
    job = market.funded_job()
    jc, _, provider, _ = _parts(job)
    nft = market.mint(provider, job.cell)
    market.ln.advance_time(EXEC_WINDOW + 5)
    with fails("deliver_before_deadline"):
        jc.deliver(provider, nft)


def test_fail_deliver_status_funded(market: Market) -> None:
    """Until FUNDED the provider cannot deliver (and should not start)."""
    job = market.awarded_job()
    assert job.app is not None and job.provider is not None
    nft = market.mint(job.provider, job.cell)
    with fails("deliver_status_funded"):
        job.app.deliver(job.provider, nft)


def test_fail_deliver_by_provider(market: Market, shared_funded_job: Job) -> None:
    job = shared_funded_job
    jc, client, _, _ = _parts(job)
    nft = market.mint(client, job.cell)
    with fails("deliver_by_provider"):
        jc.deliver(client, nft)


def test_fail_confirm_by_client(market: Market) -> None:
    job = market.delivered_job()
    jc, _, provider, _ = _parts(job)
    (mallory,) = market.accounts(1)
    st = jc.state()
    with fails("confirm_by_client"):  # same references as the client's call, other signer
        jc.call(mallory, "confirm", [5], inner=6, **jc.settle_refs(st, st.client, pioneer=True))
    with fails("confirm_by_client"):
        jc.confirm(provider, 5)


def test_fail_double_confirm_and_claim(market: Market) -> None:
    job = market.delivered_job()
    jc, client, provider, _ = _parts(job)
    jc.confirm(client, 5)
    with fails("confirm_status_delivered"):
        jc.confirm(client, 5)
    market.ln.advance_time(REVIEW + 5)
    with fails("claim_status_delivered"):
        jc.claim(provider)


def test_fail_double_claim(market: Market) -> None:
    job = market.delivered_job()
    jc, _, provider, _ = _parts(job)
    market.ln.advance_time(REVIEW + 5)
    jc.claim(provider)
    with fails("claim_status_delivered"):
        jc.claim(provider)


def test_fail_claim_after_window(market: Market) -> None:
    job = market.delivered_job()
    jc, _, provider, _ = _parts(job)
    with fails("claim_after_window"):
        jc.claim(provider)


def test_fail_confirm_in_window_and_rating(market: Market) -> None:
    job = market.delivered_job()
    jc, client, _, _ = _parts(job)
    with fails("rating_range"):
        jc.confirm(client, 6)
    market.ln.advance_time(REVIEW + 5)
    with fails("confirm_in_window"):
        jc.confirm(client, 5)
    with fails("reject_in_window"):
        jc.reject(client, "too late")


def test_fail_liquidate_after_deadline(market: Market) -> None:
    job = market.funded_job()
    jc, client, _, _ = _parts(job)
    with fails("liquidate_after_deadline"):
        jc.liquidate(client)


def test_fail_liquidate_status(market: Market) -> None:
    job = market.delivered_job()
    jc, client, _, _ = _parts(job)
    market.ln.advance_time(EXEC_WINDOW + 5)
    with fails("liquidate_status"):  # a delivered job is reviewed, not liquidated
        jc.liquidate(client)


def test_fail_job_update_and_delete(market: Market) -> None:
    job = market.delivered_job()
    jc, client, _, _ = _parts(job)
    sp = suggested(market.algod)
    for txn, rule in (
        (
            transaction.ApplicationUpdateTxn(
                client.address, sp, jc.app_id, jc.prog.approval, jc.prog.clear
            ),
            "no_update",
        ),
        (transaction.ApplicationDeleteTxn(client.address, sp, jc.app_id), "delete_by_template"),
    ):
        atc = AtomicTransactionComposer()
        atc.add_transaction(twsig(txn, client))
        with fails(rule):
            execute(market.algod, atc)
    # the Template itself refuses to delete a Job that still holds funds
    with fails("close_when_final"):
        market.tc.close_job(client, job.job_id)


def test_fail_fee_drain_settlement(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """Settlement inner txns carry fee 0: underpaying the outer fee fails, no funds move."""
    job = market.delivered_job()
    jc, client, _, escrow = _parts(job)
    st = jc.state()
    d = deltas(jc.address, escrow.address)
    optin = transaction.AssetTransferTxn(
        client.address, suggested(market.algod), client.address, 0, st.nft
    )
    execute_atc = AtomicTransactionComposer()
    execute_atc.add_transaction(twsig(optin, client))
    execute(market.algod, execute_atc)
    with rejected("fee"):
        jc.call(
            client, "confirm", [5], fee=MIN_FEE, **jc.settle_refs(st, client.address, pioneer=True)
        )
    assert d() == {jc.address: 0, escrow.address: 0}


def test_fail_escrow_plain(market: Market) -> None:
    """An escrow holding an asset opt-in could not be closed at settlement: refused."""
    job = market.awarded_job()
    assert job.app is not None
    escrow = market.accounts(1)[0]
    asset = market.mint(job.client, job.cell)
    optin = transaction.AssetTransferTxn(
        escrow.address, suggested(market.algod), escrow.address, 0, asset
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(optin, escrow))
    execute(market.algod, atc)
    with fails("escrow_plain"):
        job.app.fund(job.client, escrow)
    assert job.app.state().status == Status.AWARDED


def test_fail_fund_before_deadline(market: Market) -> None:
    job = market.awarded_job()
    assert job.app is not None
    market.ln.advance_time(EXEC_WINDOW + 5)
    with fails("fund_before_deadline"):
        job.app.fund(job.client, market.empty_account())
