"""Hiring a relay on the market (thesis 6.5 future work; issue 13).

Before it drives to a won task, a robot that knows its mesh scenario (the DEM and the radio the
emulator uses) asks BackPropagation - Algorithm 3, the offline experiment's code, through
`mob.simulation.emulation.relay_plan` - whether its goal stays in reach of the lander through
the robots it hears over Zenoh (their status messages carry their positions). When it does not,
the robot becomes a client: it requests a RELAY job for the relay point on the Template with its
own key and its own reserve, the other robots price it with their cost model and bid, and the
winner drives there and holds it. The robot drives meanwhile: it is cut off until the relay is
in place, and its journal resubmits whatever it could not send.

Once per job: the decision is a journal fact (`relay:<job>`), and the RELAY order is an
ordinary client order journalled in `state_dir/orders/relay-<job>`, so a restart after a kill
-9 resumes that order instead of placing a second one.

A heard position is a hint (any key signs validly): a false one can make the robot hire a relay
it did not need, or not hire one it needed; it cannot spend more than the policy's reserve.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from functools import cached_property, partial
from typing import Any

from mob.engine.task import TaskKind
from mob.robot_client.robot.executor import Frame
from mob.robot_client.robot.own_orders import OwnOrders
from mob.robot_client.robot.record import RelayHireState

log = logging.getLogger(__name__)

PEER_TTL_S = 30.0  # a robot not heard for this long is not counted on as a relay
RELAY_RINGS = 2  # the relay job names a cell: its point's cell or one within two rings
#: the RELAY order's steps from which the robot may drive (the relay is paid for)
RELAY_IN_PLACE_STEPS = ("funded", "delivered", "verified")


@dataclass
class Peer:
    x: float
    y: float
    heard: float  # monotonic


class Peers:
    """Where the other robots are, as their Zenoh status messages say (thread-safe)."""

    def __init__(self, frame: Frame, me: str) -> None:
        self.frame, self.me = frame, me
        self._lock = threading.Lock()
        self._peers: dict[str, Peer] = {}
        self.heard = 0

    def heard_at(self, sender: str, lat: float, lon: float, now: float | None = None) -> None:
        if sender == self.me:
            return
        x, y = self.frame.to_xy(lat, lon)
        with self._lock:
            self._peers[sender] = Peer(x, y, time.monotonic() if now is None else now)
            self.heard += 1

    def positions(self, now: float | None = None) -> dict[str, tuple[float, float]]:
        t = time.monotonic() if now is None else now
        with self._lock:
            return {a: (p.x, p.y) for a, p in self._peers.items() if t - p.heard <= PEER_TTL_S}


class RelayHire:
    """The relay check before a drive, and the RELAY orders it places (one thread each)."""

    def __init__(self, ctx: Any, status: Any) -> None:
        self.ctx = ctx
        self.status = status  # RobotStatusFile: `relays` shows the decisions and the orders
        self.peers = Peers(ctx.frame, ctx.me.address)
        self.orders = OwnOrders(ctx)  # the RELAY orders, journalled in state_dir/orders
        self._waiting: dict[int, float] = {}  # job -> when the drive first waited for its relay
        self._said_waiting: set[int] = set()

    @property
    def enabled(self) -> bool:
        return self.ctx.cfg.relay is not None  # the config refuses a relay without a scenario

    @cached_property
    def scenario(self) -> Any:
        from mob.simulation.emulation.scenario import load_scenario

        return load_scenario(self.ctx.cfg.scenario)

    @cached_property
    def terrain(self) -> Any:
        from mob.simulation.emulation.radio_link import build_terrain

        return build_terrain(self.scenario.terrain)

    # -- the check, before the drive -----------------------------------------------------------
    def before_drive(
        self, job_id: int, cell: str, kind: TaskKind, pos: tuple[float, float]
    ) -> None:
        """Decide once per job whether its goal needs a relay; hire one when it does."""
        pol = self.ctx.cfg.relay
        if not self.enabled or kind.value not in pol.kinds:
            return
        facts = self.ctx.facts
        st = facts.relay(job_id)
        if st is None:
            st = self.decide(job_id, cell, kind, pos)
            facts.set_relay(job_id, st)
        self.status.relays[job_id] = st
        if st.needed and not st.outcome:
            self._start(st)

    def decide(
        self, job_id: int, cell: str, kind: TaskKind, pos: tuple[float, float]
    ) -> RelayHireState:
        from mob.simulation.emulation.relay_plan import plan_relays

        goal = self.ctx.frame.task_waypoints(cell, kind)[-1]  # it delivers where its path ends
        helpers = list(self.peers.positions().values())
        plan = plan_relays(
            self.terrain, self.scenario.radio, pos, goal, helpers, speed_m_s=self.ctx.ds.speed_m_s
        )
        base = RelayHireState(
            job_id=job_id,
            needed=False,
            goal=(round(goal[0], 2), round(goal[1], 2)),
            start=(round(pos[0], 2), round(pos[1], 2)),
            decided_after_s=round(plan.decided_after_s, 2),
            peers=len(helpers),
        )
        if plan.reachable_alone or not plan.relays:
            why = plan.aborted or "the goal is in reach through the mesh as it is"
            log.info("job %d: BackPropagation: no relay needed (%s)", job_id, why)
            return base.model_copy(update={"reason": why})
        point = plan.relays[0]
        rcell = relay_cell(self.ctx.frame, self.scenario, self.terrain, point, goal)
        log.info(
            "job %d: BackPropagation: the goal (%.0f, %.0f) m is out of reach; a relay is "
            "needed at (%.0f, %.0f) m: requesting a RELAY job on cell %s",
            job_id,
            goal[0],
            goal[1],
            point[0],
            point[1],
            rcell,
        )
        return base.model_copy(
            update={
                "needed": True,
                "reason": "the goal is out of reach of the lander",
                "point": (round(point[0], 2), round(point[1], 2)),
                "cell": rcell,
                "order": f"relay-{job_id}",
            }
        )

    def ready(self, job_id: int) -> bool:
        """Whether the robot may drive to the job: no relay needed, or the RELAY job is funded
        (from then on the relay needs nothing more from this robot until its hold ends), or
        the order ended (hired or not), or the policy's `max_wait_s` is over. Driving into the
        shadow sooner would cut the robot off before it has funded its own relay."""
        st = self.status.relays.get(job_id)
        if not self.enabled or st is None or not st.needed or st.outcome:
            return True
        if st.step in RELAY_IN_PLACE_STEPS:
            return True
        first = self._waiting.setdefault(job_id, time.monotonic())
        if time.monotonic() - first > self.ctx.cfg.relay.max_wait_s:
            log.warning(
                "job %d: the RELAY order %s is not funded after %.0f s: driving without it",
                job_id,
                st.order,
                self.ctx.cfg.relay.max_wait_s,
            )
            return True
        if job_id not in self._said_waiting:
            self._said_waiting.add(job_id)
            log.info("job %d: waiting for the RELAY order %s to be funded", job_id, st.order)
        return False

    def return_if_done(self, books: Any) -> None:
        """Once a job that needed a relay is over, drive back to where the robot started, in
        reach of the lander: the relay is paid to hold its point only for its hold time and
        is free to leave after it, and a robot left behind the ridge is off the market (it
        could still win a job it hears through the relay, then lose the relay and the job).
        Once per job (a journal fact); a stop mid-drive drives back again after a restart."""
        if not self.enabled:
            return
        for job_id, st in list(self.status.relays.items()):
            if not st.needed or st.returned or st.start is None:
                continue
            rec = self.status.jobs.get(job_id)
            if rec is None or not rec.outcome:  # still working on it
                continue
            here = (books.pos[0], books.pos[1])
            log.info(
                "job %d over (%s): driving back into reach, to (%.0f, %.0f) m",
                job_id,
                rec.outcome,
                st.start[0],
                st.start[1],
            )
            from mob.robot_client.robot.executor import drive_to

            drive = drive_to(
                self.ctx.ds,
                here,
                st.start,
                time_scale=self.ctx.cfg.time_scale,
                terrain=self.terrain,
                on_progress=partial(_moving, books, job_id),
                stop=self.ctx.stop_event.is_set,
            )
            if self.ctx.stop_event.is_set():
                return
            books.moved_to(drive.end, drive.distance_m)
            done = st.model_copy(update={"returned": True})
            self.status.relays[job_id] = done
            self.ctx.facts.set_relay(job_id, done)
            books.state("idle")

    # -- the order -------------------------------------------------------------------------------
    def resume_all(self) -> None:
        """After a restart: carry on every RELAY order that had not ended."""
        if not self.enabled:
            return
        for job_id, st in self.ctx.facts.relays().items():
            self.status.relays[job_id] = st
            if st.needed and not st.outcome:
                self._start(st)

    def _start(self, st: RelayHireState) -> None:
        self.orders.start(st.order, self._order, st)

    def _order(self, st: RelayHireState) -> None:
        from mob.robot_client.customer import OrderRequest, OrderResult

        pol = self.ctx.cfg.relay
        ctx = self.ctx

        def progress(step: str, r: OrderResult) -> None:
            cur = self.status.relays.get(st.job_id, st)
            upd: dict[str, Any] = {"step": step, "relay_job_id": r.job_id}
            if r.winner:
                upd.update(winner=r.winner, price_microalgo=r.price_microalgo)
            new = cur.model_copy(update=upd)
            self.status.relays[st.job_id] = new
            ctx.facts.set_relay(st.job_id, new)  # a restart knows the relay is funded

        def error(text: str) -> None:
            cur = self.status.relays.get(st.job_id, st)
            self.status.relays[st.job_id] = cur.model_copy(update={"error": text})

        def request() -> OrderRequest:
            return OrderRequest(
                kind=TaskKind.RELAY,
                cell=st.cell,
                reserve_microalgo=pol.reserve_microalgo,
                bid_window_s=pol.bid_window_s,
                exec_window_s=pol.exec_window_s,
                review_window_s=pol.review_window_s,
                hold_s=pol.hold_s,
            )

        res = self.orders.drive(st.order, request, progress, error)
        if res is None:  # stopped: the next start resumes it
            return
        done = self.status.relays.get(st.job_id, st).model_copy(
            update={
                "outcome": res.outcome,
                "relay_job_id": res.job_id,
                "winner": res.winner or "",
                "price_microalgo": res.price_microalgo,
                "verify_ok": res.verify_ok,
                "error": "",
            }
        )
        self.status.relays[st.job_id] = done
        ctx.facts.set_relay(st.job_id, done)
        log.info("relay order %s ended: %s", st.order, res.outcome)


def _moving(books: Any, job_id: int, state: str, pos: tuple[float, float]) -> None:
    books.moving(state, pos, job_id)


def relay_cell(
    frame: Frame,
    scenario: Any,
    terrain: Any,
    point: tuple[float, float],
    goal: tuple[float, float],
) -> str:
    """The cell a RELAY job names. The relay holds its cell's centre, up to a few metres from
    BackPropagation's point, which sits on the edge of line of sight: of the point's cell and
    the cells within `RELAY_RINGS` rings, the centre nearest the point that links both to the
    lander and to the goal in the emulator's radio model (the point's own cell if none does)."""
    from mob.simulation.emulation.radio_link import LinkModel
    from mob.simulation.emulation.scenario import HostSpec

    trio = scenario.model_copy(
        update={
            "hosts": [
                HostSpec(name="lander", role="lander"),
                HostSpec(name="g"),
                HostSpec(name="c"),
            ]
        }
    )
    model = LinkModel(trio, terrain=terrain)
    home = frame.grid.cell(*frame.to_latlon(*point))
    cands = [home]
    for k in range(1, RELAY_RINGS + 1):
        cands += frame.grid.ring(home, k)
    best, best_d = home, math.inf
    for c in cands:
        xy = frame.to_xy(*frame.grid.centre(c))
        links = {(p.a, p.b): p.up for p in model.losses([(0.0, 0.0), goal, xy])}
        d = math.hypot(xy[0] - point[0], xy[1] - point[1])
        if links[(0, 2)] and links[(1, 2)] and d < best_d:
            best, best_d = c, d
    return best
