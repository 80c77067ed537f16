"""The async throughput benchmark and the node's phase sums it reads from /metrics."""

from __future__ import annotations

import pytest

from mob.localnet.bench_async import async_throughput
from mob.localnet.phases import PHASES, PhaseClock, parse_prometheus


def test_phase_sums_survive_the_prometheus_text() -> None:
    clock = PhaseClock()
    clock.add("evaluate", 0.25)
    clock.add("evaluate", 0.5)
    with clock.timed("decode"):
        pass
    clock.add_txns(7)
    back = parse_prometheus("\n".join(["algod_ledger_round 3", *clock.prometheus()]))
    assert back["evaluate"] == (2, pytest.approx(0.75))
    assert back["decode"][0] == 1 and back["txns"] == (7, 0.0)
    assert set(back) == {*PHASES, "txns"}


@pytest.mark.integration
@pytest.mark.parametrize(("group_size", "groups"), [(1, 60), (16, 6)])
def test_every_presigned_group_reaches_a_block_and_the_phases_add_up(
    group_size: int, groups: int
) -> None:
    run = async_throughput(group_size, groups, in_flight=16, interval_s=0.05, senders=4, seed=3)
    assert run.txns == groups * group_size  # the node counted exactly these in its blocks
    phases = {p.phase: p for p in run.phases}
    assert phases["submit"].count == phases["decode"].count == phases["queue"].count == groups
    # a block's evaluation and index are parts of the block; nothing is counted twice
    assert phases["evaluate"].count >= phases["block"].count >= 1
    assert phases["block"].seconds >= phases["index"].seconds
    assert phases["block"].seconds <= run.wall_s + 1.0
    assert run.blocks >= phases["block"].count  # probe blocks add rounds, not block calls
    assert run.tx_per_s == pytest.approx(run.txns / run.wall_s)
