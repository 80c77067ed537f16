"""Force-based connectivity maintenance, the thesis's benchmark (FBA, eq. 6.5, Table 6.5).

Every link is a spring. The force a node at distance d exerts on a relay is

    f(d) = k_a (1/d^2 - 1/TR^2)   if d > OR      (attraction, > 0 toward the node)
    f(d) = k_r (1/OR^2 - 1/d^2)   if d <= OR     (repulsion, <= 0)

with OR the optimal (sufficient-rate) distance and TR the transmission reach of the antennas.
Each relay sums the forces of its mesh neighbours plus those of L and R_o (always added, at the
positions it last heard); the resultant, in metres, is its next navigation goal, refreshed every
control period. Beyond TR the printed attraction changes sign; we take its magnitude, so L and
R_o keep pulling (our reading: a far R_o repelling its relays would make no sense). A relay that
is disconnected from L keeps its last force. R_o itself drives its waypoints regardless.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from mob.simulation import two_ray
from mob.simulation.backpropagation import SCIENCE
from mob.simulation.errors import PlanningError, SimulationError
from mob.simulation.world import LANDER, World

log = logging.getLogger(__name__)


class FBAConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "FBA1"
    k_a: float = Field(default=8000.0, gt=0)
    k_r: float = Field(default=8000.0, gt=0)
    control_period_s: float = Field(default=1.0, gt=0)
    arrive_tol_m: float = Field(default=1.0, gt=0)


# Table 6.5
FBA_SETS: dict[str, FBAConfig] = {
    "FBA1": FBAConfig(name="FBA1", k_a=8000.0, k_r=8000.0),
    "FBA2": FBAConfig(name="FBA2", k_a=16000.0, k_r=8000.0),
    "FBA3": FBAConfig(name="FBA3", k_a=8000.0, k_r=16000.0),
}


def spring_force(
    d: ArrayLike, k_a: float, k_r: float, optimal_m: float, reach_m: float
) -> NDArray[np.float64]:
    """Eq. 6.5 (signed: > 0 attracts, < 0 repels); d is clipped at 1 cm."""
    dd = np.maximum(np.asarray(d, dtype=np.float64), 1e-2)
    attract = k_a * (1.0 / dd**2 - 1.0 / reach_m**2)
    repel = k_r * (1.0 / optimal_m**2 - 1.0 / dd**2)
    return np.where(dd > optimal_m, attract, repel)


class ForceBased:
    """FBA controller for the relays; R_o drives its waypoints without waiting."""

    def __init__(
        self, world: World, waypoints: NDArray[np.float64], cfg: FBAConfig | None = None
    ) -> None:
        self.cfg = cfg or FBA_SETS["FBA1"]
        self.name = self.cfg.name
        self.w = world
        self.waypoints = np.asarray(waypoints, dtype=np.float64)
        self.wp = 0
        self.tasks = 0
        self.decision_times_s: list[float] = []
        a = world.antennas
        self.optimal_m = two_ray.rate_range_m(world.radio, a[1], a[2] if len(a) > 2 else a[0])
        self.reach_m = two_ray.link_range_m(world.radio, a[1], a[2] if len(a) > 2 else a[0])
        self.last_force = np.zeros((world.n, 2))
        self._next_control = 0.0

    def force_on(self, k: int) -> NDArray[np.float64]:
        """Resultant force on relay k from its neighbours, L and R_o (what k knows)."""
        w = self.w
        t = w.table
        me = w.node_pos(k)
        nbrs = set(t.j[t.up & (t.i == k)].tolist()) | set(t.i[t.up & (t.j == k)].tolist())
        nbrs |= {LANDER, SCIENCE}
        nbrs.discard(k)
        others = np.array([w.seen(k, j) for j in sorted(nbrs)])
        delta = others - me
        d = np.hypot(delta[:, 0], delta[:, 1])
        f = spring_force(d, self.cfg.k_a, self.cfg.k_r, self.optimal_m, self.reach_m)
        far = d > self.reach_m
        f = np.where(far, np.abs(f), f)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(d[:, None] > 1e-9, delta / d[:, None], 0.0)
        return np.asarray((f[:, None] * unit).sum(axis=0))

    def on_step(self) -> None:
        w = self.w
        fleet = w.fleet
        # R_o: next waypoint as soon as the previous one is reached.
        if self.wp < len(self.waypoints):
            goal = self.waypoints[self.wp]
            if float(np.hypot(*(fleet.pos[0] - goal))) <= self.cfg.arrive_tol_m:
                self.tasks += 1
                self.wp += 1
                fleet.stop(0)
            elif not fleet.moving[0]:
                try:
                    fleet.set_goal(0, goal)
                except (PlanningError, SimulationError):
                    self.wp += 1  # unreachable waypoint: skip it
        if w.t + 1e-9 < self._next_control:
            return
        self._next_control = w.t + self.cfg.control_period_s
        t0 = time.perf_counter()
        for k in range(2, w.n):
            if w.reach[k]:
                self.last_force[k] = self.force_on(k)
            f = self.last_force[k]
            if float(np.hypot(*f)) < 0.05:
                continue
            goal = w.node_pos(k) + f
            lo = np.array(w.terrain.bounds[:2]) + w.terrain.resolution_m
            hi = np.array(w.terrain.bounds[2:]) - w.terrain.resolution_m
            goal = np.clip(goal, lo, hi)
            try:
                fleet.set_goal(k - 1, goal)
            except (PlanningError, SimulationError):
                fleet.stop(k - 1)
        self.decision_times_s.append(time.perf_counter() - t0)
