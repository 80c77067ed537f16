"""Liveness (issue 12, deliverable 3): every job status has an exit that each party can take
alone, however the other parties block it (they never act, close their accounts, destroy
their assets, never collect). Each test is one row of the liveness table in docs/contracts.md
and ends in a final state with every µAlgo back where it belongs (exact balances, pull
credits included). Blocking moves are raw algosdk transactions."""

from __future__ import annotations

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.template_client import ACCOUNT_MBR
from mob.contracts.constants import JOB_BOX, Status, box_mbr, job_box_name
from tests.contracts.conftest import BID_WINDOW, EXEC_WINDOW, REVIEW, Job, Market
from tests.contracts.helpers import MIN_FEE, fails

MBR = ACCOUNT_MBR
CID_LEN = len("QmSpec" + "x" * 40)


def _job_box_mbr(job_id: int) -> int:
    return box_mbr(job_box_name(job_id), JOB_BOX.fixed_size + CID_LEN)


def _close_account(market: Market, who: Signer) -> None:
    """`who` leaves: closes its account (it holds no asset) to the dispenser."""
    sp = suggested(market.algod)
    txn = transaction.PaymentTxn(
        who.address,
        sp,
        market.ln.dispenser_address,
        0,
        close_remainder_to=market.ln.dispenser_address,
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, who))
    execute(market.algod, atc)
    assert market.balance(who.address) == 0


def _refundable(market: Market, who: str) -> int:
    rep = market.tc.reputation(who)
    return rep.refundable if rep else 0


def _app_mbr(market: Market) -> int:
    """The Job app's creation MBR (pages + schema), credited to the sponsor by close_job."""
    return market.tc.award_mbr() - MBR


# -- OPEN ------------------------------------------------------------------------------------


def test_liveness_open_best_bidder_when_client_never_awards(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """OPEN after the bid deadline, the client never awards and closes its account: after the
    execution deadline anyone (here the best bidder) expires the job; both bidders withdraw
    exactly their collateral; the client's box MBR waits in its reputation box (pull)."""
    job = market.open_job([5_000_000, 4_000_000])
    outbid, best = job.providers
    tc = market.tc
    _close_account(market, job.client)
    d = deltas(outbid.address, best.address, tc.address)
    market.ln.advance_time(BID_WINDOW + 5)
    with fails("expire_unawarded"):  # only the client may decline before the exec deadline
        tc.expire(best, job.job_id)
    market.ln.advance_time(EXEC_WINDOW)
    client_before = _refundable(market, job.client.address)
    tc.expire(best, job.job_id)
    tc.withdraw(best)
    tc.withdraw(outbid)
    box = _job_box_mbr(job.job_id)
    assert d() == {
        outbid.address: 1_000_000 - 2 * MIN_FEE,  # 20 % of 5 Algo; withdraw pays 1 inner
        best.address: 800_000 - 3 * MIN_FEE,  # expire + withdraw (the refused expire: none)
        tc.address: -1_800_000,  # the freed box MBR stays: owed to the client (credited)
    }
    assert _refundable(market, job.client.address) - client_before == box
    assert not tc.job_exists(job.job_id)


# -- AWARDED ---------------------------------------------------------------------------------


def test_liveness_awarded_provider_when_client_never_funds(market: Market) -> None:  # type: ignore[no-untyped-def]
    """AWARDED, the client never funds and closes its account; the provider closed its own
    too. After the execution deadline a stranger liquidates (LAPSED): the collateral - at least
    the minimum balance - reaches the provider's closed account; close_job returns the Job's
    balance and MBR to the sponsor (the client, credited)."""
    # issue 12 finding 4b: a price whose ceil(price x ratio) is below the 0.1 Algo minimum
    # balance (0.08 Algo here) - the collateral is the minimum balance, so its payment to the
    # provider's closed account succeeds (it re-creates the account)
    job = market.awarded_job(prices=[400_000], reserve=4_000_000, min_price=400_000)
    assert job.app is not None and job.provider is not None
    jc, tc = job.app, market.tc
    st = jc.state()
    assert st.collateral == MBR
    _close_account(market, job.client)
    _close_account(market, job.provider)
    (stranger,) = market.accounts(1)
    market.ln.advance_time(EXEC_WINDOW + 5)
    jc.liquidate(stranger)
    assert jc.state().status == Status.LAPSED
    assert market.balance(job.provider.address) == st.collateral  # a fresh account again
    before = _refundable(market, job.client.address)
    tc.close_job(stranger, job.job_id)
    # the Job's remaining balance (its min balance) is closed to the sponsor = the client
    assert market.balance(job.client.address) == MBR
    assert _refundable(market, job.client.address) - before == _app_mbr(market) + _job_box_mbr(
        job.job_id
    )
    assert not tc.job_exists(job.job_id)


# -- FUNDED ----------------------------------------------------------------------------------


def test_liveness_funded_client_when_provider_disappears(market: Market) -> None:  # type: ignore[no-untyped-def]
    """FUNDED, the provider never delivers and closes its account; the client closed its own
    account too (the escrow is rekeyed to the Job, so nothing needs the client's key). A
    stranger liquidates after the deadline: escrow (price + min balance) and collateral reach
    the client's account."""
    job = market.funded_job()
    assert job.app is not None and job.provider is not None and job.escrow is not None
    jc = job.app
    st = jc.state()
    _close_account(market, job.provider)
    _close_account(market, job.client)
    (stranger,) = market.accounts(1)
    market.ln.advance_time(EXEC_WINDOW + 5)
    jc.liquidate(stranger)
    assert jc.state().status == Status.LIQUIDATED
    assert market.balance(job.client.address) == st.price + MBR + st.collateral
    assert market.balance(job.escrow.address) == 0
    market.tc.close_job(stranger, job.job_id)
    assert market.balance(job.client.address) == st.price + MBR + st.collateral + MBR


# -- DELIVERED / SETTLED ---------------------------------------------------------------------


def test_liveness_delivered_client_when_provider_never_claims(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """DELIVERED, the client stays silent and never opts in to the NFT, the provider never
    claims. After the review window anyone settles (`claim`, here a stranger): the provider is
    paid, the client gets its escrow remainder. After the collection window anyone returns the
    uncollected NFT to the provider (`return_nft`, opt-in MBR back), and close_job returns the
    sponsor's MBR - nothing stays locked."""
    job = market.delivered_job()
    jc, provider, client, escrow = job.app, job.provider, job.client, job.escrow
    assert jc is not None and provider is not None and escrow is not None
    st = jc.state()
    (stranger,) = market.accounts(1)
    market.ln.advance_time(REVIEW + 5)
    d = deltas(client.address, provider.address, escrow.address, jc.address)
    jc.claim(stranger)
    assert d() == {
        client.address: MBR,
        provider.address: st.price + st.collateral,
        escrow.address: -(st.price + MBR),
        jc.address: -st.collateral,
    }
    assert jc.state().status == Status.SETTLED
    with fails("return_after_window"):
        jc.return_nft(stranger)
    with fails("delete_when_empty"):
        market.tc.close_job(stranger, job.job_id)
    market.ln.advance_time(REVIEW + 5)
    d = deltas(provider.address, jc.address)
    jc.return_nft(stranger)
    assert d() == {provider.address: MBR, jc.address: -MBR}
    assert market.asset_amount(provider.address, job.nft) == 1
    assert market.asset_amount(jc.address, job.nft) is None
    with fails("return_nft_held"):
        jc.return_nft(stranger)
    before = _refundable(market, client.address)
    d = deltas(client.address)
    market.tc.close_job(stranger, job.job_id)
    assert d() == {client.address: MBR}  # the Job account's min balance, to the sponsor
    assert _refundable(market, client.address) - before == _app_mbr(market) + _job_box_mbr(
        job.job_id
    )


def test_fail_return_status_settled(market: Market) -> None:
    """An NFT under review cannot be taken back: return_nft only after a settlement."""
    job = market.delivered_job()
    assert job.app is not None
    (stranger,) = market.accounts(1)
    market.ln.advance_time(REVIEW + 5)
    with fails("return_status_settled"):
        job.app.return_nft(stranger)
    assert job.app.state().status == Status.DELIVERED


def test_pass_collect_inside_window_beats_return(market: Market) -> None:
    """The client collects within the collection window; afterwards return_nft has nothing."""
    job: Job = market.delivered_job()
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    market.ln.advance_time(REVIEW + 5)
    jc.claim(provider)
    jc.collect_nft(job.client)
    assert market.asset_amount(job.client.address, job.nft) == 1
    market.ln.advance_time(REVIEW + 5)
    with fails("return_nft_held"):
        jc.return_nft(provider)


def test_liveness_delivered_provider_closed_account_low_price(market: Market) -> None:  # type: ignore[no-untyped-def]
    """DELIVERED at a price below the 0.1 Algo minimum balance by a reseller (a bought map, so
    it may opt out of it), which then closes its account. The settlement pays the collateral
    (>= the minimum balance, `bid`) first, so the price and the opt-in MBR reach the re-created
    account: the client's claim after the review window succeeds, nothing stays locked."""
    first = market.delivered_job()
    assert first.app is not None
    first.app.confirm(first.client, 5)  # first.nft: the registered map of the cell
    market.tc.list_nft(first.client, first.nft, first.cell, 0, 1_000_000)
    job = market.funded_job(cell=first.cell, prices=[80_000], reserve=90_000)
    jc, robot, client = job.app, job.provider, job.client
    assert jc is not None and robot is not None
    market.tc.buy(robot, first.nft)
    jc.deliver(robot, first.nft)
    st = jc.state()
    assert st.price == 80_000 and st.collateral == MBR
    sp = suggested(market.algod)
    creator = first.provider
    assert creator is not None
    out = transaction.AssetTransferTxn(
        robot.address, sp, creator.address, 0, first.nft, close_assets_to=creator.address
    )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(out, robot))
    execute(market.algod, atc)
    _close_account(market, robot)
    market.ln.advance_time(REVIEW + 5)
    jc.claim(client)
    assert jc.state().status == Status.SETTLED
    assert market.balance(robot.address) == st.collateral + st.price
    market.ln.advance_time(REVIEW + 5)
    jc.return_nft(client)  # never collected: back to its creator (the reseller opted out)
    assert market.asset_amount(creator.address, first.nft) == 1
    assert market.balance(robot.address) == st.collateral + st.price + MBR  # opt-in MBR
    market.tc.close_job(client, job.job_id)
    assert not market.tc.job_exists(job.job_id)
