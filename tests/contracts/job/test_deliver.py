"""Job.deliver: the second call of the delivery group checks the NFT transfer and starts the
review."""

from __future__ import annotations

from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute
from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import Status
from tests.contracts.conftest import EXEC_WINDOW, Job, Market
from tests.contracts.helpers import (
    MIN_FEE,
    _assert_funded_untouched,
    _axfer,
    _delivery,
    _parts,
    fails,
)


def test_fail_nft_asset(market: Market, shared_funded_job: Job) -> None:
    """The transfer that starts the review must move the prepared NFT, not a worthless
    look-alike."""
    job = shared_funded_job
    assert job.provider is not None
    nft, other = market.mint(job.provider, job.cell), market.mint(job.provider, job.cell)
    xfer = _axfer(market, job.provider, job.provider.address, 1, other)
    with fails("nft_asset"):
        _delivery(market, job, xfer=xfer, nft=nft)
    _assert_funded_untouched(job)


def test_fail_deliver_prepared(market: Market, shared_funded_job: Job) -> None:
    """deliver without prepare_delivery (skipping every NFT shape check) is refused; the
    Job is not opted in, so the 'transfer' is the provider's self-transfer."""
    job = shared_funded_job
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    nft = market.mint(provider, job.cell)
    atc = AtomicTransactionComposer()
    xfer = _axfer(market, provider, provider.address, 1, nft)
    jc.add_call(atc, provider, "deliver", [xfer], assets=[nft])
    with fails("deliver_prepared"):
        execute(market.algod, atc)
    _assert_funded_untouched(job)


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


def test_pass_deliver_group(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """The one legitimate shape [pay MBR, prepare_delivery, axfer NFT, deliver]: the provider
    pays exactly the opt-in MBR and 4 fees (prepare's covers its one inner opt-in)."""
    job = market.funded_job()
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    nft = market.mint(provider, job.cell)
    d = deltas(provider.address, jc.address)
    jc.deliver(provider, nft)
    assert d() == {provider.address: -ASSET_OPTIN_MBR - 5 * MIN_FEE, jc.address: ASSET_OPTIN_MBR}
    st = JobClient(market.algod, jc.app_id).state()
    assert (st.status, st.nft, st.held_mbr) == (Status.DELIVERED, nft, ASSET_OPTIN_MBR)
    assert market.asset_amount(jc.address, nft) == 1
    assert market.asset_amount(provider.address, nft) == 0
