"""The robot's books: which jobs it tracks, its per-job records, what it has committed to, the
money the market credited it, and the status it shows.

Kept apart from the auction and the delivery because every phase reads and writes them and none
owns them: the auction asks how much capacity is committed and which listed maps are reserved,
the delivery moves the robot and adds distance, both record bids and outcomes. Everything here
that must survive a kill -9 is written through `Facts` at once; `status.json` (and the mesh
status message) is a view of it rewritten at most every `STATUS_EVERY_S` when it changed, and
every `STATUS_HEARTBEAT_S` when it did not.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable

from mob.contracts.clients.client_base import asset_holding
from mob.contracts.clients.job_client import asset_creator
from mob.contracts.errors import NotFoundError
from mob.robot_client.robot.context import RobotContext
from mob.robot_client.robot.facts import IntentKeys, Purpose
from mob.robot_client.robot.record import Decision, JobRecord, Mode, Outcome
from mob.robot_client.robot.state import RobotState, RobotStatusFile, write_status

log = logging.getLogger(__name__)

STATUS_EVERY_S = 1.0
#: an unchanged status is rewritten and announced this often (peers forget a robot after
#: relay_hire.PEER_TTL_S): at 100 agents a status every second was 10 000 messages a second
#: for the fleet to check and a fifth of its CPU in status files (issue 19)
STATUS_HEARTBEAT_S = 10.0
CREDIT_CHECK_S = 5.0  # idle robots look for credited commissions / refunds this often


class Books:
    def __init__(self, ctx: RobotContext) -> None:
        self.ctx = ctx
        facts = ctx.facts
        start = facts.pos()
        if start is None:
            start = ctx.frame.to_xy(*ctx.cfg.start) if ctx.cfg.start else (0.0, 0.0)
            facts.set_pos(start)
        #: where the robot is (lander metres); the bidder's planner reads this very list
        self.pos: list[float] = [float(start[0]), float(start[1])]
        self.tracked: set[int] = facts.tracked()
        self.scanned = facts.scanned()
        self.status = RobotStatusFile(
            robot=ctx.ds.name,
            address=ctx.me.address,
            datasheet=ctx.ds.name,
            pid=os.getpid(),
            market=ctx.tc.app_id,
            distance_m=facts.distance_m(),
            bids_placed=facts.bids_placed(),
            jobs=facts.jobs(),
        )
        self._show_at(self.pos)
        self._last_status = 0.0
        self._last_beat = -STATUS_HEARTBEAT_S  # the first status is written and announced
        self._last_shown: tuple[object, ...] | None = None  # last status announced on the mesh
        self._last_body = ""  # last status.json written, but for `updated`
        self._last_credit_check = 0.0

    # -- jobs tracked ----------------------------------------------------------------------------
    def track(self, job_ids: Iterable[int]) -> None:
        self.tracked.update(job_ids)

    def scanned_up_to(self, counter: int, skip: set[int] | frozenset[int] = frozenset()) -> None:
        """Track every job up to the Template's job counter (the backstop of the event
        stream) but those in `skip` (already declined from their event)."""
        if counter > self.scanned:
            self.track(j for j in range(self.scanned + 1, counter + 1) if j not in skip)
            self.scanned = counter
            self.save_tracking()

    def save_tracking(self) -> None:
        self.ctx.facts.set_tracking(self.tracked, self.scanned)

    def record(self, job_id: int) -> JobRecord:
        rec = self.status.jobs.get(job_id)
        if rec is None:
            rec = self.status.jobs[job_id] = JobRecord(job_id=job_id)
        return rec

    def save_record(self, rec: JobRecord) -> None:
        self.status.jobs[rec.job_id] = rec
        self.ctx.facts.set_job(rec)

    def finish(self, job_id: int, rec: JobRecord) -> None:
        """Stop tracking a job; collect any refund the market credited us; out of the asset of
        a map we bought and delivered."""
        if rec.bids or rec.decision is Decision.WON:
            self.withdraw(IntentKeys.once(Purpose.WITHDRAW, job_id))
        if rec.decision is Decision.WON and rec.mode is Mode.BUY:
            self.close_out(job_id, rec.asset_id or rec.buy_asset)
        self.tracked.discard(job_id)
        self.save_record(rec)
        self.save_tracking()

    def count_bid(self, rec: JobRecord, price: int) -> None:
        """A bid of ours confirmed on chain."""
        rec.bids += 1
        rec.last_bid_microalgo = price
        self.status.bids_placed += 1
        self.ctx.facts.set_bids_placed(self.status.bids_placed)

    # -- commitments -----------------------------------------------------------------------------
    def _open_records(self) -> list[JobRecord]:
        return [r for r in self.status.jobs.values() if r.job_id in self.tracked]

    def committed(self) -> int:
        """Auctions this robot leads plus jobs it won and has not finished."""
        return sum(
            1
            for r in self._open_records()
            if r.working or (r.decision is Decision.BID and self._leading(r.job_id))
        )

    def reserved_maps(self) -> set[int]:
        """Listed maps an open buy bid or won buy job of ours will purchase."""
        return {
            r.buy_asset
            for r in self._open_records()
            if r.mode is Mode.BUY
            and r.buy_asset
            and r.outcome is Outcome.OPEN
            and r.decision in (Decision.BID, Decision.WON)
        }

    def _leading(self, job_id: int) -> bool:
        try:
            return self.ctx.tc.job(job_id).best_bidder == self.ctx.me.address
        except NotFoundError:
            return False

    # -- money -----------------------------------------------------------------------------------
    def collect_credits(self, now: float) -> None:
        """While idle, now and then withdraw what the Template credited us outside our own
        jobs' ends - a pioneer's resale commissions arrive whenever someone buys its map."""
        if now - self._last_credit_check < CREDIT_CHECK_S:
            return
        self._last_credit_check = now
        self.withdraw(IntentKeys.withdraw_idle(now))

    def close_out(self, job_id: int, asset_id: int) -> None:
        """Out of `asset_id` once our holding is empty (the bought map went to the client):
        its opt-in locked 0.1 Algo of our balance. Not out of our own mint (a creator cannot),
        nor while we still hold the map (a rejected or failed delivery: it is ours to reuse)."""
        ctx = self.ctx
        if not asset_id:
            return
        try:
            if asset_holding(ctx.algod, ctx.me.address, asset_id) != 0:
                return
            creator = asset_creator(ctx.algod, asset_id)
        except Exception as exc:  # algod down: skipped, the 0.1 Algo stays locked
            log.info("job %d: close-out of asset %d not checked (%s)", job_id, asset_id, exc)
            return
        if creator == ctx.me.address:
            return
        market = ctx.market
        intent = market.send(
            IntentKeys.once(Purpose.CLOSE_OUT, job_id),
            Purpose.CLOSE_OUT,
            lambda: market.build_close_out(asset_id, creator),
            {"asset": asset_id},
        )
        log.info("job %d: closed out of bought asset %d (%s)", job_id, asset_id, intent.state)

    def withdraw(self, key: str) -> None:
        """Withdraw whatever the Template credited us (refunds, MBRs, commissions), if any."""
        if self.ctx.journal.intents("pending", purpose=Purpose.WITHDRAW):
            return  # one on its way already takes all there is: a second would be refused
        rep = self.ctx.tc.reputation(self.ctx.me.address)
        if rep is not None and rep.refundable > 0:
            market = self.ctx.market
            intent = market.send(key, Purpose.WITHDRAW, market.build_withdraw)
            log.info("withdrew %d µAlgo refunds (%s)", rep.refundable, intent.state)

    # -- where the robot is and what it shows ------------------------------------------------------
    def moved_to(self, pos: tuple[float, float], driven_m: float) -> None:
        """The end of a drive: the new position and the distance, journalled."""
        self.status.distance_m += driven_m
        self.ctx.facts.set_distance_m(self.status.distance_m)
        self.pos[:] = [float(pos[0]), float(pos[1])]
        self._show_at(self.pos)
        self.ctx.facts.set_pos((self.pos[0], self.pos[1]))

    def moving(self, state: str, pos: tuple[float, float], job_id: int) -> None:
        """Progress of a drive (shown only: the drive is journalled when it ends)."""
        self._show_at(pos)
        self.state("driving" if state == "driving" else "mapping", job_id)
        self.publish_status()

    def _show_at(self, pos: tuple[float, float] | list[float]) -> None:
        st = self.status
        st.x_m, st.y_m = float(pos[0]), float(pos[1])
        st.lat, st.lon = self.ctx.frame.to_latlon(st.x_m, st.y_m)

    def state(self, state: RobotState, job_id: int | None = None) -> None:
        self.status.state = state
        self.status.job_id = job_id

    def publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < STATUS_EVERY_S:
            return
        self._last_status = now
        beat = force or now - self._last_beat >= STATUS_HEARTBEAT_S
        self.status.waiting = self.ctx.outages.waiting()
        mesh = self.ctx.mesh
        if mesh is not None:
            self.status.dropped_messages = mesh.drops.total
            self.status.dropped_reasons = mesh.dropped[-5:]
            self.status.dropped_by_reason = mesh.drops.stats()
            from mob.robot_client.mesh.transport import RobotStatus, key_expr

            tc = self.ctx.tc
            mesh_state = self.status.state if self.status.state != "starting" else "idle"
            shown = (mesh_state, self.status.lat, self.status.lon, self.status.job_id)
            if beat or shown != self._last_shown:
                try:
                    mesh.publish(
                        key_expr(tc.app_id, "status", self.ctx.me.address),
                        "status",
                        RobotStatus(
                            market=tc.app_id,
                            state=mesh_state,  # type: ignore[arg-type]
                            lat=self.status.lat,
                            lon=self.status.lon,
                            job_id=self.status.job_id,
                        ),
                    )
                    self._last_shown = shown
                except Exception as exc:  # status is best effort
                    log.debug("status not published: %s", exc)
        body = self.status.model_dump_json(exclude={"updated"})
        if beat or body != self._last_body:
            write_status(self.ctx.cfg.state_dir, self.status)
            self._last_body = body
        if beat:
            self._last_beat = now
