"""The fleet's shared job-spec cache: one read per CID for all agents, failures not kept,
memory bounded."""

from __future__ import annotations

import threading
import time

import pytest

from mob.robot_client.robot.auction import SharedSpecs


def test_concurrent_agents_read_a_spec_once() -> None:
    specs = SharedSpecs()
    reads: list[str] = []

    def read() -> bytes:
        reads.append("x")
        time.sleep(0.05)  # slow enough for every agent to miss at once
        return b'{"hold_s": 3}'

    got: list[bytes] = []
    barrier = threading.Barrier(20)

    def agent() -> None:
        barrier.wait()
        got.append(specs.get("bafy-one", read))

    threads = [threading.Thread(target=agent) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(5)
    assert got == [b'{"hold_s": 3}'] * 20 and len(reads) == 1


def test_a_failed_read_is_not_kept_and_memory_is_bounded() -> None:
    specs = SharedSpecs(max_items=3)

    def fail() -> bytes:
        raise TimeoutError("ipfs slow")

    with pytest.raises(TimeoutError):
        specs.get("bafy-a", fail)
    assert specs.get("bafy-a", lambda: b"a") == b"a"  # read again, not the failure
    for cid in ("bafy-b", "bafy-c", "bafy-d"):
        specs.get(cid, lambda c=cid: c.encode())
    assert len(specs._data) == 3 and "bafy-a" not in specs._data  # the oldest went first
    assert specs.get("bafy-d", fail) == b"bafy-d"  # kept: no read
