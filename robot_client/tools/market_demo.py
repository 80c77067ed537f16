"""`mob demo`: the whole market of thesis Fig. 4.6 on one machine, in about two minutes.

Brings up the embedded localnet, an IPFS node and a Zenoh router; deploys a Template; starts
the first six Table 4.7 robots as separate daemon processes (each with its own owner account,
journal and state directory) on a ring around the lander; a client orders five tasks (mapping
and imaging) on cells near the lander; the robots bid, the winners drive and map in the
simulation, pin and mint their maps and deliver the NFTs; the client verifies each NFT and pays.
Then the make-or-buy "buy" path: the client lists one of its new maps on the Template's resale
market and a second client orders the same cell; the robots price the listed map below driving
there, the winner buys it (the pioneer earns its commission) and delivers it. The run ends with
a summary - who won what at what price, distance driven, NFTs minted, money flows - and stops
every process it started, also on failure or Ctrl-C.

By default a seed fixes the summary's `REPEATABLE_*` fields: the robots bid once each at their
price (Algorithm 1, `bidding="once"`, on a Template with a 1 µAlgo step), the orders come one
after the other, and the accounts are derived from the seed. `auction="descending"` and
`orders="concurrent"` run the thesis's continuous lower bids and overlapping orders instead.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, cast

from algosdk import account, transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, Field

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.template_client import TemplateClient, TemplateParams
from mob.core.net import free_port
from mob.engine.task import TaskKind
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
from mob.robot_client.errors import DemoError
from mob.robot_client.robot.config import DEFAULT_LANDER, Bidding, DaemonConfig
from mob.robot_client.robot.record import Decision
from mob.robot_client.robot.state import RobotStatusFile, read_status

log = logging.getLogger(__name__)

ROBOT_FUNDS = 1_000_000_000  # 1000 Algo per robot owner: collateral + fees + MBRs
CLIENT_FUNDS = 5_000_000_000
RESERVE = 400_000_000  # 400 Algo per task; the Table 4.7 robots price ~30 m tasks at ~210

#: The order in which the client posts its orders: one after the other (each waits for the
#: previous job to settle and the robots to be idle again), or staggered 1.5 s apart while the
#: earlier ones still run (the thesis's 20-60 s gaps, scaled; robots then price from wherever
#: their drive has got to, and job and asset ids follow the interleaving).
Orders = Literal["sequential", "concurrent"]

#: The summary's fields that a seed fixes under `auction="once"` and `orders="sequential"`:
#: same seed, same values, run after run. The rest (bids on chain, fees, rounds, balances net
#: of fees, elapsed time, and the asset and app ids, which Algorand numbers by the count of
#: transactions before them) depends on which bid reaches the chain first.
REPEATABLE_JOB_FIELDS = (
    "job",
    "kind",
    "cell",
    "winner",
    "mode",
    "price_algo",
    "offers",
    "distance_m",
    "nft",
    "verified",
    "outcome",
)
REPEATABLE_ROBOT_FIELDS = ("robot", "offers", "won", "completed", "distance_m", "earned_algo")
#: A robot's decisions that mean it priced the job under the reserve (it offered its price).
OFFERED = (Decision.BID, Decision.AT_FLOOR, Decision.WON, Decision.LOST)


class DemoOptions(BaseModel):
    seed: int = Field(default=7, ge=0)
    robots: int = Field(default=6, ge=1, le=9)
    tasks: int = Field(default=5, ge=1, le=10)
    time_scale: float = Field(default=40.0, gt=0, le=10_000)  # the daemons' own bound
    bid_window_s: int = Field(default=8, ge=3)
    exec_window_s: int = Field(default=120, ge=10)
    review_window_s: int = Field(default=15, ge=3)
    lander: tuple[float, float] = DEFAULT_LANDER
    timeout_s: float = Field(default=170.0, gt=0, le=86_400)
    resale: bool = Field(
        default=True,
        description="after the five orders, the client lists a map and a second client orders "
        "the same cell: a robot buys the existing map instead of making one",
    )
    resale_price_algo: float = Field(default=40.0, gt=0, le=RESERVE / 1e6)
    auction: Bidding = Field(
        default="once",
        description="how the robots bid: once (Algorithm 1, repeatable per seed) or "
        "descending (re-bid under the best rival down to the floor)",
    )
    orders: Orders = Field(default="sequential", description="sequential or concurrent orders")
    moves: bool = Field(
        default=False,
        description="then the market's other moves (`market_moves`): a robot that dies "
        "mid-task and its job re-auctioned, and a region order merged into one mosaic",
    )

    @property
    def repeatable(self) -> bool:
        """Whether a seed fixes the summary's `REPEATABLE_*` fields."""
        return self.auction == "once" and self.orders == "sequential"


def repeatable_view(summary: dict[str, Any]) -> dict[str, Any]:
    """The part of a demo summary a seed fixes (see `REPEATABLE_JOB_FIELDS`)."""
    rs = summary.get("resale") or {}
    return {
        "app_id": summary["app_id"],
        "jobs": [{k: j[k] for k in REPEATABLE_JOB_FIELDS} for j in summary["jobs"]],
        "robots": [{k: r[k] for k in REPEATABLE_ROBOT_FIELDS} for r in summary["robots"]],
        "resale": {k: v for k, v in rs.items() if k not in ("asset", "commission_algo")},
        "nfts_minted": summary["nfts_minted"],
        "settled": summary["settled"],
        "moves": _repeatable_moves(summary.get("moves")),
    }


def _repeatable_moves(moves: dict[str, Any] | None) -> dict[str, Any] | None:
    """What a seed fixes of `--moves`: the cells, who won each attempt and cell at what price,
    how each ended, and the mosaic's size (not job or asset ids, nor collateral net of fees)."""
    if not moves:
        return None
    ra, rg = moves["reauction"], moves["region"]
    m = rg.get("mosaic") or {}
    return {
        "reauction": {
            "cell": ra["cell"],
            "attempts": [(a["winner"], a["price_algo"], a["outcome"]) for a in ra["attempts"]],
            "excluded": ra["excluded"],
        },
        "region": {
            "cells": [(c["cell"], c["winner"], c["price_algo"], c["fate"]) for c in rg["cells"]],
            "mosaic": [m.get(k) for k in ("width_px", "height_px", "gap_pixels", "sources")],
        },
    }


def seeded_account(seed: int, i: int) -> tuple[str, str]:
    """(private key, address) of the demo's i-th account for `seed`: the same every run, so
    that addresses (and the single bids' tie-break, which hashes them) repeat with the seed.
    Demo accounts only: their keys are derivable from the seed by anyone."""
    import base64
    import hashlib

    from nacl.signing import SigningKey

    key = SigningKey(hashlib.sha256(f"mob-demo:{seed}:{i}".encode()).digest())
    sk = base64.b64encode(bytes(key) + bytes(key.verify_key)).decode()
    return sk, str(account.address_from_private_key(sk))  # type: ignore[no-untyped-call]


def fund_accounts(
    algod: AlgodClient, disp: Signer, amounts: list[int], seed: int | None = None, first: int = 0
) -> list[Signer]:
    """Accounts, one per amount, funded by `disp` in one group: new random ones, or with
    `seed` the same ones every run (`seeded_account`, numbered from `first`)."""
    out: list[Signer] = []
    atc = AtomicTransactionComposer()
    for i, amount in enumerate(amounts):
        if seed is None:
            sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
        else:
            sk, addr = seeded_account(seed, first + i)
        out.append(Signer(str(addr), str(sk)))
        pay = transaction.PaymentTxn(disp.address, suggested(algod), addr, amount)
        atc.add_transaction(twsig(pay, disp))
    execute(algod, atc)
    return out


def task_plan(opts: DemoOptions) -> list[tuple[TaskKind, str]]:
    """Five cells 3-5 rings (about 15-25 m) from the lander's cell, mapping and imaging."""
    from mob.goldberg import MoonGrid

    g = MoonGrid()
    rng = random.Random(opts.seed)
    home = g.cell(*opts.lander)
    ring = [c for k in (3, 4, 5) for c in g.ring(home, k)]
    cells = rng.sample(ring, opts.tasks)
    kinds = [TaskKind.MAP, TaskKind.IMAGE, TaskKind.MAP, TaskKind.IMAGE, TaskKind.MAP]
    return [(kinds[i % len(kinds)], c) for i, c in enumerate(cells)]


def robot_starts(
    opts: DemoOptions, n: int, outer_m: float = 20.0, jitter: float = 0.3
) -> list[tuple[float, float]]:
    """Robots on a ring of 6-`outer_m` m around the lander, evenly spread in angle give or
    take `jitter` rad, seeded."""
    from mob.goldberg import LocalTangentPlane
    from mob.robot_client.maps.artifact import MOON_RADIUS_M

    rng = random.Random(opts.seed + 1)
    plane = LocalTangentPlane(opts.lander[0], opts.lander[1], radius_m=MOON_RADIUS_M)
    out = []
    for i in range(n):
        a = 2 * math.pi * i / n + rng.uniform(-jitter, jitter)
        r = rng.uniform(6.0, outer_m)
        ll = plane.from_enu([r * math.cos(a)], [r * math.sin(a)])[0]
        out.append((round(float(ll[0]), 7), round(float(ll[1]), 7)))
    return out


class MarketDemo:
    """Owns every process and session the demo starts; `close()` stops them all."""

    def __init__(self, root: Path, opts: DemoOptions, say: Callable[[str], None]) -> None:
        self.root = root
        self.opts = opts
        self.say = say
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.localnet_dir = root / "localnet"
        self.ipfs_dir = root / "ipfs"
        self._router_stop = threading.Event()
        self._router: threading.Thread | None = None
        self.mesh: Any = None
        self.ipfs: Any = None
        self.names: dict[str, str] = {}
        self.logs: dict[str, Path] = {}  # process name -> its log
        self._index: Any = None

    def audit_index(self) -> Any:
        """The demo's own audit index (a temp file, removed by `close`): synced incrementally,
        so the resale lookup and the final balance read each block once."""
        if self._index is None:
            from mob.robot_client.audit.indexer import AuditIndex

            tmp = Path(os.environ.get("TMPDIR", "/tmp"))
            self._index = AuditIndex(tmp / f"mob-demo-audit-{os.getpid()}.sqlite")
        return self._index

    # -- infrastructure ------------------------------------------------------------------------
    def start_infra(self, block_interval_s: float = 0.0) -> tuple[AlgodClient, Signer, str, str]:
        from mob.localnet.funding import dispenser_key
        from mob.localnet.process import start as start_localnet
        from mob.robot_client.ipfs.client import IpfsClient
        from mob.robot_client.ipfs.node import start as start_ipfs
        from mob.robot_client.mesh.transport import run_router

        # no KMD or indexer: the demo signs with its own keys, and their fixed AlgoKit ports
        # would keep a second demo (or a running `mob localnet start`) from starting
        st = start_localnet(
            self.localnet_dir,
            port=free_port(),
            kmd_port=None,
            indexer_port=None,
            block_interval_s=block_interval_s,
        )
        self.say(f"localnet up on {st.algod_server} (round {st.round})")
        node = start_ipfs(self.ipfs_dir, api_port=None, swarm_port=None)
        assert node.api
        self.say(f"IPFS node up at {node.api}")
        router = f"tcp/127.0.0.1:{free_port()}"
        self._router = threading.Thread(
            target=run_router, args=([router], self._router_stop), daemon=True
        )
        self._router.start()
        time.sleep(0.3)
        self.say(f"Zenoh router listening on {router}")
        algod = AlgodClient(st.token, st.algod_server)
        sk = dispenser_key(self.localnet_dir)
        disp = Signer(str(account.address_from_private_key(sk)), sk)  # type: ignore[no-untyped-call]
        self.ipfs = IpfsClient(node.api)
        return algod, disp, node.api, router

    def open_mesh(self, router: str, private_key: str) -> Any:
        """The client's Zenoh session: it signs job announcements with the client's key."""
        from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

        self.mesh = MeshTransport(MeshConfig(connect=[router]), private_key)
        return self.mesh

    def fund(
        self, algod: AlgodClient, disp: Signer, amounts: list[int], first: int = 0
    ) -> list[Signer]:
        seed = self.opts.seed if self.opts.repeatable else None
        return fund_accounts(algod, disp, amounts, seed, first)

    def start_robots(
        self, algod: AlgodClient, app_id: int, owners: list[Signer], ipfs_api: str, router: str
    ) -> list[Path]:
        from mob.core.keys import write_key
        from mob.engine.datasheet import table_4_7

        sheets = table_4_7()[: len(owners)]
        starts = robot_starts(self.opts, len(owners))
        server = cast(str, algod.algod_address)
        token = cast(str, algod.algod_token)
        dirs = []
        for ds, owner, start in zip(sheets, owners, starts, strict=True):
            d = self.root / "robots" / ds.name
            d.mkdir(parents=True, exist_ok=True)
            key = write_key(d / "owner.key", owner.private_key)
            cfg = DaemonConfig(
                datasheet=ds.name,
                key_file=key,
                state_dir=d,
                start=start,
                lander=self.opts.lander,
                app_id=app_id,
                algod_server=server,
                algod_token=token,
                ipfs_api=ipfs_api,
                mesh_connect=[router],
                time_scale=self.opts.time_scale,
                terrain_seed=self.opts.seed,
                bidding=self.opts.auction,
            )
            self.spawn(ds.name, cfg, owner.address)
            dirs.append(d)
        return dirs

    def spawn(self, name: str, cfg: DaemonConfig, address: str) -> None:
        """Start robot daemon `name` as its own process on `cfg` (written to its state
        directory), logging to `daemon.log` there; `close` stops it."""
        d = cfg.state_dir
        (d / "config.json").write_text(cfg.model_dump_json(indent=1))
        self._popen(
            name, ["-m", "mob.robot_client.robot", str(d / "config.json")], d / "daemon.log"
        )
        self.names[address] = name

    def spawn_fleet(self, name: str, config: Path) -> subprocess.Popen[bytes]:
        """Start `mob robot fleet --config config` (every agent in one process), logging to
        `<name>.log` beside the config; `close` stops it."""
        log_path = config.with_name(f"{name}.log")
        return self._popen(name, ["-m", "mob", "robot", "fleet", "--config", str(config)], log_path)

    def _popen(self, name: str, args: list[str], log_path: Path) -> subprocess.Popen[bytes]:
        with open(log_path, "ab") as log_fh:  # the child keeps its own copy of the descriptor
            proc = subprocess.Popen(
                [sys.executable, *args],
                stdout=log_fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        self.procs[name], self.logs[name] = proc, log_path
        return proc

    def wait_robots(self, dirs: list[Path], timeout_s: float = 60.0) -> list[RobotStatusFile]:
        deadline = time.monotonic() + timeout_s
        while True:
            ready = []
            for d in dirs:
                try:
                    st = read_status(d)
                except Exception:
                    continue
                if st.state != "starting":
                    ready.append(st)
            if len(ready) == len(dirs):
                return ready
            for name, p in self.procs.items():
                if p.poll() is not None:
                    tail = self.logs[name].read_text(errors="replace")[-1500:]
                    raise DemoError(f"robot {name} exited with {p.returncode}:\n{tail}")
            if time.monotonic() > deadline:
                raise DemoError(f"only {len(ready)}/{len(dirs)} robots ready in {timeout_s:g}s")
            time.sleep(0.2)

    def wait_idle(self, dirs: list[Path], timeout_s: float = 60.0) -> None:
        """Until every robot is idle with no job open: the next order then finds each one where
        its last job left it, free to bid (sequential orders)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                sts = [read_status(d) for d in dirs]
            except Exception:
                sts = []
            if sts and all(
                s.state == "idle" and not any(j.working for j in s.jobs.values()) for s in sts
            ):
                return
            time.sleep(0.2)
        log.warning("robots not all idle after %.0f s; ordering anyway", timeout_s)

    def close(self) -> None:
        from mob.localnet.process import stop as stop_localnet
        from mob.robot_client.ipfs.node import stop as stop_ipfs

        if self._index is not None:
            path = self._index.path
            self._index.close()
            for suffix in ("", "-wal", "-shm"):
                Path(str(path) + suffix).unlink(missing_ok=True)

        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in self.procs.items():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                log.warning("robot %s did not stop; killing pid %d", name, p.pid)
                p.kill()
                p.wait(timeout=5)
        if self.procs:
            self.say(f"{len(self.procs)} robot daemons stopped")
        if self.mesh is not None:
            self.mesh.close()
        self._router_stop.set()
        if self._router is not None:
            self._router.join(timeout=5)
            self.say("Zenoh router stopped")
        if self.ipfs is not None:
            self.ipfs.close()
        if (self.ipfs_dir / "ipfs.pid").exists() or self.ipfs_dir.exists():
            stop_ipfs(self.ipfs_dir)
            self.say("IPFS node stopped")
        if self.localnet_dir.exists() and stop_localnet(self.localnet_dir):
            self.say("localnet stopped")


def _balances(algod: AlgodClient, addrs: list[str]) -> dict[str, int]:
    out = {}
    for a in addrs:
        out[a] = int(cast(dict[str, Any], algod.account_info(a, exclude="all"))["amount"])
    return out


def run_market_demo(
    root: Path, say: Callable[[str], None], opts: DemoOptions | None = None
) -> dict[str, Any]:
    """Run the demo under `root` (wiped first: it is the demo's own scratch space)."""
    opts = opts or DemoOptions()
    t0 = time.monotonic()
    # the client's award retries while the chain's clock catches up with the bid deadline are
    # expected; the robots' journals log them in their own daemon.log
    logging.getLogger("mob.robot_client.chain.journal").setLevel(logging.ERROR)
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    demo = MarketDemo(root, opts, lambda m: say(f"[{time.monotonic() - t0:5.1f}s] {m}"))
    with sigterm_as_ctrl_c():
        try:
            return _run(demo, opts, t0)
        finally:
            demo.close()


@contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (in the main thread), so the
    caller's `finally` stops what it started as on Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(*_: object) -> None:
    # once: a second SIGTERM (`timeout` forwarding its own, `pkill` matching parent and child)
    # must not cut the cleanup short and leave the localnet and IPFS running
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt


def _run(demo: MarketDemo, opts: DemoOptions, t0: float) -> dict[str, Any]:
    say = demo.say
    algod, disp, ipfs_api, router = demo.start_infra()
    # single bids: any lower price must be able to bid, so the step is 1 µAlgo (with the
    # default 1 % step a robot less than 1 % under the first bid could not bid at all)
    step = {"step_bps": 0, "step_floor": 1} if opts.auction == "once" else {}
    tc = TemplateClient.deploy(algod, disp, TemplateParams(min_duration=3, **step))
    say(f"Template deployed: app {tc.app_id}")
    people = demo.fund(algod, disp, [ROBOT_FUNDS] * opts.robots + [CLIENT_FUNDS] * 2)
    owners, client, client2 = people[:-2], people[-2], people[-1]
    dirs = demo.start_robots(algod, tc.app_id, owners, ipfs_api, router)
    say(f"started {len(dirs)} robot daemons: {', '.join(demo.procs)}")
    demo.wait_robots(dirs)
    say("all robots are following the market")
    parties = [o.address for o in owners] + [client.address, client2.address]
    before = _balances(algod, parties)
    # every order is journalled in its own state directory under the demo's scratch space
    buyer = Buyer(
        algod,
        tc.app_id,
        client,
        ipfs=demo.ipfs,
        mesh=demo.open_mesh(router, client.private_key),
        orders_dir=demo.root / "orders" / "client",
    )
    plan = task_plan(opts)
    name = demo.names.get

    shown: dict[int, int] = {}

    def progress(step: str, r: OrderResult) -> None:
        if step == "bid":
            b = r.bids[-1]
            if shown.get(r.job_id) == b.price_microalgo:
                return  # the same bid seen twice (block and signed Zenoh notice)
            shown[r.job_id] = b.price_microalgo
            say(f"job {r.job_id}: best bid {b.price_microalgo / 1e6:.3f} Algo by {name(b.bidder)}")
        elif step == "awarded":
            say(
                f"job {r.job_id}: awarded to {name(r.winner or '')} at "
                f"{r.price_microalgo / 1e6:.3f} Algo"
            )
        elif step in ("funded", "delivered"):
            extra = f" (asset {r.asset_id})" if step == "delivered" else ""
            say(f"job {r.job_id}: {step}{extra}")
        elif step == "verified":
            verdict = "passed" if r.verify_ok else f"FAILED {r.failed_checks}"
            say(f"job {r.job_id}: NFT {r.asset_id} verification {verdict}")
        elif step != "requested":
            say(f"job {r.job_id}: {step}")

    def request(kind: TaskKind, cell: str) -> OrderRequest:
        return OrderRequest(
            kind=kind,
            cell=cell,
            reserve_microalgo=RESERVE,
            bid_window_s=opts.bid_window_s,
            exec_window_s=opts.exec_window_s,
            review_window_s=opts.review_window_s,
        )

    def order(i: int) -> OrderResult:
        kind, cell = plan[i]
        if opts.orders == "concurrent":
            time.sleep(1.5 * i)  # clients do not post all at once (thesis: 20-60 s gaps, scaled)
        say(f"client orders {kind.value} of cell {cell}")
        return buyer.run(
            request(kind, cell), policy=Policy.VERIFY, progress=progress, name=f"order-{i + 1}"
        )

    if opts.orders == "sequential":
        results = []
        for i in range(len(plan)):
            demo.wait_idle(dirs)
            results.append(order(i))
    else:
        with ThreadPoolExecutor(max_workers=len(plan)) as pool:
            futures = [pool.submit(order, i) for i in range(len(plan))]
            remaining = opts.timeout_s - (time.monotonic() - t0)
            results = [f.result(timeout=max(1.0, remaining)) for f in futures]
    resale: dict[str, Any] | None = None
    if opts.resale:
        if opts.orders == "sequential":
            demo.wait_idle(dirs)
        resale = _resale(demo, algod, tc, buyer, client2, router, results, request, progress, opts)
        if resale is not None:
            results.append(resale.pop("result"))
    moves: dict[str, Any] | None = None
    if opts.moves:
        from mob.robot_client.tools.market_moves import run_moves

        demo.wait_idle(dirs)
        (lost,) = demo.fund(algod, disp, [ROBOT_FUNDS], first=len(people))
        parties.append(lost.address)
        before[lost.address] = ROBOT_FUNDS
        used = {r.cell for r in results}
        moves = run_moves(
            demo, algod, tc, buyer, lost, ipfs_api, router, dirs, used, progress, opts, RESERVE
        )
    time.sleep(opts.bid_window_s / 2 + 1)  # robots withdraw their refunds
    if moves is not None:  # the robot that died is one of the fleet (its collateral is gone)
        from mob.robot_client.tools.market_moves import LOST_ROBOT

        dirs = [*dirs, demo.root / "robots" / LOST_ROBOT]
    robots = [read_status(d) for d in dirs]
    after = _balances(algod, parties)
    clients = [client.address, client2.address]
    summary = _summary(demo, algod, tc, results, robots, before, after, clients)
    summary["resale"] = resale
    summary["moves"] = moves
    summary["elapsed_s"] = round(time.monotonic() - t0, 1)
    summary["seed"] = opts.seed
    summary["auction"] = opts.auction
    summary["orders"] = opts.orders
    summary["repeatable"] = opts.repeatable
    say(f"market demo finished in {summary['elapsed_s']} s")
    return summary


def _resale(
    demo: MarketDemo,
    algod: AlgodClient,
    tc: TemplateClient,
    buyer: Buyer,
    client2: Signer,
    router: str,
    results: list[OrderResult],
    request: Callable[[TaskKind, str], OrderRequest],
    progress: Callable[[str, OrderResult], None],
    opts: DemoOptions,
) -> dict[str, Any] | None:
    """Make or *buy*: the first client lists a map it paid for; a second client orders the
    same cell, and the robots price buying that map against driving there."""
    import h3

    say, name = demo.say, demo.names.get
    done = next((r for r in results if r.outcome == "settled" and r.kind == "map"), None)
    if done is None:
        say("resale skipped: no settled mapping job to resell")
        return None
    cell_int = int(h3.str_to_int(done.cell))
    price = int(opts.resale_price_algo * 1e6)
    tc.list_nft(buyer.client, done.asset_id, cell_int, 0, price)
    say(
        f"client lists map NFT {done.asset_id} of cell {done.cell} for {price / 1e6:.3f} Algo "
        f"(pioneer {name(done.winner or '')} earns {tc.params().commission_bps / 100:g} %)"
    )
    say(f"second client orders map of cell {done.cell}")
    from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

    # its own Zenoh session: announcements are signed by the client that posts the job
    with MeshTransport(MeshConfig(connect=[router]), client2.private_key) as mesh:
        second = Buyer(
            algod,
            tc.app_id,
            client2,
            ipfs=demo.ipfs,
            mesh=mesh,
            orders_dir=demo.root / "orders" / "client2",
        )
        res = second.run(
            request(TaskKind.MAP, done.cell), policy=Policy.VERIFY, progress=progress, name="resale"
        )
    sold = [e for e in _template_events(demo, algod, tc, "Sold") if e["asset"] == done.asset_id]
    return {
        "result": res,
        "asset": done.asset_id,
        "cell": done.cell,
        "pioneer": name(done.winner or "", ""),
        "list_price_algo": price / 1e6,
        "bought_by": name(sold[-1]["buyer"], "") if sold else "",
        "commission_algo": int(sold[-1]["commission"]) / 1e6 if sold else 0.0,
        "job": res.job_id,
        "outcome": res.outcome,
        "delivered_same_nft": res.asset_id == done.asset_id,
    }


def _template_events(
    demo: MarketDemo, algod: AlgodClient, tc: TemplateClient, event: str
) -> list[dict[str, Any]]:
    """`event`s the Template logged so far (the index follows the chain up to now first)."""
    index = demo.audit_index()
    index.sync(algod)
    rows = index.rows(
        "SELECT args FROM events WHERE app_id = ? AND name = ? ORDER BY round",
        [tc.app_id, event],
    )
    return [json.loads(r["args"]) for r in rows]


def _summary(
    demo: MarketDemo,
    algod: AlgodClient,
    tc: TemplateClient,
    results: list[OrderResult],
    robots: list[RobotStatusFile],
    before: dict[str, int],
    after: dict[str, int],
    clients: list[str],
) -> dict[str, Any]:
    names = demo.names
    jobs = []
    first_job_of: dict[int, int] = {}  # asset -> the job that minted it
    for r in results:
        won = next((s for s in robots if s.address == r.winner), None)
        rec = won.jobs.get(r.job_id) if won else None
        seen = [s.jobs[r.job_id] for s in robots if r.job_id in s.jobs]
        minted_by = first_job_of.setdefault(r.asset_id, r.job_id) if r.asset_id else None
        jobs.append(
            {
                "job": r.job_id,
                "kind": r.kind,
                "cell": r.cell,
                "outcome": r.outcome,
                "winner": names.get(r.winner or "", ""),
                "mode": rec.mode if rec else "",
                "price_algo": r.price_microalgo / 1e6,
                "bids": len(r.bids),
                # robots that priced it under the reserve (bid, or held back by a lower bid)
                "offers": sum(1 for x in seen if x.decision in OFFERED),
                "distance_m": round(rec.distance_m, 1) if rec else 0.0,
                "asset": r.asset_id,
                # which NFT, in words a seed repeats: a new one, or the one job N minted
                "nft": (
                    ""
                    if minted_by is None
                    else "new"
                    if minted_by == r.job_id
                    else f"job {minted_by}'s"
                ),
                "verified": r.verify_ok,
            }
        )
    awarded: dict[str, int] = {}
    for e in _template_events(demo, algod, tc, "JobAwarded"):
        awarded[e["provider"]] = awarded.get(e["provider"], 0) + 1
    fleet = []
    for s in robots:
        rep = tc.reputation(s.address)
        fleet.append(
            {
                "robot": names.get(s.address, s.robot),
                "bids": s.bids_placed,
                "offers": sum(1 for j in s.jobs.values() if j.decision in OFFERED),
                # from the chain, not the status: a robot that died may not have written it
                "won": awarded.get(s.address, 0),
                "distance_m": round(s.distance_m, 1),
                "completed": rep.completed if rep else 0,
                "earned_algo": (rep.earned if rep else 0) / 1e6,
                "net_algo": (after[s.address] - before[s.address]) / 1e6,
            }
        )
    money: dict[str, Any] = {
        "client_net_algo": sum(after[c] - before[c] for c in clients) / 1e6,
        "robots_net_algo": sum(after[s.address] - before[s.address] for s in robots) / 1e6,
    }
    money.update(_audit_balance(demo, algod))
    return {
        "app_id": tc.app_id,
        "jobs": jobs,
        "robots": fleet,
        # a bought map is delivered again, not minted again
        "nfts_minted": len({r.asset_id for r in results if r.asset_id}),
        "settled": sum(1 for r in results if r.outcome == "settled"),
        "money": money,
        "logs": str(demo.root / "robots"),
    }


def _audit_balance(demo: MarketDemo, algod: AlgodClient) -> dict[str, Any]:
    """Money flows of the whole chain from the audit index (every µAlgo, fees included)."""
    try:
        from mob.robot_client.audit.flows import balance_report

        index = demo.audit_index()
        index.sync(algod)
        rep = balance_report(index)
        return {
            "audit_rounds": [rep.first_round, rep.last_round],
            "audit_balanced": rep.balanced,
            "audit_total_net_microalgo": rep.total,
            "fees_microalgo": sum(p.fees for p in rep.parties.values()),
        }
    except Exception as exc:  # the audit index is another module; the demo still reports
        log.warning("audit summary unavailable: %s", exc)
        return {"audit_error": str(exc)}


def summary_json(summary: dict[str, Any]) -> str:
    return json.dumps(summary, indent=2)
