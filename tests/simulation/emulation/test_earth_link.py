"""The Earth link's delay line on pipes: delay, bandwidth, queue limit and blackouts."""

from __future__ import annotations

import os

from mob.simulation.emulation.earth_link import Direction, EarthLink
from mob.simulation.emulation.scenario import EarthLinkSpec


def _pipe_direction() -> tuple[Direction, int]:
    r, w = os.pipe()
    os.set_blocking(r, False)
    return Direction("test", -1, w), r


def _read_all(fd: int) -> bytes:
    try:
        return os.read(fd, 1 << 20)
    except BlockingIOError:
        return b""


def test_frames_wait_the_one_way_delay_plus_their_serialisation() -> None:
    spec = EarthLinkSpec(delay_s=2.5, bandwidth_kbps=8.0)  # 1 byte per ms
    link = EarthLink(spec, [], t0=0.0)
    d, r = _pipe_direction()
    link.accept(d, b"a" * 100, now=1.0)  # 0.1 s on the wire
    link.accept(d, b"b" * 100, now=1.0)  # queued behind the first
    link.deliver(d, now=3.59)
    assert _read_all(r) == b""
    link.deliver(d, now=3.6)
    assert _read_all(r) == b"a" * 100
    link.deliver(d, now=3.69)
    assert _read_all(r) == b""
    link.deliver(d, now=3.7)
    assert _read_all(r) == b"b" * 100
    assert d.counters()["frames_out"] == 2 and d.counters()["bytes_out"] == 200


def test_a_full_queue_drops_the_tail() -> None:
    spec = EarthLinkSpec(delay_s=0.0, bandwidth_kbps=8.0, queue_s=0.5)
    link = EarthLink(spec, [], t0=0.0)
    d, _ = _pipe_direction()
    for _ in range(10):
        link.accept(d, b"x" * 100, now=0.0)  # each 0.1 s: the 7th would wait > 0.5 s
    assert d.dropped_queue == 4 and len(d.queue) == 6


def test_blackouts_drop_what_is_sent_or_would_arrive_in_them() -> None:
    spec = EarthLinkSpec(delay_s=2.5)
    link = EarthLink(spec, [(10.0, 14.0)], t0=100.0)
    d, r = _pipe_direction()
    link.accept(d, b"before", now=105.0)  # arrives at 107.5: fine
    link.accept(d, b"lands-dark", now=108.0)  # arrives at 110.5, inside the blackout
    link.accept(d, b"sent-dark", now=111.0)  # sent inside it
    link.accept(d, b"after", now=114.5)  # arrives at 117
    link.deliver(d, now=120.0)
    assert _read_all(r) == b"beforeafter"
    assert d.dropped_blackout == 2
    assert link.dark(111.0) and not link.dark(114.0) and not link.dark(109.9)


def test_blackouts_ordered_at_run_time_merge_into_the_schedule() -> None:
    link = EarthLink(EarthLinkSpec(), [(10.0, 20.0)], t0=0.0)
    link.add_blackout(15.0, 10.0)
    link.add_blackout(40.0, 1.0)
    assert link.blackouts == [(10.0, 25.0), (40.0, 41.0)]
    assert link.dark(24.0) and not link.dark(30.0) and link.dark(40.5)
