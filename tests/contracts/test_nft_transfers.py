"""The NFT-transfer rules (`nft_*`) of Job.deliver and Template.list_nft, parametrized by method."""

from __future__ import annotations

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import TransactionWithSigner

from mob.contracts.clients.client_base import Signer, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from tests.contracts.conftest import LONG, Job, Market
from tests.contracts.helpers import _as, _assert_funded_untouched, _axfer, _delivery, _list, fails


@pytest.fixture(scope="module")
def bought_job(market: Market) -> Job:
    """FUNDED job on a settled cell whose provider bought the cell's registered map on the
    market (so `map_bought_by_provider` passes): it holds the map without having minted it,
    so it may close its holding of it - the creator cannot (protocol)."""
    from tests.contracts.conftest import _settled

    settled = _settled(market)
    client, provider = market.accounts(2)
    market.tc.list_nft(settled.client, settled.nft, settled.cell, 0, 1_000_000)
    market.tc.buy(provider, settled.nft)
    job = market.request(client, cell=settled.cell, exec_window=LONG)
    market.tc.bid(provider, job.job_id, 5_000_000)
    market.past_bid_deadline()
    app_id, _ = market.tc.award(client, job.job_id)
    job.app = JobClient(market.algod, app_id)
    job.provider, job.price, job.nft = provider, 5_000_000, settled.nft
    job.escrow = market.empty_account()
    job.app.fund(client, job.escrow)
    return job


NFT_METHODS = ["deliver", "list_nft"]


def _nft_attack(market: Market, request: pytest.FixtureRequest, method: str, variant: str) -> None:
    """The honest delivery / listing group with the NFT transfer replaced by `variant`."""
    m: Signer = request.getfixturevalue("mallory")
    if method == "deliver":
        job: Job = request.getfixturevalue(
            "bought_job" if variant == "close" else "shared_funded_job"
        )
        jc, holder = job.app, job.provider
        assert jc is not None and holder is not None
        # a fresh NFT the provider made; the bought map for the close (its creator could not)
        nft = job.nft if variant == "close" else market.mint(holder, job.cell)
        target, bought = jc.address, variant == "close"
    else:
        job = request.getfixturevalue("prepared_a")
        nft, holder, target, bought = job.nft, job.client, market.tc.address, False
    mid: tuple[TransactionWithSigner, ...] = ()
    caller = holder
    if variant == "receiver":  # the holder keeps the NFT (self-transfer)
        xfer = _axfer(market, holder, holder.address, 1, nft)
    elif variant == "amount":  # nothing moves
        xfer = _axfer(market, holder, target, 0, nft)
    elif variant == "sender":  # the NFT arrives from an accomplice, not from the caller
        mid = (_axfer(market, m, m.address, 0, nft), _axfer(market, holder, m.address, 1, nft))
        xfer = _axfer(market, m, target, 1, nft)
    elif variant == "close":  # the transfer also closes the holder's holding
        xfer = _axfer(market, holder, target, 1, nft, close_assets_to=target)
    else:
        assert variant == "rekey"  # the transfer also hands the holder's account to mallory
        caller = _as(holder, m)
        xfer = twsig(
            transaction.AssetTransferTxn(
                holder.address, suggested(market.algod), target, 1, nft, rekey_to=m.address
            ),
            holder,
        )
    if method == "deliver":
        try:
            _delivery(
                market, job, xfer=xfer, mid=mid, deliver_caller=caller, nft=nft, bought=bought
            )
        finally:
            _assert_funded_untouched(job)
    else:
        try:
            _list(market, caller, xfer, before=mid, prepare=job)
        finally:
            assert market.tc.listing(nft) is None  # the whole group refused
            assert market.asset_amount(holder.address, nft) == 1


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_receiver(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_receiver"):
        _nft_attack(market, request, method, "receiver")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_amount(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_amount"):
        _nft_attack(market, request, method, "amount")


# list_nft: an accomplice's transfer is impossible there - prepare_listing checks that the
# caller holds the (total 1) NFT and list_nft must follow it at +2 (`list_in_group`)
@pytest.mark.parametrize("method", ["deliver"])
def test_fail_nft_sender(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_sender"):
        _nft_attack(market, request, method, "sender")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_close_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("nft_close_to_zero"):
        _nft_attack(market, request, method, "close")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_rekey_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("nft_rekey_to_zero"):
        _nft_attack(market, request, method, "rekey")
