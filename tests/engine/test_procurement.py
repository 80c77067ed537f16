"""Algorithm 2 on the in-process market: collect, screen, rank, award, verify, pay/liquidate."""

from __future__ import annotations

import pytest

from mob.engine.datasheet import get_datasheet
from mob.engine.errors import ProcurementError
from mob.engine.local_market import (
    FixedPlanner,
    GreatCirclePlanner,
    LocalBus,
    LocalSettlement,
    PeerQuotes,
    SimClock,
)
from mob.engine.make_or_buy import Bid, MakeOrBuyBidder, Mode, RebidPolicy
from mob.engine.procurement import (
    Artefact,
    Outcome,
    Procurement,
    keep_lowest_per_robot,
    rank,
    verify_artefact,
)
from mob.engine.task import Task, TaskKind, TaskSpec

CELL = "8cf2930f42903ff"


def market(
    robots: dict[str, float], clock: SimClock, rebid: bool = True, step: int = 1_000_000
) -> LocalBus:
    bidders = [
        MakeOrBuyBidder(
            n,
            get_datasheet(n),
            FixedPlanner(d),
            clock,
            rebid_policy=RebidPolicy(min_step_microalgo=step),
        )
        for n, d in robots.items()
    ]
    return LocalBus(bidders, clock, latency_s=0.5, rebid=rebid)


def test_cheapest_wins_and_is_paid() -> None:
    clock = SimClock()
    bus = market({"a200_0001": 60, "j100_0006": 30, "j100_0004": 5}, clock, rebid=False)
    settle = LocalSettlement()
    task = Task(task_id="img", kind=TaskKind.IMAGE, cell=CELL)
    res = Procurement(bus, clock, settle, t_max_s=5).run(task)
    assert res.outcome is Outcome.PAID
    assert [b.robot for b in res.bids] == ["j100_0006", "a200_0001"]  # j100_0004: no camera
    assert res.winner is not None and res.winner.robot == "j100_0006"
    assert [d.robot for d in bus.declines] == ["j100_0004"]
    assert [x[0] for x in settle.log] == ["sign", "execute", "pay", "transfer"]
    assert res.closed_s == pytest.approx(5.0) and res.started_s == 0.0
    assert res.verification is not None and res.verification.passed


def test_descending_auction_lowers_the_price() -> None:
    robots = {"j100_0006": 30.0, "j100_0007": 29.0}  # same datasheet, 1 m apart
    task = Task(task_id="m", kind=TaskKind.MAP)
    clock = SimClock()
    plain = Procurement(market(robots, clock, rebid=False), clock, LocalSettlement(), t_max_s=60)
    first = plain.run(task)
    assert first.winner is not None and first.winner.robot == "j100_0007"
    clock = SimClock()
    bus = market(robots, clock, rebid=True, step=2_000_000)
    res = Procurement(bus, clock, LocalSettlement(), t_max_s=60, poll_s=1).run(task)
    assert res.winner is not None and len(res.bids) == 2
    loser = next(b for b in res.bids if b.robot != res.winner.robot)
    # Undercutting drove the price below every opening bid...
    assert res.winner.price_microalgo < first.winner.price_microalgo
    # ...until the loser could not undercut the winner by one more step above its floor.
    assert res.winner.price_microalgo - 2_000_000 < loser.floor_microalgo
    assert res.winner.price_microalgo >= res.winner.floor_microalgo
    assert res.winner.price_microalgo <= loser.price_microalgo
    assert res.rounds > 3


def test_reserve_and_acceptance_rule() -> None:
    clock = SimClock()
    task = Task(task_id="m", kind=TaskKind.MAP, reserve_microalgo=1000)
    res = Procurement(market({"a200_0001": 30}, clock), clock, LocalSettlement(), t_max_s=3).run(
        task
    )
    assert res.outcome is Outcome.NO_AWARD and res.winner is None and len(res.bids) == 1
    clock = SimClock()
    res = Procurement(
        market({"a200_0001": 30}, clock), clock, LocalSettlement(), t_max_s=3,
        acceptance_rule=lambda bids, t: bids[0].mode is Mode.MAKE,
    ).run(task)  # fmt: skip
    assert res.outcome is Outcome.PAID


def test_failed_delivery_is_liquidated() -> None:
    clock = SimClock()
    settle = LocalSettlement(fail_robots={"a200_0001"})
    res = Procurement(market({"a200_0001": 30}, clock), clock, settle, t_max_s=2).run(
        Task(task_id="m", kind=TaskKind.MAP)
    )
    assert res.outcome is Outcome.LIQUIDATED
    assert settle.log[-1][0] == "liquidate"
    assert res.verification is not None and not res.verification.passed


def test_no_bids_and_deadline_screen() -> None:
    clock = SimClock()
    res = Procurement(market({"j100_0004": 30}, clock), clock, LocalSettlement(), t_max_s=2).run(
        Task(task_id="i", kind=TaskKind.IMAGE)
    )
    assert res.outcome is Outcome.NO_BIDS
    clock = SimClock()
    res = Procurement(market({"a200_0001": 30}, clock), clock, LocalSettlement(), t_max_s=2).run(
        Task(task_id="m", kind=TaskKind.MAP, deadline_s=99.0)  # needs 100 s
    )
    assert res.outcome is Outcome.NO_BIDS
    with pytest.raises(ProcurementError, match="t_max_s"):
        Procurement(market({}, clock), clock, LocalSettlement(), t_max_s=0)


def test_hybrid_through_peer_quotes() -> None:
    clock = SimClock()
    bidders: list[MakeOrBuyBidder] = []
    bus = LocalBus(bidders, clock)
    for n in ("j100_0004", "j100_0006"):
        bidders.append(MakeOrBuyBidder(n, get_datasheet(n), FixedPlanner(10), clock,
                                       quotes=PeerQuotes(bus, n)))  # fmt: skip
    bus.bidders = bidders
    job = Task(
        task_id="j", kind=TaskKind.PROCESS, parts=(Task(task_id="j/img", kind=TaskKind.IMAGE),)
    )
    res = Procurement(bus, clock, LocalSettlement(), t_max_s=3).run(job)
    modes = {b.robot: b.mode for b in res.bids}
    assert modes["j100_0004"] is Mode.HYBRID  # processes, buys the image from j100_0006
    # j100_0006 images itself but buys the (cheaper) processing from j100_0004.
    assert modes["j100_0006"] is Mode.HYBRID
    b6 = next(b for b in res.bids if b.robot == "j100_0006")
    assert [(c.task_id, c.mode) for c in b6.components] == [("j", "buy"), ("j/img", "make")]
    assert b6.components[0].quote is not None
    assert b6.components[0].quote.provider == "j100_0004"


def test_ranking_and_improvement() -> None:
    def bid(robot: str, price: int, risk: float, t: float = 0.0) -> Bid:
        return Bid(task_id="t", robot=robot, price_microalgo=price, floor_microalgo=0,
                   mode=Mode.MAKE, cost_usd=0, dt_s=1, risk=risk, submitted_s=t,
                   deadline_s=None, components=())  # fmt: skip

    bids = [bid("a", 10, 0.5), bid("b", 10, 0.1), bid("c", 5, 0.9), bid("a", 8, 0.5, 1)]
    assert [(b.robot, b.price_microalgo) for b in rank(bids)] == [
        ("c", 5), ("a", 8), ("b", 10), ("a", 10)
    ]  # fmt: skip
    improved = keep_lowest_per_robot(bids, Task(task_id="t", kind=TaskKind.MAP))
    assert sorted((b.robot, b.price_microalgo) for b in improved) == [("a", 8), ("b", 10), ("c", 5)]


def test_verify_artefact_reasons() -> None:
    task = Task(task_id="t", kind=TaskKind.MAP, cell=CELL,
                spec=TaskSpec(resolution_m=0.05, sensors=("2d_lidar",)))  # fmt: skip
    good = Artefact(task_id="t", kind=TaskKind.MAP, cell=CELL, resolution_m=0.05,
                    sensors=("2d_lidar",))  # fmt: skip
    assert verify_artefact(good, task).passed
    bad = good.model_copy(update={"resolution_m": 0.5, "cell": "8cf2930f42901ff", "sensors": ()})
    v = verify_artefact(bad, task)
    assert not v.passed and len(v.reasons) == 3
    assert not verify_artefact(None, task).passed


def test_great_circle_planner() -> None:
    p = GreatCirclePlanner(-89.5, 0.0)
    t = Task(task_id="t", kind=TaskKind.MAP, cell=CELL)
    assert p.task_distance_m(t) < 5  # the robot stands in the cell
    assert 6 < p.exec_distance_m(t) < 12  # coverage of a ~3 m cell
    assert p.exec_distance_m(Task(task_id="t", kind=TaskKind.IMAGE, cell=CELL)) == 0
