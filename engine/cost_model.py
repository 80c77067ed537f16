"""The robot's cost function (thesis eq. 4.1-4.5, Table 4.4) and its pricing rule.

v1 (CASE'24, eq. 4.4):  C = E * F_E * LU * P_u,                   E = dD * E_d
v2 (eq. 4.5):           C = (E * F_E + dt * F_T) * LU * P_u + fees, E = dD * E_d + E_stat
with dD = D_task + D_exec, dt = dD / V + t_task and L = lifetime_days * 86 400 s.

LU is selectable: ``plus-one`` (dt / L + 1, as v1 prints it) or ``fraction`` (dt / L, as
Table 4.4 prints it). With ``fraction`` a 100 s task on a 95-day robot scales cost by ~1e-5,
so fees dominate; ``plus-one`` is the default and every result records which form it used.

E_stat is the stationary energy of imaging / processing / relaying: power (W, datasheet) x
t_task (s). v1 predates stationary tasks and leaves it out (its dt still holds t_task).

Fees = the chain's minimum fee x the transactions the job needs, converted from µAlgo to $ by
the configured rate. Price = cost x (1 + margin) in µAlgo, rounded up.

P_u comes from the datasheet or from a Gaussian model: the relative extra path a robot drives
because of localisation error and detours is eps ~ N(mu, sigma^2); the robot budgets for the
`confidence` quantile, P_u = max(1, 1 + mu + z * sigma). The defaults (mu 0.25, sigma 0.15,
95 %) give 1.497, close to the datasheets' 1.5.
"""

from __future__ import annotations

import logging
import math
from statistics import NormalDist
from typing import Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field

from mob.engine.datasheet import Datasheet
from mob.engine.errors import CostModelError
from mob.engine.task import Task, TaskKind

log = logging.getLogger(__name__)

MICROALGO_PER_ALGO = 1_000_000
CostModelName = Literal["v1", "v2"]
LifetimeForm = Literal["plus-one", "fraction"]


class GaussianUncertainty(BaseModel):
    """P_u from a Gaussian model of the relative extra distance driven."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mean: float = Field(default=0.25, ge=0, description="mean relative extra path")
    sigma: float = Field(default=0.15, ge=0, description="sd of the relative extra path")
    confidence: float = Field(default=0.95, gt=0, lt=1, description="budgeted quantile")

    def p_u(self) -> float:
        z = NormalDist().inv_cdf(self.confidence)
        return max(1.0, 1.0 + self.mean + z * self.sigma)


DEFAULT_TXNS: dict[str, int] = {
    # bid app call + collateral payment, accept (app call + escrow rekey), deliver (mint NFT,
    # app call), confirm; imaging/processing deliver no NFT mint; relay: no artefact at all.
    TaskKind.MAP.value: 7,
    TaskKind.IMAGE.value: 6,
    TaskKind.PROCESS.value: 6,
    TaskKind.RELAY.value: 5,
}


class FeeModel(BaseModel):
    """Operational fees (Delta $): minimum transaction fee x transactions per job."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_fee_microalgo: int = Field(default=1000, ge=0, description="chain minimum fee, µAlgo")
    txns_per_job: dict[str, int] = Field(default_factory=lambda: dict(DEFAULT_TXNS))

    def n_txns(self, kind: TaskKind) -> int:
        try:
            return self.txns_per_job[kind.value]
        except KeyError:
            raise CostModelError(
                f"txns_per_job has no entry for task kind {kind.value!r}"
            ) from None


class PricingPolicy(BaseModel):
    """PRICE(C): margin and the $ -> µAlgo exchange rate."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    margin: float = Field(default=0.2, ge=0, description="profit margin on top of cost")
    usd_per_algo: float = Field(default=0.2, gt=0, description="exchange rate, $ per Algo")

    @property
    def microalgo_per_usd(self) -> float:
        return MICROALGO_PER_ALGO / self.usd_per_algo

    def price_microalgo(self, cost_usd: float) -> int:
        """Cost x (1 + margin) in µAlgo, rounded up (never sell below cost)."""
        if cost_usd < 0 or not math.isfinite(cost_usd):
            raise CostModelError(f"cost_usd must be a finite number >= 0 (got {cost_usd})")
        return math.ceil(cost_usd * (1.0 + self.margin) * self.microalgo_per_usd)

    def microalgo_to_usd(self, microalgo: float) -> float:
        return microalgo / self.microalgo_per_usd


class CostParams(BaseModel):
    """Everything that selects or overrides a term of the cost function."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    model: CostModelName = "v2"
    lifetime_form: LifetimeForm = "plus-one"
    f_e: float | None = Field(default=None, ge=0, description="override F_E, $/Ws")
    f_t: float | None = Field(default=None, ge=0, description="override F_T, $/s")
    p_u: float | None = Field(default=None, ge=1, description="override P_u")
    p_u_model: Literal["datasheet", "gaussian"] = "datasheet"
    gaussian: GaussianUncertainty = GaussianUncertainty()
    stationary_energy: bool = Field(default=True, description="v2: add power x t_task to E")
    fees: FeeModel = FeeModel()
    pricing: PricingPolicy = PricingPolicy()

    def with_min_fee(self, min_fee_microalgo: int) -> CostParams:
        """The same parameters with the chain's current minimum fee (e.g. from algod params)."""
        fees = self.fees.model_copy(update={"min_fee_microalgo": int(min_fee_microalgo)})
        return self.model_copy(update={"fees": FeeModel.model_validate(fees.model_dump())})


class CostEstimate(BaseModel):
    """What any cost function must return: the cost ($) and how long the job takes (s)."""

    model_config = ConfigDict(frozen=True)

    cost_usd: float
    dt_s: float


class CostBreakdown(CostEstimate):
    """Every term of eq. 4.4 / 4.5 for one robot and one task."""

    robot: str
    kind: TaskKind
    model: CostModelName
    lifetime_form: LifetimeForm
    d_task_m: float
    d_exec_m: float
    distance_m: float
    speed_m_s: float
    t_task_s: float
    energy_per_m: float
    stationary_power_w: float
    e_move_ws: float
    e_stationary_ws: float
    energy_ws: float
    lifetime_s: float
    lu: float
    f_e: float
    f_t: float
    p_u: float
    energy_cost_usd: float
    time_cost_usd: float
    n_txns: int
    fees_usd: float
    margin: float
    price_usd: float
    price_microalgo: int


class CostFunction(Protocol):
    """Plug point for a company's own cost function (see docs/grid-and-cost.md)."""

    def estimate(
        self, ds: Datasheet, task: Task, d_task_m: float, d_exec_m: float = 0.0
    ) -> CostEstimate: ...


def stationary_profile(ds: Datasheet, task: Task) -> tuple[float, float]:
    """(power W, t_task s) of the stationary part of a task for this robot."""
    t_override = task.spec.stationary_time_s
    if task.kind is TaskKind.IMAGE:
        return ds.picture_power_w, ds.picture_time_s if t_override is None else t_override
    if task.kind is TaskKind.PROCESS:
        return ds.processing_power_w, ds.processing_time_s if t_override is None else t_override
    if task.kind is TaskKind.RELAY:
        return ds.relay_power_w, 0.0 if t_override is None else t_override
    return 0.0, 0.0 if t_override is None else t_override


def lifetime_usage(dt_s: float, lifetime_s: float, form: LifetimeForm) -> float:
    """LU = dt / L (+ 1 in the v1 form)."""
    frac = dt_s / lifetime_s
    return frac + 1.0 if form == "plus-one" else frac


class CostModel:
    """The thesis cost function with the selectable terms of `CostParams`."""

    def __init__(self, params: CostParams | None = None) -> None:
        self.params = params or CostParams()

    def p_u(self, ds: Datasheet) -> float:
        p = self.params
        if p.p_u is not None:
            return p.p_u
        return p.gaussian.p_u() if p.p_u_model == "gaussian" else ds.p_u

    def fees_usd(self, kind: TaskKind) -> tuple[int, float]:
        """(transactions, $) of the operational fees of a job of this kind (v2 only)."""
        fees = self.params.fees
        n = fees.n_txns(kind)
        return n, self.params.pricing.microalgo_to_usd(n * fees.min_fee_microalgo)

    def breakdown(
        self, ds: Datasheet, task: Task, d_task_m: float, d_exec_m: float = 0.0
    ) -> CostBreakdown:
        """Every term of the cost of `task` for the robot of `ds`."""
        for name, val in (("d_task_m", d_task_m), ("d_exec_m", d_exec_m)):
            if not (math.isfinite(val) and val >= 0):
                raise CostModelError(f"{name} must be a finite number >= 0 (got {val})")
        p = self.params
        power, t_task = stationary_profile(ds, task)
        dist = d_task_m + d_exec_m
        dt = dist / ds.speed_m_s + t_task
        e_move = dist * ds.energy_per_m
        use_stat = p.model == "v2" and p.stationary_energy
        e_stat = power * t_task if use_stat else 0.0
        energy = e_move + e_stat
        f_e = ds.f_e if p.f_e is None else p.f_e
        f_t = ds.f_t if p.f_t is None else p.f_t
        p_u = self.p_u(ds)
        lu = lifetime_usage(dt, ds.lifetime_s, p.lifetime_form)
        energy_cost = energy * f_e
        if p.model == "v1":
            time_cost, n_tx, fees = 0.0, 0, 0.0
            cost = energy_cost * lu * p_u
        else:
            time_cost = dt * f_t
            n_tx, fees = self.fees_usd(task.kind)
            cost = (energy_cost + time_cost) * lu * p_u + fees
        price_usd = cost * (1.0 + p.pricing.margin)
        return CostBreakdown(
            cost_usd=cost,
            dt_s=dt,
            robot=ds.name,
            kind=task.kind,
            model=p.model,
            lifetime_form=p.lifetime_form,
            d_task_m=d_task_m,
            d_exec_m=d_exec_m,
            distance_m=dist,
            speed_m_s=ds.speed_m_s,
            t_task_s=t_task,
            energy_per_m=ds.energy_per_m,
            stationary_power_w=power if use_stat else 0.0,
            e_move_ws=e_move,
            e_stationary_ws=e_stat,
            energy_ws=energy,
            lifetime_s=ds.lifetime_s,
            lu=lu,
            f_e=f_e,
            f_t=f_t,
            p_u=p_u,
            energy_cost_usd=energy_cost,
            time_cost_usd=time_cost,
            n_txns=n_tx,
            fees_usd=fees,
            margin=p.pricing.margin,
            price_usd=price_usd,
            price_microalgo=p.pricing.price_microalgo(cost),
        )

    def estimate(
        self, ds: Datasheet, task: Task, d_task_m: float, d_exec_m: float = 0.0
    ) -> CostEstimate:
        return self.breakdown(ds, task, d_task_m, d_exec_m)
