"""Job.collect_nft: a client not opted in at the settlement collects its NFT later."""

from __future__ import annotations

from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import fails


def test_fail_collect_status_settled(market: Market, delivered: Job) -> None:
    """The client cannot collect the NFT before paying (while the review runs)."""
    jc = delivered.app
    assert jc is not None
    with fails("collect_status_settled"):
        jc.collect_nft(delivered.client)  # opt-in + collect_nft in one group
    assert market.asset_amount(jc.address, delivered.nft) == 1
    assert market.asset_amount(delivered.client.address, delivered.nft) is None


def test_fail_collect_by_client(market: Market, settled_b: Job) -> None:
    jc, provider = settled_b.app, settled_b.provider
    assert jc is not None and provider is not None
    st = jc.state()
    with fails("collect_by_client"):
        jc.call(provider, "collect_nft", [], inner=2, st=st, accounts=[st.client], assets=[st.nft])


def test_fail_collect_nft_held(market: Market, settled_b: Job) -> None:
    """A confirmed job already released the NFT: a collect has nothing to take."""
    jc = settled_b.app
    assert jc is not None
    with fails("collect_nft_held"):
        jc.collect_nft(settled_b.client)
