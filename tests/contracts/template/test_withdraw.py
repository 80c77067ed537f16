"""Template.withdraw: a credited refund paid to its account; also the guard of every method
(`fee_bound`, `call_rekey_to_zero`, inner fees never paid by the app), shown on withdraw."""

from __future__ import annotations

from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute, suggested
from mob.contracts.constants import rep_box_name
from tests.contracts.conftest import Market
from tests.contracts.helpers import MIN_FEE, fails, rejected


def test_fail_refund_positive(market: Market) -> None:
    job = market.open_job([5_000_000, 4_000_000])
    first = job.providers[0]
    market.tc.withdraw(first)
    with fails("refund_positive"):  # no double withdrawal
        market.tc.withdraw(first)


def test_fail_fee_drain_inner(market: Market, deltas) -> None:  # type: ignore[no-untyped-def]
    """An inner payment never spends the app's Algos on fees: a caller paying only its own
    fee is refused by the protocol and the Template's balance does not move."""
    job = market.open_job([5_000_000, 4_000_000])
    first = job.providers[0]
    d = deltas(market.tc.address, first.address)
    with rejected("fee"):
        market.tc.call(first, "withdraw", [], fee=MIN_FEE, boxes=[rep_box_name(first.address)])
    assert d() == {market.tc.address: 0, first.address: 0}


def test_fail_fee_bound(market: Market) -> None:
    """A mis-built call cannot burn the caller's Algos on a huge fee."""
    (a,) = market.accounts(1)
    with fails("fee_bound"):
        market.tc.call(a, "withdraw", [], fee=17 * MIN_FEE, boxes=[rep_box_name(a.address)])


def test_fail_call_rekey_to_zero(market: Market) -> None:
    """The app call itself may not rekey its sender (e.g. a client tricked into signing)."""

    job = market.open_job([5_000_000, 4_000_000])
    first, attacker = job.providers[0], market.accounts(1)[0]
    sp = suggested(market.algod, inner=1)
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=market.tc.app_id,
        method=market.tc.prog.method("withdraw"),
        sender=first.address,
        sp=sp,
        signer=first.signer,
        method_args=[],
        boxes=[(market.tc.app_id, rep_box_name(first.address))],
        rekey_to=attacker.address,
    )
    with fails("call_rekey_to_zero"):
        execute(market.algod, atc)


def test_fail_rep_exists(market: Market) -> None:
    """An account that never touched the market has nothing to withdraw."""
    (a,) = market.accounts(1)
    with fails("rep_exists"):
        market.tc.withdraw(a)
