"""The re-bid rule of the daemon's auction phase in-process: first bid, one contract step below
the best rival, the job's minimum price, and the stop at a floor."""

from __future__ import annotations

from typing import Any

from mob.contracts.clients.template_client import JobInfo, min_step
from mob.contracts.constants import Status
from mob.robot_client.robot.auction import next_price
from mob.robot_client.robot.record import Decision, JobRecord


def job(**over: Any) -> JobInfo:
    fields: dict[str, Any] = {
        "job_id": 1,
        "client": "C",
        "kind": 0,
        "cell": 0,
        "spec_hash": b"",
        "spec_cid": "",
        "reserve": 1_000_000,
        "min_price": 100_000,
        "bid_deadline": 100,
        "exec_deadline": 200,
        "review_window": 10,
        "step_bps": 100,  # 1 %
        "step_floor": 1_000,
        "collateral_bps": 2_000,
        "best_bidder": None,
        "best_price": 0,
        "best_collateral": 0,
        "best_round": 0,
        "bid_count": 0,
        "status": Status.OPEN,
        "job_app": 0,
        "unit_name": "",
    }
    return JobInfo(**{**fields, **over})


def rec(best: int, floor: int) -> JobRecord:
    return JobRecord(job_id=1, decision=Decision.BID, my_best_microalgo=best, floor_microalgo=floor)


def test_first_bid_is_our_best_capped_by_the_reserve() -> None:
    assert next_price(job(), rec(800_000, 500_000)) == 800_000
    assert next_price(job(), rec(1_500_000, 500_000)) == 1_000_000


def test_rebid_is_one_step_below_the_rival() -> None:
    rival = job(bid_count=1, best_bidder="R", best_price=900_000)
    assert next_price(rival, rec(950_000, 500_000)) == 900_000 - min_step(900_000, 100, 1_000)
    assert next_price(rival, rec(700_000, 500_000)) == 700_000  # already below: our best


def test_stops_at_our_floor() -> None:
    r = rec(950_000, 600_000)
    assert next_price(job(bid_count=1, best_bidder="R", best_price=600_000), r) is None
    assert r.decision is Decision.AT_FLOOR and r.done_bidding


def test_the_jobs_minimum_price() -> None:
    # a first bid below the job's minimum goes in at the minimum
    assert next_price(job(min_price=200_000), rec(150_000, 100_000)) == 200_000
    # a rival at the minimum cannot be undercut
    r = rec(950_000, 50_000)
    at_min = job(bid_count=1, best_bidder="R", best_price=100_500)
    assert next_price(at_min, r) is None and r.decision is Decision.AT_FLOOR


def test_once_bids_its_first_price_and_never_again() -> None:
    # Algorithm 1's single bid: the first price, whatever the rival, and no re-bid after it
    assert next_price(job(), rec(800_000, 500_000), once=True) == 800_000
    assert next_price(job(), rec(1_500_000, 500_000), once=True) == 1_000_000  # the reserve
    rival = job(bid_count=1, best_bidder="R", best_price=900_000)
    assert next_price(rival, rec(700_000, 500_000), once=True) == 700_000
    r = rec(700_000, 500_000)
    r.bids = 1
    assert next_price(rival, r, once=True) is None and r.decision is Decision.AT_FLOOR


def test_once_holds_back_when_a_rival_is_already_lower() -> None:
    rival = job(bid_count=1, best_bidder="R", best_price=900_000)
    step_under = 900_000 - min_step(900_000, 100, 1_000)
    # one contract step under the rival is still a bid; a price above that is not
    assert next_price(rival, rec(step_under, 500_000), once=True) == step_under
    r = rec(step_under + 1, 500_000)
    assert next_price(rival, r, once=True) is None and r.decision is Decision.AT_FLOOR
    # the descending rule would undercut in the same state
    assert next_price(rival, rec(step_under + 1, 500_000)) == step_under


def test_the_single_bids_tie_break_is_small_repeatable_and_parts_robots() -> None:
    from algosdk import account

    from mob.robot_client.robot.auction import TIE_BREAK_MICROALGO, tie_break_microalgo

    addrs = [str(account.generate_account()[1]) for _ in range(20)]  # type: ignore[no-untyped-call]
    ties = [tie_break_microalgo(a, 6) for a in addrs]
    assert all(0 <= t < TIE_BREAK_MICROALGO for t in ties)
    assert ties == [tie_break_microalgo(a, 6) for a in addrs]
    assert len(set(ties)) > 15  # 20 robots with the same price mostly no longer tie
    assert [tie_break_microalgo(a, 7) for a in addrs] != ties  # a new draw per job
