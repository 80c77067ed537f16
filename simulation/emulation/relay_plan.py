"""Does a robot's goal need a relay, and where? Algorithm 3 (BackPropagation, the code of the
offline connectivity experiment) run on the mesh scenario's own DEM and radio.

R_o is the robot that must reach `goal`; the other robots are the candidate relays. The
controller is stepped in simulated time (no wall time) until R_o's BACKPROPAGATION call ends
with a `Navigate`: its link path lists every robot that must move and its goal. A link path
with only R_o means the goal is in reach through the mesh as it is; otherwise each other
robot's goal is a relay point. On the market the relay points become RELAY jobs (the thesis's
future work): who holds them is decided by an auction, not by BackPropagation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mob.simulation.backpropagation import SCIENCE, BackPropagation, BPConfig, Navigate
from mob.simulation.kinematics import RobotSpec
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams
from mob.simulation.world import World


@dataclass(frozen=True)
class RelayPlan:
    goal: tuple[float, float]
    reachable_alone: bool
    relays: tuple[tuple[float, float], ...]  # relay points, from the lander outwards
    decided_after_s: float  # simulated time of the decision
    aborted: str = ""


def plan_relays(
    terrain: Terrain,
    radio: RadioParams,
    science_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    helpers_xy: list[tuple[float, float]],
    *,
    speed_m_s: float = 0.5,
    antenna: Antenna | None = None,
    lander_antenna: Antenna | None = None,
    cfg: BPConfig | None = None,
    timeout_s: float = 60.0,
) -> RelayPlan:
    ant = antenna or Antenna()
    specs = [
        RobotSpec(name=f"r{k}", speed_m_s=speed_m_s, antenna=ant)
        for k in range(1 + len(helpers_xy))
    ]
    world = World(
        terrain,
        radio,
        specs,
        [science_xy, *helpers_xy],
        dt=0.1,
        lander_antenna=lander_antenna,
    )
    bp = BackPropagation(world, np.asarray([goal_xy], dtype=np.float64), cfg or BPConfig())
    seen: list[Navigate] = []
    aborted: list[str] = []
    science = bp.science
    orig_nav, orig_abort = science.on_navigate, science.on_abort

    def on_navigate(msg: Navigate) -> None:
        seen.append(msg)
        orig_nav(msg)

    def on_abort(msg: object) -> None:
        aborted.append(str(getattr(msg, "reason", "aborted")))
        orig_abort(msg)  # type: ignore[arg-type]

    science.on_navigate = on_navigate  # type: ignore[method-assign]
    science.on_abort = on_abort  # type: ignore[method-assign]
    while not seen and not aborted and world.t < timeout_s:
        bp.on_step()
        world.step()
    if not seen:
        return RelayPlan(goal_xy, False, (), world.t, aborted[0] if aborted else "timeout")
    lp = seen[0].lp
    relays = tuple((float(g[0]), float(g[1])) for node, g in lp if node != SCIENCE)
    return RelayPlan(goal_xy, not relays, relays[::-1], world.t)
