"""Job.claim: anyone settles after a silent review window."""

from __future__ import annotations

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.job_client import INNER
from tests.contracts.conftest import REVIEW, Job, Market
from tests.contracts.helpers import MBR, MIN_FEE, _assert_delivered, _parts, fails


def test_fail_claim_after_window_anyone(market: Market, delivered: Job, mallory: Signer) -> None:
    """Anyone may settle a silent client's job (a provider that never claims must not lock
    the escrow, issue 12), but never inside the review window: the client, the provider or
    a stranger all get `claim_after_window`."""
    jc = delivered.app
    assert jc is not None and delivered.provider is not None
    with fails("claim_after_window"):
        jc.claim(delivered.client)
    with fails("claim_after_window"):
        jc.claim(delivered.provider)
    st = jc.state()
    refs = jc.settle_refs(st, mallory.address, pioneer=True)
    refs["accounts"] = [st.client, st.provider]  # a stranger's call: 8 references at most
    with fails("claim_after_window"):
        jc.call(mallory, "claim", [], inner=INNER["claim"], **refs)
    _assert_delivered(delivered)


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
