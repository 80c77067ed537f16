"""After the award: follow the job's Job app and do the work, through to the job's end.

    AWARDED   wait for FUNDED (escrow rekeyed to the Job app); past the deadline unfunded ->
              liquidate (LAPSED: the collateral comes back)
    FUNDED    get the map - buy the listed one the bid was priced on, or drive + cover the cell
              in the simulation, build the map, pin + mint it (publish journal) - and deliver
              the NFT
    DELIVERED the client confirms, or after the silent review window the robot claims
    final     the record's outcome; the bookkeeping withdraws the refunds

Each expensive or paying step is done once across restarts: the drive result and the minted or
bought asset are journal facts, the purchase and the delivery journalled groups. The map is
minted for the job (the publish journal keys on it), so a cell mapped again gets a new NFT.

A delivery that cannot succeed is never retried blindly: before the group is signed the robot
checks it holds the NFT. Not holding an NFT it did not mint for this job (a stale fact) it
re-plans and mints the job's own map; otherwise - and when algod refuses the delivery, or
building it fails `MAX_DELIVER_ATTEMPTS` times - it gives up, logs why once, records it as a
fact, and leaves the job to the client's liquidation at the deadline.
"""

from __future__ import annotations

import logging
from enum import StrEnum
from typing import TYPE_CHECKING

import h3
from pydantic import BaseModel, ConfigDict

from mob.contracts.clients.client_base import asset_holding
from mob.contracts.clients.job_client import JobClient, JobState
from mob.contracts.constants import FINAL_STATUSES, Status
from mob.contracts.constants import TaskKind as ChainKind
from mob.engine.make_or_buy import check_capability
from mob.engine.task import SPLITTABLE, Task, TaskKind
from mob.robot_client.chain.market import KINDS
from mob.robot_client.errors import DaemonError
from mob.robot_client.health.failure_policy import Service
from mob.robot_client.robot.bookkeeping import Books
from mob.robot_client.robot.context import RobotContext
from mob.robot_client.robot.executor import build_artifact, execute_task
from mob.robot_client.robot.facts import IntentKeys, Purpose
from mob.robot_client.robot.failpoints import Failpoint
from mob.robot_client.robot.record import JobRecord, Mode, Outcome
from mob.robot_client.robot.relay_hire import RelayHire
from mob.robot_client.robot.sub_jobs import SubJobs

if TYPE_CHECKING:
    from mob.robot_client.maps.publish_journal import PublishJournal

log = logging.getLogger(__name__)


class Purchase(StrEnum):
    BOUGHT = "bought"  # the NFT is ours: deliver it
    PENDING = "pending"  # the journalled purchase is in flight: the next tick settles it
    GONE = "gone"  # cannot be bought any more (sold, delisted, relisted dearer, refused)


class BuyResult(BaseModel):
    """What buying the listed map of a buy job came to."""

    model_config = ConfigDict(frozen=True)

    purchase: Purchase
    asset_id: int = 0  # when BOUGHT


PENDING = BuyResult(purchase=Purchase.PENDING)
GONE = BuyResult(purchase=Purchase.GONE)

#: Failed attempts at building / sending one job's delivery before the robot gives up on it.
MAX_DELIVER_ATTEMPTS = 3


class Delivery:
    def __init__(
        self,
        ctx: RobotContext,
        books: Books,
        relays: RelayHire | None = None,
        sub_jobs: SubJobs | None = None,
    ) -> None:
        self.ctx = ctx
        self.books = books
        self.relays = relays  # the reach check before a drive (a robot with a mesh scenario)
        self.sub_jobs = sub_jobs  # the sub-job orders of a hybrid job's bought parts
        self._pub_journal: PublishJournal | None = None
        self._deliver_failures: dict[int, int] = {}

    def follow(self, job_id: int, rec: JobRecord, now: float) -> None:
        """One look at the Job app of a job we won: act on its status, or note its outcome."""
        market = self.ctx.market
        jc = JobClient(self.ctx.algod, rec.job_app)
        try:
            st = jc.state()
        except Exception:  # the Job app was deleted by close_job: it is over
            if rec.outcome is Outcome.OPEN:
                rec.outcome = self._closed_outcome(rec)
            return
        if st.status == Status.AWARDED:
            self.books.state("bidding", job_id)
            if now > st.exec_deadline:
                market.send(
                    IntentKeys.retried(Purpose.LIQUIDATE, job_id, now),
                    Purpose.LIQUIDATE,
                    lambda: market.build_liquidate(jc, st),
                )
        elif st.status == Status.FUNDED:
            if self.ctx.faults.hit(Failpoint.NEVER_DELIVER):
                return
            if now > st.exec_deadline:
                return  # too late: the client liquidates and takes the collateral
            if self.ctx.facts.gave_up(job_id):
                return  # said why once; the client liquidates at the deadline
            self._execute(job_id, rec, jc, st)
        elif st.status == Status.DELIVERED:
            self.books.state("delivering", job_id)
            if now > st.review_deadline + 1:
                market.send(
                    IntentKeys.retried(Purpose.CLAIM, job_id, now),
                    Purpose.CLAIM,
                    lambda: market.build_claim(jc, st),
                )
        elif st.status in FINAL_STATUSES:
            rec.outcome = Outcome.of_status(st.status)
            log.info("job %d: %s", job_id, rec.outcome.value)

    def _closed_outcome(self, rec: JobRecord) -> Outcome:
        """Outcome of a job closed before we looked: where did our NFT end up?"""
        # a robot killed right after delivering has the asset in its journal's facts but not
        # yet in the record; restarted after the client closed the job, it must still tell
        asset = rec.asset_id or self.ctx.facts.asset(rec.job_id)
        if not asset:
            return Outcome.CLOSED
        rec.asset_id = asset
        for who, outcome in (
            (rec.client, Outcome.SETTLED),
            (self.ctx.me.address, Outcome.REJECTED),
        ):
            if who and asset_holding(self.ctx.algod, who, asset) == 1:
                return outcome
        return Outcome.CLOSED

    def _execute(self, job_id: int, rec: JobRecord, jc: JobClient, st: JobState) -> None:
        cell = h3.int_to_str(st.cell)
        kind = KINDS[ChainKind(st.kind)]
        asset_id = self.ctx.facts.asset(job_id)
        if not asset_id and rec.mode is Mode.BUY:
            bought = self._buy(job_id, rec)
            if bought.purchase is Purchase.PENDING:
                return
            if bought.purchase is Purchase.GONE:
                task = Task(task_id=str(job_id), kind=kind, cell=cell)
                if check_capability(self.ctx.ds, task):
                    log.error(
                        "job %d: the map is gone and %s cannot make it", job_id, self.ctx.ds.name
                    )
                    return  # the client liquidates and takes the collateral
                log.warning("job %d: the listed map is gone, making it instead", job_id)
                rec.mode = Mode.MAKE
                self.books.save_record(rec)
            else:
                asset_id = bought.asset_id
        if not asset_id and rec.mode is Mode.HYBRID and not self._parts_held(job_id, rec, st):
            return
        if not asset_id:
            if not self._drive(job_id, cell, kind, rec):
                return
            self.books.state("mapping", job_id)
            if not self.ctx.outages.due(Service.IPFS):
                return  # IPFS is down: try again once its backoff has passed
            asset_id = self._publish(job_id, cell, kind, st, rec)
            self.ctx.outages.ok(Service.IPFS)
        rec.asset_id = asset_id
        self.books.state("delivering", job_id)
        market = self.ctx.market
        key = IntentKeys.once(Purpose.DELIVER, job_id)
        if self.ctx.journal.get(key) is None and not self._deliverable(job_id, rec, asset_id):
            return
        try:
            intent = market.send(
                key, Purpose.DELIVER, lambda: market.build_deliver(jc, st, asset_id)
            )
        except OSError:
            raise  # algod unreachable: the daemon keeps following, nothing was refused
        except Exception as exc:
            n = self._deliver_failures.get(job_id, 0) + 1
            self._deliver_failures[job_id] = n
            if n >= MAX_DELIVER_ATTEMPTS:
                self._give_up(job_id, f"the delivery of asset {asset_id} failed {n} times: {exc}")
            else:
                log.warning("job %d: delivering asset %d failed (%d): %s", job_id, asset_id, n, exc)
            return
        if intent.state == "failed":
            self._give_up(job_id, f"algod refused the delivery of asset {asset_id}: {intent.error}")
            return
        delivered = [e for e in market.events(intent) if e["event"] == "Delivered"]
        log.info(
            "job %d: delivered asset %d (%s%s)",
            job_id,
            asset_id,
            intent.state,
            f", cid {delivered[-1]['cid']}" if delivered else "",
        )

    def _parts_held(self, job_id: int, rec: JobRecord, st: JobState) -> bool:
        """Whether every part a hybrid bid bought is held (its sub-job settled); while an order
        runs, False. A part that cannot be had is made instead when the robot can make it,
        else the job is given up (the client liquidates it at the deadline)."""
        if self.sub_jobs is None:
            return True
        self.books.state("buying", job_id)
        before = [p.model_dump() for p in rec.parts]
        ready = self.sub_jobs.parts_ready(job_id, rec, st.exec_deadline)
        if [p.model_dump() for p in rec.parts] != before:
            self.books.save_record(rec)
        if ready is None:
            failed = [p for p in rec.parts if p.outcome and not p.asset_id]
            cannot = [
                p.kind
                for p in failed
                if check_capability(self.ctx.ds, Task(task_id="p", kind=TaskKind(p.kind)))
            ]
            why = "; ".join(f"{p.kind} sub-job {p.outcome} {p.error}".strip() for p in failed)
            if cannot:
                self._give_up(job_id, f"{why}, and {self.ctx.ds.name} cannot make it")
                return False
            log.warning("job %d: %s: making the part itself", job_id, why)
            rec.mode, rec.parts = Mode.MAKE, [p for p in rec.parts if p.asset_id]
            self.books.save_record(rec)
            return True
        return ready

    def _deliverable(self, job_id: int, rec: JobRecord, asset_id: int) -> bool:
        """Whether we hold `asset_id` to deliver; if not, re-plan (mint this job's own map) or
        give up - never sign a delivery the ledger must refuse."""
        ctx = self.ctx
        if asset_holding(ctx.algod, ctx.me.address, asset_id) == 1:
            return True
        if rec.mode in (Mode.MAKE, Mode.HYBRID) and ctx.facts.minted(job_id) != asset_id:
            # not the NFT minted for this job (a fact from before maps were minted per job):
            # forget it, the next look mints the job's own map
            log.warning(
                "job %d: asset %d is not held and was not minted for this job: re-planning, "
                "minting the job's own map",
                job_id,
                asset_id,
            )
            ctx.facts.set_asset(job_id, 0)
            rec.asset_id = 0
            self.books.save_record(rec)
            return False
        what = "bought for" if rec.mode is Mode.BUY else "minted for"
        self._give_up(job_id, f"asset {asset_id} {what} this job is no longer held")
        return False

    def _give_up(self, job_id: int, reason: str) -> None:
        """Stop trying to deliver `job_id` (a journal fact, so a restart does not retry)."""
        self.ctx.facts.set_gave_up(job_id, reason)
        log.error(
            "job %d: giving up the delivery: %s (the client liquidates at the deadline)",
            job_id,
            reason,
        )

    def _drive(self, job_id: int, cell: str, kind: TaskKind, rec: JobRecord) -> bool:
        """Drive to the cell and cover it in the simulation, once (a journal fact); False when
        interrupted by a stop (the drive is then redone from the start position) or while the
        relay it hired is not funded yet (`relay_hire`)."""
        ctx = self.ctx
        done = ctx.facts.drive(job_id)
        if done is None:
            ctx.faults.crash(Failpoint.CRASH_AFTER_FUNDED, f"with job {job_id} funded")
            pos = (self.books.pos[0], self.books.pos[1])
            terrain = None
            if self.relays is not None and ctx.cfg.scenario is not None:
                self.relays.before_drive(job_id, cell, kind, pos)
                if not self.relays.ready(job_id):
                    return False  # its relay is not paid for yet: look again next tick
                terrain = self.relays.terrain  # drive on the DEM the radio sees
            spec = ctx.facts.spec(job_id)
            # parts the robot makes itself (a split job it did not buy a part of) come first:
            # the image a processing job processes
            made = [] if rec.mode is Mode.HYBRID or spec is None else list(spec.parts)
            kinds = [k for k in made if k in SPLITTABLE.get(kind, ())] + [kind]
            log.info(
                "job %d funded: driving to %s (%s)",
                job_id,
                cell,
                " + ".join(k.value for k in kinds),
            )
            for k in kinds:
                step = execute_task(
                    ctx.ds,
                    ctx.frame,
                    pos,
                    cell,
                    k,
                    time_scale=ctx.cfg.time_scale,
                    terrain_seed=ctx.cfg.terrain_seed,
                    terrain=terrain,
                    on_progress=lambda s, p: self.books.moving(s, p, job_id),
                    stop=ctx.stop_event.is_set,
                    spec=spec,
                )
                if ctx.stop_event.is_set():
                    return False
                done = step if done is None else done.then(step)
                pos = step.end
            assert done is not None
            ctx.facts.set_drive(job_id, done)
            self.books.moved_to(done.end, done.distance_m)
        rec.distance_m = done.distance_m
        return True

    def _buy(self, job_id: int, rec: JobRecord) -> BuyResult:
        """Buy the listed map this bid was priced on; GONE when it cannot be bought any more
        (sold to someone else, delisted, or relisted above what this job pays)."""
        ctx, market = self.ctx, self.ctx.market
        self.books.state("buying", job_id)
        key = IntentKeys.once(Purpose.BUY, job_id)
        if ctx.journal.get(key) is None:
            if rec.buy_price == 0:
                # priced on a map we hold (`ChainMapRegistry._owned`): reuse it, buy nothing
                if asset_holding(ctx.algod, ctx.me.address, rec.buy_asset) != 1:
                    return GONE
                log.info("job %d: delivering map asset %d we hold", job_id, rec.buy_asset)
                ctx.facts.set_asset(job_id, rec.buy_asset)
                return BuyResult(purchase=Purchase.BOUGHT, asset_id=rec.buy_asset)
            listing = ctx.tc.listing(rec.buy_asset)
            if listing is None or not listing.active or listing.seller == ctx.me.address:
                return GONE
            if listing.price > rec.buy_price:
                # relisted dearer after the bid was priced on it: making may now be cheaper
                log.warning(
                    "job %d: map relisted at %d > %d priced", job_id, listing.price, rec.buy_price
                )
                return GONE
        intent = market.send(
            key,
            Purpose.BUY,
            lambda: market.build_buy(rec.buy_asset, rec.buy_price),
            {"asset": rec.buy_asset, "max_price": rec.buy_price},
        )
        if intent.state == "pending":
            return PENDING
        if intent.state != "confirmed":
            log.warning("job %d: purchase %s (%s)", job_id, intent.state, intent.error)
            return GONE
        # once: the restart must finish the job
        ctx.faults.crash(
            Failpoint.CRASH_AFTER_BUY, f"right after buying for job {job_id}", once=key
        )
        sold = [e for e in market.events(intent) if e["event"] == "Sold"]
        log.info(
            "job %d: bought map asset %d for %s µAlgo (pioneer commission %s)",
            job_id,
            rec.buy_asset,
            sold[-1]["price"] if sold else "?",
            sold[-1]["commission"] if sold else "?",
        )
        ctx.facts.set_asset(job_id, rec.buy_asset)
        return BuyResult(purchase=Purchase.BOUGHT, asset_id=rec.buy_asset)

    def _publish(self, job_id: int, cell: str, kind: TaskKind, st: JobState, rec: JobRecord) -> int:
        """Build, pin and mint the job's own map, once (the asset is a journal fact; the
        publish journal keys on the job, so a restart reuses what it pinned or minted for it)."""
        ctx = self.ctx
        known = ctx.facts.asset(job_id)
        if known:
            return known
        from mob.robot_client.maps.publish import publish_map
        from mob.robot_client.maps.publish_journal import PublishJournal

        ipfs = ctx.ipfs()
        if ipfs is None:
            raise DaemonError("ipfs_api: no IPFS node reachable to publish the map")
        if self._pub_journal is None:
            self._pub_journal = PublishJournal(ctx.cfg.state_dir / "publish.jsonl")
        drive = ctx.facts.drive(job_id)
        art = build_artifact(
            cell,
            kind,
            ctx.cfg.lander,
            ctx.cfg.terrain_seed,
            job_app_id=st.app_id,
            provider=ctx.me.address,
            survey_time=drive.survey_time() if drive is not None else "",
            inputs=tuple(p.asset_id for p in rec.parts if p.asset_id),
        )
        res = publish_map(
            art,
            ipfs=ipfs,
            algod=ctx.algod,
            private_key=ctx.me.private_key,
            journal=self._pub_journal,
            job_app_id=st.app_id,
            price_microalgos=st.price,
            pioneer=ctx.tc.pioneer(st.cell, st.kind) is None,
        )
        ctx.facts.set_minted(job_id, res.asset_id)
        ctx.facts.set_asset(job_id, res.asset_id)
        log.info(
            "job %d: map %s %s as asset %d",
            job_id,
            res.map_cid,
            "already minted for this job" if res.reused else "minted",
            res.asset_id,
        )
        return res.asset_id
