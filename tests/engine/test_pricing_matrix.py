"""Vectorised price matrix == the scalar cost model (exact method bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.engine.cost_model import CostModel, CostParams, PricingPolicy
from mob.engine.datasheet import load_datasheets
from mob.engine.errors import PricingError
from mob.engine.make_or_buy import check_capability
from mob.engine.pricing_matrix import NO_BID, TaskArrays, distance_matrix, price_matrix
from mob.engine.task import Task, TaskKind, TaskSpec

SHEETS = list(load_datasheets().values())  # 13 robots: Tables 4.7 and 6.4


def make_tasks(rng: np.random.Generator, n: int, specs: bool = True) -> list[Task]:
    kinds = list(TaskKind)
    out = []
    for j in range(n):
        t = float(rng.uniform(0, 200)) if rng.random() < 0.3 else None
        sensors: tuple[str, ...] = ("rgbd_camera",) if specs and rng.random() < 0.1 else ()
        out.append(Task(task_id=f"t{j}", kind=kinds[int(rng.integers(4))],
                        spec=TaskSpec(stationary_time_s=t, sensors=sensors)))  # fmt: skip
    return out


def scalar(params: CostParams, tasks: list[Task], d: np.ndarray, x: np.ndarray, busy: list[bool]):
    cm = CostModel(params)
    cost = np.empty(d.shape)
    price = np.empty(d.shape, dtype=np.int64)
    for i, ds in enumerate(SHEETS):
        for j, t in enumerate(tasks):
            if check_capability(ds, t, busy=busy[i]) is not None:
                cost[i, j], price[i, j] = np.inf, NO_BID
                continue
            b = cm.breakdown(ds, t, float(d[i, j]), float(x[j]))
            cost[i, j], price[i, j] = b.cost_usd, b.price_microalgo
    return cost, price


PARAMS = [
    CostParams(),
    CostParams(model="v1"),
    CostParams(lifetime_form="fraction", f_t=0.01),
    CostParams(
        p_u_model="gaussian", f_e=0.001, pricing=PricingPolicy(margin=0.05, usd_per_algo=0.31)
    ),
    CostParams(stationary_energy=False),
]


@pytest.mark.parametrize("params", PARAMS)
def test_exact_equals_scalar_bit_for_bit(params: CostParams) -> None:
    rng = np.random.default_rng(7)
    tasks = make_tasks(rng, 120)
    x = np.where(rng.random(120) < 0.5, rng.uniform(0, 15, 120), 0.0)
    d = rng.uniform(0, 800, (len(SHEETS), 120))
    busy = [i == 3 for i in range(len(SHEETS))]
    want_c, want_p = scalar(params, tasks, d, x, busy)
    ta = TaskArrays.from_tasks(tasks, x)
    pm = price_matrix(SHEETS, ta, d, params, busy=busy)
    assert pm.cost_usd is not None
    assert np.array_equal(pm.cost_usd, want_c)
    assert np.array_equal(pm.price_microalgo, want_p)
    assert (pm.price_microalgo[3] == NO_BID).all()
    # Sorted input takes the per-run path: same numbers, permuted.
    ts, perm = ta.sorted()
    pm_s = price_matrix(SHEETS, ts, d[:, perm], params, busy=busy)
    assert np.array_equal(pm_s.price_microalgo, want_p[:, perm])
    # The fast method: same within rounding, sorted or not.
    for tt, dd, wp, wc in (
        (ta, d, want_p, want_c),
        (ts, d[:, perm], want_p[:, perm], want_c[:, perm]),
    ):
        fast = price_matrix(SHEETS, tt, dd, params, busy=busy, method="fast")
        assert fast.cost_usd is not None
        ok = wp >= 0
        assert np.array_equal(fast.price_microalgo < 0, ~ok)
        assert np.allclose(fast.cost_usd[ok], wc[ok], rtol=1e-12, atol=0)
        assert np.abs(fast.price_microalgo - wp).max() <= 1
        only = price_matrix(SHEETS, tt, dd, params, busy=busy, method="fast", with_cost=False)
        assert only.cost_usd is None
        assert np.abs(only.price_microalgo - wp).max() <= 1


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_random_matrices_match(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    tasks = make_tasks(rng, n, specs=False)
    x = rng.uniform(0, 20, n)
    d = rng.uniform(0, 3000, (len(SHEETS), n))
    busy = [False] * len(SHEETS)
    want_c, want_p = scalar(CostParams(), tasks, d, x, busy)
    pm = price_matrix(SHEETS, TaskArrays.from_tasks(tasks, x), d)
    assert np.array_equal(pm.price_microalgo, want_p)
    assert np.array_equal(pm.cost_usd, want_c)  # type: ignore[arg-type]


def test_best_and_distance_matrix() -> None:
    robots = np.array([[0.0, 0.0], [100.0, 0.0]])
    tasks_xy = np.array([[10.0, 0.0], [90.0, 0.0], [50.0, 30.0]])
    d = distance_matrix(robots, tasks_xy)
    assert d[0, 2] == pytest.approx(np.hypot(50, 30))
    sheets = [SHEETS[0], SHEETS[0]]
    tasks = [Task(task_id=f"t{j}", kind=TaskKind.MAP) for j in range(3)]
    pm = price_matrix(sheets, TaskArrays.from_tasks(tasks), d)
    idx, price = pm.best()
    assert idx.tolist()[:2] == [0, 1]
    assert price[0] == pm.price_microalgo[0, 0]
    img = [Task(task_id="i", kind=TaskKind.IMAGE)]
    pm2 = price_matrix([SHEETS[3]], TaskArrays.from_tasks(img), np.zeros((1, 1)))  # j100_0004
    assert pm2.best()[0].tolist() == [-1] and pm2.best()[1].tolist() == [NO_BID]


def test_out_buffers_and_errors() -> None:
    tasks = [Task(task_id="a", kind=TaskKind.MAP), Task(task_id="b", kind=TaskKind.PROCESS)]
    ta = TaskArrays.from_tasks(tasks)
    d = np.ones((2, 2))
    out = (np.empty((2, 2)), np.empty((2, 2), dtype=np.int64))
    pm = price_matrix(SHEETS[:2], ta, d, out=out)
    assert pm.price_microalgo is out[1]
    with pytest.raises(PricingError, match="d_task_m"):
        price_matrix(SHEETS[:2], ta, np.ones((3, 2)))
    with pytest.raises(PricingError, match="d_task_m"):
        price_matrix(SHEETS[:2], ta, np.array([[1.0, np.nan], [1.0, 1.0]]))
    with pytest.raises(PricingError, match="method"):
        price_matrix(SHEETS[:2], ta, d, method="magic")
    with pytest.raises(PricingError, match="d_exec_m"):
        TaskArrays.from_tasks(tasks, [1.0])
    with pytest.raises(PricingError, match="busy"):
        price_matrix(SHEETS[:2], ta, d, busy=[True])
