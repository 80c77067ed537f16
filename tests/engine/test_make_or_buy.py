"""Algorithm 1: capability, make / buy / hybrid, no-bid reasons, re-bid policy, plug-ins."""

from __future__ import annotations

import math

import pytest

from mob.engine.cost_model import CostEstimate, CostModel, PricingPolicy
from mob.engine.datasheet import Datasheet, get_datasheet
from mob.engine.local_market import FixedPlanner, ListRegistry, SimClock
from mob.engine.make_or_buy import (
    Bid,
    DeclineReason,
    MakeOrBuyBidder,
    Mode,
    NoBid,
    Quote,
    RebidPolicy,
)
from mob.engine.task import Task, TaskKind, TaskSpec

CELL = "8cf2930f42903ff"
RATE = 5e6  # µAlgo per $ at the default 0.2 $/Algo


class StaticQuotes:
    """Peers that quote only the sub-job `for_task`."""

    def __init__(self, for_task: str, *quotes: Quote) -> None:
        self.for_task, self.q = for_task, quotes
        self.asked: list[str] = []

    def quotes(self, task: Task, deadline_s: float | None) -> list[Quote]:
        self.asked.append(task.task_id)
        if task.task_id != self.for_task:
            return []
        return [q.model_copy(update={"task_id": task.task_id}) for q in self.q]


class Sink:
    def __init__(self) -> None:
        self.bids: list[Bid] = []

    def submit_bid(self, bid: Bid) -> None:
        self.bids.append(bid)


def bidder(name: str, d: float = 30.0, **kw: object) -> MakeOrBuyBidder:
    return MakeOrBuyBidder(name, get_datasheet(name), FixedPlanner(d), SimClock(), **kw)  # type: ignore[arg-type]


def test_make_bid_prices_the_cost() -> None:
    sink = Sink()
    b = bidder("a200_0001", bid_sink=sink)
    task = Task(task_id="t", kind=TaskKind.MAP, cell=CELL)
    bid = b.make_or_buy_bid(task)
    assert isinstance(bid, Bid)
    cost = CostModel().breakdown(get_datasheet("a200_0001"), task, 30.0).cost_usd
    assert bid.mode is Mode.MAKE and bid.cost_usd == cost
    assert bid.price_microalgo == math.ceil(cost * 1.2 * RATE)
    assert bid.floor_microalgo == math.ceil(cost * RATE)  # floor = cost, no margin
    assert sink.bids == [bid]


def test_capability_and_busy() -> None:
    img = Task(task_id="t", kind=TaskKind.IMAGE, cell=CELL)
    nb = bidder("j100_0004").make_or_buy_bid(img)
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.NO_CAMERA
    b = bidder("a200_0001")
    b.busy = True
    nb = b.make_or_buy_bid(img)
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.BUSY
    b.busy, b.active = False, False
    assert b.make_or_buy_bid(img).reason is DeclineReason.NOT_ACTIVE  # type: ignore[union-attr]
    spec = TaskSpec(sensors=("rgbd_camera",))
    nb = bidder("a200_0001").make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP, spec=spec))
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.MISSING_SENSOR
    assert isinstance(
        bidder("husky_ro").make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP, spec=spec)), Bid
    )
    coarse = TaskSpec(resolution_m=0.01)
    nb = bidder("a200_0001").make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP, spec=coarse))
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.RESOLUTION


def test_buy_existing_map_from_registry() -> None:
    reg = ListRegistry()
    reg.add(CELL, TaskKind.MAP, Quote(task_id="-", provider="pioneer-A", price_microalgo=1000,
                                      source="pioneer", asset_id=1234))  # fmt: skip
    bid = bidder("a200_0001", registry=reg).make_or_buy_bid(
        Task(task_id="t", kind=TaskKind.MAP, cell=CELL)
    )
    assert isinstance(bid, Bid) and bid.mode is Mode.BUY
    assert bid.components[0].quote is not None and bid.components[0].quote.asset_id == 1234
    # Resale price 1000 µAlgo = 0.0002 $, priced with the 20 % margin: ceil(0.0002 x 1.2 x 5e6)
    assert bid.price_microalgo == 1200
    # A robot without a camera can still sell an existing image it can buy.
    reg.add(CELL, TaskKind.IMAGE, Quote(task_id="-", provider="r", price_microalgo=5000,
                                        source="resale"))  # fmt: skip
    bid = bidder("j100_0004", registry=reg).make_or_buy_bid(
        Task(task_id="t", kind=TaskKind.IMAGE, cell=CELL)
    )
    assert isinstance(bid, Bid) and bid.mode is Mode.BUY and bid.price_microalgo == 6000


def test_expensive_offer_is_ignored() -> None:
    reg = ListRegistry()
    reg.add(CELL, TaskKind.MAP, Quote(task_id="-", provider="p", price_microalgo=10**12))
    bid = bidder("a200_0001", registry=reg).make_or_buy_bid(
        Task(task_id="t", kind=TaskKind.MAP, cell=CELL)
    )
    assert isinstance(bid, Bid) and bid.mode is Mode.MAKE


def test_hybrid_composite_job() -> None:
    # Processing of an image: j100_0004 processes but has no camera, so it buys the image.
    image = Task(task_id="t/image", kind=TaskKind.IMAGE, cell=CELL)
    job = Task(task_id="t", kind=TaskKind.PROCESS, cell=CELL, parts=(image,))
    quotes = StaticQuotes(
        "t/image", Quote(task_id="-", provider="j100_0006", price_microalgo=50_000, dt_s=45)
    )
    b = bidder("j100_0004", d=10.0, quotes=quotes)
    bid = b.make_or_buy_bid(job)
    assert isinstance(bid, Bid) and bid.mode is Mode.HYBRID
    make, buy = bid.components
    assert make.mode == "make" and buy.mode == "buy" and quotes.asked == ["t", "t/image"]
    c_make = CostModel().breakdown(get_datasheet("j100_0004"), job, 10.0).cost_usd
    assert bid.cost_usd == pytest.approx(c_make + 50_000 / RATE)
    assert bid.dt_s == max(make.dt_s, 45)
    # No quote for the part: C_buy = infinity -> no bid.
    nb = bidder("j100_0004", d=10.0).make_or_buy_bid(job)
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.NO_CAMERA
    assert "t/image" in nb.detail


def test_deadline_and_reserve() -> None:
    late = Task(task_id="t", kind=TaskKind.MAP, deadline_s=50.0)  # a200 needs 100 s for 30 m
    nb = bidder("a200_0001").make_or_buy_bid(late)
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.DEADLINE
    cheap = Task(task_id="t", kind=TaskKind.MAP, reserve_microalgo=1000)
    assert isinstance(bidder("a200_0001").make_or_buy_bid(cheap), Bid)  # client may still accept
    nb = bidder("a200_0001", respect_reserve=True).make_or_buy_bid(cheap)
    assert isinstance(nb, NoBid) and nb.reason is DeclineReason.ABOVE_RESERVE
    # Reserve between floor and price: the bid is capped at the reserve.
    full = bidder("a200_0001").make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP))
    assert isinstance(full, Bid)
    mid = (full.floor_microalgo + full.price_microalgo) // 2
    capped = bidder("a200_0001", respect_reserve=True).make_or_buy_bid(
        Task(task_id="t", kind=TaskKind.MAP, reserve_microalgo=mid)
    )
    assert isinstance(capped, Bid) and capped.price_microalgo == mid


def test_rebid_policy_descends_to_the_floor() -> None:
    b = bidder("a200_0001", rebid_policy=RebidPolicy(min_step_microalgo=10_000))
    bid = b.make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP))
    assert isinstance(bid, Bid)
    assert b.rebid(bid, None) is None  # nobody else
    assert b.rebid(bid, bid.price_microalgo + 1) is None  # already leading
    new = b.rebid(bid, bid.price_microalgo)
    assert isinstance(new, Bid) and new.price_microalgo == bid.price_microalgo - 10_000
    out = b.rebid(bid, bid.floor_microalgo + 5_000)
    assert isinstance(out, NoBid) and out.reason is DeclineReason.AT_FLOOR
    exact = b.rebid(bid, bid.floor_microalgo + 10_000)
    assert isinstance(exact, Bid) and exact.price_microalgo == bid.floor_microalgo


def test_quote_for_peers() -> None:
    q = bidder("j100_0006").quote(Task(task_id="s", kind=TaskKind.IMAGE))
    assert q is not None and q.provider == "j100_0006" and q.price_microalgo > 0
    assert bidder("j100_0004").quote(Task(task_id="s", kind=TaskKind.IMAGE)) is None


class FlatRate:
    """A company's own cost function: 0.5 $/m plus 0.01 $/s, nothing else."""

    def estimate(
        self, ds: Datasheet, task: Task, d_task_m: float, d_exec_m: float = 0.0
    ) -> CostEstimate:
        dt = (d_task_m + d_exec_m) / ds.speed_m_s
        return CostEstimate(cost_usd=0.5 * (d_task_m + d_exec_m) + 0.01 * dt, dt_s=dt)


def test_plug_in_cost_function() -> None:
    b = bidder("a200_0001", cost_fn=FlatRate(), pricing=PricingPolicy(margin=0.0, usd_per_algo=1.0))
    bid = b.make_or_buy_bid(Task(task_id="t", kind=TaskKind.MAP))
    assert isinstance(bid, Bid)
    assert bid.cost_usd == pytest.approx(0.5 * 30 + 0.01 * 100)
    assert bid.price_microalgo == 16_000_000
