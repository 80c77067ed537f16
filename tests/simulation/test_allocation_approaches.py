"""The four approaches on hand-made robot states (flat ground, no noise)."""

from __future__ import annotations

import numpy as np
import pytest

from mob.engine.cost_model import CostModel
from mob.engine.datasheet import get_datasheet
from mob.engine.task import TaskKind
from mob.simulation.allocation.approaches import (
    MarketAllocator,
    PathLengths,
    RandomAllocator,
    RobotView,
    RoutingAllocator,
    approach_names,
    jobs_of,
    make_allocator,
)
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.scenarios import Order, Site

SITE = Site()
HEX = SITE.hexagons(2)


def view(name: str, pos: tuple[float, float], busy: bool = False) -> RobotView:
    return RobotView(name=name, datasheet=get_datasheet(name), spawned=True, pos=pos,
                     plan_start=pos, has_current=busy)  # fmt: skip


def order(kind: str, hex_index: int | None = 0, oid: str = "o1") -> Order:
    h = None if hex_index is None else HEX[hex_index]
    return Order(order_id=oid, kind=kind, client="client0", arrival_s=0.0, hexagon=h)  # type: ignore[arg-type]


@pytest.fixture()
def paths() -> PathLengths:
    return PathLengths(None)


def test_mb_nearest_capable_robot_wins_and_busy_declines(paths: PathLengths) -> None:
    mb = MarketAllocator(CostModel(), paths)
    robots = [view("j100_0003", (2.0, 0.0)), view("j100_0002", (30.0, 0.0))]
    dec = mb.decide(0.0, jobs_of(order("exploration")), robots)
    assert [a.robot for a in dec.assignments] == ["j100_0003"]
    a = dec.assignments[0]
    assert a.not_before_s == pytest.approx(mb.t_max_s) and a.price_usd is not None
    assert a.price_usd >= a.computed_cost_usd  # never sells below cost
    robots = [view("j100_0003", (2.0, 0.0), busy=True), view("j100_0002", (30.0, 0.0))]
    dec = mb.decide(0.0, jobs_of(order("exploration")), robots)
    assert [a.robot for a in dec.assignments] == ["j100_0002"]
    # Nobody idle: the order waits for the next tick.
    dec = mb.decide(0.0, jobs_of(order("exploration")), [view("j100_0003", (0, 0), busy=True)])
    assert not dec.assignments and len(dec.unassigned) == 1


def test_mb_queue_variant_lets_busy_robots_bid_from_their_queue_end(paths: PathLengths) -> None:
    near = view("j100_0003", (2.0, 0.0), busy=True)
    far = view("j100_0002", (30.0, 0.0))
    plain = MarketAllocator(CostModel(), paths).decide(0.0, jobs_of(order("exploration")),
                                                       [near, far])  # fmt: skip
    assert [a.robot for a in plain.assignments] == ["j100_0002"]
    near = view("j100_0003", (2.0, 0.0), busy=True)
    queued = MarketAllocator(CostModel(), paths, queue_bids=True).decide(
        0.0, jobs_of(order("exploration")), [near, view("j100_0002", (30.0, 0.0))]
    )
    a = queued.assignments[0]
    assert a.robot == "j100_0003"
    assert a.planned_d_task_m == pytest.approx(paths(near.plan_start, HEX[0].centre))


def test_mb_imaging_buys_processing_from_a_peer(paths: PathLengths) -> None:
    # j100_0006 images cheaply but processes slowly (120 s); a200_0001 processes in 20 s.
    robots = [view("j100_0006", (1.0, 0.0)), view("a200_0001", (60.0, 0.0))]
    dec = MarketAllocator(CostModel(), paths).decide(0.0, jobs_of(order("imaging")), robots)
    by_job = {a.job.job_id: a for a in dec.assignments}
    assert by_job["o1"].robot == "j100_0006"
    part = by_job["o1/proc"]
    assert part.robot == "a200_0001" and part.mode == "buy" and part.order_winner == "j100_0006"
    # A camera-less robot is never given an image.
    dec = MarketAllocator(CostModel(), paths).decide(
        0.0, jobs_of(order("imaging")), [view("j100_0004", (0, 0)), view("j100_0002", (50, 0))]
    )
    img = next(a for a in dec.assignments if a.job.kind is TaskKind.IMAGE)
    assert img.robot == "j100_0002"


def test_random_refuses_what_it_cannot_do(paths: PathLengths) -> None:
    robots = [view("j100_0004", (0.0, 0.0))]  # no camera
    alloc = RandomAllocator(CostModel(), paths, np.random.default_rng(0))
    dec = alloc.decide(0.0, jobs_of(order("imaging")), robots)
    assert [j.kind for j in dec.unassigned] == [TaskKind.IMAGE]
    assert [a.job.kind for a in dec.assignments] == [TaskKind.PROCESS]
    picks = []
    for seed in (1, 1, 2):
        rs = [view("j100_0002", (0, 0)), view("j100_0003", (5, 5)), view("j100_0005", (9, 0))]
        d = RandomAllocator(CostModel(), paths, np.random.default_rng(seed)).decide(
            0.0, [j for k in range(6) for j in jobs_of(order("exploration", k, f"o{k}"))], rs
        )
        picks.append([a.robot for a in d.assignments])
    assert picks[0] == picks[1] and len(set(picks[0])) > 1


def test_ort_replans_unstarted_jobs_and_places_processing(paths: PathLengths) -> None:
    cost = CostModel()
    mb_cost = RoutingAllocator("market", cost, paths)
    robots = [view("a200_0001", (0.0, 0.0)), view("j100_0004", (40.0, 0.0)),
              view("j100_0006", (8.0, 0.0))]  # fmt: skip
    dec = mb_cost.decide(0.0, jobs_of(order("imaging", 1)), robots)
    assert dec.replace_queues
    kinds = {a.job.kind: a.robot for a in dec.assignments}
    # Processing is separable: the cheapest processor of the fleet gets it (a200_0001).
    assert kinds[TaskKind.PROCESS] == "a200_0001"
    euc = RoutingAllocator("euclidean", cost, paths)
    dec = euc.decide(0.0, jobs_of(order("imaging", 1)), robots)
    kinds = {a.job.kind: a.robot for a in dec.assignments}
    assert kinds[TaskKind.PROCESS] == kinds[TaskKind.IMAGE]  # stays with the data
    # Re-planning: an unstarted job queued on a far robot moves to a closer idle one.
    far = view("j100_0002", (60.0, 0.0))
    near = view("j100_0003", (HEX[3].centre[0], HEX[3].centre[1]))
    first = euc.decide(0.0, jobs_of(order("exploration", 3, "x")), [far])
    far.queue = list(first.assignments)
    again = euc.decide(5.0, [], [far, near])
    assert [a.robot for a in again.assignments] == ["j100_0003"]


def test_factory_and_names(paths: PathLengths) -> None:
    rng = np.random.default_rng(0)
    assert make_allocator("ORT_mb", CostModel(), paths, rng).name == "ORT_mb"
    assert approach_names("MB, Random") == ("MB", "Random")
    with pytest.raises(AllocationConfigError, match="unknown approach 'GA'"):
        approach_names("MB,GA")
    with pytest.raises(AllocationConfigError, match="unknown approach"):
        make_allocator("GA", CostModel(), paths, rng)
