"""`CoalescedRuns`: never two withdrawals at once, and no order's credit left behind."""

from __future__ import annotations

import threading
import time

from hypothesis import given, settings
from hypothesis import strategies as st

from mob.robot_client.customer.coalesce import CoalescedRuns


@settings(max_examples=30, deadline=None)
@given(
    orders=st.integers(1, 12),
    work_ms=st.lists(st.integers(0, 4), min_size=1, max_size=12),
)
def test_every_credit_is_withdrawn_and_no_two_withdrawals_overlap(
    orders: int, work_ms: list[int]
) -> None:
    # each order deposits a credit (its job's close), then asks for a withdrawal that takes
    # every credit there is - as the Template's `withdraw` does
    runs = CoalescedRuns()
    lock = threading.Lock()
    credit = 0
    inside = 0
    overlap = 0
    withdrawn = 0
    sent = 0

    def withdraw(turn: int) -> None:
        nonlocal credit, inside, overlap, withdrawn, sent
        with lock:
            inside += 1
            overlap = max(overlap, inside)
            take, credit = credit, 0
            sent += take > 0
        time.sleep(work_ms[turn % len(work_ms)] / 1000)  # the group's confirmation
        with lock:
            withdrawn += take
            inside -= 1

    def order(k: int) -> None:
        nonlocal credit
        time.sleep(work_ms[k % len(work_ms)] / 2000)
        with lock:
            credit += 1
        runs.run(withdraw)

    threads = [threading.Thread(target=order, args=(k,)) for k in range(orders)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert overlap == 1  # never two at once: a second would be refused `refund_positive`
    assert credit == 0 and withdrawn == orders  # every order's credit withdrawn
    assert 1 <= sent <= orders


def test_a_caller_that_finds_a_run_under_way_returns_and_that_run_goes_again() -> None:
    runs = CoalescedRuns()
    started, release = threading.Event(), threading.Event()
    turns: list[int] = []

    def slow(turn: int) -> None:
        turns.append(turn)
        if turn == 0:
            started.set()
            release.wait(5)

    first = threading.Thread(target=runs.run, args=(slow,))
    first.start()
    assert started.wait(5)
    t0 = time.monotonic()
    runs.run(lambda turn: turns.append(100 + turn))  # under way: not run by this caller
    assert time.monotonic() - t0 < 1.0
    release.set()
    first.join(5)
    assert turns == [0, 1]  # the first caller went once more, for the second
