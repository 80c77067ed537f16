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
from mob.simulation.planner import SHORT_SEGMENT_SAMPLES
from mob.simulation.watch import Watch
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
        # Relay goals stay a pixel inside the raster.
        x_min, y_min, x_max, y_max = world.terrain.bounds
        res = world.terrain.resolution_m
        self._goal_box = ((x_min + res, y_min + res), (x_max - res, y_max - res))
        # The compiled control needs the relays to share one slope limit (one planner).
        lims = {s.max_slope_deg for s in world.fleet.specs[1:]}
        self.compiled = world.kernel_eligible and len(lims) <= 1
        self._fba_consts: NDArray[np.float64] | None = None

    def force_on(self, k: int) -> NDArray[np.float64]:
        """Resultant force on relay k from its neighbours, L and R_o (what k knows).

        Plain Python for the handful of neighbours of the experiment's mesh, with the
        operations of `spring_force` and numpy's hypot in their order (the same floats as
        `force_on_numpy`, which tests/simulation/test_force_based.py compares it to)."""
        w = self.w
        t = w.table
        me_x, me_y = w.node_pos(k).tolist()
        nbrs = {LANDER, SCIENCE}
        for a, b, u in zip(t.i.tolist(), t.j.tolist(), t.up.tolist(), strict=True):
            if u and (a == k or b == k):
                nbrs.add(b if a == k else a)
        nbrs.discard(k)
        c = self.cfg
        opt, reach = self.optimal_m, self.reach_m
        inv_reach2 = 1.0 / reach**2
        inv_opt2 = 1.0 / opt**2
        fx = fy = 0.0
        first = True
        for j in sorted(nbrs):
            ox, oy = w.seen(k, j).tolist()
            dx, dy = ox - me_x, oy - me_y
            d = float(np.hypot(dx, dy))
            dd = d if d > 1e-2 else 1e-2
            if dd > opt:
                f = c.k_a * (1.0 / (dd * dd) - inv_reach2)
            else:
                f = c.k_r * (inv_opt2 - 1.0 / (dd * dd))
            if d > reach:
                f = abs(f)
            ux, uy = (dx / d, dy / d) if d > 1e-9 else (0.0, 0.0)
            if first:
                fx, fy, first = f * ux, f * uy, False
            else:
                fx += f * ux
                fy += f * uy
        return np.array([fx, fy])

    def force_on_numpy(self, k: int) -> NDArray[np.float64]:
        """`force_on` in numpy (the reference of the plain-Python form)."""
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

    def watch(self) -> Watch | None:
        """Until when `on_step` does nothing (for `World.kernel`): the next control period,
        R_o stopping or reaching its waypoint. None: it acts at the next step."""
        goal = None
        moving = np.zeros(self.w.fleet.n, dtype=bool)
        if self.wp < len(self.waypoints):
            if not self.w.fleet.moving[0]:
                return None  # R_o idle short of its waypoint: on_step plans its drive
            g = self.waypoints[self.wp]
            goal = (float(g[0]), float(g[1]))
            moving[0] = True
        # on_step controls when t + 1e-9 >= the period's start.
        return Watch(
            wake_t=self._next_control - 1e-9,
            moving=True,
            moving_mask=moving,
            goal=goal,
            goal_tol_m=self.cfg.arrive_tol_m,
        )

    def _control(self) -> None:
        """Every relay: its resultant force, and a drive towards position + force."""
        w, fleet = self.w, self.w.fleet
        pos = fleet.pos
        (lo_x, lo_y), (hi_x, hi_y) = self._goal_box
        for k in range(2, w.n):
            if w.reach[k]:
                self.last_force[k] = self.force_on(k)
            fx, fy = self.last_force[k].tolist()
            if float(np.hypot(fx, fy)) < 0.05:
                continue
            px, py = pos[k - 1].tolist()
            # np.clip(position + force, lo, hi) on Python floats.
            goal = np.array([min(max(px + fx, lo_x), hi_x), min(max(py + fy, lo_y), hi_y)])
            try:
                fleet.set_goal(k - 1, goal)
            except (PlanningError, SimulationError):
                fleet.stop(k - 1)

    def _control_compiled(self) -> None:
        """`_control` with the forces and straight-line checks compiled
        (`world_kernel.fba_control`); detours are planned here as before."""
        from mob.simulation.world_kernel import fba_control

        w, fleet = self.w, self.w.fleet
        t = w.table
        if self._fba_consts is None:
            lim = fleet.specs[1].max_slope_deg if fleet.n > 1 else fleet.specs[0].max_slope_deg
            planner = fleet.planner(1 if fleet.n > 1 else 0)
            ter = w.terrain
            (lo_x, lo_y), (hi_x, hi_y) = self._goal_box
            self._fba_consts = np.array([
                self.cfg.k_a, self.cfg.k_r, self.optimal_m, self.reach_m,
                1.0 / self.reach_m**2, 1.0 / self.optimal_m**2, lo_x, lo_y, hi_x, hi_y,
                lim, ter.resolution_m / 2.0, SHORT_SEGMENT_SAMPLES,
            ])  # fmt: skip
            self._fba_bounds = np.array([*ter.bounds, ter.x0, ter.y0, ter.resolution_m])
            self._fba_slope = np.ascontiguousarray(planner.terrain.slope_deg)
            self._fba_goals = np.zeros((w.n, 2))
            self._fba_act = np.zeros(w.n, dtype=np.int64)
        fba_control(
            w.positions(), np.asarray(w.comp, dtype=np.int64), w.seen_pos,
            t.i.astype(np.int64), t.j.astype(np.int64), t.up, w.reach, self.last_force,
            self._fba_consts, self._fba_slope, self._fba_bounds, self._fba_goals,
            self._fba_act,
        )  # fmt: skip
        for k, a in enumerate(self._fba_act.tolist()):
            if k < 2 or a == 0:
                continue
            gx, gy = self._fba_goals[k].tolist()
            if a == 1:
                px, py = fleet.pos[k - 1].tolist()
                fleet.set_path(k - 1, np.array([[px, py], [gx, gy]]))
                continue
            try:
                fleet.set_goal(k - 1, np.array([gx, gy]))
            except (PlanningError, SimulationError):
                fleet.stop(k - 1)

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
        if self.compiled:
            self._control_compiled()
        else:
            self._control()
        self.decision_times_s.append(time.perf_counter() - t0)
