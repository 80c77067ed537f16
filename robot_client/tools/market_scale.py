"""`mob bench market --robots N --jobs M --clients K` (issue 19): the whole market at scale.

One embedded localnet, one IPFS node and one Zenoh router (`MarketDemo`'s), N robots of the
Table 4.7 datasheets spread over the jobs' region, each with a service radius (`place_robots`),
all but `daemons` of them agents of one `mob robot fleet` process (the daemon's code path; the
others daemons of their own, one process each), and K clients - each its own account and
journal - ordering M jobs on distinct cells at once. Every job must reach a final state; the audit must balance to
the µAlgo. The report: wall time from the first order to the last final state, auctions/s,
txns/s and blocks over that span, p50/p95 from request to settlement, and CPU and peak RSS of
the fleet, each daemon, the localnet and the clients' process (from /proc, so Linux only).
"""

from __future__ import annotations

import logging
import math
import os
import random
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

log = logging.getLogger(__name__)

ROBOT_FUNDS = 1_000_000_000
CLIENT_FUNDS = 20_000_000_000
RESERVE = 400_000_000


class ScaleOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    robots: int = Field(ge=1, le=1000)
    jobs: int = Field(ge=1, le=1000)
    clients: int = Field(ge=1, le=100)
    seed: int = Field(default=0, ge=0)
    time_scale: float = Field(default=60.0, gt=0, le=10_000)
    bid_window_s: int = Field(default=20, ge=3, le=3600)
    exec_window_s: int = Field(default=300, ge=10, le=86_400)
    review_window_s: int = Field(default=10, ge=3, le=86_400)
    poll_s: float = Field(default=1.0, gt=0, le=30)
    capacity: int = Field(
        default=2, ge=1, le=100, description="auctions led + jobs won at once, per robot"
    )
    stagger_s: float = Field(default=0.2, ge=0, le=60, description="between one order and the next")
    timeout_s: float = Field(default=1800.0, gt=0, le=86_400)
    block_interval_s: float = Field(
        default=0.5,
        ge=0,
        le=10,
        description="the localnet's batching: one block of every group queued in this many s "
        "(0: dev mode, a block per group - one evaluator run of ~0.1 s each)",
    )

    shared_reads: bool = Field(
        default=True,
        description="the fleet's agents share their reads of a round, and so do each "
        "client's orders",
    )
    shared_mesh: bool = Field(
        default=True, description="the fleet's agents share one Zenoh session to the router"
    )
    request_window: int = Field(
        default=34,
        ge=6,
        le=34,
        description="job ids each request references (above 6: calls to the client's "
        "box-reference carrier app), so concurrent requests do not race for 6 ids",
    )
    service_radius_m: float | None = Field(
        default=None,
        gt=0,
        le=100_000,
        description="every robot's operating area (`service_radius_m`); None: the smallest "
        "radius that leaves each job `min_in_range` robots able to do it",
    )
    min_in_range: int = Field(
        default=3,
        ge=1,
        le=1000,
        description="with the automatic radius: robots able to do each job within it (3: "
        "about 7 on average at 100 robots, near the thesis's 6-robot auctions)",
    )
    bidding: Literal["once", "descending"] = Field(
        default="once",
        description="the robots' `bidding`: once (Algorithm 1, each robot one bid at its "
        "price, on a Template with a 1 µAlgo step, as `mob demo`) or descending (thesis 4.3: "
        "re-bid one step under the best rival down to the floor - a price war per job)",
    )
    contention: Literal["none", "listen"] = Field(
        default="listen",
        description="the robots' `contention`: listen (announce, hold behind an announced "
        "rival; ours) or none (the thesis's protocol: every robot bids at once)",
    )

    listen_s: float = Field(
        default=0.0,
        ge=0.0,
        le=30.0,
        description="with contention listen: the robots' `intent_listen_s` (announce, wait "
        "up to this long - this x price / reserve - then send unless a lower rival was heard)",
    )

    daemons: int = Field(
        default=1,
        ge=0,
        le=100,
        description="robots that run as daemon processes of their own (`python -m "
        "mob.robot_client.robot`, what `mob robot run` runs) instead of fleet agents, so the "
        "row reports a daemon process's CPU and peak RSS",
    )

    retry_no_bids: int = Field(
        default=0,
        ge=0,
        le=10,
        description="each order requests a job that drew no bid again, up to this many "
        "times (`mob order run --retries N --retry-no-bids`; 0: an empty auction ends the "
        "order, as in the thesis)",
    )

    @model_validator(mode="after")
    def _clients_have_jobs(self) -> ScaleOptions:
        if self.clients > self.jobs:
            raise ValueError(f"clients: {self.clients} clients for {self.jobs} jobs")
        if self.daemons > self.robots:
            raise ValueError(f"daemons: {self.daemons} daemons for {self.robots} robots")
        return self


class ProcessUse(BaseModel):
    role: str
    pid: int
    cpu_s: float
    peak_rss_mb: float


class ScaleRow(BaseModel):
    robots: int
    jobs: int
    clients: int
    seed: int
    wall_s: float
    outcomes: dict[str, int]
    all_final: bool
    settled: int
    auctions_per_s: float
    txns: int
    txns_per_s: float
    blocks: int
    p50_settle_s: float | None
    p95_settle_s: float | None
    audit_balanced: bool | None
    processes: list[ProcessUse]
    rss_per_agent_mb: float | None  # the fleet's peak RSS over its agents
    startup_s: float
    fleet_agents: int = 0  # robots in the fleet (the others are daemons of their own)
    daemon_peak_rss_mb: float | None = None  # the largest peak RSS of a daemon process
    daemon_exits: list[int] = Field(default_factory=list)  # each daemon's exit code
    shared_reads: bool = True
    shared_mesh: bool = True
    contention: str = "listen"
    listen_s: float = 0.0  # the robots' intent_listen_s
    bidding: str = "once"
    service_radius_m: float | None = None  # the robots' operating area (None: every cell)
    in_range_mean: float | None = None  # robots able to do a job within it, mean over jobs
    in_range_min: int | None = None  # ... and the fewest any job had
    fleet_exit: int = 0  # the fleet's exit code: its worst agent's (0: every agent ran to the end)
    node_requests: int | None = None  # the fleet's reads sent to the node (shared reads only)
    read_hits: int | None = None  # ... and those answered from the round cache
    # the localnet's evaluator over the span (its /metrics): where a saturated node's time goes
    eval_runs: int = 0
    eval_s: float = 0.0
    rejected_runs: int = 0  # runs whose block go-algorand refused (a group taken out, re-run)
    rejected_s: float = 0.0
    retry_no_bids: int = 0  # the orders' retries of an empty auction
    first_attempt_settled: int = 0  # settled by the first request
    requests: int = 0  # job requests over all orders and attempts (jobs + re-requests)

    @property
    def passed(self) -> bool:
        """Every job final, the audit not unbalanced, the fleet and every daemon exited 0."""
        return (
            self.all_final
            and self.audit_balanced is not False
            and not self.fleet_exit
            and not any(self.daemon_exits)
        )


def _proc_use(role: str, pid: int) -> ProcessUse | None:
    """CPU seconds (user + system, children not included) and peak RSS of a live process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = os.sysconf("SC_CLK_TCK")
        cpu = (int(stat[11]) + int(stat[12])) / ticks
        status = Path(f"/proc/{pid}/status").read_text()
        hwm = next(int(ln.split()[1]) for ln in status.splitlines() if ln.startswith("VmHWM"))
    except (OSError, StopIteration, IndexError, ValueError):
        return None
    return ProcessUse(role=role, pid=pid, cpu_s=round(cpu, 2), peak_rss_mb=round(hwm / 1024, 1))


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    xs = sorted(values)
    return round(xs[min(len(xs) - 1, math.ceil(q * len(xs)) - 1)], 2)


class Placement(BaseModel):
    """Where the robots start and how far each may go: robots spread evenly over the disc
    that holds the jobs' cells, so that a job is near some robots and far from others."""

    starts: list[tuple[float, float]]  # lat, lon
    service_radius_m: float
    in_range: list[int]  # per job: robots able to do it within the radius, at their start


def place_robots(
    seed: int,
    cameras: list[bool],
    cells: list[str],
    needs_camera: list[bool],
    radius_m: float | None,
    min_in_range: int,
) -> Placement:
    """Seeded uniform starts over the jobs' disc (1 cell edge beyond the farthest centre);
    with `radius_m` None, the smallest whole-metre radius at which every job has
    `min_in_range` able robots (all of them when fewer exist). `cameras[i]`: robot i carries a
    hyperspectral camera; `needs_camera[j]`: job j is an imaging job."""
    from mob.robot_client.robot.config import DEFAULT_LANDER
    from mob.robot_client.robot.executor import Frame

    frame = Frame(DEFAULT_LANDER)
    centres = [frame.to_xy(*frame.grid.centre(c)) for c in cells]
    disc = max(math.hypot(x, y) for x, y in centres) + 4.0
    rng = random.Random(seed + 2)
    starts: list[tuple[float, float]] = []
    xy: list[tuple[float, float]] = []
    for _ in cameras:
        r, a = disc * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)
        lat, lon = frame.to_latlon(r * math.cos(a), r * math.sin(a))
        starts.append((round(lat, 7), round(lon, 7)))
        xy.append(frame.to_xy(*starts[-1]))  # what the robot itself will compute
    able = [
        sorted(math.dist(c, p) for p, cam in zip(xy, cameras, strict=True) if cam or not need)
        for c, need in zip(centres, needs_camera, strict=True)
    ]
    if radius_m is None:
        kth = [d[min(min_in_range, len(d)) - 1] for d in able if d]
        radius_m = float(max(1, math.ceil(max(kth, default=1.0))))
    return Placement(
        starts=starts,
        service_radius_m=radius_m,
        in_range=[sum(1 for x in d if x <= radius_m) for d in able],
    )


def _cells(seed: int, n: int) -> list[str]:
    """n distinct cells on rings 3.. around the lander's cell, seeded."""
    from mob.goldberg import MoonGrid
    from mob.robot_client.robot.config import DEFAULT_LANDER

    g = MoonGrid()
    home = g.cell(*DEFAULT_LANDER)
    pool: list[str] = []
    k = 3
    while len(pool) < 2 * n:
        pool += list(g.ring(home, k))
        k += 1
    return random.Random(seed).sample(pool, n)


def run_scale_row(opts: ScaleOptions, root: Path, say: Callable[[str], None]) -> ScaleRow:
    """One row of the benchmark under `root` (wiped first)."""
    from algosdk.v2client.algod import AlgodClient

    from mob.contracts.clients.template_client import TemplateClient, TemplateParams
    from mob.core.keys import write_key
    from mob.engine.datasheet import table_4_7
    from mob.engine.task import TaskKind
    from mob.localnet.phases import fetch_phases
    from mob.robot_client.chain.shared_reads import RoundCachedAlgod
    from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy, RetryPolicy
    from mob.robot_client.robot.config import DaemonConfig
    from mob.robot_client.robot.fleet import FleetConfig
    from mob.robot_client.tools.market_demo import (
        DemoOptions,
        MarketDemo,
        _audit_balance,
    )

    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    t0 = time.monotonic()
    demo = MarketDemo(root, DemoOptions(seed=opts.seed, auction=opts.bidding), say)
    try:
        algod, disp, ipfs_api, router = demo.start_infra(opts.block_interval_s)
        # single bids: any lower price must be able to bid (as `mob demo`), so a 1 µAlgo step
        step = {"step_bps": 0, "step_floor": 1} if opts.bidding == "once" else {}
        tc = TemplateClient.deploy(algod, disp, TemplateParams(min_duration=3, **step))
        amounts = [ROBOT_FUNDS] * opts.robots + [CLIENT_FUNDS] * opts.clients
        accounts = [  # a group holds at most 16 transactions
            a
            for i in range(0, len(amounts), 16)
            for a in demo.fund(algod, disp, amounts[i : i + 16], first=i)
        ]
        people, buyers_keys = accounts[: opts.robots], accounts[opts.robots :]
        sheets = table_4_7()
        kinds = [TaskKind.MAP, TaskKind.IMAGE]
        cells = _cells(opts.seed, opts.jobs)
        fleet_sheets = [sheets[i % len(sheets)] for i in range(opts.robots)]
        place = place_robots(
            opts.seed,
            [ds.hyperspectral for ds in fleet_sheets],
            cells,
            [kinds[j % 2] is TaskKind.IMAGE for j in range(opts.jobs)],
            opts.service_radius_m,
            opts.min_in_range,
        )
        say(
            f"robots spread over the jobs' region; service radius {place.service_radius_m:.0f} "
            f"m: {min(place.in_range)}-{max(place.in_range)} able robots in range of a job"
        )
        robots = []
        for i, (owner, start) in enumerate(zip(people, place.starts, strict=True)):
            ds = fleet_sheets[i]
            d = root / "robots" / f"r{i:03d}"
            d.mkdir(parents=True)
            robots.append(
                DaemonConfig(
                    datasheet=ds.name,
                    key_file=write_key(d / "owner.key", owner.private_key),
                    state_dir=d,
                    start=start,
                    app_id=tc.app_id,
                    algod_server=str(algod.algod_address),
                    algod_token=str(algod.algod_token),
                    ipfs_api=ipfs_api,
                    mesh_connect=[router],
                    time_scale=opts.time_scale,
                    terrain_seed=opts.seed,
                    poll_s=opts.poll_s,
                    capacity=opts.capacity,
                    contention=opts.contention,
                    intent_listen_s=opts.listen_s,
                    bidding=opts.bidding,
                    service_radius_m=place.service_radius_m,
                )
            )
        cfg_path = root / "fleet.json"
        reads_path = root / "fleet-reads.json"
        daemons = [f"daemon{i}" for i in range(opts.daemons)]
        for name, cfg, owner in zip(daemons, robots, people, strict=False):
            demo.spawn(name, cfg, owner.address)
        agents = robots[opts.daemons :]
        fleet = None
        if agents:
            fleet_cfg = FleetConfig(
                robots=agents,
                shared_reads=opts.shared_reads,
                shared_mesh=opts.shared_mesh,
                reads_file=reads_path,
            )
            cfg_path.write_text(fleet_cfg.model_dump_json())
            fleet = demo.spawn_fleet("fleet", cfg_path)
            say(f"fleet of {len(agents)} robot agents started (pid {fleet.pid})")
        if daemons:
            say(f"{len(daemons)} robot(s) as daemon processes of their own")
        demo.wait_robots([r.state_dir for r in robots], timeout_s=max(120.0, 2.0 * opts.robots))
        startup = time.monotonic() - t0
        say(f"all {opts.robots} agents follow the market ({startup:.1f} s)")
        # one algod client per company, as each client's own process would have: kept-alive
        # connections, and with shared reads its orders share their reads of a round (the
        # fleet's cache); else algosdk's own client, a connection per request
        cached = [
            RoundCachedAlgod(str(algod.algod_token), str(algod.algod_address))
            for _ in buyers_keys
            if opts.shared_reads
        ]
        client_algods: list[AlgodClient] = [*cached] or [algod] * len(buyers_keys)
        buyers = [
            Buyer(
                client_algods[k],
                tc.app_id,
                c,
                ipfs=demo.ipfs,
                mesh=None,
                orders_dir=root / "orders" / f"client{k}",
                request_window=opts.request_window,
                # the clients' requests in flight together stay within the id window
                max_requests_in_flight=max(1, opts.request_window // opts.clients),
            )
            for k, c in enumerate(buyers_keys)
        ]
        first_round = int(algod.status()["last-round"])  # type: ignore[call-overload]
        phases_before = fetch_phases(algod.algod_address, algod.algod_token)
        settle_s: list[float] = []
        lock = threading.Lock()
        done = 0

        retry = RetryPolicy(retries=opts.retry_no_bids, no_bids=True)

        def order(j: int) -> OrderResult:
            nonlocal done
            time.sleep(opts.stagger_s * j)
            req = OrderRequest(
                kind=kinds[j % 2],
                cell=cells[j],
                reserve_microalgo=RESERVE,
                bid_window_s=opts.bid_window_s,
                exec_window_s=opts.exec_window_s,
                review_window_s=opts.review_window_s,
            )
            t = time.monotonic()
            try:
                res = buyers[j % opts.clients].run(
                    req, policy=Policy.VERIFY, name=f"order-{j}", retry=retry
                )
            except Exception as exc:  # one failed order is a row's finding, not its end
                say(f"order {j} failed: {type(exc).__name__}: {exc}")
                log.warning("order %d failed", j, exc_info=True)  # where, for the kept logs
                res = OrderResult(
                    job_id=0,
                    kind=str(req.kind),
                    cell=req.cell,
                    reserve_microalgo=req.reserve_microalgo,
                    name=f"order-{j}",
                    outcome=f"error:{type(exc).__name__}",
                    reason=str(exc)[:300],
                )
            with lock:
                done += 1
                if res.outcome == "settled":
                    settle_s.append(time.monotonic() - t)
                again = f" (attempt {res.attempt + 1})" if res.attempt else ""
                say(f"{done}/{opts.jobs} final: order {j} {res.outcome}{again}")
            return res

        t_start = time.monotonic()
        # daemon threads, not a pool: on Ctrl-C / SIGTERM the `finally` below stops the
        # localnet, IPFS and the fleet at once instead of waiting for orders that can no
        # longer end, and the process exits without them
        slots: list[OrderResult | None] = [None] * opts.jobs
        threads = [
            threading.Thread(
                target=lambda j=j: slots.__setitem__(j, order(j)),
                name=f"order-{j}",
                daemon=True,
            )
            for j in range(opts.jobs)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=max(0.0, t_start + opts.timeout_s - time.monotonic()))
        if any(r is None for r in slots):
            raise TimeoutError(f"orders not final after {opts.timeout_s:.0f} s (timeout_s)")
        results = [r for r in slots if r is not None]
        wall = time.monotonic() - t_start
        last_round = int(algod.status()["last-round"])  # type: ignore[call-overload]
        phases = fetch_phases(algod.algod_address, algod.algod_token)
        (eval_runs, eval_s), (rejected_runs, rejected_s) = (
            _since(phases_before, phases, k) for k in ("evaluate", "rejected")
        )
        uses = [
            u
            for u in (
                _proc_use("fleet", fleet.pid) if fleet is not None else None,
                *(_proc_use("daemon", demo.procs[n].pid) for n in daemons),
                _proc_use("localnet", _localnet_pid(demo.localnet_dir)),
                _proc_use("clients", os.getpid()),
            )
            if u is not None
        ]
        outcomes: dict[str, int] = {}
        for r in results:
            outcomes[r.outcome] = outcomes.get(r.outcome, 0) + 1
        time.sleep(2.0)  # robots withdraw their refunds before the audit reads the chain
        index = demo.audit_index()
        index.sync(algod)  # every block once; the audit below reads the same index
        (span,) = index.rows(
            "SELECT COALESCE(SUM(txns), 0) AS txns FROM blocks WHERE round > ? AND round <= ?",
            [first_round, last_round],
        )
        txns = int(span["txns"])
        audit = _audit_balance(demo, algod)
        for c in cached:
            c.close()  # the clients' kept-alive connections
        stopping = ([fleet] if fleet is not None else []) + [demo.procs[n] for n in daemons]
        for proc in stopping:
            if proc.poll() is None:
                proc.terminate()  # the fleet's last counters are written on the way out
        exits = []
        for proc in stopping:
            try:
                exits.append(proc.wait(timeout=40))
            except Exception:
                proc.kill()
                exits.append(-9)
        fleet_exit = exits.pop(0) if fleet is not None else 0
        if fleet_exit:
            say(f"the fleet exited {fleet_exit}: an agent crashed or stopped (see fleet.log)")
        for name, code in zip(daemons, exits, strict=True):
            if code:
                say(f"{name} exited {code} (see robots/*/daemon.log)")
        reads = _read_json(reads_path)
        fleet_use = next((u for u in uses if u.role == "fleet"), None)
        final = {"settled", "rejected", "liquidated", "no_bids", "lapsed", "closed", "expired"}
        return ScaleRow(
            robots=opts.robots,
            jobs=opts.jobs,
            clients=opts.clients,
            seed=opts.seed,
            wall_s=round(wall, 2),  # the precision of the p50/p95 it bounds
            outcomes=outcomes,
            all_final=all(r.outcome in final for r in results),
            settled=outcomes.get("settled", 0),
            auctions_per_s=round(opts.jobs / wall, 3),
            txns=txns,
            txns_per_s=round(txns / wall, 1),
            blocks=last_round - first_round,
            p50_settle_s=_pct(settle_s, 0.5),
            p95_settle_s=_pct(settle_s, 0.95),
            audit_balanced=audit.get("audit_balanced"),
            processes=uses,
            rss_per_agent_mb=round(fleet_use.peak_rss_mb / len(agents), 1) if fleet_use else None,
            startup_s=round(startup, 1),
            fleet_agents=len(agents),
            daemon_peak_rss_mb=max(
                (u.peak_rss_mb for u in uses if u.role == "daemon"), default=None
            ),
            daemon_exits=exits,
            shared_reads=opts.shared_reads,
            shared_mesh=opts.shared_mesh,
            contention=opts.contention,
            listen_s=opts.listen_s,
            bidding=opts.bidding,
            service_radius_m=place.service_radius_m,
            in_range_mean=round(sum(place.in_range) / len(place.in_range), 1),
            in_range_min=min(place.in_range),
            fleet_exit=fleet_exit,
            node_requests=reads.get("requests") if opts.shared_reads else None,
            read_hits=reads.get("hits") if opts.shared_reads else None,
            eval_runs=eval_runs,
            eval_s=round(eval_s, 1),
            rejected_runs=rejected_runs,
            rejected_s=round(rejected_s, 1),
            retry_no_bids=opts.retry_no_bids,
            first_attempt_settled=sum(r.outcome == "settled" and not r.attempt for r in results),
            requests=sum(1 + r.attempt for r in results if r.job_id or r.attempts),
        )
    finally:
        demo.close()


def _since(
    before: dict[str, tuple[int, float]], after: dict[str, tuple[int, float]], phase: str
) -> tuple[int, float]:
    """(runs, seconds) of a node phase between two `/metrics` reads."""
    (n0, s0), (n1, s1) = before.get(phase, (0, 0.0)), after.get(phase, (0, 0.0))
    return n1 - n0, s1 - s0


def _read_json(path: Path) -> dict[str, int]:
    import json

    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


def _localnet_pid(data_dir: Path) -> int:
    try:
        return int((data_dir / "localnet.pid").read_text().strip())
    except (OSError, ValueError):
        return -1
