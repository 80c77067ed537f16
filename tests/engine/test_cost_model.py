"""Cost v1 (eq. 4.4) / v2 (eq. 4.5): worked examples for every Table 4.7 robot, properties.

Shared numbers of the worked examples (defaults of CostParams):
  L    = 95 d x 86 400 s/d = 8 208 000 s
  LU   = dt / L + 1                         (plus-one form)
  fees = n_txns x 1000 µAlgo x 0.2 $/Algo / 1e6 µAlgo/Algo
       = 7 x 0.0002 $ = 0.0014 $  (map)      6 x 0.0002 $ = 0.0012 $  (image)
  F_T  = C_T of the datasheet, P_u = 1.5, margin 20 %, 0.2 $/Algo -> 5e6 µAlgo per $
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.engine.cost_model import (
    CostModel,
    CostParams,
    FeeModel,
    GaussianUncertainty,
    PricingPolicy,
)
from mob.engine.datasheet import get_datasheet, table_4_7
from mob.engine.errors import CostModelError
from mob.engine.make_or_buy import DeclineReason, check_capability
from mob.engine.task import Task, TaskKind, TaskSpec

L = 95 * 86_400.0
MAP = Task(task_id="m", kind=TaskKind.MAP)
IMAGE_60 = Task(task_id="i", kind=TaskKind.IMAGE, spec=TaskSpec(stationary_time_s=60))

# 30 m mapping task (D_task = 30 m, D_exec = 0): E = 30 E_d, dt = 30 / V,
# C = (E F_E + dt C_T) LU P_u + 0.0014
MAP_30 = {
    "a200_0001": (30 * 2.4, 30 / 0.3, (72.0 * 0.000211 + 100.0 * 0.21) * (100.0 / L + 1) * 1.5 + 0.0014),
    "j100_0002": (30 * 1.2, 30 / 0.5, (36.0 * 0.0003 + 60.0 * 0.35) * (60.0 / L + 1) * 1.5 + 0.0014),
    "j100_0003": (30 * 0.6, 30 / 0.5, (18.0 * 0.0001 + 60.0 * 0.35) * (60.0 / L + 1) * 1.5 + 0.0014),
    "j100_0004": (30 * 0.1, 30 / 0.1, (3.0 * 0.0001 + 300.0 * 0.07) * (300.0 / L + 1) * 1.5 + 0.0014),
    "j100_0005": (30 * 1.5, 30 / 0.6, (45.0 * 0.0004 + 50.0 * 0.42) * (50.0 / L + 1) * 1.5 + 0.0014),
    "j100_0006": (30 * 0.6, 30 / 0.2, (18.0 * 0.0001 + 150.0 * 0.14) * (150.0 / L + 1) * 1.5 + 0.0014),
}  # fmt: skip
for _n in ("j100_0007", "j100_0008", "j100_0009"):
    MAP_30[_n] = MAP_30["j100_0006"]
# The same numbers evaluated by hand (to 9 significant digits).
MAP_30_COST = {
    "a200_0001": 31.5245720,  # (0.015192 + 21) x 1.0000121832 x 1.5 + 0.0014
    "j100_0002": 31.5178304,  # (0.0108 + 21) x 1.0000073099 x 1.5 + 0.0014
    "j100_0003": 31.5043303,  # (0.0018 + 21) x 1.0000073099 x 1.5 + 0.0014
    "j100_0004": 31.5030013,  # (0.0003 + 21) x 1.0000365497 x 1.5 + 0.0014
    "j100_0005": 31.5285921,  # (0.018 + 21) x 1.0000060916 x 1.5 + 0.0014
    "j100_0006": 31.5046757,  # (0.0018 + 21) x 1.0000182749 x 1.5 + 0.0014
}
for _n in ("j100_0007", "j100_0008", "j100_0009"):
    MAP_30_COST[_n] = MAP_30_COST["j100_0006"]

# 60 s imaging task on the spot (D_task = 0): E = P_pic x 60 s, dt = 60 s,
# C = (E F_E + 60 C_T) LU P_u + 0.0012. j100_0003 / j100_0004 have no camera: no bid.
IMAGE = {
    "a200_0001": (20 * 60, (1200.0 * 0.000211 + 60 * 0.21) * (60 / L + 1) * 1.5 + 0.0012),
    "j100_0002": (50 * 60, (3000.0 * 0.0003 + 60 * 0.35) * (60 / L + 1) * 1.5 + 0.0012),
    "j100_0005": (50 * 60, (3000.0 * 0.0004 + 60 * 0.42) * (60 / L + 1) * 1.5 + 0.0012),
    "j100_0006": (55 * 60, (3300.0 * 0.0001 + 60 * 0.14) * (60 / L + 1) * 1.5 + 0.0012),
}
IMAGE_COST = {
    "a200_0001": 19.2811409,  # (0.2532 + 12.6) x 1.0000073099 x 1.5 + 0.0012
    "j100_0002": 32.8514401,  # (0.9 + 21) x ...
    "j100_0005": 39.6014895,  # (1.2 + 25.2) x ...
    "j100_0006": 13.0962957,  # (0.33 + 8.4) x ...
}


@pytest.mark.parametrize("name", sorted(MAP_30))
def test_worked_map_30_m(name: str) -> None:
    ds = get_datasheet(name)
    e, dt, cost = MAP_30[name]
    b = CostModel().breakdown(ds, MAP, 30.0)
    assert b.energy_ws == pytest.approx(e)
    assert b.dt_s == pytest.approx(dt)
    assert b.lu == pytest.approx(dt / L + 1)
    assert b.fees_usd == pytest.approx(0.0014) and b.n_txns == 7
    assert b.cost_usd == pytest.approx(cost, rel=1e-12)
    assert b.cost_usd == pytest.approx(MAP_30_COST[name], abs=1e-6)
    # Price = cost x 1.2 x 5e6 µAlgo/$, rounded up.
    assert b.price_microalgo == math.ceil(b.cost_usd * 1.2 * 5e6)
    assert check_capability(ds, MAP) is None


@pytest.mark.parametrize("name", [d.name for d in table_4_7()])
def test_worked_imaging_60_s(name: str) -> None:
    ds = get_datasheet(name)
    if name in ("j100_0003", "j100_0004"):
        assert check_capability(ds, IMAGE_60) is DeclineReason.NO_CAMERA
        return
    key = name if name in IMAGE else "j100_0006"
    e, cost = IMAGE[key]
    b = CostModel().breakdown(ds, IMAGE_60, 0.0)
    assert b.t_task_s == 60 and b.dt_s == 60
    assert b.e_stationary_ws == pytest.approx(e) and b.e_move_ws == 0
    assert b.cost_usd == pytest.approx(cost, rel=1e-12)
    assert b.cost_usd == pytest.approx(IMAGE_COST[key], abs=1e-6)
    assert check_capability(ds, IMAGE_60) is None


def test_v1_is_eq_4_4() -> None:
    # C = dD E_d F_E P_u (dD / (V L) + 1) = 30 x 2.4 x 0.000211 x 1.5 x (30 / (0.3 L) + 1)
    b = CostModel(CostParams(model="v1")).breakdown(get_datasheet("a200_0001"), MAP, 30.0)
    assert b.cost_usd == pytest.approx(30 * 2.4 * 0.000211 * 1.5 * (30 / (0.3 * L) + 1))
    assert b.fees_usd == 0 and b.time_cost_usd == 0


def test_fraction_form_makes_fees_dominate() -> None:
    b = CostModel(CostParams(lifetime_form="fraction")).breakdown(
        get_datasheet("a200_0001"), MAP, 30.0
    )
    assert b.lu == pytest.approx(100 / L)  # ~1.2e-5
    assert b.cost_usd == pytest.approx((0.015192 + 21) * 100 / L * 1.5 + 0.0014)
    assert b.fees_usd / b.cost_usd == pytest.approx(0.0014 / (21.015192 * 100 / L * 1.5 + 0.0014))
    assert b.fees_usd / b.cost_usd > 0.78  # fees are most of the cost


def test_defaults_and_overrides() -> None:
    ds = get_datasheet("j100_0002")
    proc = Task.model_validate({"task_id": "p", "kind": "processing"})  # alias
    b = CostModel().breakdown(ds, proc, 0.0)
    assert b.kind is TaskKind.PROCESS and b.t_task_s == 40 and b.e_stationary_ws == 20 * 40
    b2 = CostModel(CostParams(f_e=0.0, f_t=0.0)).breakdown(ds, MAP, 30.0)
    assert b2.cost_usd == pytest.approx(0.0014)  # only the fees remain
    b3 = CostModel(CostParams(fees=FeeModel(min_fee_microalgo=2000))).breakdown(ds, MAP, 1.0)
    assert b3.fees_usd == pytest.approx(7 * 2000 / 1e6 * 0.2)
    b3b = CostModel(CostParams().with_min_fee(2000)).breakdown(ds, MAP, 1.0)
    assert b3b.fees_usd == b3.fees_usd
    with pytest.raises(ValueError, match="min_fee_microalgo"):
        CostParams().with_min_fee(-1)
    relay = Task(task_id="r", kind=TaskKind.RELAY, spec=TaskSpec(stationary_time_s=100))
    b4 = CostModel().breakdown(ds, relay, 0.0)
    assert b4.e_stationary_ws == pytest.approx(0.063 * 100) and b4.n_txns == 5


def test_gaussian_uncertainty() -> None:
    g = GaussianUncertainty()
    assert g.p_u() == pytest.approx(1 + 0.25 + 1.6448536 * 0.15, rel=1e-6)  # ~1.4967
    assert GaussianUncertainty(mean=0, sigma=0, confidence=0.5).p_u() == 1.0
    b = CostModel(CostParams(p_u_model="gaussian")).breakdown(get_datasheet("a200_0001"), MAP, 30)
    assert b.p_u == pytest.approx(g.p_u())


def test_pricing_rounds_up() -> None:
    pol = PricingPolicy(margin=0.0, usd_per_algo=1.0)
    assert pol.price_microalgo(1e-6) == 1
    assert pol.price_microalgo(1.0000001e-6) == 2
    assert pol.price_microalgo(0.0) == 0
    with pytest.raises(CostModelError, match="cost_usd"):
        pol.price_microalgo(-1)


def test_bad_input_names_the_field() -> None:
    with pytest.raises(CostModelError, match="d_task_m"):
        CostModel().breakdown(get_datasheet("a200_0001"), MAP, -1)
    with pytest.raises(CostModelError, match="d_exec_m"):
        CostModel().breakdown(get_datasheet("a200_0001"), MAP, 1, float("nan"))


names = st.sampled_from([d.name for d in table_4_7()])
kinds = st.sampled_from(list(TaskKind))
dist = st.floats(0, 5000, allow_nan=False)
forms = st.sampled_from(["plus-one", "fraction"])


@settings(max_examples=150, deadline=None)
@given(names, kinds, dist, dist, st.floats(0, 600), forms, st.sampled_from(["v1", "v2"]))
def test_cost_monotone_and_non_negative(
    name: str, kind: TaskKind, d: float, extra: float, t: float, form: str, model: str
) -> None:
    ds = get_datasheet(name)
    cm = CostModel(CostParams.model_validate({"model": model, "lifetime_form": form}))
    task = Task(task_id="x", kind=kind, spec=TaskSpec(stationary_time_s=t))
    longer = Task(task_id="x", kind=kind, spec=TaskSpec(stationary_time_s=t + 10))
    b = cm.breakdown(ds, task, d)
    assert b.cost_usd >= 0 and b.price_microalgo >= 0
    assert cm.breakdown(ds, task, d + extra).cost_usd >= b.cost_usd
    assert cm.breakdown(ds, longer, d).cost_usd >= b.cost_usd
    assert b.price_microalgo >= b.cost_usd * 5e6  # margin >= 0, rounded up


@settings(max_examples=100, deadline=None)
@given(names, kinds, dist, st.floats(0, 600), forms)
def test_v1_equals_v2_without_time_rate_and_fees(
    name: str, kind: TaskKind, d: float, t: float, form: str
) -> None:
    ds = get_datasheet(name)
    task = Task(task_id="x", kind=kind, spec=TaskSpec(stationary_time_s=t))
    common = {"lifetime_form": form, "f_t": 0.0, "stationary_energy": False}
    no_fees = FeeModel(min_fee_microalgo=0)
    v1 = CostModel(CostParams.model_validate({**common, "model": "v1"})).breakdown(ds, task, d)
    v2 = CostModel(CostParams.model_validate({**common, "model": "v2", "fees": no_fees}))
    assert v2.breakdown(ds, task, d).cost_usd == v1.cost_usd
    # With fees, v2 exceeds v1 by exactly the fees.
    v2f = CostModel(CostParams.model_validate({**common, "model": "v2"})).breakdown(ds, task, d)
    assert v2f.cost_usd - v2f.fees_usd == pytest.approx(v1.cost_usd, rel=1e-12, abs=1e-15)
