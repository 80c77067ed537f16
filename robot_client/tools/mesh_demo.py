"""`mob demo --mesh`: the market running over the emulated lunar mesh (issue 13).

Every participant is a host of `mob mesh up` (`mob.simulation.emulation`): the lander (algod,
IPFS, the Zenoh router), one robot daemon per host, the ground station on Earth (the client,
2.5 s away each way). The demo shows what the thesis is about:

1. the client orders, from Earth, a map of a cell behind a crater ridge and a picture near the
   lander; an Earth blackout hits during the first auction;
2. the robot that wins the far cell checks, in its own daemon (`robot.relay_hire`), with
   BackPropagation (Algorithm 3, the offline experiment's code) on the scenario's DEM and the
   positions of the robots it hears over Zenoh, whether its goal stays in reach: it does not;
3. it hires the relay on the market: it requests a RELAY job (the relay point, a hold time, its
   own reserve) on the Template, as a client with its own key; the other robots price it with
   their cost model and bid; the winner drives to the relay point and holds it, and is paid
   when its job ends;
4. the far robot drives around the ridge (its drive plans on the same DEM) - cut off until the
   relay is in place - maps, and delivers through the relay; the client verifies from Earth
   and pays.

Processes: `run_mesh_demo` (root namespace) brings the mesh up and runs `inner` inside the
lander's namespace; `inner` starts the services and the daemons, and runs the client on the
ground host (`host-orders`), reporting what happens as it happens (the robots' relay
decisions from their `status.json`); afterwards the root process turns ns-3's captures into
flow statistics and topology pictures.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import random
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from mob.engine.task import TaskKind
from mob.robot_client.robot.config import DEFAULT_LANDER, RelayPolicy
from mob.robot_client.robot.executor import Frame
from mob.simulation.emulation.scenario import (
    EarthLinkSpec,
    HostSpec,
    MeshScenario,
    ResolvedRun,
    Ridge,
    TerrainSpec,
    WifiSpec,
)

log = logging.getLogger(__name__)

MODULE = "mob.robot_client.tools.mesh_demo"  # run as `python -m` inside the hosts
RESERVE = 400_000_000  # a picture near the lander (the Table 4.7 robots ask ~270-370)
FAR_RESERVE = 1_500_000_000  # the map behind the ridge, ~110 m away (they ask ~520-800)
RELAY_RESERVE = 4_000_000_000  # holding a relay point for 3600 s: they ask ~2300-12000
ROBOT_FUNDS = 5_000_000_000
CLIENT_FUNDS = 10_000_000_000  # the story's two orders, the plan's five; a fifth for client 2


class MeshDemoOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = Field(default=7, ge=0)
    robots: int = Field(default=4, ge=2, le=6)
    earth_delay_s: float = Field(default=2.5, ge=0, le=10, description="one way (thesis 3.2.2)")
    earth_kbps: float = Field(default=2048.0, gt=0)
    blackout_s: float = Field(default=8.0, gt=0, le=120)
    time_scale: float = Field(default=40.0, gt=0, le=1000)  # ns-3 follows drives at 4 Hz
    bid_window_s: int = Field(default=20, ge=5, le=600)
    exec_window_s: int = Field(default=420, ge=60, le=7200)
    # the Earth client needs ~35 s to verify and ~60 s to land its confirmation: a shorter
    # window lets the robot claim first (settled all the same, but the confirm is refused)
    review_window_s: int = Field(default=240, ge=10, le=3600)
    relay_hold_s: float = Field(
        default=3600.0,
        gt=0,
        description="simulated s (90 s wall at x40: the Earth client's funding, the drive, "
        "the map and its delivery)",
    )
    far_xy: tuple[float, float] = (105.0, 30.0)
    tasks: int = Field(
        default=5,
        ge=0,
        le=10,
        description="then the market demo's orders (`mob demo`'s plan) from the ground",
    )
    resale: bool = Field(
        default=True,
        description="with them, the far map resold: the ground lists it and a second client "
        "orders the same cell; a robot buys the map instead of driving behind the ridge again",
    )
    resale_price_algo: float = Field(default=40.0, gt=0, le=RESERVE / 1e6)
    timeout_s: float = Field(default=2400.0, gt=0, le=86_400)


def demo_scenario(opts: MeshDemoOptions) -> MeshScenario:
    """The lander, the ground station, robots on a ring of 15-25 m around the lander, and a
    crater ridge 55 m east that hides the far cell from the lander."""
    rng = random.Random(opts.seed + 1)
    hosts = [HostSpec(name="lander", role="lander"), HostSpec(name="ground", role="ground")]
    for i in range(opts.robots):
        a = 2 * math.pi * i / opts.robots + rng.uniform(-0.3, 0.3)
        r = rng.uniform(15.0, 25.0)
        hosts.append(
            HostSpec(name=f"r{i + 1}", x=round(r * math.cos(a), 2), y=round(r * math.sin(a), 2))
        )
    ridge = Ridge(x0=55.0, y0=-5.0, x1=55.0, y1=90.0, height_m=15.0, width_m=6.0)
    return MeshScenario(
        name="mesh-demo",
        seed=opts.seed,
        hosts=hosts,
        terrain=TerrainSpec(kind="flat", size_m=600.0, ridges=[ridge]),
        wifi=WifiSpec(pcap=True),
        earth=EarthLinkSpec(delay_s=opts.earth_delay_s, bandwidth_kbps=opts.earth_kbps),
    )


# -- orders placed from a host (the ground station, or a robot hiring a relay) ---------------
class HostOrder(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str
    kind: str
    cell: str
    reserve_microalgo: int
    hold_s: float | None = None
    delay_s: float = 0.0  # wait this long before placing it


class ResaleStep(BaseModel):
    """List a map NFT the host's client holds, then order its cell as a second client."""

    model_config = ConfigDict(extra="forbid")

    asset_id: int = Field(ge=1)
    cell: str
    price_microalgo: int = Field(gt=0)
    buyer_key_file: Path  # the second client
    reserve_microalgo: int = Field(gt=0)
    delay_s: float = Field(default=0.0, ge=0)


class HostOrders(BaseModel):
    """What `host-orders` runs inside a host: orders on a Template, over that host's links."""

    model_config = ConfigDict(extra="forbid")

    who: str
    key_file: Path
    app_id: int
    algod_server: str
    algod_token: str
    ipfs_api: str
    mesh_connect: list[str]
    orders_dir: Path
    orders: list[HostOrder]
    resale: ResaleStep | None = None
    bid_window_s: int
    exec_window_s: int
    review_window_s: int
    http_timeout_s: float = 60.0


def run_host_orders(
    cfg: HostOrders, emit: Callable[[dict[str, Any]], None]
) -> list[dict[str, Any]]:
    """Place every order of `cfg` and drive them to the end; every step is emitted as a JSON
    line. HTTP timeouts are sized for the Earth link; the failure policy rides out blackouts."""
    from mob.contracts.clients.client_base import Signer
    from mob.core.keys import load_key
    from mob.robot_client.chain.keepalive import KeepAliveAlgodClient
    from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
    from mob.robot_client.ipfs.client import IpfsClient
    from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

    k = load_key(cfg.key_file)
    sk = k.private_key
    me = Signer(k.address, sk)
    algod = KeepAliveAlgodClient(cfg.algod_token, cfg.algod_server, timeout_s=cfg.http_timeout_s)
    ipfs = IpfsClient(cfg.ipfs_api, timeout=cfg.http_timeout_s)
    mesh = MeshTransport(MeshConfig(connect=cfg.mesh_connect), sk)
    buyer = Buyer(algod, cfg.app_id, me, ipfs=ipfs, mesh=mesh, orders_dir=cfg.orders_dir)
    t0 = time.monotonic()

    def progress_of(who: str) -> Callable[[str, OrderResult], None]:
        return lambda step, r: progress(step, r, who)

    def progress(step: str, r: OrderResult, who: str = cfg.who) -> None:
        ev: dict[str, Any] = {
            "who": who,
            "t": round(time.monotonic() - t0, 1),
            "step": step,
            "job_id": r.job_id,
            "kind": r.kind,
            "cell": r.cell,
        }
        if step == "bid" and r.bids:
            ev.update(price=r.bids[-1].price_microalgo, bidder=r.bids[-1].bidder)
        if step == "awarded":
            ev.update(winner=r.winner, price=r.price_microalgo)
        if step == "delivered":
            ev.update(asset_id=r.asset_id)
        if step == "verified":
            ev.update(ok=r.verify_ok, failed=r.failed_checks)
        emit(ev)

    def request(o: HostOrder) -> OrderRequest:
        return OrderRequest(
            kind=TaskKind.parse(o.kind),
            cell=o.cell,
            reserve_microalgo=o.reserve_microalgo,
            bid_window_s=cfg.bid_window_s,
            exec_window_s=cfg.exec_window_s,
            review_window_s=cfg.review_window_s,
            hold_s=o.hold_s,
        )

    def say(step: str, **ev: Any) -> None:
        emit({"who": cfg.who, "t": round(time.monotonic() - t0, 1), "step": step, **ev})

    def one(o: HostOrder) -> dict[str, Any]:
        time.sleep(o.delay_s)
        say("ordering", kind=o.kind, cell=o.cell, name=o.name)
        r = buyer.run(request(o), policy=Policy.VERIFY, progress=progress, name=o.name)
        return r.model_dump(mode="json")

    def resell(rs: ResaleStep) -> dict[str, Any]:
        """Make or buy over the mesh: the client lists the map it paid for; a second client
        orders the same cell; the robots price buying it against driving there."""
        import h3

        time.sleep(rs.delay_s)
        buyer.tc.list_nft(me, rs.asset_id, int(h3.str_to_int(rs.cell)), 0, rs.price_microalgo)
        say("listed", asset_id=rs.asset_id, cell=rs.cell, price=rs.price_microalgo)
        k2 = load_key(rs.buyer_key_file)
        who2 = f"{cfg.who}, client 2"
        with MeshTransport(MeshConfig(connect=cfg.mesh_connect), k2.private_key) as mesh2:
            second = Buyer(
                algod,
                cfg.app_id,
                Signer(k2.address, k2.private_key),
                ipfs=ipfs,
                mesh=mesh2,
                orders_dir=cfg.orders_dir,
            )
            o = HostOrder(
                name="resale", kind="map", cell=rs.cell, reserve_microalgo=rs.reserve_microalgo
            )
            emit(
                {
                    "who": who2,
                    "t": round(time.monotonic() - t0, 1),
                    "step": "ordering",
                    "kind": "map",
                    "cell": rs.cell,
                    "name": "resale",
                }
            )
            r = second.run(
                request(o), policy=Policy.VERIFY, progress=progress_of(who2), name="resale"
            )
        out = r.model_dump(mode="json")
        out["resold_asset"] = rs.asset_id
        return out

    try:
        with ThreadPoolExecutor(max_workers=len(cfg.orders) + 1) as pool:
            futures = [pool.submit(one, o) for o in cfg.orders]
            if cfg.resale is not None:
                futures.append(pool.submit(resell, cfg.resale))
            return [f.result() for f in futures]
    finally:
        mesh.close()
        ipfs.close()
        algod.close()


# -- the orchestrator inside the lander ------------------------------------------------------
class Inner:
    def __init__(self, run: ResolvedRun, root: Path, opts: MeshDemoOptions) -> None:
        self.run, self.root, self.opts = run, root, opts
        self.t0 = time.monotonic()
        self.frame = Frame(DEFAULT_LANDER)
        self.events: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.names: dict[str, str] = {}  # address -> host
        self.snapshots: list[dict[str, Any]] = []
        self.relay_states: dict[str, Any] = {}  # host -> its RelayHireState

    def say(self, msg: str, **ev: Any) -> None:
        t = round(time.monotonic() - self.t0, 1)
        print(f"[{t:6.1f}s] {msg}", flush=True)
        with self.lock:
            self.events.append({"t": t, "msg": msg, **ev})

    # connectivity as the emulator's model links say, printed when it changes
    def watch_mesh(self) -> None:
        from mob.simulation.emulation.status import read_status

        lander = next(h.name for h in self.run.hosts if h.role == "lander")
        robots = [h.name for h in self.run.hosts if h.role == "robot"]
        last: dict[str, int | None] = {}
        path = self.run.run_dir / "ns3.status.json"
        while not self.stop.wait(0.5):
            st = read_status(path)
            hops = _hops(lander, st.get("links", []))
            for r in robots:
                h = hops.get(r)
                if r in last and last[r] != h:
                    if h is None:
                        self.say(
                            f"[mesh] {r} cut off from the lander (no route)", kind="cutoff", host=r
                        )
                        self.snapshot(st, f"{r} cut off")
                    elif last[r] is None:
                        via = _via(lander, r, st.get("links", []))
                        self.say(
                            f"[mesh] {r} reaches the lander again, {h} hop(s){via}",
                            kind="reconnect",
                            host=r,
                            hops=h,
                        )
                        self.snapshot(st, f"{r} back, {h} hops")
                last[r] = h
            if not self.snapshots and st.get("state") == "running":
                self.snapshot(st, "start")

    def snapshot(self, st: dict[str, Any], label: str) -> None:
        sim = float(st.get("sim_time_s", 0.0))
        self.snapshots.append(
            {
                "label": label,
                "sim_time_s": sim,
                "positions": st.get("positions", {}),
                "links": st.get("links", []),
            }
        )

    def run_demo(self) -> dict[str, Any]:

        from mob.core.keys import write_key
        from mob.engine.datasheet import table_4_7
        from mob.robot_client.tools.market_demo import fund_accounts
        from mob.robot_client.tools.mesh_market import LanderServices, start_robot

        opts, run = self.opts, self.run
        services = LanderServices(self.root)
        robots: dict[str, Any] = {}
        children: list[subprocess.Popen[str]] = []
        try:
            algod = services.start()
            self.say(
                f"lander: algod, IPFS and the Zenoh router up (algod port {services.algod_port})"
            )
            tc, disp = services.deploy(algod)
            self.say(f"Template deployed: app {tc.app_id}")
            hosts = [h for h in run.hosts if h.role == "robot"]
            people = fund_accounts(
                algod, disp, [ROBOT_FUNDS] * len(hosts) + [CLIENT_FUNDS, CLIENT_FUNDS // 5]
            )
            owners, client, client2 = people[:-2], people[-2], people[-1]
            sheets = table_4_7()
            # every robot knows the scenario (its DEM: it drives around the ridge; its radio:
            # its relay planner) and may hire a relay when a won task's goal is out of reach
            scn_file = self.root / "scenario.json"
            scn_file.write_text(run.scenario.model_dump_json(indent=1))
            relay = RelayPolicy(
                reserve_microalgo=RELAY_RESERVE,
                hold_s=opts.relay_hold_s,
                bid_window_s=max(8, opts.bid_window_s // 2),
                exec_window_s=opts.exec_window_s,
                review_window_s=opts.review_window_s,
            )
            for h, owner, ds in zip(hosts, owners, sheets, strict=False):
                robots[h.name] = start_robot(
                    run,
                    h.name,
                    services,
                    owner,
                    tc.app_id,
                    self.root,
                    datasheet=ds.name,
                    time_scale=opts.time_scale,
                    scenario=scn_file,
                    relay=relay,
                )
                self.names[owner.address] = h.name
            from mob.robot_client.tools.mesh_market import wait_ready

            for p in robots.values():
                wait_ready(p)
            self.say(
                f"{len(robots)} robot daemons up, each on its own mesh host: {', '.join(robots)}"
            )
            threading.Thread(target=self.watch_mesh, daemon=True).start()
            lander_ip = next(h.earth_ip for h in run.hosts if h.role == "lander")
            assert lander_ip is not None
            far_cell = self.frame.grid.cell(*self.frame.to_latlon(*opts.far_xy))
            near_xy = (-12.0, 14.0)
            near_cell = self.frame.grid.cell(*self.frame.to_latlon(*near_xy))
            ckey = write_key(self.root / "client.key", client.private_key)
            ground = HostOrders(
                who="ground",
                key_file=ckey,
                app_id=tc.app_id,
                orders_dir=self.root / "orders" / "ground",
                orders=[
                    HostOrder(
                        name="far-map", kind="map", cell=far_cell, reserve_microalgo=FAR_RESERVE
                    ),
                    HostOrder(
                        name="near-image",
                        kind="image",
                        cell=near_cell,
                        reserve_microalgo=RESERVE,
                        delay_s=5.0,
                    ),
                ],
                bid_window_s=opts.bid_window_s,
                exec_window_s=opts.exec_window_s,
                review_window_s=opts.review_window_s,
                http_timeout_s=60.0 + 4 * opts.earth_delay_s,
                **services.urls(lander_ip),
            )
            self.say(
                f"ground station (Earth, {opts.earth_delay_s:g} s away) orders a map of cell "
                f"{far_cell} behind the ridge and a picture of {near_cell}"
            )
            gproc = self.spawn_orders("ground", ground)
            children.append(gproc)
            threading.Thread(target=self.relay_lines, args=(gproc, "ground"), daemon=True).start()
            threading.Thread(target=self.watch_relays, args=(robots,), daemon=True).start()
            threading.Thread(
                target=self.blackout_during_first_auction, args=(tc,), daemon=True
            ).start()
            deadline = time.monotonic() + opts.timeout_s
            while gproc.poll() is None:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the demo did not finish in {opts.timeout_s:g} s")
                time.sleep(0.5)
            # the RELAY order ends after the far job: the relay is paid when its hold is over
            while not self.relays_done():
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the relay order did not end in {opts.timeout_s:g} s")
                time.sleep(0.5)
            for c in children:
                c.wait(timeout=max(1.0, deadline - time.monotonic()))
            results = self.read_results("ground")
            market: list[dict[str, Any]] = []
            if opts.tasks or opts.resale:
                market = self.market_plan(ground, results, client2, deadline)
            time.sleep(3.0)
            relay_results = self.relay_results()
            self.stop.set()
            audit = self.audit(algod, tc.app_id)
            status = {n: p.status().model_dump(mode="json") for n, p in robots.items()}
            return {
                "app_id": tc.app_id,
                "far_cell": far_cell,
                "near_cell": near_cell,
                "orders": results,
                "market_orders": [r for r in market if r.get("name") != "resale"],
                "resale": next((r for r in market if r.get("name") == "resale"), None),
                "relay_orders": relay_results,
                "robots": {
                    n: {
                        "address": s["address"],
                        "datasheet": s["datasheet"],
                        "distance_m": s["distance_m"],
                        "state": s["state"],
                    }
                    for n, s in status.items()
                },
                "names": self.names,
                "events": self.events,
                "snapshots": self.snapshots,
                "audit": audit,
            }
        finally:
            self.stop.set()
            for c in children:
                if c.poll() is None:
                    c.terminate()
            for p in robots.values():
                p.stop()
            services.stop()

    def market_plan(
        self,
        ground: HostOrders,
        story: list[dict[str, Any]],
        client2: Any,
        deadline: float,
    ) -> list[dict[str, Any]]:
        """`mob demo`'s market over the mesh, from the ground: its orders on cells 3-5 rings
        around the lander (`market_demo.task_plan`, same seed), and the far map resold - the
        ground lists the NFT it paid for and a second client orders the same cell, so a robot
        prices buying the map against driving behind the ridge again."""
        from mob.core.keys import write_key
        from mob.robot_client.tools.market_demo import DemoOptions, task_plan

        opts = self.opts
        plan = (
            task_plan(DemoOptions(seed=opts.seed, tasks=opts.tasks, lander=DEFAULT_LANDER))
            if opts.tasks
            else []
        )
        # one auction after the other: a robot leads one auction at a time, so five at once
        # need five distinct leaders among the robots in reach (two are far off by now, behind
        # the ridge and at the relay point) and a job can close with no bid
        gap = opts.bid_window_s + 5.0
        far = next((r for r in story if r.get("name") == "far-map"), None)
        resale = None
        if opts.resale and far is not None and far.get("outcome") == "settled":
            resale = ResaleStep(
                asset_id=far["asset_id"],
                cell=far["cell"],
                price_microalgo=round(opts.resale_price_algo * 1e6),
                buyer_key_file=write_key(self.root / "client2.key", client2.private_key),
                reserve_microalgo=RESERVE,
                # after the plan's auctions: a robot is free to buy it
                delay_s=gap * len(plan) + 10.0 if plan else 0.0,
            )
        elif opts.resale:
            self.say("resale skipped: the far map did not settle")
        if not plan and resale is None:
            return []
        self.say(
            f"the market demo's plan over the mesh: {len(plan)} orders from the ground"
            + (f", and the far map resold at {opts.resale_price_algo:g} Algo" if resale else "")
        )
        # the pictures first: four of the six robots carry the camera and a robot leads one
        # auction at a time, so maps posted first can take every camera robot in reach (the
        # robots that went behind the ridge and to the relay point price a picture near the
        # lander above its reserve) and leave a picture with no bid
        order = sorted(range(len(plan)), key=lambda i: plan[i][0] is not TaskKind.IMAGE)
        cfg = ground.model_copy(
            update={
                "who": "ground",
                "orders": [
                    HostOrder(
                        name=f"order-{i + 1}",
                        kind=plan[i][0].value,
                        cell=plan[i][1],
                        reserve_microalgo=RESERVE,
                        delay_s=gap * k,
                    )
                    for k, i in enumerate(order)
                ],
                "resale": resale,
            }
        )
        proc = self.spawn_orders("market", cfg, host="ground")
        lines = threading.Thread(target=self.relay_lines, args=(proc, "market"), daemon=True)
        lines.start()
        while proc.poll() is None:
            if time.monotonic() > deadline:
                proc.terminate()
                raise TimeoutError(f"the demo did not finish in {opts.timeout_s:g} s")
            time.sleep(0.5)
        lines.join(timeout=5.0)
        if proc.returncode != 0:
            tail = (self.root / "orders-market.log").read_text(errors="replace")[-1500:]
            raise RuntimeError(f"the market plan failed (exit {proc.returncode}):\n{tail}")
        return self.read_results("market")

    def audit(self, algod: Any, app_id: int) -> dict[str, Any]:
        """Every job rebuilt from blocks by the audit (`mob audit job`): the relay job is a job
        like the others; and the whole chain's money flows balance."""
        from mob.contracts.clients.template_client import TemplateClient
        from mob.robot_client.audit.flows import balance_report
        from mob.robot_client.audit.indexer import AuditIndex
        from mob.robot_client.audit.reports import job_timeline

        index = AuditIndex(self.root / "audit.sqlite")
        try:
            index.sync(algod)
            jobs = {}
            for j in range(1, TemplateClient(algod, app_id).job_counter() + 1):
                tl = job_timeline(index, app_id, j)
                jobs[str(j)] = {
                    "status": tl.status,
                    "events": [st["event"] for st in tl.steps],
                    "bids": len(tl.bids),
                    "payments": len(tl.payments),
                }
            rep = balance_report(index)
            out = {"jobs": jobs, "balanced": rep.balanced}
            self.say(
                "audit (from blocks): "
                + ", ".join(f"job {j} {v['status']}" for j, v in jobs.items())
                + f"; money flows balance: {rep.balanced}",
                kind="audit",
            )
            return out
        except Exception as exc:  # the audit is a report here, not a step of the market
            log.warning("audit unavailable: %s", exc)
            return {"error": str(exc)}
        finally:
            index.close()

    def spawn_orders(
        self, who: str, cfg: HostOrders, host: str | None = None
    ) -> subprocess.Popen[str]:
        ground = next(h.name for h in self.run.hosts if h.role == "ground")
        host = ground if (host or who) == "ground" else (host or who)
        path = self.root / f"orders-{who}.json"
        path.write_text(cfg.model_dump_json(indent=1))
        from mob.simulation.emulation.netns import exec_argv

        log_path = self.root / f"orders-{who}.log"
        return subprocess.Popen(
            exec_argv(
                self.run.host(host).netns,
                [
                    sys.executable,
                    "-m",
                    MODULE,
                    "host-orders",
                    str(path),
                    str(self.root / f"results-{who}.json"),
                ],
            ),
            stdout=subprocess.PIPE,
            stderr=open(log_path, "w"),
            text=True,
        )

    def read_results(self, who: str) -> list[dict[str, Any]]:
        p = self.root / f"results-{who}.json"
        return json.loads(p.read_text()) if p.exists() else []

    def relay_lines(self, proc: subprocess.Popen[str], who: str) -> None:
        assert proc.stdout is not None
        shown: set[tuple[Any, ...]] = set()
        for line in proc.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            if ev.get("step") == "bid":  # the same best bid, seen in a block and a notice
                seen = (ev.get("job_id"), ev.get("price"))
                if seen in shown:
                    continue
                shown.add(seen)
            self.say(
                _describe(ev, self.names), source=who, **{k: v for k, v in ev.items() if k != "t"}
            )

    def blackout_during_first_auction(self, tc: Any) -> None:
        from mob.simulation.emulation.positions import send_datagram

        job = 0
        while not self.stop.is_set() and not job:
            try:
                job = next(
                    (j for j in range(1, tc.job_counter() + 1) if tc.job(j).bid_count >= 1), 0
                )
            except Exception:
                pass
            time.sleep(0.3)
        if not job:
            return
        send_datagram(self.run.run_dir / "earth.sock", {"duration_s": self.opts.blackout_s})
        self.say(
            f"[earth] blackout: the Earth link is dark for {self.opts.blackout_s:g} s, "
            f"during the auction of job {job}",
            kind="blackout",
            job_id=job,
        )

    def watch_relays(self, robots: dict[str, Any]) -> None:
        """Tell what the robots' own relay planners decide and how their RELAY orders go
        (each daemon's `status.json`: `relays`)."""
        seen: dict[tuple[str, int], tuple[Any, ...]] = {}
        while not self.stop.wait(0.5):
            for host, proc in robots.items():
                try:
                    relays = proc.status().relays
                except Exception:  # being rewritten
                    continue
                for job_id, st in relays.items():
                    key = (host, job_id)
                    now = (
                        st.needed,
                        st.step,
                        st.relay_job_id,
                        st.winner,
                        st.outcome,
                        st.returned,
                    )
                    if seen.get(key) == now:
                        continue
                    self.relay_event(host, st, seen.get(key))
                    seen[key] = now
                    if st.needed:
                        self.relay_states[host] = st

    def relay_event(self, host: str, st: Any, before: tuple[Any, ...] | None) -> None:
        if before is None:
            if not st.needed:
                self.say(
                    f"[{host}] BackPropagation: job {st.job_id}'s goal is in reach, no relay "
                    f"needed ({st.reason})",
                    kind="bp",
                    relay=False,
                )
                return
            gx, gy = st.goal
            px, py = st.point or (0.0, 0.0)
            self.say(
                f"[{host}] BackPropagation (Algorithm 3, in its daemon, {st.peers} robots heard "
                f"over Zenoh) after {st.decided_after_s:.1f} s simulated: the goal "
                f"({gx:.0f}, {gy:.0f}) m of job {st.job_id} is out of reach behind the ridge; "
                f"a relay is needed at ({px:.0f}, {py:.0f}) m: it requests a RELAY job on cell "
                f"{st.cell}",
                kind="bp",
                relay=True,
                relay_xy=[px, py],
                host=host,
            )
            return
        _, step, job, winner, outcome, returned = before
        if st.returned and not returned and st.start is not None:
            self.say(
                f"[{host}] job {st.job_id} over: drove back into reach, to "
                f"({st.start[0]:.0f}, {st.start[1]:.0f}) m (the relay is free to leave)",
                kind="returned",
                host=host,
            )
        if st.relay_job_id and st.relay_job_id != job:
            self.say(f"[{host}] RELAY job {st.relay_job_id} requested", kind="relay_job")
        if st.winner and st.winner != winner:
            self.say(
                f"[{host}] RELAY job {st.relay_job_id}: awarded to "
                f"{self.names.get(st.winner, '?')} at {st.price_microalgo / 1e6:.3f} Algo",
                kind="relay_award",
            )
        if st.step != step and st.step == "funded":
            self.say(
                f"[{host}] RELAY job {st.relay_job_id}: funded - {host} drives to job "
                f"{st.job_id} now",
                kind="relay_step",
            )
        elif st.step != step and st.step in ("delivered", "verified"):
            self.say(f"[{host}] RELAY job {st.relay_job_id}: {st.step}", kind="relay_step")
        if st.outcome and st.outcome != outcome:
            self.say(f"[{host}] RELAY job {st.relay_job_id}: {st.outcome}", kind="relay_end")

    def relay_results(self) -> list[dict[str, Any]]:
        """The RELAY orders, as rows of the same shape as the ground's orders."""
        return [
            {
                "job_id": st.relay_job_id,
                "for_job": st.job_id,
                "ordered_by": host,
                "kind": "relay",
                "cell": st.cell,
                "winner": st.winner or None,
                "price_microalgo": st.price_microalgo,
                "outcome": st.outcome or "open",
                "verify_ok": st.verify_ok,
                "point": st.point,
            }
            for host, st in self.relay_states.items()
        ]

    def relays_done(self) -> bool:
        return all(st.outcome for st in self.relay_states.values())


def _describe(ev: dict[str, Any], names: dict[str, str]) -> str:
    who, step = ev.get("who"), ev.get("step")
    job = f"job {ev.get('job_id')}"
    if step == "ordering":
        return f"[{who}] orders {ev.get('kind')} of cell {ev.get('cell')}"
    if step == "bid":
        return f"[{who}] {job}: best bid {ev.get('price', 0) / 1e6:.3f} Algo by {names.get(ev.get('bidder', ''), '?')}"
    if step == "awarded":
        return f"[{who}] {job}: awarded to {names.get(ev.get('winner') or '', '?')} at {ev.get('price', 0) / 1e6:.3f} Algo"
    if step == "delivered":
        return f"[{who}] {job}: delivered (asset {ev.get('asset_id')})"
    if step == "listed":
        return (
            f"[{who}] lists map NFT {ev.get('asset_id')} of cell {ev.get('cell')} for "
            f"{ev.get('price', 0) / 1e6:.3f} Algo on the Template's resale market"
        )
    if step == "verified":
        return f"[{who}] {job}: verification {'passed' if ev.get('ok') else 'FAILED ' + str(ev.get('failed'))}"
    return f"[{who}] {job}: {step}"


def _hops(src: str, links: list[dict[str, Any]]) -> dict[str, int]:
    adj: dict[str, list[str]] = {}
    for ln in links:
        if ln.get("up"):
            adj.setdefault(ln["a"], []).append(ln["b"])
            adj.setdefault(ln["b"], []).append(ln["a"])
    out = {src: 0}
    q = deque([src])
    while q:
        u = q.popleft()
        for v in adj.get(u, []):
            if v not in out:
                out[v] = out[u] + 1
                q.append(v)
    return out


def _via(src: str, dst: str, links: list[dict[str, Any]]) -> str:
    hops = _hops(dst, links)
    if hops.get(src, 0) < 2:
        return ""
    # the neighbour of dst closest to the lander
    adj = {
        ln["b"] if ln["a"] == dst else ln["a"]
        for ln in links
        if ln.get("up") and dst in (ln["a"], ln["b"])
    }
    lh = _hops(src, links)
    best = min(adj, key=lambda n: lh.get(n, 99), default=None)
    return f" via {best}" if best else ""


def main(argv: list[str]) -> int:
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    p = argparse.ArgumentParser(prog="mesh_demo")
    sp = p.add_subparsers(dest="cmd", required=True)
    q = sp.add_parser("inner")
    q.add_argument("run_dir", type=Path)
    q.add_argument("opts", type=Path)
    q.add_argument("out", type=Path)
    h = sp.add_parser("host-orders")
    h.add_argument("config", type=Path)
    h.add_argument("out", type=Path)
    a = p.parse_args(argv)
    if a.cmd == "host-orders":
        cfg = HostOrders.model_validate_json(a.config.read_text())

        def emit(ev: dict[str, Any]) -> None:
            print(json.dumps(ev), flush=True)

        orders = run_host_orders(cfg, emit)
        a.out.write_text(json.dumps(orders, indent=1))
        return 0
    run = ResolvedRun.model_validate_json((a.run_dir / "run.json").read_text())
    opts = MeshDemoOptions.model_validate_json(a.opts.read_text())
    root = a.run_dir / "market"
    root.mkdir(exist_ok=True)
    res = Inner(run, root, opts).run_demo()
    a.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main(sys.argv[1:]))


# -- the root-namespace side ------------------------------------------------------------------
def _interrupt(*_: object) -> None:
    import signal

    # one stop is enough: a second SIGTERM (a supervisor's, `timeout`'s) must not cut the
    # teardown short and leave namespaces behind
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt


def run_mesh_demo(
    run_dir: Path, opts: MeshDemoOptions, say: Callable[[str], None]
) -> dict[str, Any]:
    """Bring the demo's mesh up, run the market inside it, bring it down, then measure."""
    import signal

    from mob.simulation.emulation.emulator import Mesh
    from mob.simulation.emulation.topology_plot import draw_topology, hops_in_use

    scn = demo_scenario(opts)
    mesh = Mesh(run_dir)
    if threading.current_thread() is threading.main_thread():
        # SIGTERM tears the mesh down like Ctrl-C does (the default would leave it behind)
        signal.signal(signal.SIGTERM, _interrupt)
    say(f"mesh demo, seed {opts.seed}: bringing up {len(scn.hosts)} hosts")
    mesh.up(scn, say=say)
    out = mesh.run_dir / "demo-result.json"
    optf = mesh.run_dir / "demo-options.json"
    optf.write_text(opts.model_dump_json())
    try:
        proc = subprocess.Popen(
            mesh.exec_argv(
                "lander",
                [sys.executable, "-m", MODULE, "inner", str(mesh.run_dir), str(optf), str(out)],
            ),
            stdout=subprocess.PIPE,
            stderr=open(mesh.run_dir / "logs" / "inner.log", "w"),  # noqa: SIM115 - the child owns it
            text=True,
        )
        assert proc.stdout is not None
        for line in proc.stdout:
            say(line.rstrip())
        code = proc.wait()
        if code != 0:
            tail = (mesh.run_dir / "logs" / "inner.log").read_text(errors="replace")[-2500:]
            raise RuntimeError(f"the market inside the mesh failed (exit {code}):\n{tail}")
    finally:
        mesh.down()
    result: dict[str, Any] = json.loads(out.read_text())
    stats = mesh.stats()
    macs = json.loads((mesh.run_dir / "macs.json").read_text())
    pictures = []
    for k, snap in enumerate(result.get("snapshots", [])):
        t = float(snap["sim_time_s"])
        routes = hops_in_use(mesh.run_dir / "pcap", macs, t, t + 2.0)
        pictures.append(
            str(draw_topology(scn, snap, mesh.run_dir / "pictures" / f"topology-{k}.png", routes))
        )
    result["pictures"] = pictures
    result["mesh_stats"] = {
        "frames": stats["frames"],
        "wire_bytes": stats["wire_bytes"],
        "management_bytes": stats["management_bytes"],
        "flows": len(stats["flows"]),
        "relayed_flows": sum(1 for f in stats["flows"] if (f["hops_max"] or 0) >= 2),
        "earth": stats["earth"],
    }
    result["run_dir"] = str(mesh.run_dir)
    result["seed"] = opts.seed
    return result
