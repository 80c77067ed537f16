"""Job.confirm: the client settles in the review window (provider paid, NFT to the client)."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute, suggested, twsig
from mob.contracts.clients.job_client import INNER
from mob.contracts.constants import Status, job_box_name
from tests.contracts.conftest import REVIEW, Job, Market
from tests.contracts.helpers import MBR, MIN_FEE, _assert_delivered, _parts, fails, rejected


def test_fail_client_opted_in(market: Market, delivered: Job) -> None:
    """confirm pushes the NFT to the client: without its opt-in the settlement would pay
    the provider and leave the client without the map."""
    jc = delivered.app
    assert jc is not None
    st = jc.state()
    with fails("client_opted_in"):
        jc.call(
            delivered.client,
            "confirm",
            [5],
            inner=INNER["confirm"],
            **jc.settle_refs(st, delivered.client.address, pioneer=True),
        )
    _assert_delivered(delivered)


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
    from mob.contracts.constants import JOB_BOX, box_mbr

    return box_mbr(job_box_name(job.job_id), JOB_BOX.fixed_size + len("QmSpec" + "x" * 40))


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
