"""OR-Tools routing, the exact optimum and the optimality / scaling studies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation.allocation.errors import AllocationConfigError, SolverError
from mob.simulation.allocation.optimality import (
    OptimalityConfig,
    brute_force,
    exact_optimum,
    mb_allocation,
    ort_allocation,
    random_instance,
    run_optimality,
)
from mob.simulation.allocation.routing import solve_routes
from mob.simulation.allocation.scaling import ScalingConfig, run_scaling


def _line_costs(starts: list[float], tasks: list[float]) -> np.ndarray:
    pts = starts + tasks
    size = len(pts) + 1
    m = np.zeros((size, size), dtype=np.int64)
    for a, pa in enumerate(pts):
        for b in range(len(starts), len(pts)):
            if a != b:
                m[a, b] = int(abs(pa - pts[b]) * 10)
    return m


def test_routing_splits_a_line_between_two_robots() -> None:
    # Robots at 0 and 100, tasks near each: each robot takes its own side, nearest first.
    m = _line_costs([0.0, 100.0], [5.0, 10.0, 95.0, 90.0])
    sol = solve_routes([m], [0, 0], [[0, 1]] * 4)
    assert sol.routes == ((0, 1), (2, 3))
    assert sol.objective == (10 * 10) + (10 * 10)


def test_routing_respects_allowed_vehicles_and_errors() -> None:
    m = _line_costs([0.0, 100.0], [5.0, 10.0])
    sol = solve_routes([m], [0, 0], [[1], [0, 1]])
    # Task 0 may only go to the robot at 100, which then takes task 1 on its way (100->10->5).
    assert sol.routes == ((), (1, 0)) and sol.objective == 900 + 50
    with pytest.raises(SolverError, match="task 0"):
        solve_routes([m], [0, 0], [[], [0]])
    with pytest.raises(AllocationConfigError, match="cost_by_class"):
        solve_routes([m[:3, :3]], [0, 0], [[0], [0]])
    empty = solve_routes([np.zeros((3, 3), dtype=np.int64)], [0, 0], [])
    assert empty.routes == ((), ())


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), n_r=st.integers(1, 3), n_t=st.integers(1, 4))
def test_exact_optimum_matches_brute_force_and_bounds_every_method(
    seed: int, n_r: int, n_t: int
) -> None:
    inst = random_instance(n_r, n_t, np.random.default_rng(seed))
    opt, queues = exact_optimum(inst)
    assert opt == pytest.approx(brute_force(inst), rel=1e-9)
    assert inst.allocation_cost(queues) == pytest.approx(opt, rel=1e-9)
    assert sorted(b for q in queues for b in q) == list(range(n_t))
    mb = inst.allocation_cost(mb_allocation(inst, list(range(n_t)), rebid=False))
    ort = inst.allocation_cost(ort_allocation(inst, "greedy")[0])
    assert mb >= opt - 1e-9 and ort >= opt - 1e-6


def test_optimality_and_scaling_reports() -> None:
    rows = run_optimality(OptimalityConfig(instances=2, n_robots=2, n_tasks=5, guided_ms=50))
    assert len(rows) == 2
    for r in rows:
        assert r.mb_gap_pct >= -1e-9 and r.ort_guided_gap_pct >= -1e-6
    sc = run_scaling(ScalingConfig(sizes=((3, 6), (6, 12)), ort_time_limit_ms=200))
    assert [(r.n_robots, r.n_tasks) for r in sc] == [(3, 6), (6, 12)]
    assert all(r.mb_over_ort > 0.5 and r.mb_ms_per_task > 0 for r in sc)
