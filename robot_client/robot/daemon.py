"""The robot bidder daemon (thesis Fig. 4.6, one robot of one owner in its own process).

Every tick it follows the Template on chain - the job counter and the box of every job it
tracks - so a job is found even when its Zenoh announcement is lost (the announcement only
wakes the loop early). Per job it runs a small state machine whose every step is either a
read of the chain or a journalled transaction (`mob.robot_client.chain.journal`):

    OPEN      price it once with the make-or-buy bidder (Algorithm 1); bid when it has spare
              capacity; re-bid one contract step below the best rival down to its floor
    deadline  the client awards; if it does not within a grace period, the winner awards
    AWARDED   wait for FUNDED (escrow rekeyed to the Job app); past the deadline unfunded ->
              liquidate (LAPSED: the collateral comes back)
    FUNDED    drive + cover the cell in the simulation, build the map, pin + mint (publish
              journal), deliver the NFT
    DELIVERED the client confirms, or after the silent review window the robot claims
    final     withdraw refunds (outbid collateral, MBR credits), stop tracking

A kill -9 at any point is safe: on restart `settle()` finishes every recorded group with its
identical bytes, the simulated drive result and the minted asset are journal facts, and the
state machine resumes from what the chain says.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from typing import Any

import h3
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer, asset_holding
from mob.contracts.clients.job_client import JobClient, JobState
from mob.contracts.clients.template_client import JobInfo, min_step
from mob.contracts.constants import FINAL_STATUSES, Status
from mob.contracts.constants import TaskKind as ChainKind
from mob.contracts.errors import ContractsError, NotFoundError
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.engine.cost_model import CostModel, CostParams, PricingPolicy
from mob.robot_client.engine.datasheet import Datasheet, get_datasheet
from mob.robot_client.engine.make_or_buy import (
    Bid,
    MakeOrBuyBidder,
    NoBid,
    RebidPolicy,
    check_capability,
)
from mob.robot_client.engine.task import Task, TaskKind, TaskSpec
from mob.robot_client.errors import DaemonError
from mob.robot_client.robot.chain import KINDS, Market, chain_now
from mob.robot_client.robot.config import DaemonConfig
from mob.robot_client.robot.executor import DriveResult, Frame, build_artifact, execute_task
from mob.robot_client.robot.map_registry import BUY_FEES_MICROALGO, ChainMapRegistry
from mob.robot_client.robot.state import JobRecord, RobotState, RobotStatusFile, write_status

log = logging.getLogger(__name__)

BID_MARGIN_S = 1.5  # do not start a bid this close to the deadline (it may land after it)
STATUS_EVERY_S = 1.0
CREDIT_CHECK_S = 5.0  # idle robots look for credited commissions / refunds this often


class _ZeroClock:
    def now(self) -> float:
        return 0.0


class _FramePlanner:
    """D_task: straight line from the robot to the cell centre; D_exec: the coverage path."""

    def __init__(self, frame: Frame, pos: list[float]) -> None:
        self.frame = frame
        self.pos = pos

    def task_distance_m(self, task: Task) -> float:
        if task.cell is None:
            return 0.0
        cx, cy = self.frame.task_waypoints(task.cell, TaskKind.IMAGE)[0]
        return float(((cx - self.pos[0]) ** 2 + (cy - self.pos[1]) ** 2) ** 0.5)

    def exec_distance_m(self, task: Task) -> float:
        if task.kind is not TaskKind.MAP or task.cell is None:
            return 0.0
        from mob.goldberg.coverage import exec_distance_m

        return exec_distance_m(task.cell, grid=self.frame.grid)


class RobotDaemon:
    def __init__(self, cfg: DaemonConfig, algod: AlgodClient | None = None) -> None:
        from mob.localnet.keys import load_key

        self.cfg = cfg
        self.ds: Datasheet = get_datasheet(cfg.datasheet)
        key = load_key(cfg.key_file)
        self.me = Signer(key.address, key.private_key)
        self.algod = algod or _algod(cfg)
        app_id = cfg.app_id or _deployed_app(self.algod)
        cfg.state_dir.mkdir(parents=True, exist_ok=True)
        self.journal = TxnJournal(cfg.state_dir / "journal.sqlite")
        self.market = Market(self.algod, app_id, self.me, self.journal)
        self.tc = self.market.tc
        self.params = self.tc.params()
        self.frame = Frame(cfg.lander)
        pos = self.journal.fact("pos")
        if pos is None:
            pos = list(self.frame.to_xy(*cfg.start)) if cfg.start else [0.0, 0.0]
            self.journal.set_fact("pos", pos)
        self.pos: list[float] = [float(pos[0]), float(pos[1])]
        pricing = PricingPolicy(margin=cfg.margin, usd_per_algo=cfg.usd_per_algo)
        self.bidder = MakeOrBuyBidder(
            self.me.address,
            self.ds,
            _FramePlanner(self.frame, self.pos),
            _ZeroClock(),
            cost_fn=CostModel(CostParams(pricing=pricing)),
            rebid_policy=RebidPolicy(floor_margin=max(0.0, cfg.floor_margin)),
            respect_reserve=True,
            registry=ChainMapRegistry(
                self.tc, self.me.address, self._ipfs_client, self._reserved_maps
            ),
        )
        self.stop_event = threading.Event()
        self.wake = threading.Event()
        self.tracked: set[int] = set(self.journal.fact("tracked", []))
        self.scanned = int(self.journal.fact("scanned", 0))
        self.status = RobotStatusFile(
            robot=self.ds.name,
            address=self.me.address,
            datasheet=self.ds.name,
            pid=os.getpid(),
            market=app_id,
            distance_m=float(self.journal.fact("distance_m", 0.0)),
            bids_placed=int(self.journal.fact("bids_placed", 0)),
            jobs={int(k): JobRecord(**v) for k, v in self.journal.fact("jobs", {}).items()},
        )
        self._set_pos(self.pos)
        from mob.robot_client.chain.follower import EventFollower

        self.follower = EventFollower(self.algod, app_id, self.journal.fact("follow_round"))
        self.mesh: Any = None
        self._last_status = 0.0
        self._last_credit_check = 0.0
        self._ipfs: Any = None
        self._pub_journal: Any = None

    # -- lifecycle -----------------------------------------------------------------------------
    def run(self) -> None:
        signal.signal(signal.SIGTERM, lambda *_: self.stop_event.set())
        signal.signal(signal.SIGINT, lambda *_: self.stop_event.set())
        settled = self.journal.settle(self.algod)
        for i in settled:
            if i.state == "expired":
                self.journal.forget_expired(i.key)
        if settled:
            log.info("settled %d pending intents after restart", len(settled))
        self._open_mesh()
        self._state("idle")
        log.info(
            "robot %s (%s) on Template %d at (%.1f, %.1f) m",
            self.ds.name,
            self.me.address,
            self.tc.app_id,
            *self.pos,
        )
        try:
            while not self.stop_event.is_set():
                try:
                    self.tick()
                except ContractsError as exc:
                    log.warning("tick: %s", exc)
                except OSError as exc:  # algod briefly unreachable: keep following
                    log.warning("tick: chain unreachable: %s", exc)
                self.wake.wait(self.cfg.poll_s)
                self.wake.clear()
        finally:
            self._state("offline")
            self._publish_status(force=True)
            if self.mesh is not None:
                self.mesh.close()
            self.journal.close()

    def _open_mesh(self) -> None:
        if not (self.cfg.mesh_connect or self.cfg.mesh_listen):
            return
        from mob.robot_client.mesh.transport import (
            JobAnnouncement,
            MeshConfig,
            MeshTransport,
            key_expr,
        )

        try:
            self.mesh = MeshTransport(
                MeshConfig(connect=self.cfg.mesh_connect, listen=self.cfg.mesh_listen),
                self.me.private_key,
            )
        except Exception as exc:  # the chain alone is enough to keep working
            log.warning("mesh unavailable, following the chain only: %s", exc)
            return

        def on_job(env: Any, body: JobAnnouncement) -> None:
            self.status.announcements_heard += 1
            if body.market == self.tc.app_id and body.job_id not in self.tracked:
                log.info("heard announcement of job %d from %s", body.job_id, env.sender)
                self.wake.set()  # the chain is still the source of truth

        self.mesh.subscribe(key_expr(self.tc.app_id, "job", "*"), "job", on_job)
        self.mesh.declare_alive(f"mob/v1/{self.tc.app_id}/alive/{self.me.address}")
        self.status.mesh = True

    # -- one tick ------------------------------------------------------------------------------
    def tick(self) -> None:
        # the event stream finds new jobs (JobRequested); the job counter is the backstop for
        # jobs posted before the follower's first round
        try:
            for ev in self.follower.poll():
                if ev["event"] == "JobRequested" and int(ev["job_id"]) > self.scanned:
                    self.tracked.add(int(ev["job_id"]))
                    log.info("job %d requested on chain (round %d)", ev["job_id"], ev["round"])
            self.journal.set_fact("follow_round", self.follower.next_round)
        except Exception as exc:  # blocks unavailable: the box poll below still finds jobs
            log.debug("event follower: %s", exc)
        counter = self.tc.job_counter()
        if counter > self.scanned:
            for job_id in range(self.scanned + 1, counter + 1):
                self.tracked.add(job_id)
            self.scanned = counter
            self._save_tracking()
        now = chain_now(self.algod)
        for job_id in sorted(self.tracked):
            if self.stop_event.is_set():
                break
            self.handle(job_id, now)
        if not self._committed():
            self._state("idle")
            self._collect_credits(now)
        self._publish_status()

    def _collect_credits(self, now: float) -> None:
        """While idle, now and then withdraw what the Template credited us outside our own
        jobs' ends - a pioneer's resale commissions arrive whenever someone buys its map."""
        if now - self._last_credit_check < CREDIT_CHECK_S:
            return
        self._last_credit_check = now
        self._withdraw(f"withdraw:idle:{int(now)}")

    def _withdraw(self, key: str) -> None:
        """Withdraw whatever the Template credited us (refunds, MBRs, commissions), if any."""
        rep = self.tc.reputation(self.me.address)
        if rep is not None and rep.refundable > 0:
            intent = self.market.send(key, "withdraw", self.market.build_withdraw)
            log.info("withdrew %d µAlgo refunds (%s)", rep.refundable, intent.state)

    def handle(self, job_id: int, now: float) -> None:
        rec = self._record(job_id)
        try:
            job = self.tc.job(job_id)
        except NotFoundError:
            # closed (after settlement), cancelled or expired: nothing more to do but collect
            if rec.job_app and rec.decision == "won" and not rec.outcome:
                self._follow_job_app(job_id, rec, None, now)
                if not rec.outcome:
                    return
            self._finish(job_id, rec)
            return
        rec.client = job.client
        rec.kind = KINDS[ChainKind(job.kind)].value
        rec.cell = h3.int_to_str(job.cell)
        if job.status == Status.OPEN:
            self._auction(job, rec, now)
        elif job.best_bidder == self.me.address and job.job_app:
            rec.decision, rec.job_app, rec.price_microalgo = "won", job.job_app, job.best_price
            self._follow_job_app(job_id, rec, job, now)
            if rec.outcome:
                self._finish(job_id, rec)
        else:
            if rec.decision.startswith("bid"):
                rec.decision, rec.outcome = "lost", "lost"
            self._finish(job_id, rec)
        self._save_record(rec)

    # -- auction -------------------------------------------------------------------------------
    def _auction(self, job: JobInfo, rec: JobRecord, now: float) -> None:
        me = self.me.address
        if now >= job.bid_deadline:
            # Algorithm 2 has the client award; a winner left waiting awards itself.
            if job.best_bidder == me and now >= job.bid_deadline + self.cfg.award_grace_s:
                self.market.send(
                    f"award:{job.job_id}:{int(now) // 3}",
                    "award",
                    lambda: self.market.build_award(job.job_id),
                )
            return
        if rec.decision.startswith("declined") or rec.decision == "at_floor":
            return
        if job.best_bidder == me:
            return
        if not rec.decision:
            self._price(job, rec)
            if rec.decision != "bid":
                return
        if self._committed() >= self.cfg.capacity or now > job.bid_deadline - BID_MARGIN_S:
            return
        assert rec.floor_microalgo is not None and rec.my_best_microalgo is not None
        if job.bid_count == 0:
            price = min(rec.my_best_microalgo, job.reserve)
        else:
            step = min_step(job.best_price, job.step_bps, job.step_floor)
            price = min(rec.my_best_microalgo, job.best_price - step)
        if price < job.min_price:
            # the job's floor: the Template refuses any lower bid (`bid_min_price`)
            price = job.min_price
            if job.bid_count > 0 and job.best_price - step < price:
                rec.decision = "at_floor"
                log.info("job %d: best %d is at the job's floor", job.job_id, job.best_price)
                return
        if price < rec.floor_microalgo or price <= 0:
            rec.decision = "at_floor"
            log.info(
                "job %d: rival at %d, my floor %d: stop",
                job.job_id,
                job.best_price,
                rec.floor_microalgo,
            )
            return
        self._bid(job, rec, price)

    def _price(self, job: JobInfo, rec: JobRecord) -> None:
        spec = self._spec(job)
        remaining = max(0.0, job.exec_deadline - chain_now(self.algod))
        task = Task(
            task_id=str(job.job_id),
            kind=KINDS[ChainKind(job.kind)],
            cell=h3.int_to_str(job.cell),
            spec=spec,
            deadline_s=remaining * self.cfg.time_scale,
            reserve_microalgo=job.reserve,
            client=job.client,
        )
        decision = self.bidder.make_or_buy_bid(task)
        if isinstance(decision, NoBid):
            rec.decision = f"declined:{decision.reason.value}"
            log.info("job %d: no bid (%s %s)", job.job_id, decision.reason.value, decision.detail)
            return
        assert isinstance(decision, Bid)
        rec.decision, rec.cost_usd = "bid", decision.cost_usd
        main = decision.components[0]
        rec.mode = main.mode
        if main.mode == "buy" and main.quote is not None and main.quote.asset_id:
            rec.buy_asset = main.quote.asset_id
            rec.buy_price = main.quote.price_microalgo - BUY_FEES_MICROALGO
        rec.my_best_microalgo, rec.floor_microalgo = (
            decision.price_microalgo,
            decision.floor_microalgo,
        )
        if self.cfg.fault == "never-deliver":
            # adversary: underbids its own cost and will never execute
            cost = self.bidder.pricing.price_microalgo(decision.cost_usd) / (1 + self.cfg.margin)
            low = max(1, int(cost * (1 + self.cfg.floor_margin)))
            rec.my_best_microalgo, rec.floor_microalgo = min(low, job.reserve), low
        log.info(
            "job %d (%s %s): %s, cost $%.3f, first bid %d µAlgo, floor %d",
            job.job_id,
            rec.kind,
            rec.cell,
            f"buy listed asset {rec.buy_asset}" if rec.mode == "buy" else "make",
            decision.cost_usd,
            rec.my_best_microalgo,
            rec.floor_microalgo,
        )

    def _spec(self, job: JobInfo) -> TaskSpec:
        """The client's job spec from IPFS, checked against the on-chain hash (or defaults)."""
        import hashlib
        import json

        cached = self.journal.fact(f"spec:{job.job_id}")
        if cached is not None:
            return TaskSpec(**cached)
        spec = TaskSpec()
        ipfs = self._ipfs_client()
        if ipfs is not None:
            try:
                raw = ipfs.cat(job.spec_cid, timeout=2.0, max_bytes=16_384)
                if hashlib.sha256(raw).digest() == job.spec_hash:
                    d = json.loads(raw)
                    spec = TaskSpec(
                        resolution_m=d.get("metres_per_pixel"), sensors=tuple(d.get("sensors", ()))
                    )
                else:
                    log.warning("job %d: spec %s does not match its hash", job.job_id, job.spec_cid)
            except Exception as exc:  # spec unreachable: price the defaults
                log.info("job %d: spec not readable (%s), using defaults", job.job_id, exc)
        self.journal.set_fact(f"spec:{job.job_id}", spec.model_dump(mode="json"))
        return spec

    def _bid(self, job: JobInfo, rec: JobRecord, price: int) -> None:
        self._state("bidding", job.job_id)
        # keyed by the auction state it answers: a bid refused because a rival got in first
        # (stale box references, step) is retried under a new key once the state moved on
        key = f"bid:{job.job_id}:{price}:{job.bid_count}"
        tried = self.journal.get(key)
        if tried is not None and tried.state != "pending":
            return
        intent = self.market.send(
            key,
            "bid",
            lambda: self.market.build_bid(job, price),
            {"job_id": job.job_id, "price": price},
        )
        if intent.state == "confirmed":
            rec.bids += 1
            rec.last_bid_microalgo = price
            self.status.bids_placed += 1
            self.journal.set_fact("bids_placed", self.status.bids_placed)
            placed = [e for e in self.market.events(intent) if e["event"] == "BidPlaced"]
            if placed:  # what the contract recorded: collateral taken, round of the bid
                ev = placed[-1]
                log.info(
                    "job %d: bid %d µAlgo, collateral %d, round %d (txn %s)",
                    job.job_id,
                    ev["price"],
                    ev["collateral"],
                    ev["round"],
                    intent.txids[-1],
                )
            else:
                log.info("job %d: bid %d µAlgo (txn %s)", job.job_id, price, intent.txids[-1])
            self._notice(job.job_id, price, intent.txids[-1])
        else:
            log.info("job %d: bid %d not taken (%s)", job.job_id, price, intent.error)

    def _notice(self, job_id: int, price: int, txid: str) -> None:
        if self.mesh is None:
            return
        from mob.robot_client.mesh.transport import BidNotice, key_expr

        try:
            self.mesh.publish(
                key_expr(self.tc.app_id, "bid", job_id, self.me.address),
                "bid",
                BidNotice(market=self.tc.app_id, job_id=job_id, price_microalgo=price, txid=txid),
            )
        except Exception as exc:  # informational only
            log.debug("bid notice not sent: %s", exc)

    # -- after the award -----------------------------------------------------------------------
    # award / claim / liquidate keys carry a 3-second bucket of the clock: the contract refuses
    # them until the chain's clock (the previous block's timestamp) passes the deadline, and a
    # refused group can never commit, so a later bucket may sign again; a second success is
    # impossible by contract (status checks), so nothing is duplicated.
    def _follow_job_app(self, job_id: int, rec: JobRecord, job: JobInfo | None, now: float) -> None:
        jc = JobClient(self.algod, rec.job_app)
        try:
            st = jc.state()
        except Exception:  # the Job app was deleted by close_job: it is over
            rec.outcome = rec.outcome or self._closed_outcome(rec)
            return
        if st.status == Status.AWARDED:
            self._state("bidding", job_id)
            if now > st.exec_deadline:
                self.market.send(
                    f"liquidate:{job_id}:{int(now) // 3}",
                    "liquidate",
                    lambda: self.market.build_liquidate(jc, st),
                )
        elif st.status == Status.FUNDED:
            if self.cfg.fault == "never-deliver":
                return
            if now > st.exec_deadline:
                return  # too late: the client liquidates and takes the collateral
            self._execute(job_id, rec, jc, st)
        elif st.status == Status.DELIVERED:
            self._state("delivering", job_id)
            if now > st.review_deadline + 1:
                self.market.send(
                    f"claim:{job_id}:{int(now) // 3}",
                    "claim",
                    lambda: self.market.build_claim(jc, st),
                )
        elif st.status in FINAL_STATUSES:
            rec.outcome = Status(st.status).name.lower()
            log.info("job %d: %s", job_id, rec.outcome)

    def _closed_outcome(self, rec: JobRecord) -> str:
        """Outcome of a job closed before we looked: where did our NFT end up?"""
        if not rec.asset_id:
            return "closed"
        for who, outcome in ((rec.client, "settled"), (self.me.address, "rejected")):
            if asset_holding(self.algod, who, rec.asset_id) == 1:
                return outcome
        return "closed"

    def _execute(self, job_id: int, rec: JobRecord, jc: JobClient, st: JobState) -> None:
        cell = h3.int_to_str(st.cell)
        kind = KINDS[ChainKind(st.kind)]
        asset_id = int(self.journal.fact(f"asset:{job_id}", 0))
        if not asset_id and rec.mode == "buy":
            bought = self._buy(job_id, rec, st)
            if bought == "pending":
                return  # the purchase is in flight: the next tick settles it
            if bought is None:
                if check_capability(self.ds, Task(task_id=str(job_id), kind=kind, cell=cell)):
                    log.error("job %d: the map is gone and %s cannot make it", job_id, self.ds.name)
                    return  # the client liquidates and takes the collateral
                log.warning("job %d: the listed map is gone, making it instead", job_id)
                rec.mode = "make"
                self._save_record(rec)
            else:
                asset_id = int(bought)
        if not asset_id:
            if not self._drive(job_id, cell, kind, rec):
                return
            self._state("mapping", job_id)
            asset_id = self._publish(job_id, cell, kind, st)
        rec.asset_id = asset_id
        self._state("delivering", job_id)
        intent = self.market.send(
            f"deliver:{job_id}", "deliver", lambda: self.market.build_deliver(jc, st, asset_id)
        )
        delivered = [e for e in self.market.events(intent) if e["event"] == "Delivered"]
        log.info(
            "job %d: delivered asset %d (%s%s)",
            job_id,
            asset_id,
            intent.state,
            f", cid {delivered[-1]['cid']}" if delivered else "",
        )

    def _drive(self, job_id: int, cell: str, kind: TaskKind, rec: JobRecord) -> bool:
        """Drive to the cell and cover it in the simulation, once (a journal fact); False when
        interrupted by a stop (the drive is then redone from the start position)."""
        done = self.journal.fact(f"exec:{job_id}")
        if done is None:
            if self.cfg.fault == "crash-after-funded":
                log.error("fault injection: crashing with job %d funded", job_id)
                os._exit(137)
            log.info("job %d funded: driving to %s (%s)", job_id, cell, kind.value)
            start = (self.pos[0], self.pos[1])
            result = execute_task(
                self.ds,
                self.frame,
                start,
                cell,
                kind,
                time_scale=self.cfg.time_scale,
                terrain_seed=self.cfg.terrain_seed,
                on_progress=lambda s, p: self._moving(s, p, job_id),
                stop=self.stop_event.is_set,
            )
            if self.stop_event.is_set():
                return False
            self.journal.set_fact(f"exec:{job_id}", result.model_dump(mode="json"))
            self.status.distance_m += result.distance_m
            self.journal.set_fact("distance_m", self.status.distance_m)
            self._set_pos(list(result.end))
            self.journal.set_fact("pos", self.pos)
            done = result.model_dump(mode="json")
        rec.distance_m = DriveResult(**done).distance_m
        return True

    def _buy(self, job_id: int, rec: JobRecord, st: JobState) -> int | str | None:
        """Buy the listed map this bid was priced on: its asset id, "pending" while the
        journalled purchase is in flight, None when it cannot be bought any more (sold to
        someone else, delisted, or relisted above what this job pays)."""
        self._state("buying", job_id)
        key = f"buy:{job_id}"
        if self.journal.get(key) is None:
            listing = self.tc.listing(rec.buy_asset)
            if listing is None or not listing.active or listing.seller == self.me.address:
                return None
            if listing.price > rec.buy_price:
                # relisted dearer after the bid was priced on it: making may now be cheaper
                log.warning(
                    "job %d: map relisted at %d > %d priced", job_id, listing.price, rec.buy_price
                )
                return None
        intent = self.market.send(
            key,
            "buy",
            lambda: self.market.build_buy(rec.buy_asset, rec.buy_price),
            {"asset": rec.buy_asset, "max_price": rec.buy_price},
        )
        if intent.state == "pending":
            return "pending"
        if intent.state != "confirmed":
            log.warning("job %d: purchase %s (%s)", job_id, intent.state, intent.error)
            return None
        if self.cfg.fault == "crash-after-buy" and not self.journal.fact(f"fault:{key}"):
            self.journal.set_fact(f"fault:{key}", True)  # once: the restart must finish the job
            log.error("fault injection: crashing right after buying for job %d", job_id)
            os._exit(137)
        sold = [e for e in self.market.events(intent) if e["event"] == "Sold"]
        log.info(
            "job %d: bought map asset %d for %s µAlgo (pioneer commission %s)",
            job_id,
            rec.buy_asset,
            sold[-1]["price"] if sold else "?",
            sold[-1]["commission"] if sold else "?",
        )
        self.journal.set_fact(f"asset:{job_id}", rec.buy_asset)
        return rec.buy_asset

    def _publish(self, job_id: int, cell: str, kind: TaskKind, st: JobState) -> int:
        known = self.journal.fact(f"asset:{job_id}")
        if known:
            return int(known)
        from mob.robot_client.maps.publish import publish_map
        from mob.robot_client.maps.publish_journal import PublishJournal

        ipfs = self._ipfs_client()
        if ipfs is None:
            raise DaemonError("ipfs_api: no IPFS node reachable to publish the map")
        if self._pub_journal is None:
            self._pub_journal = PublishJournal(self.cfg.state_dir / "publish.jsonl")
        art = build_artifact(cell, kind, self.cfg.lander, self.cfg.terrain_seed)
        pioneer = self.tc.pioneer(st.cell, st.kind) is None
        res = publish_map(
            art,
            ipfs=ipfs,
            algod=self.algod,
            private_key=self.me.private_key,
            journal=self._pub_journal,
            job_app_id=st.app_id,
            price_microalgos=st.price,
            pioneer=pioneer,
        )
        self.journal.set_fact(f"asset:{job_id}", res.asset_id)
        log.info("job %d: map %s minted as asset %d", job_id, res.map_cid, res.asset_id)
        return res.asset_id

    def _finish(self, job_id: int, rec: JobRecord) -> None:
        """Stop tracking a job; collect any refund the market credited us."""
        if rec.bids or rec.decision == "won":
            self._withdraw(f"withdraw:{job_id}")
        self.tracked.discard(job_id)
        self._save_record(rec)
        self._save_tracking()

    # -- bookkeeping ---------------------------------------------------------------------------
    def _committed(self) -> int:
        """Auctions this robot leads plus jobs it won and has not finished."""
        n = 0
        for r in self.status.jobs.values():
            if r.job_id not in self.tracked:
                continue
            won = r.decision == "won" and not r.outcome
            if won or (r.decision == "bid" and self._leading(r.job_id)):
                n += 1
        return n

    def _reserved_maps(self) -> set[int]:
        """Listed maps an open buy bid or won buy job of ours will purchase."""
        return {
            r.buy_asset
            for r in self.status.jobs.values()
            if r.job_id in self.tracked
            and r.mode == "buy"
            and r.buy_asset
            and not r.outcome
            and r.decision in ("bid", "won")
        }

    def _leading(self, job_id: int) -> bool:
        try:
            return self.tc.job(job_id).best_bidder == self.me.address
        except NotFoundError:
            return False

    def _record(self, job_id: int) -> JobRecord:
        rec = self.status.jobs.get(job_id)
        if rec is None:
            rec = self.status.jobs[job_id] = JobRecord(job_id=job_id)
        return rec

    def _save_record(self, rec: JobRecord) -> None:
        self.status.jobs[rec.job_id] = rec
        self.journal.set_fact(
            "jobs", {str(k): v.model_dump(mode="json") for k, v in self.status.jobs.items()}
        )

    def _save_tracking(self) -> None:
        self.journal.set_fact("tracked", sorted(self.tracked))
        self.journal.set_fact("scanned", self.scanned)

    def _ipfs_client(self) -> Any:
        if self._ipfs is None:
            from mob.robot_client.ipfs.client import IpfsClient, resolve_api

            try:
                self._ipfs = IpfsClient(resolve_api(self.cfg.ipfs_api))
            except Exception as exc:  # no node configured
                log.warning("no IPFS node: %s", exc)
                return None
        return self._ipfs

    def _set_pos(self, pos: list[float]) -> None:
        self.pos[:] = [float(pos[0]), float(pos[1])]
        lat, lon = self.frame.to_latlon(self.pos[0], self.pos[1])
        self.status.x_m, self.status.y_m, self.status.lat, self.status.lon = (
            self.pos[0],
            self.pos[1],
            lat,
            lon,
        )

    def _moving(self, state: str, pos: tuple[float, float], job_id: int) -> None:
        lat, lon = self.frame.to_latlon(pos[0], pos[1])
        self.status.x_m, self.status.y_m, self.status.lat, self.status.lon = (
            pos[0],
            pos[1],
            lat,
            lon,
        )
        self._state("driving" if state == "driving" else "mapping", job_id)
        self._publish_status()

    def _state(self, state: RobotState, job_id: int | None = None) -> None:
        self.status.state = state
        self.status.job_id = job_id

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < STATUS_EVERY_S:
            return
        self._last_status = now
        if self.mesh is not None:
            self.status.dropped_messages = len(self.mesh.dropped)
            self.status.dropped_reasons = self.mesh.dropped[-5:]
            from mob.robot_client.mesh.transport import RobotStatus, key_expr

            mesh_state = self.status.state if self.status.state != "starting" else "idle"
            try:
                self.mesh.publish(
                    key_expr(self.tc.app_id, "status", self.me.address),
                    "status",
                    RobotStatus(
                        market=self.tc.app_id,
                        state=mesh_state,  # type: ignore[arg-type]
                        lat=self.status.lat,
                        lon=self.status.lon,
                        job_id=self.status.job_id,
                    ),
                )
            except Exception as exc:  # status is best effort
                log.debug("status not published: %s", exc)
        write_status(self.cfg.state_dir, self.status)


def _algod(cfg: DaemonConfig) -> AlgodClient:
    if cfg.algod_server:
        return AlgodClient(cfg.algod_token or "", cfg.algod_server)
    from mob.localnet.settings import algod_client

    return algod_client()  # type: ignore[no-any-return]


def _deployed_app(algod: AlgodClient) -> int:
    from mob.contracts.clients.deploy import deployed_app_id

    return deployed_app_id(algod)


def run_daemon(cfg: DaemonConfig) -> None:
    RobotDaemon(cfg).run()
