"""The robot bidder daemon (thesis Fig. 4.6, one robot of one owner in its own process).

Every tick it follows the Template on chain - the job counter and the box of every job it
tracks - so a job is found even when its Zenoh announcement is lost (the announcement only
wakes the loop early). Per job it runs a small state machine whose every step is either a
read of the chain or a journalled transaction (`mob.robot_client.chain.journal`); the steps
live with the phase they belong to and `RobotDaemon` only wires them and loops:

    `auction`       OPEN: price, bid, re-bid down to the floor; past the deadline award
    `delivery`      AWARDED .. final: follow the Job app; drive / buy, publish, deliver, claim
    `bookkeeping`   tracked jobs and their `record`s, capacity, refunds, `status.json`
    `facts`         every journal key; `failpoints` the fault tests' misbehaviour
    `relay_hire`    before a drive, BackPropagation's reach check; a RELAY order when needed
    `sub_jobs`      quotes of a split job's parts over Zenoh; a won part's sub-job order

A kill -9 at any point is safe: on restart `settle()` finishes every recorded group with its
identical bytes, the simulated drive result and the minted asset are journal facts, and the
state machine resumes from what the chain says. One daemon per state directory: a second one is
refused (an exclusive lock the kernel releases when the holder dies).

Outages follow `mob.robot_client.health.failure_policy`: algod down stops the tick and it is
retried with bounded backoff; IPFS down holds only the jobs that publish, the rest go on; a
Zenoh router away is shown (the session reconnects by itself; the chain alone is enough). All
of it shows in `status.json` (`waiting`). What cannot heal - disk full, corrupt journal - ends
the daemon with one line and exit code `EXIT_UNHEALABLE` for a supervisor (docs/faults.md).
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

from mob.contracts.clients.template_client import TemplateClient
from mob.contracts.constants import Status
from mob.contracts.constants import TaskKind as ChainKind
from mob.contracts.errors import ContractsError, NotFoundError
from mob.core.errors import InUseError
from mob.core.process import hold_lock
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.chain.market import KINDS, Market, chain_now
from mob.robot_client.errors import DaemonError, MessageRejected
from mob.robot_client.health.failure_policy import Fault, Service, Unhealable, classify
from mob.robot_client.robot.auction import Auction
from mob.robot_client.robot.bookkeeping import Books
from mob.robot_client.robot.config import DaemonConfig
from mob.robot_client.robot.context import RobotContext
from mob.robot_client.robot.delivery import Delivery
from mob.robot_client.robot.executor import Frame
from mob.robot_client.robot.record import Decision, Outcome
from mob.robot_client.robot.relay_hire import RelayHire
from mob.robot_client.robot.state import RobotStatusFile

log = logging.getLogger(__name__)


class RobotDaemon:
    def __init__(
        self, cfg: DaemonConfig, algod: AlgodClient | None = None, mesh_sessions: Any = None
    ) -> None:
        """`algod` / `mesh_sessions` (`MeshSessions`): a client and Zenoh sessions shared with
        other agents of the same process (`mob robot fleet`); by default the daemon has its own."""
        from mob.core.keys import load_key

        ds = cfg.robot_datasheet()  # first: a bad name is the likelier mistake
        me = load_key(cfg.key_file)
        algod = algod or algod_for(cfg)
        app_id = cfg.app_id or _deployed_app(algod)
        cfg.state_dir.mkdir(parents=True, exist_ok=True)
        self._lock_fd: int | None = None
        try:
            self._lock_fd = hold_lock(cfg.state_dir / LOCK_FILE)
        except InUseError as exc:
            raise DaemonError(f"state_dir: {exc}; one daemon per state directory") from None
        journal = TxnJournal(cfg.state_dir / "journal.sqlite")
        self.cfg, self.me, self.journal = cfg, me, journal
        self._mesh_sessions = mesh_sessions
        self.ctx = RobotContext(
            cfg=cfg,
            ds=ds,
            me=me,
            algod=algod,
            journal=journal,
            market=Market(algod, app_id, me, journal),
            frame=Frame(cfg.lander),
        )
        self.tc: TemplateClient = self.ctx.tc
        self.stop_event = self.ctx.stop_event
        self.params = self._until_reachable(self.tc.params)  # fails early: app_id no Template
        self.books = Books(self.ctx)
        self.status: RobotStatusFile = self.books.status
        self.auction = Auction(self.ctx, self.books)
        # jobs the event stream showed out of our range, not tracked (`declines_unseen`); kept
        # until the job counter passes them, then known by `books.scanned`. A restart before
        # that tracks them from the counter and declines them the long way.
        self._unseen: set[int] = set()
        self.relays = RelayHire(self.ctx, self.status)
        self.sub_jobs = self.auction.sub_jobs
        self.delivery = Delivery(self.ctx, self.books, self.relays, self.sub_jobs)
        self.wake = threading.Event()
        self._reporter: Any = None
        self._swept = time.monotonic()
        from mob.robot_client.chain.follower import EventFollower

        self.follower = EventFollower(algod, app_id, self.ctx.facts.follow_round())

    # -- lifecycle -----------------------------------------------------------------------------
    def run(self) -> None:
        if threading.current_thread() is threading.main_thread():  # an agent of a fleet: not
            signal.signal(signal.SIGTERM, lambda *_: self.stop_event.set())
            signal.signal(signal.SIGINT, lambda *_: self.stop_event.set())
        try:
            settled = self._until_reachable(lambda: self.journal.settle(self.ctx.algod))
            for i in settled or []:
                if i.state == "expired":
                    self.journal.forget_expired(i.key)
            if settled:
                log.info("settled %d pending intents after restart", len(settled))
            self._open_mesh()
            self.relays.resume_all()
            self.sub_jobs.resume_all()
            self._report_position()
            self.books.state("idle")
            log.info(
                "robot %s (%s) on Template %d at (%.1f, %.1f) m",
                self.ctx.ds.name,
                self.me.address,
                self.tc.app_id,
                *self.books.pos,
            )
            while not self.stop_event.is_set():
                self._guarded_tick()
                wait = max(self.cfg.poll_s, self.ctx.outages.delay(Service.ALGOD))
                self.wake.wait(wait)
                self.wake.clear()
        except Exception as exc:  # the one place an unhealable fault becomes `Unhealable`
            fault = classify(exc)
            if fault is not None and not fault.transient:
                raise Unhealable(fault.reason) from exc
            raise
        finally:
            self._shutdown()

    def _report_position(self) -> None:
        """In an emulated mesh, tell the emulator where this robot is, also mid-drive (its
        links follow the position)."""
        cfg = self.cfg
        if cfg.position_socket is None or cfg.mesh_host is None:
            return
        from mob.simulation.emulation.positions import PositionReporter

        st = self.books.status
        self._reporter = PositionReporter(
            cfg.position_socket, cfg.mesh_host, lambda: (st.x_m, st.y_m)
        ).start()
        log.info("reporting positions as mesh host %s", cfg.mesh_host)

    def _shutdown(self) -> None:
        self.auction.close()
        if self._reporter is not None:
            self._reporter.stop()
        try:
            self.books.state("offline")
            self.books.publish_status(force=True)
        except Exception as exc:  # a full disk: the pid going away says "not running"
            log.debug("last status not written: %s", exc)
        if self.ctx.mesh is not None:
            self.ctx.mesh.close()
        self.release()

    def release(self) -> None:
        """Close the journal and free the state directory (also for a daemon never run)."""
        self.journal.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # the next daemon on this state may start
            self._lock_fd = None

    def _until_reachable(self, call: Any) -> Any:
        """`call()`, retried with the failure policy's backoff while algod is unreachable
        (None if stopped meanwhile)."""
        outages = self.ctx.outages
        while True:
            try:
                out = call()
            except Exception as exc:
                fault = classify(exc)
                if fault is None or not fault.transient:
                    raise
                outages.failed(fault)
                if self.stop_event.wait(outages.delay(fault.service or Service.ALGOD)):
                    return None
                continue
            outages.ok(Service.ALGOD)
            return out

    def _guarded_tick(self) -> None:
        """One tick under the failure policy: a transient outage is waited out (with backoff,
        shown in the status), a refusal is logged, anything else - an unhealable fault, a bug -
        ends the loop (`run` says which)."""
        outages = self.ctx.outages
        try:
            self.tick()
            outages.ok(Service.ALGOD)
            self._sweep_pending()
        except Exception as exc:
            fault = classify(exc)
            if fault is not None and fault.transient:
                outages.failed(fault)
            elif fault is None and isinstance(exc, ContractsError):
                log.warning("tick: %s", exc)
            else:
                raise
        self._check_mesh()
        self.books.publish_status(force=bool(outages.waiting()))

    def _sweep_pending(self) -> None:
        """Finish intents left pending by an outage under a key no step asks for again (an
        award or claim key carries a time bucket): resent with identical bytes until they
        commit, are refused or pass their last valid round - never left pending for good."""
        now = time.monotonic()
        if now - self._swept < SWEEP_EVERY_S:
            return
        self._swept = now
        for i in self.journal.settle(self.ctx.algod, wait_rounds=2):
            if i.state == "expired":
                self.journal.forget_expired(i.key)
            log.info("swept intent %s: %s", i.key, i.state)

    def _check_mesh(self) -> None:
        """Zenoh reconnects by itself; we only show whether a router or peer is reachable."""
        mesh = self.ctx.mesh
        if mesh is None or not self.cfg.mesh_connect:
            return
        if mesh.connected():
            self.ctx.outages.ok(Service.ZENOH)
        elif not self.ctx.outages.down(Service.ZENOH) or self.ctx.outages.due(Service.ZENOH):
            where = ", ".join(self.cfg.mesh_connect)
            self.ctx.outages.failed(Fault(Service.ZENOH, f"no router or peer reachable at {where}"))

    def _open_mesh(self) -> None:
        cfg = self.cfg
        if not (cfg.mesh_connect or cfg.mesh_listen):
            return
        from mob.robot_client.mesh.transport import (
            JobAnnouncement,
            MeshConfig,
            MeshTransport,
            RobotStatus,
            key_expr,
        )
        from mob.robot_client.robot.hints import AnnouncementCheck

        try:
            mcfg = MeshConfig(connect=cfg.mesh_connect, listen=cfg.mesh_listen)
            shared = self._mesh_sessions
            session = shared.session_for(mcfg) if shared is not None else None
            mesh = MeshTransport(mcfg, self.me.private_key, session=session)
        except Exception as exc:  # the chain alone is enough to keep working
            log.warning("mesh unavailable, following the chain only: %s", exc)
            return
        self.ctx.mesh = mesh
        app_id = self.tc.app_id

        check = AnnouncementCheck(self.tc, lambda: self.books.scanned)

        def on_job(env: Any, body: JobAnnouncement) -> None:
            # any key signs validly: only a job that is on chain as announced counts
            try:
                why = check.why_false(body)
            except Exception as exc:  # algod unreachable: the tick finds a real job anyway
                why = f"cannot check it on chain ({type(exc).__name__})"
            if why is not None:
                self.status.announcements_dropped += 1
                raise MessageRejected(f"hint: announcement from {env.sender}: {why}")
            self.status.announcements_heard += 1
            if body.job_id not in self.books.tracked:
                log.info("heard announcement of job %d from %s", body.job_id, env.sender)
                self.wake.set()  # the chain is still the source of truth

        mesh.subscribe(key_expr(app_id, "job", "*"), "job", on_job)

        def on_status(env: Any, body: RobotStatus) -> None:
            # where the others are: BackPropagation's candidate relays (`relay_hire`)
            if body.market != app_id:
                raise MessageRejected(f"hint: status for market {body.market}, not {app_id}")
            self.relays.peers.heard_at(env.sender, body.lat, body.lon)
            self.status.peers_heard = self.relays.peers.heard

        mesh.subscribe(key_expr(app_id, "status", "*"), "status", on_status)
        # sub-job quotes (Algorithm 1 hybrid mode): answer asks, hear the quotes addressed to us
        if cfg.sub_jobs.answer:
            mesh.subscribe(key_expr(app_id, "quote_ask", "*"), "quote_ask", self.sub_jobs.heard_ask)
        mesh.subscribe(key_expr(app_id, "quote", "*", "*"), "quote", self.sub_jobs.heard_quote)
        if cfg.contention == "listen":
            from mob.robot_client.robot.bid_intents import BidIntents

            intents = BidIntents(self.me.address, app_id, cfg.intent_hold_s)
            mesh.subscribe(key_expr(app_id, "intent", "*"), "intent", intents.heard)
            self.auction.intents = intents
        mesh.declare_alive(f"mob/v1/{app_id}/alive/{self.me.address}")
        self.status.mesh = True

    # -- one tick ------------------------------------------------------------------------------
    def tick(self) -> None:
        books = self.books
        # the event stream finds new jobs (JobRequested); the job counter is the backstop for
        # jobs posted before the follower's first round
        try:
            for ev in self.follower.poll():
                if ev["event"] == "JobRequested" and int(ev["job_id"]) > books.scanned:
                    if self.auction.declines_unseen(ev):
                        self._unseen.add(int(ev["job_id"]))
                        continue
                    books.track([int(ev["job_id"])])
                    log.info("job %d requested on chain (round %d)", ev["job_id"], ev["round"])
            self.ctx.facts.set_follow_round(self.follower.next_round)
        except Exception as exc:  # blocks unavailable: the box poll below still finds jobs
            log.debug("event follower: %s", exc)
        books.scanned_up_to(self.tc.job_counter(), skip=self._unseen)
        self._unseen = {j for j in self._unseen if j > books.scanned}
        self.sub_jobs.answer_asks(self.auction)
        self.auction.reap()  # the answers to our bids sent on earlier ticks
        now = chain_now(self.ctx.algod)
        for job_id in sorted(books.tracked):
            if self.stop_event.is_set():
                break
            try:
                self.handle(job_id, now)
            except Exception as exc:
                fault = classify(exc)
                if fault is None or fault.service is not Service.IPFS:
                    raise
                self.ctx.outages.failed(fault)  # this job waits for IPFS; the others go on
        if not books.committed():
            books.state("idle")
            books.collect_credits(now)
            self.relays.return_if_done(books)  # back into reach after a job behind a ridge
        books.publish_status()

    def handle(self, job_id: int, now: float) -> None:
        """One step of one tracked job: the auction while OPEN, the Job app once we won."""
        books = self.books
        rec = books.record(job_id)
        try:
            job = self.tc.job(job_id)
        except NotFoundError:
            # closed (after settlement), cancelled or expired: nothing more to do but collect
            if rec.job_app and rec.working:
                self.delivery.follow(job_id, rec, now)
                if rec.outcome is Outcome.OPEN:
                    return
            if rec.outcome is Outcome.OPEN:  # never won: say it ended, unseen (no bids, expired)
                rec.outcome = Outcome.CLOSED
            books.finish(job_id, rec)
            return
        rec.client = job.client
        rec.kind = KINDS[ChainKind(job.kind)].value
        rec.cell = h3.int_to_str(job.cell)
        if job.status == Status.OPEN:
            self.auction.step(job, rec, now)
            if rec.decision is Decision.DECLINED and not rec.bids:
                # nothing of ours in it: stop looking at it every tick (at a hundred robots,
                # each following every job was the fleet's busiest loop)
                rec.outcome = Outcome.DECLINED
                books.finish(job_id, rec)
        elif job.best_bidder == self.me.address and job.job_app:
            rec.decision, rec.job_app, rec.price_microalgo = (
                Decision.WON,
                job.job_app,
                job.best_price,
            )
            self.delivery.follow(job_id, rec, now)
            if rec.outcome is not Outcome.OPEN:
                books.finish(job_id, rec)
        else:
            if rec.decision is Decision.BID:
                rec.decision = Decision.LOST
            if rec.outcome is Outcome.OPEN:  # a rival was awarded it (declined or outbid alike)
                rec.outcome = Outcome.LOST
            books.finish(job_id, rec)
        books.save_record(rec)


def algod_for(cfg: DaemonConfig) -> AlgodClient:
    """The node `cfg` names (`algod_server`), or the embedded localnet."""
    if cfg.algod_server:
        return AlgodClient(cfg.algod_token or "", cfg.algod_server)
    from mob.localnet.settings import algod_client

    return algod_client()  # type: ignore[no-any-return]


def _deployed_app(algod: AlgodClient) -> int:
    from mob.contracts.clients.deploy import deployed_app_id

    return deployed_app_id(algod)


def run_daemon(cfg: DaemonConfig) -> None:
    RobotDaemon(cfg).run()


LOCK_FILE = "daemon.lock"
SWEEP_EVERY_S = 5.0  # how often pending intents no step revisits are driven to an end


def exit_unhealable(exc: Unhealable) -> int:
    """Say why in one line (stderr and the log) and return the exit code for a supervisor."""
    from mob.robot_client.health.failure_policy import EXIT_UNHEALABLE

    line = f"robot daemon {os.getpid()} stopped at {time.strftime('%H:%M:%S')}: {exc}"
    log.critical("%s", line)
    return EXIT_UNHEALABLE
