"""Scenarios of the allocation experiments: hexagon layout, task files, fleets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mob.engine.task import TaskKind
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.scenarios import (
    HEX_EDGE_M,
    KindWeights,
    Site,
    hex_centres,
    make_task_file,
    mapping_subsets,
    table_4_7_fleet,
)


def test_seven_hexagon_set_is_one_cell_and_its_ring() -> None:
    c = hex_centres(1)
    assert len(c) == 7 and c[0] == (0.0, 0.0)
    # Flat-top neighbours share an edge: centres sqrt(3) x edge apart.
    for p in c[1:]:
        assert math.hypot(*p) == pytest.approx(math.sqrt(3) * HEX_EDGE_M)
    assert len(hex_centres(3)) == 1 + 3 * 3 * 4
    with pytest.raises(AllocationConfigError, match="rings"):
        hex_centres(-1)


def test_hexagon_coverage_and_cell() -> None:
    site = Site()
    hexes = site.hexagons(1)
    h = hexes[0]
    assert len(h.waypoints) == 6
    # Six centroids at a / sqrt(3) from the centre; the open path is 5 a / sqrt(3).
    assert h.exec_distance_m == pytest.approx(5 * HEX_EDGE_M / math.sqrt(3))
    first = h.coverage_from((100.0, 0.0))[0]
    assert first == max(h.waypoints, key=lambda p: p[0])
    assert len({x.cell for x in hexes}) >= 6  # distinct Moon-grid cells under the centres


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8))
def test_task_file_protocol(seed: int, n: int) -> None:
    hexes = Site().hexagons(2)
    tf = make_task_file(0, np.random.default_rng(seed), hexes, n_tasks=n)
    times = [o.arrival_s for o in tf.orders]
    assert len(tf.orders) == n and 0 <= times[0] <= 20
    gaps = np.diff(times)
    assert np.all(gaps >= 20) and np.all(gaps <= 60)
    for o in tf.orders:
        assert o.client in {"client0", "client1", "client2"}
        task = o.task()
        if o.kind == "processing":
            assert o.hexagon is None and task.kind is TaskKind.PROCESS
        else:
            assert o.hexagon in hexes and task.cell == o.hexagon.cell
        if o.kind == "imaging":
            assert [p.kind for p in task.parts] == [TaskKind.PROCESS]
    again = make_task_file(0, np.random.default_rng(seed), hexes, n_tasks=n)
    assert again == tf


def test_fleet_spawns_as_table_4_7() -> None:
    fleet = table_4_7_fleet()
    assert [m.spawn_s for m in fleet] == [0, 0, 20, 40, 60, 80, 80, 80, 80]
    assert len({m.start for m in fleet}) == 9
    with pytest.raises(AllocationConfigError, match="n_robots"):
        table_4_7_fleet(10)


def test_subsets_and_weights() -> None:
    subs = mapping_subsets(0, np.random.default_rng(0), exhaustive=True)
    assert len(subs) == 127 and len(set(subs)) == 127
    rnd = mapping_subsets(20, np.random.default_rng(1))
    assert all(1 <= len(s) <= 7 and len(set(s)) == len(s) for s in rnd)
    with pytest.raises(ValidationError, match="must not all be 0"):
        KindWeights(exploration=0, imaging=0, processing=0)
    tf = make_task_file(1, np.random.default_rng(0), Site().hexagons(1), n_tasks=10,
                        weights=KindWeights(exploration=1, imaging=0, processing=0))  # fmt: skip
    assert {o.kind for o in tf.orders} == {"exploration"}
