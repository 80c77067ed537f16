"""Dropped mesh messages: bounded counts by reason class and aggregated log lines."""

from __future__ import annotations

import logging

import pytest

from mob.robot_client.mesh.drops import DropLog, reason_class

LOG = logging.getLogger("test.drops")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize(
    ("reason", "cls"),
    [
        ("nonce: replay of message ab from X", "replay"),
        ("rate: sender X is over its rate limit", "rate"),
        ("body.kind: Input should be 'map'", "body"),
        ("sig: signature does not verify for sender X", "sig"),
        ("ts: 1 is more than 300 s from now", "clock"),
        ("hint: job 9 is not on chain", "hint"),
        ("what ever this is", "other"),
    ],
)
def test_reason_classes_are_few_and_short(reason: str, cls: str) -> None:
    assert reason_class(reason) == cls


def test_a_flood_is_counted_in_bounded_memory_and_logged_in_a_few_lines(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = Clock()
    drops = DropLog(LOG, interval_s=60.0, recent=5, clock=clock)
    with caplog.at_level(logging.WARNING, logger=LOG.name):
        for i in range(10_000):
            clock.t = i * 0.001  # 10 s of flood
            drops.drop(
                f"rate: sender S{i} is over its rate limit"
                if i % 10
                else f"nonce: replay of message {i} from S"
            )
        drops.flush()
    assert drops.total == 10_000
    assert drops.stats() == {"rate": 9000, "replay": 1000}
    assert len(drops.reasons()) == 5 and drops.reasons()[-1].startswith("rate: sender S9999")
    lines = [r.getMessage() for r in caplog.records]
    # the first drop of each class, then one summary
    assert len(lines) == 3, lines
    assert lines[-1].startswith("dropped 10000 messages in the last 10 s: rate 9000, replay 1000")


def test_one_summary_per_interval(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    drops = DropLog(LOG, interval_s=60.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger=LOG.name):
        for i in range(6000):  # 10 minutes at 10 drops/s
            clock.t = i * 0.1
            drops.drop("sig: signature does not verify for sender X")
        drops.flush()
    lines = [r.getMessage() for r in caplog.records]
    summaries = [m for m in lines if not m.startswith("dropped message")]
    # a steady flood: one detail line when it starts, then one summary a minute
    assert len(lines) == len(summaries) + 1 and 9 <= len(summaries) <= 11, lines
    assert sum(int(s.split()[1]) for s in summaries) == 6000


def test_nothing_dropped_logs_nothing(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.DEBUG, logger=LOG.name):
        DropLog(LOG).flush()
    assert caplog.records == []
