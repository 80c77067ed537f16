"""Job.reject: the client refuses the map in the review window (NFT back, collateral to it)."""

from __future__ import annotations

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import MAX_REASON_LEN, Status
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import (
    MBR,
    MIN_FEE,
    _assert_delivered,
    _bought_and_funded,
    _opt_out,
    _parts,
    fails,
)


def test_fail_reject_by_client(market: Market, delivered: Job, mallory: Signer) -> None:
    """A stranger (or the provider) cannot reject a good delivery: it would cost the
    provider its collateral and reputation and the client its map."""
    jc = delivered.app
    assert jc is not None
    for who in (mallory, delivered.provider):
        assert who is not None
        with fails("reject_by_client"):
            jc.reject(who, "griefing")
    _assert_delivered(delivered)


def test_fail_reason_length(market: Market, delivered: Job) -> None:
    jc = delivered.app
    assert jc is not None
    with fails("reason_length"):
        jc.reject(delivered.client, "x" * (MAX_REASON_LEN + 1))
    _assert_delivered(delivered)


def test_fail_reject_status_delivered(market: Market, shared_funded_job: Job) -> None:
    """The client cannot reject before any delivery to take the provider's collateral."""
    jc = shared_funded_job.app
    assert jc is not None
    with fails("reject_status_delivered"):
        jc.reject(shared_funded_job.client, "nothing delivered yet")
    assert jc.state().status == Status.FUNDED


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


def test_pass_reject_bought_map_after_provider_opted_out(
    market: Market, settled: Job, deltas
) -> None:  # type: ignore[no-untyped-def]
    """A reseller that opts out of the map after delivering cannot block the client's reject:
    the NFT goes back to its creator (the pioneer) instead, the client gets the collateral."""
    job, reseller = _bought_and_funded(market, settled)
    jc = job.app
    assert jc is not None and settled.provider is not None
    jc.deliver(reseller, settled.nft)
    pioneer = settled.provider.address
    _opt_out(market, reseller, settled.nft, pioneer)  # holds 0 now: closing frees its MBR
    assert market.asset_amount(reseller.address, settled.nft) is None
    st = jc.state()
    held_by_pioneer = market.asset_amount(pioneer, settled.nft) or 0
    assert st.escrow is not None
    escrow = market.balance(st.escrow)  # the price + its minimum balance, closed back
    d = deltas(job.client.address, reseller.address, jc.address)
    res = jc.reject(job.client, "wrong resolution")
    assert d() == {
        job.client.address: st.collateral + escrow - MIN_FEE * 6,  # call + 5 inner
        reseller.address: ASSET_OPTIN_MBR,  # its opt-in MBR back; no NFT, no collateral
        jc.address: -(st.collateral + ASSET_OPTIN_MBR),
    }
    assert market.asset_amount(pioneer, settled.nft) == held_by_pioneer + 1
    assert jc.state().status == Status.REJECTED
    first = res.inner_txns[0]
    assert first["type"] == "axfer" and first["arcv"] == pioneer and first["aclose"] == pioneer
