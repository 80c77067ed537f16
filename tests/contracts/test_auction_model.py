"""Property test: random bids, withdrawals and time steps on the chain agree with a pure-Python
reference model of the descending-price auction (best bid, refunds, every balance, fees)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mob.contracts.clients.template_client import collateral_for, min_step
from mob.contracts.constants import REP_BOX, box_mbr
from mob.contracts.errors import RuleViolation
from tests.contracts.conftest import BID_WINDOW, PARAMS, Market

FEE = 1_000
RESERVE = 1_000_000
MIN_PRICE = 650_000
REP_MBR = box_mbr(REP_BOX.prefix + bytes(32), REP_BOX.fixed_size)


@dataclass
class AuctionModel:
    """The auction as the thesis describes it: lower bids replace higher ones by at least
    max(floor, bps x best), never below the job's min price; collateral
    max(ceil(price x ratio), min balance); outbid collateral refundable."""

    reserve: int
    min_price: int = 1
    open: bool = True
    best: tuple[int, int, int] | None = None  # (bidder, price, collateral)
    refundable: dict[int, int] = field(default_factory=dict)
    has_rep: set[int] = field(default_factory=set)
    balance: dict[int, int] = field(default_factory=dict)  # delta per bidder
    template: int = 0  # delta of the Template account

    def bid(self, who: int, price: int) -> str | None:
        if not self.open:
            return "bid_before_deadline"
        if price < self.min_price:
            return "bid_min_price"
        if price > self.reserve:
            return "bid_within_reserve"
        if self.best is not None:
            best = self.best[1]
            if not (
                best > price and best - price >= min_step(best, PARAMS.step_bps, PARAMS.step_floor)
            ):
                return "bid_step"
        coll = collateral_for(price, PARAMS.collateral_bps)
        mbr = 0 if who in self.has_rep else REP_MBR
        self.has_rep.add(who)
        if self.best is not None:
            prev, _, prev_coll = self.best
            self.refundable[prev] = self.refundable.get(prev, 0) + prev_coll
        self.best = (who, price, coll)
        self.balance[who] = self.balance.get(who, 0) - coll - mbr - 2 * FEE
        self.template += coll + mbr
        return None

    def withdraw(self, who: int) -> str | None:
        if who not in self.has_rep:
            return "rep_exists"
        amount = self.refundable.get(who, 0)
        if amount == 0:
            return "refund_positive"
        self.refundable[who] = 0
        self.balance[who] = self.balance.get(who, 0) + amount - 2 * FEE
        self.template -= amount
        return None


ops = st.lists(
    st.one_of(
        st.tuples(st.just("bid"), st.integers(0, 2), st.integers(600_000, 1_050_000)),
        st.tuples(st.just("withdraw"), st.integers(0, 2), st.just(0)),
        st.tuples(st.just("close"), st.just(0), st.just(0)),
    ),
    min_size=1,
    max_size=7,
)


@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)
@given(steps=ops)
def test_chain_matches_reference_model(market: Market, steps: list[tuple[str, int, int]]) -> None:
    run_against_model(market, steps)


@pytest.mark.slow
@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(steps=ops)
def test_chain_matches_reference_model_long(
    market: Market, steps: list[tuple[str, int, int]]
) -> None:
    run_against_model(market, steps)


def run_against_model(market: Market, steps: list[tuple[str, int, int]]) -> None:
    people = market.accounts(4)
    client, bidders = people[0], people[1:]
    job = market.request(client, reserve=RESERVE, min_price=MIN_PRICE)
    tc = market.tc
    model = AuctionModel(reserve=RESERVE, min_price=MIN_PRICE)
    addrs = [b.address for b in bidders]
    start = market.balances(*addrs, tc.address)
    for op, who, price in steps:
        if op == "close":  # time step past the bid deadline: the auction closes
            if model.open:
                market.ln.advance_time(BID_WINDOW + 5)
                model.open = False
            continue
        expected = model.bid(who, price) if op == "bid" else model.withdraw(who)
        try:
            if op == "bid":
                tc.bid(bidders[who], job.job_id, price)
            else:
                tc.withdraw(bidders[who])
            got = None
        except RuleViolation as exc:
            got = exc.rule
        assert got == expected, (op, who, price)
    info = tc.job(job.job_id)
    if model.best is None:
        assert info.best_bidder is None and info.bid_count == 0
    else:
        assert (info.best_bidder, info.best_price, info.best_collateral) == (
            addrs[model.best[0]],
            model.best[1],
            model.best[2],
        )
    for i, a in enumerate(addrs):
        rep = tc.reputation(a)
        assert (rep.refundable if rep else 0) == model.refundable.get(i, 0)
        assert market.balance(a) - start[a] == model.balance.get(i, 0)
    assert market.balance(tc.address) - start[tc.address] == model.template
