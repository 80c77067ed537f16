"""The lead time robots and clients take from a node's recent confirmation times (issue 19)."""

from __future__ import annotations

import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mob.robot_client.chain import latency
from mob.robot_client.chain.latency import LEAD_FACTOR, ConfirmTimes, confirm_times


@given(
    samples=st.lists(st.floats(0, 600, allow_nan=False), max_size=80),
    floor=st.floats(0, 10, allow_nan=False),
)
def test_the_lead_is_the_floor_or_the_scaled_75th_percentile_of_the_last_window(
    samples: list[float], floor: float
) -> None:
    t = ConfirmTimes(window=32)
    for s in samples:
        t.add(s)
    lead = t.lead_s(floor)
    recent = sorted(samples[-32:])
    if not recent:
        assert lead == floor
    else:
        assert lead == max(floor, LEAD_FACTOR * recent[(3 * len(recent)) // 4])
        assert lead >= floor and lead <= max(floor, LEAD_FACTOR * max(recent))


def test_old_samples_no_longer_count_and_trackers_are_per_node(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    t = ConfirmTimes()
    t.add(20.0)
    assert t.lead_s(1.5) == LEAD_FACTOR * 20.0
    later = time.monotonic() + latency.MAX_AGE_S + 1
    monkeypatch.setattr(latency.time, "monotonic", lambda: later)
    assert t.lead_s(1.5) == 1.5  # a load two minutes ago says nothing about now
    a, b = confirm_times("http://node-a:4001"), confirm_times("http://node-b:4001")
    assert a is confirm_times("http://node-a:4001") and a is not b
