"""BackPropagation connectivity maintenance (thesis Algorithm 3, section 6.3).

Each robot runs its own `BPAgent`. Agents act only on what they would know on a real mesh:
their own state, what they last heard from other nodes (`World.seen`, hop counts the mesh
protocol exposes while they are connected) and the messages they receive over the mesh:

    BPCall(goal, LP)   "call BACKPROPAGATION(goal, LP) on you" (LP = link path with goals)
    Navigate(LP, cap)  the call terminated: every robot of LP drives to its goal
    Abort()            no feasible chain; the science rover gives up this waypoint
    MoveTo(goal)       a robot that depended on a newly added relay moves into L's range

Algorithm 3 on robot r, BACKPROPAGATION(goal, LP):
    if |LP| > 0: goal <- GOALUPDATER(goal)      closest point to r on the sufficient-rate
                                                circle around the previous robot's goal that
                                                has line of sight and is reachable
    if RANGECHECKER(goal): navigation on every robot of LP || r
    else: LP <- LP || r; nb <- CLOSESTNEIGHBOR  closest robot to goal with fewer hops to L
          if nb = L: n_r <- ADDINGROBOTTOLP      closest free robot to r; call BP on it
          else: call BP on nb
The slowest robot of LP caps every LP robot's speed; a robot disconnected for longer than
`failsafe_delay_s` drives back to its last connected position (thesis line 2883). Algorithm 3
is one call per goal: when R_o's drive ends away from the waypoint (fail-safe, failed drive,
lost plan) BP gives the waypoint up and starts the next one. Each call's messages leave after
`decision_latency_s` of sim time (0.5 s: "below one second", thesis line 3040), or after the
call's real wall time with `measured_latency`.

`BPConfig(improved=True)` is our variant (section "beyond the thesis" of docs/simulation.md):
relays keep their own top speed, the science rover starts driving while the chain is computed
and pauses only at the edge of sufficient rate while relays are still moving, a relay that is
already well placed stays put, a disconnected rover first waits for the relays before
falling back, and a waypoint left unfinished is planned again up to `max_retries` times, each
retry forced to add a relay.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from mob.simulation import two_ray
from mob.simulation.errors import PlanningError, SimulationError
from mob.simulation.watch import AHEAD_FRESH_S, AHEAD_M, Watch
from mob.simulation.world import LANDER, World

log = logging.getLogger(__name__)

SCIENCE = 1  # node of R_o


class BPConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    improved: bool = False
    decision_latency_s: float = Field(
        default=0.5,
        ge=0,
        description="sim time one BackPropagation call takes (thesis 6.5: < 1 s); fixed so that "
        "a seed reproduces a run exactly",
    )
    measured_latency: bool = Field(
        default=False,
        description="delay each call's messages by the real wall time the call took instead "
        "(not bit-reproducible: depends on the machine and its load)",
    )
    failsafe_delay_s: float = Field(default=1.0, ge=0, description="disconnection tolerated, s")
    failsafe_hold_s: float = Field(default=0.0, ge=0, description="wait before falling back, s")
    circle_margin: float = Field(default=0.95, gt=0, le=1, description="circle radius factor")
    circle_samples: int = Field(default=72, ge=8, le=720)
    max_retries: int = Field(
        default=3,
        ge=0,
        description="BP+ only: re-plans of one waypoint after a fail-safe, each forced to add a "
        "relay. Algorithm 3 has no retry: BP gives the waypoint up (see ScienceAgent.tick)",
    )
    plan_timeout_s: float = Field(default=30.0, gt=0)
    arrive_tol_m: float = Field(default=1.0, gt=0)


@dataclass(frozen=True)
class BPCall:
    request: int
    goal: tuple[float, float]
    lp: tuple[tuple[int, tuple[float, float]], ...]
    force_relay: bool = False  # improved variant: a retry after a fail-safe must add a relay
    prev_from: tuple[float, float] | None = None  # improved: where the previous robot starts


@dataclass(frozen=True)
class Navigate:
    request: int
    lp: tuple[tuple[int, tuple[float, float]], ...]
    speed_cap: float


@dataclass(frozen=True)
class Abort:
    request: int
    reason: str


@dataclass(frozen=True)
class MoveTo:
    goal: tuple[float, float]


@dataclass
class BPStats:
    decision_times_s: list[float] = field(default_factory=list)
    aborts: int = 0
    relays_added: int = 0
    failsafes: int = 0


def _xy(p: NDArray[np.float64]) -> tuple[float, float]:
    return (float(p[0]), float(p[1]))


class BPAgent:
    """The BackPropagation instance of one robot (node >= 1)."""

    def __init__(self, node: int, world: World, cfg: BPConfig, stats: BPStats) -> None:
        self.node = node
        self.idx = node - 1
        self.w = world
        self.cfg = cfg
        self.stats = stats
        self.last_connected = world.node_pos(node)
        self.disconnected_since: float | None = None
        self.failsafe = False
        self.navigating = False
        self.lp_nodes: tuple[int, ...] = ()
        self.held = False
        self._call_wall_s: float | None = None  # measured latency: wall time of this call

    # --- helpers ------------------------------------------------------------------------
    def pos(self) -> NDArray[np.float64]:
        return self.w.fleet.pos[self.idx]

    def knows(self, k: int) -> NDArray[np.float64]:
        """Where this robot believes node k is (last heard)."""
        return self.w.seen(self.node, k)

    def send(self, dst: int, payload: object, delay: float | None = None) -> None:
        d = self.cfg.decision_latency_s if delay is None else delay
        if delay is None and self.cfg.measured_latency:
            # The real time this robot has spent deciding so far (0 outside a call).
            t0 = self._call_wall_s
            d = 0.0 if t0 is None else time.perf_counter() - t0
        self.w.bus.send(self.w.t, self.node, dst, payload, d)

    def drive_to(self, goal: NDArray[np.float64], speed_cap: float = math.inf) -> bool:
        try:
            self.w.fleet.set_goal(self.idx, goal)
        except (PlanningError, SimulationError) as exc:
            log.debug("node %d cannot drive to %s: %s", self.node, goal, exc)
            self.w.fleet.stop(self.idx)
            return False
        self.w.fleet.speed_cap[self.idx] = speed_cap
        return True

    def link_ok(
        self, pts: NDArray[np.float64], other: int, other_pos: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        return self.w.mesh.link_ok(pts, other_pos, self.node, other, need_rate=True)

    # --- Algorithm 3 components -----------------------------------------------------------
    def goal_updater(
        self,
        prev: int,
        prev_goal: NDArray[np.float64],
        prev_from: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64] | None:
        me = self.pos()
        if self.cfg.improved:
            found = self._covering_goal(prev, prev_goal, prev_from)
            if found is not None:
                return found
        r = self.cfg.circle_margin * two_ray.rate_range_m(
            self.w.radio, self.w.antennas[self.node], self.w.antennas[prev]
        )
        ang = np.linspace(0.0, 2 * math.pi, self.cfg.circle_samples, endpoint=False)
        cand = prev_goal + r * np.column_stack([np.cos(ang), np.sin(ang)])
        order = np.argsort(np.hypot(*(cand - me).T))
        cand = cand[order]
        ok = self.w.terrain.contains(cand, margin_m=self.w.terrain.resolution_m)
        ok &= self.w.terrain.reachable(me, cand, self.w.fleet.specs[self.idx].max_slope_deg)
        if ok.any():
            k = np.flatnonzero(ok)
            ok[k] = self.link_ok(cand[k], prev, prev_goal)
        if not ok.any():
            return None
        return cand[int(np.argmax(ok))].copy()

    def _covering_goal(
        self, prev: int, prev_goal: NDArray[np.float64], prev_from: NDArray[np.float64] | None
    ) -> NDArray[np.float64] | None:
        """Improved goal updater: a place linked to the previous robot along its whole drive.

        Stays put when possible (zero displacement), else the closest such point on the
        sufficient-rate circle; None when no candidate covers the drive (then the thesis's
        goal-only rule applies).
        """
        me = self.pos()
        start = prev_goal if prev_from is None else prev_from
        path = self._drive_samples(prev, start, prev_goal)
        r = self.cfg.circle_margin * two_ray.rate_range_m(
            self.w.radio, self.w.antennas[self.node], self.w.antennas[prev]
        )
        ang = np.linspace(0.0, 2 * math.pi, self.cfg.circle_samples, endpoint=False)
        cand = prev_goal + r * np.column_stack([np.cos(ang), np.sin(ang)])
        cand = cand[np.argsort(np.hypot(*(cand - me).T))]
        lim = self.w.fleet.specs[self.idx].max_slope_deg
        ok = self.w.terrain.contains(cand, margin_m=self.w.terrain.resolution_m)
        ok &= self.w.terrain.reachable(me, cand, lim)
        for c in [me, *cand[ok]]:
            if bool(np.all(self.w.mesh.link_ok(path, c, prev, self.node, need_rate=True))):
                return np.asarray(c, dtype=np.float64).copy()
        return None

    def _drive_samples(
        self, node: int, start: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Points every quarter LOS cell along the path `node` would plan from start to goal."""
        try:
            path = self.w.fleet.planner(node - 1).plan(start, goal)
        except SimulationError:
            path = np.stack([start, goal])
        step = self.w.mesh.los_tolerance_m / 2.0
        out = [path[:1]]
        for a, b in itertools.pairwise(path):
            n = max(int(np.ceil(float(np.hypot(*(b - a))) / step)), 1)
            out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
        return np.concatenate(out)

    def _anchors(self, lp_nodes: set[int]) -> list[int]:
        """Nodes outside LP still connected to L when LP's robots are taken out of the mesh."""
        t = self.w.table
        keep = t.up & ~np.isin(t.i, list(lp_nodes)) & ~np.isin(t.j, list(lp_nodes))
        seen = {LANDER}
        frontier = [LANDER]
        pairs = list(zip(t.i[keep].tolist(), t.j[keep].tolist(), strict=True))
        while frontier:
            nxt = []
            for a, b in pairs:
                for u, v in ((a, b), (b, a)):
                    if u in frontier and v not in seen:
                        seen.add(v)
                        nxt.append(v)
            frontier = nxt
        return sorted(seen)

    def range_checker(self, goal: NDArray[np.float64], lp_nodes: set[int]) -> bool:
        """Is `goal` linked at sufficient rate to a node that stays connected without LP?

        The improved variant also checks the drive there: every point of the planned path
        (a quarter LOS cell apart) must be linked to some such node.
        """
        pts = goal[None, :]
        if self.cfg.improved:
            pts = self._drive_samples(self.node, self.pos(), goal)
        covered = np.zeros(len(pts), dtype=bool)
        for a in self._anchors(lp_nodes):
            where = self.w.lander_xy if a == LANDER else self.w.node_goal(a)
            todo = np.flatnonzero(~covered)
            covered[todo] |= self.link_ok(pts[todo], a, where)
            if covered.all():
                return True
        return False

    def closest_neighbour(self, goal: NDArray[np.float64], lp_nodes: set[int]) -> int | None:
        hops = self.w.hops()
        mine = hops[self.node]
        best, best_d = None, math.inf
        for k in range(self.w.n):
            if k in lp_nodes or not np.isfinite(hops[k]) or hops[k] >= mine:
                continue
            d = float(np.hypot(*(self.knows(k) - goal)))
            if d < best_d:
                best, best_d = k, d
        return best

    def adding_robot(self, lp_nodes: set[int]) -> int | None:
        me = self.pos()
        best, best_d = None, math.inf
        for k in range(1, self.w.n):
            if k in lp_nodes or not self.w.reach[k]:
                continue
            d = float(np.hypot(*(self.knows(k) - me)))
            if d < best_d:
                best, best_d = k, d
        return best

    def _dependents(self, nr: int, lp_nodes: set[int]) -> list[int]:
        """Robots that lose L if n_r leaves its place."""
        before = set(self._anchors(set()))
        after = set(self._anchors({nr}))
        return [k for k in before - after - lp_nodes - {nr} if k != LANDER]

    # --- message handling -----------------------------------------------------------------
    def on_call(self, msg: BPCall) -> None:
        t0 = time.perf_counter()
        self._call_wall_s = t0
        try:
            self._backpropagation(msg)
        finally:
            self._call_wall_s = None
            self.stats.decision_times_s.append(time.perf_counter() - t0)

    def _backpropagation(self, msg: BPCall) -> None:
        goal = np.asarray(msg.goal, dtype=np.float64)
        if msg.lp:
            prev, prev_goal = msg.lp[-1]
            pf = None if msg.prev_from is None else np.asarray(msg.prev_from)
            g = self.goal_updater(prev, np.asarray(prev_goal), pf)
            if g is None:
                self.send(SCIENCE, Abort(msg.request, f"no relay position for node {self.node}"))
                return
        else:
            g = goal
        lp = (*msg.lp, (self.node, _xy(g)))
        lp_nodes = {k for k, _ in lp}
        forced = msg.force_relay and not msg.lp
        if not forced and self.range_checker(g, lp_nodes):
            cap = min(self.w.speed(k) for k in lp_nodes)
            nav = Navigate(msg.request, lp, math.inf if self.cfg.improved else cap)
            for k in lp_nodes:
                self.send(k, nav)
            return
        nb = self.closest_neighbour(g, lp_nodes)
        if nb is None or nb == LANDER:
            nr = self.adding_robot(lp_nodes)
            if nr is None:
                self.send(SCIENCE, Abort(msg.request, "no free robot to add to the link path"))
                return
            self.stats.relays_added += 1
            for dep in self._dependents(nr, lp_nodes):
                self._send_into_lander_range(dep)
            self.send(nr, BPCall(msg.request, _xy(g), lp, prev_from=_xy(self.pos())))
        else:
            self.send(nb, BPCall(msg.request, _xy(g), lp, prev_from=_xy(self.pos())))

    def _send_into_lander_range(self, dep: int) -> None:
        r = 0.9 * two_ray.rate_range_m(self.w.radio, self.w.antennas[dep], self.w.antennas[0])
        p = self.knows(dep) - self.w.lander_xy
        n = float(np.hypot(*p))
        if n <= r:
            return
        goal = self.w.lander_xy + p / n * r
        self.send(dep, MoveTo(_xy(goal)))

    def on_navigate(self, msg: Navigate) -> None:
        goal = dict(msg.lp)[self.node]
        self.lp_nodes = tuple(k for k, _ in msg.lp)
        self.navigating = self.drive_to(np.asarray(goal), msg.speed_cap)
        self.failsafe = False

    def on_move_to(self, msg: MoveTo) -> None:
        self.drive_to(np.asarray(msg.goal))

    def on_abort(self, msg: Abort) -> None:  # only the science rover acts on aborts
        pass

    # --- every step -----------------------------------------------------------------------
    def tick(self) -> None:
        w = self.w
        if w.reach[self.node]:
            self.disconnected_since = None
            if self.held:
                self.held = False
                w.fleet.speed_cap[self.idx] = math.inf
            if not w.fleet.moving[self.idx] or not self.failsafe:
                self.last_connected = self.pos().copy()
            if self.failsafe and not w.fleet.moving[self.idx]:
                self.failsafe = False
            return
        if self.disconnected_since is None:
            self.disconnected_since = w.t
        waited = w.t - self.disconnected_since
        if not self.failsafe and waited >= self.cfg.failsafe_delay_s + self.cfg.failsafe_hold_s:
            # Fail-safe: back to the last position where this robot had a connection.
            self.failsafe = True
            self.stats.failsafes += 1
            self.navigating = False
            self.drive_to(self.last_connected)
        elif (
            not self.failsafe
            and self.cfg.failsafe_hold_s > 0
            and waited >= self.cfg.failsafe_delay_s
        ):
            self.held = True
            w.fleet.speed_cap[self.idx] = 0.0  # hold still; relays may still bring the link back


class ScienceAgent(BPAgent):
    """R_o: drives its waypoints, starting a BackPropagation for each one."""

    def __init__(
        self, node: int, world: World, cfg: BPConfig, stats: BPStats, waypoints: NDArray[np.float64]
    ) -> None:
        super().__init__(node, world, cfg, stats)
        self.waypoints = np.asarray(waypoints, dtype=np.float64)
        self.wp = 0
        self.tasks = 0
        self.request = 0
        self.pending_since: float | None = None
        self.retries = 0
        self.skipped = 0
        self._ahead_t = -math.inf
        self._ahead_ok = True
        self._ahead_target = np.full(2, np.nan)

    @property
    def done(self) -> bool:
        return self.wp >= len(self.waypoints)

    def start_request(self, retry: bool = False) -> None:
        self.request += 1
        self.pending_since = self.w.t
        goal = self.waypoints[self.wp]
        # R_o's own BackPropagation call, after its decision latency.
        force = retry and self.cfg.improved
        self.send(self.node, BPCall(self.request, _xy(goal), (), force_relay=force))
        if self.cfg.improved and not retry:
            # Start towards the goal at once; the gate in tick() stops at the edge of range.
            self.navigating = self.drive_to(goal)
            self.lp_nodes = (self.node,)

    def on_navigate(self, msg: Navigate) -> None:
        if msg.request != self.request:
            return
        self.pending_since = None
        super().on_navigate(msg)

    def on_abort(self, msg: Abort) -> None:
        if msg.request != self.request:
            return
        log.debug("waypoint %d aborted: %s", self.wp, msg.reason)
        self.stats.aborts += 1
        self.pending_since = None
        self._skip()

    def _skip(self) -> None:
        self.skipped += 1
        self.wp += 1
        self.retries = 0
        self.navigating = False
        self.w.fleet.stop(self.idx)

    def _ahead_linked(self, lookahead_m: float = AHEAD_M) -> bool:
        """Would R_o, one metre further along its path, still hear a connected node?

        Re-evaluated every 0.5 s (R_o covers 0.5 m of its 1 m look-ahead meanwhile)."""
        w = self.w
        tgt = w.fleet.target[self.idx]
        if w.t - self._ahead_t < AHEAD_FRESH_S and np.array_equal(tgt, self._ahead_target):
            return self._ahead_ok
        self._ahead_t = w.t
        self._ahead_target = tgt.copy()
        self._ahead_ok = self._ahead_check(lookahead_m)
        return self._ahead_ok

    def _ahead_check(self, lookahead_m: float) -> bool:
        w = self.w
        me = self.pos()
        d = w.fleet.target[self.idx] - me
        n = float(np.hypot(*d))
        if n < 1e-9:
            return True
        ahead = me + d / n * min(lookahead_m, n)
        for k in range(w.n):
            if k == self.node or not w.reach[k]:
                continue
            if bool(self.link_ok(ahead[None, :], k, w.node_pos(k))[0]):
                return True
        return False

    def _relays_moving(self) -> bool:
        return any(self.w.fleet.moving[k - 1] for k in self.lp_nodes if k != self.node)

    def tick(self) -> None:
        super().tick()
        w = self.w
        if self.done or self.failsafe:
            return
        if not w.reach[self.node]:
            return
        goal = self.waypoints[self.wp]
        at_goal = float(np.hypot(*(self.pos() - goal))) <= self.cfg.arrive_tol_m
        if at_goal and self.pending_since is None:
            self.tasks += 1
            self.wp += 1
            self.retries = 0
            self.navigating = False
            w.fleet.stop(self.idx)
            if not self.done:
                self.start_request()
            return
        if self.pending_since is not None:
            if w.t - self.pending_since > self.cfg.plan_timeout_s:
                self.pending_since = None  # lost messages: plan again below
            elif not self.cfg.improved:
                return
        if self.cfg.improved:
            # Gate: at the edge of sufficient rate, wait for the plan / for moving relays;
            # and never drive into a radio shadow: look one metre ahead.
            slow = w.capacity_to(self.node) < w.radio.desired_rate_mbps * 1e6
            relays_moving = self._relays_moving()
            wait = slow and (self.pending_since is not None or relays_moving)
            if not wait and w.fleet.moving[self.idx] and (slow or not self._ahead_linked()):
                if relays_moving or self.pending_since is not None:
                    wait = True
                else:
                    w.fleet.stop(self.idx)  # ask for a relay from here (retry below)
            w.fleet.speed_cap[self.idx] = 0.0 if wait else math.inf
        if self.pending_since is None and not w.fleet.moving[self.idx] and not at_goal:
            # Idle away from the goal: first request, after a fail-safe, or a failed drive.
            retry = False
            if self.request > 0:
                # Algorithm 3 calls BackPropagation once per waypoint: after a fail-safe (or a
                # drive that ended short) BP gives the waypoint up. Re-planning it is BP+'s rule
                # (each retry must add a relay), measured against BP in docs/simulation.md.
                limit = self.cfg.max_retries if self.cfg.improved else 0
                self.retries += 1
                retry = True
                if self.retries > limit:
                    self._skip()
                    retry = False
                    if self.done:
                        return
            self.start_request(retry)


class BackPropagation:
    """The fleet controller: one agent per robot, messages delivered over the mesh."""

    def __init__(
        self, world: World, waypoints: NDArray[np.float64], cfg: BPConfig | None = None
    ) -> None:
        self.cfg = cfg or BPConfig()
        self.name = "BP+" if self.cfg.improved else "BP"
        self.w = world
        self.stats = BPStats()
        self.science = ScienceAgent(SCIENCE, world, self.cfg, self.stats, waypoints)
        self.agents: dict[int, BPAgent] = {SCIENCE: self.science}
        for k in range(2, world.n):
            self.agents[k] = BPAgent(k, world, self.cfg, self.stats)
        self._by_idx = sorted(self.agents.values(), key=lambda a: a.idx)
        self._started = False

    @property
    def tasks(self) -> int:
        return self.science.tasks

    @property
    def decision_times_s(self) -> list[float]:
        return self.stats.decision_times_s

    @property
    def failsafes(self) -> int:
        return self.stats.failsafes

    def watch(self) -> Watch | None:
        """Until when `on_step` only waits (for `World.kernel`); None: it may act next step.

        It waits while no message is due, no fail-safe or plan timer ends, nobody's link to
        L or motion changes and R_o is short of its waypoint; meanwhile each connected robot
        only remembers where it is (`last_connected`). BP+'s gate also holds while R_o's
        route stays on the same side of the desired rate and its look-ahead answer is fresh.
        """
        w, cfg = self.w, self.cfg
        if cfg.measured_latency or not self._started:
            return None
        wake = w.bus.next_due()
        mask = np.zeros(w.fleet.n, dtype=bool)
        for agent in self.agents.values():
            moving = bool(w.fleet.moving[agent.idx])
            if w.reach[agent.node]:
                if agent.held or agent.disconnected_since is not None:
                    return None
                if agent.failsafe and not moving:
                    return None
                mask[agent.idx] = not moving or not agent.failsafe
            else:
                if agent.disconnected_since is None:
                    return None
                if not agent.failsafe:
                    wake = min(wake, agent.disconnected_since + cfg.failsafe_delay_s
                               + cfg.failsafe_hold_s)  # fmt: skip
                    if cfg.failsafe_hold_s > 0 and not agent.held:
                        wake = min(wake, agent.disconnected_since + cfg.failsafe_delay_s)
        sci = self.science
        goal = None
        slow_bps = None
        ahead = None
        if not (sci.done or sci.failsafe) and w.reach[SCIENCE]:
            g = sci.waypoints[sci.wp]
            goal = (float(g[0]), float(g[1]))
            moving = bool(w.fleet.moving[sci.idx])
            if sci.pending_since is None:
                if not moving:
                    return None  # idle short of the goal: a request starts
            else:
                wake = min(wake, sci.pending_since + cfg.plan_timeout_s)
            if cfg.improved:
                # ScienceAgent.tick's gate on the current state: it must leave R_o's speed
                # cap as it is, with every input it reads watched.
                slow_bps = w.radio.desired_rate_mbps * 1e6
                slow = w.capacity_to(SCIENCE) < slow_bps
                busy = sci.pending_since is not None or sci._relays_moving()
                wait = slow and busy
                if not wait and moving:
                    ahead_bad = True
                    if not slow:
                        # The gate reads the look-ahead: the kernel refreshes it when stale
                        # and hands back when its answer changes.
                        ahead = np.array([sci._ahead_t, *sci._ahead_target.tolist(),
                                          float(sci._ahead_ok)])  # fmt: skip
                        ahead_bad = not sci._ahead_ok
                    if ahead_bad:
                        if not busy:
                            return None  # the gate stops R_o
                        wait = True
                if w.fleet.speed_cap[sci.idx] != (0.0 if wait else math.inf):
                    return None
        lc = np.array([a.last_connected for a in self._by_idx])

        def write_back() -> None:
            for a in self._by_idx:
                if mask[a.idx]:
                    a.last_connected = lc[a.idx].copy()
            if ahead is not None:
                sci._ahead_t = float(ahead[0])
                sci._ahead_target = ahead[1:3].copy()

        return Watch(
            wake_t=wake,
            reach=True,
            moving=True,
            goal=goal,
            goal_tol_m=cfg.arrive_tol_m,
            last_connected_mask=mask,
            last_connected=lc,
            slow_bps=slow_bps,
            ahead=ahead,
            on_skipped=write_back,
        )

    def on_step(self) -> None:
        w = self.w
        if not self._started:
            self._started = True
            if len(self.science.waypoints):
                self.science.start_request()
        for _src, dst, msg in w.bus.due(w.t, w.comp):
            agent = self.agents.get(dst)
            if agent is None:
                continue
            if isinstance(msg, BPCall):
                agent.on_call(msg)
            elif isinstance(msg, Navigate):
                agent.on_navigate(msg)
            elif isinstance(msg, Abort):
                agent.on_abort(msg)
            elif isinstance(msg, MoveTo):
                agent.on_move_to(msg)
        for agent in self.agents.values():
            agent.tick()
