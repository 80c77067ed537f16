"""Per-sender token buckets: the burst, the refill, the bounded table of senders."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.robot_client.mesh.ratelimit import SenderLimiter, TokenBucket


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_burst_then_refill_at_the_rate() -> None:
    clock = Clock()
    lim = SenderLimiter(rate_per_s=2.0, burst=5, clock=clock)
    assert sum(lim.allow("A") for _ in range(100)) == 5
    clock.t = 1.0  # two tokens back
    assert sum(lim.allow("A") for _ in range(100)) == 2
    clock.t = 100.0  # refills up to the burst, no further
    assert sum(lim.allow("A") for _ in range(100)) == 5


def test_senders_have_their_own_buckets_and_the_table_is_bounded() -> None:
    clock = Clock()
    lim = SenderLimiter(rate_per_s=0.0, burst=1, max_senders=3, clock=clock)
    assert lim.allow("A") and not lim.allow("A")
    assert lim.allow("B")  # A's flood does not starve B
    for i in range(1000):
        lim.allow(f"S{i}")
    assert len(lim) == 3


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="burst"):
        SenderLimiter(rate_per_s=1.0, burst=0)
    with pytest.raises(ValueError, match="rate_per_s"):
        TokenBucket(-1.0, 1, 0.0)


@settings(max_examples=200, deadline=None)
@given(
    rate=st.floats(min_value=0.0, max_value=1000.0),
    burst=st.integers(min_value=1, max_value=200),
    steps=st.lists(
        st.tuples(st.floats(min_value=0.0, max_value=2.0), st.integers(0, 50)), max_size=60
    ),
)
def test_never_more_than_burst_plus_rate_times_t(
    rate: float, burst: int, steps: list[tuple[float, int]]
) -> None:
    """Over any prefix of the run (from the first message on) at most burst + rate * t pass."""
    clock = Clock()
    lim = SenderLimiter(rate_per_s=rate, burst=burst, clock=clock)
    accepted = 0
    for dt, n in steps:
        clock.t += dt
        accepted += sum(lim.allow("A") for _ in range(n))
        assert accepted <= burst + rate * clock.t + 1e-6
