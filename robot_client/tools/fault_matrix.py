"""`mob bench faults`: the fault-injection matrix (issue 20, item 4).

For each component - robot daemon, order client, localnet, IPFS node, Zenoh router - and each
phase of a job - bidding, awarded, funded, driving, publishing, delivered, review window - one
cell runs one order against one robot daemon on its own Template and H3 cell: wait until the job
reaches the phase, take the component away (SIGKILL its process group), bring it back after
`outage_s` (the same data directory and address; the order client is continued with `mob order
resume`), then wait for the final state and check it:

    the job settles (every outage is transient, so nothing else is right);
    nothing is duplicated: one job on the Template, one NFT created by the robot and held by
    the client, the robot's reputation completed once for the price, its journal with one
    confirmed delivery, no pending intent left in either journal, distinct bids;
    the audit of the whole chain balances (every µAlgo that left an account arrived).

Beside the matrix (`extras`): a repeat order on a mapped cell settles; a robot whose state
directory fills up (its own small tmpfs; root or passwordless sudo) exits cleanly and, restarted
once there is room, finishes the job; a flood of validly signed fake messages during the auction
changes nothing the client reports.

Time to recover runs from the moment the fault is cleared (the process answers again) until the
job's Job app reaches its final status; a fault-free baseline job of the same run gives the
ratios. Cells whose fault stays inside the cell run `workers` at a time: robot and client
cells, and the IPFS and router cells, which take away a node / router of their own (their
robot and client use it; the localnet is shared). Localnet cells run alone, since every job in
flight would feel the outage.

How a phase is reached, so that the fault lands *in* it and not after it:

    bidding     the job box holds a bid (the auction is running)
    awarded     the client's award confirmed, its funding not sent (the in-process client's
                progress hook holds until the fault is in; the `mob order run` process is killed
                by its own `MOB_ORDER_CRASH_AT=award:confirmed`)
    funded      the escrow is funded, the robot has not moved (likewise, `fund:confirmed`)
    driving     the robot's status.json says `driving`
    publishing  the robot has arrived and makes its map: covers the cell, pins, mints (its
                status shows it within `ARRIVING_M` of the cell; it drives slower in these
                cells, so the outage spans the pin and the mint)
    delivered   the NFT is in the Job app, the client is verifying it (the hook of `delivered`;
                the `mob order run` process is killed when the chain shows DELIVERED)
    review      the client has verified and is deciding inside the review window: the decision
                is held and released halfway through the outage, so the confirm meets the fault
                (`mob order run` is killed by `decision:stored`)
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

from pydantic import BaseModel, Field

from mob.contracts.clients.client_base import Signer, asset_holding
from mob.contracts.constants import FINAL_STATUSES, Status
from mob.robot_client.robot.process import DaemonProcess

log = logging.getLogger(__name__)

Component = Literal["robot", "client", "localnet", "ipfs", "router"]
Phase = Literal["bidding", "awarded", "funded", "driving", "publishing", "delivered", "review"]
COMPONENTS: tuple[Component, ...] = ("robot", "client", "localnet", "ipfs", "router")
PHASES: tuple[Phase, ...] = (
    "bidding",
    "awarded",
    "funded",
    "driving",
    "publishing",
    "delivered",
    "review",
)
#: components whose fault stays inside its cell: their cells may run side by side
LOCAL: frozenset[str] = frozenset({"robot", "client", "ipfs", "router"})
#: services a cell that takes them away runs privately (its own IPFS node or Zenoh router on
#: the shared localnet), so that the outage hits its own job only
PRIVATE: frozenset[str] = frozenset({"ipfs", "router"})
#: the `mob order run` crash points (`MOB_ORDER_CRASH_AT`) of the phases the chain cannot show
#: before the client has moved on
CLIENT_CRASH_AT: dict[str, str] = {
    "awarded": "award:confirmed",
    "funded": "fund:confirmed",
    "review": "decision:stored",
}
#: client progress steps that hold the in-process client until the fault is in
HOOK_STEP: dict[str, str] = {"awarded": "awarded", "funded": "funded", "delivered": "delivered"}

RESERVE = 300_000_000
ROBOT_FUNDS = 1_000_000_000
CLIENT_FUNDS = 1_000_000_000
POLL_S = 0.05
PUBLISH_TIME_SCALE = 8.0
ARRIVING_M = 3.0  # a publishing cell's fault goes in once its robot is this near the cell


class MatrixOptions(BaseModel):
    """One run of the matrix; the same seed gives the same schedule (cells, placements)."""

    seed: int = Field(default=0, ge=0)
    components: tuple[Component, ...] = COMPONENTS
    phases: tuple[Phase, ...] = PHASES
    outage_s: float = Field(default=3.0, ge=0.0, le=120.0)
    time_scale: float = Field(default=40.0, gt=0)
    # 8 s: a loaded CI machine (three cells side by side beside another test) once took over
    # 3 s from pricing a job to its bid landing, and a 4 s window closed first
    bid_window_s: int = Field(default=8, ge=2)
    exec_window_s: int = Field(default=120, ge=10)
    review_window_s: int = Field(default=30, ge=3)
    workers: int = Field(default=3, ge=1, le=8, description="cells (all but localnet) side by side")
    cell_timeout_s: float = Field(default=120.0, gt=0)
    baseline: bool = True
    extras: bool = Field(
        default=True, description="also a repeat order on a mapped cell and a full robot disk"
    )
    root: Path | None = Field(default=None, description="scratch space (default a temp dir)")
    keep: bool = Field(default=False, description="keep the scratch space (logs) afterwards")


class CellResult(BaseModel):
    component: str  # "none" for the baseline
    phase: str
    cell: str = ""
    ok: bool = False
    outcome: str = ""  # the Job app's final status name, or what went wrong
    reason: str = ""  # the first failed check, one line
    phase_reached: bool = False
    fault_s: float | None = None  # since the order was placed
    cleared_s: float | None = None
    final_s: float | None = None
    recover_s: float | None = None  # final - cleared
    wall_s: float = 0.0
    checks: list[str] = Field(default_factory=list)  # failed checks
    helped: str = ""  # a failed cell: what one operator action (resume, restart) then gave
    excerpt: str = ""  # log lines that show why (failures only)
    logs: str = ""  # where this cell's logs are

    @property
    def short(self) -> str:
        """The label with each error cut at its exception's name (the README's table)."""
        if self.ok:
            return self.label
        why = self.reason or (self.checks[0] if self.checks else self.outcome)
        short = why.split(":", 1)[0] if " raised " in why else why
        return f"FAIL {short}" + (f"; then {self.helped}" if self.helped else "")

    @property
    def label(self) -> str:
        if self.ok:
            rec = "" if self.recover_s is None else f" {self.recover_s:.1f}s"
            return f"{self.outcome}{rec}"
        why = self.reason or (self.checks[0] if self.checks else self.outcome)
        return f"FAIL {why}" + (f"; then {self.helped}" if self.helped else "")


class MatrixReport(BaseModel):
    seed: int
    command: str
    outage_s: float
    baseline_s: float | None = None
    cells: list[CellResult]
    wall_s: float
    load_average_1m: float
    green: bool
    root: str = ""


# -- processes -----------------------------------------------------------------------------------


def _killpg(pid: int) -> None:
    """SIGKILL `pid`'s whole process group (every service here is its own session leader), so
    no child - the IPFS node's workers, the localnet's evaluator - survives its parent."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    from mob.core.process import pid_alive

    while pid_alive(pid) and time.monotonic() < deadline:
        with contextlib.suppress(ChildProcessError, OSError):
            os.waitpid(pid, os.WNOHANG)
        time.sleep(0.02)


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    # subprocesses import this checkout, whatever the console script points at
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and Path(p).is_dir())
    env.pop("MOB_ORDER_CRASH_AT", None)
    env.update(extra or {})
    return env


class Services:
    """The shared localnet, IPFS node and Zenoh router, each a process group of its own that a
    fault can kill and `restore` brings back on the same data directory and address."""

    def __init__(self, root: Path) -> None:
        from mob.core.net import free_port

        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        self.localnet_dir = root / "localnet"
        self.ipfs_dir = root / "ipfs"
        self.algod_port = free_port()
        self.ipfs_api_port = free_port()
        self.ipfs_swarm_port = free_port()
        self.router_ep = f"tcp/127.0.0.1:{free_port()}"
        self.router: subprocess.Popen[bytes] | None = None
        self.token = ""
        self.ipfs_api = ""
        self.starts: dict[str, int] = {"localnet": 0, "ipfs": 0, "router": 0}
        self.rounds_before_kill = 0

    @property
    def algod_server(self) -> str:
        return f"http://127.0.0.1:{self.algod_port}"

    def start(self) -> None:
        for c in ("localnet", "ipfs", "router"):
            self.restore(c)

    def restore(self, component: str) -> None:
        """Start `component` (again), same place; returns once it answers."""
        self.starts[component] += 1
        if component == "localnet":
            from mob.localnet.process import start

            st = start(self.localnet_dir, self.algod_port, kmd_port=None, indexer_port=None)
            self.token = st.token
            if st.round is not None and st.round < self.rounds_before_kill:
                raise RuntimeError(
                    f"the localnet came back without its chain: round {st.round}, "
                    f"{self.rounds_before_kill} before the kill"
                )
        elif component == "ipfs":
            from mob.robot_client.ipfs.node import start as start_ipfs

            node = start_ipfs(
                self.ipfs_dir, api_port=self.ipfs_api_port, swarm_port=self.ipfs_swarm_port
            )
            self.ipfs_api = str(node.api)
        elif component == "router":
            self._start_router()
        else:
            raise ValueError(f"component: {component!r} is not a service")

    def _start_router(self) -> None:
        # a process of its own (not a thread): SIGKILL must take it away like a crashed router
        port = int(self.router_ep.rsplit(":", 1)[1])
        with open(self.root / "router.log", "ab") as fh:
            self.router = subprocess.Popen(
                [sys.executable, "-m", "mob", "mesh", "router", "--listen", self.router_ep],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=_env(),
            )
        if not _wait(lambda: _port_open(port), 30.0):
            raise RuntimeError(f"the Zenoh router did not listen on {self.router_ep} in 30 s")

    def ensure(self, component: str) -> None:
        """Bring `component` back if a failed cell left it away (the next cells need it)."""
        from mob.core.process import pid_alive

        if not pid_alive(self.pid(component)):
            log.warning("%s was left away by a failed cell: starting it again", component)
            self.restore(component)

    def kill(self, component: str) -> None:
        """SIGKILL the service's process group (no clean shutdown: a crash or a power cut)."""
        if component == "localnet":  # a restart must bring the same chain back
            with contextlib.suppress(Exception):
                self.rounds_before_kill = int(self.algod().status()["last-round"])
        pid = self.pid(component)
        if pid:
            _killpg(pid)

    def pid(self, component: str) -> int | None:
        if component == "localnet":
            from mob.localnet.process import read_status

            return read_status(self.localnet_dir).pid
        if component == "ipfs":
            from mob.robot_client.ipfs.node import status

            return status(self.ipfs_dir, probe=False).pid
        if component == "router":
            return self.router.pid if self.router is not None else None
        return None

    def algod(self) -> Any:
        from algosdk.v2client.algod import AlgodClient

        return AlgodClient(self.token, self.algod_server)

    def dispenser(self) -> Signer:
        from algosdk import account

        from mob.localnet.funding import dispenser_key

        sk = dispenser_key(self.localnet_dir)
        return Signer(str(account.address_from_private_key(sk)), sk)  # type: ignore[no-untyped-call]

    def close(self) -> None:
        from mob.localnet.process import stop as stop_localnet
        from mob.robot_client.ipfs.node import stop as stop_ipfs

        if self.router is not None and self.router.poll() is None:
            _killpg(self.router.pid)
        with contextlib.suppress(Exception):
            stop_ipfs(self.ipfs_dir)
        with contextlib.suppress(Exception):
            stop_localnet(self.localnet_dir)


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


#: How long the robot may take to show the job settled after the client's order ended.
SETTLE_SEEN_S = 45.0


def _wait(pred: Callable[[], bool], timeout_s: float, poll_s: float = POLL_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if pred():
                return True
        except Exception:  # a service being away is what this harness is about
            pass
        time.sleep(poll_s)
    return False


# -- placement -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Placement:
    cell: str
    robot_start: tuple[float, float]
    cell_xy: tuple[float, float]  # the cell's centre, metres east/north of the lander


def placements(seed: int, n: int, robot_distance_m: float = 14.0) -> list[Placement]:
    """`n` distinct H3 cells 4-9 rings from the lander, each with its robot `robot_distance_m`
    away in a seeded direction (far enough that the drive is seen, near enough to be short)."""
    import math

    from mob.goldberg import LocalTangentPlane, MoonGrid
    from mob.robot_client.maps.artifact import MOON_RADIUS_M
    from mob.robot_client.robot.config import DEFAULT_LANDER

    grid = MoonGrid()
    plane = LocalTangentPlane(DEFAULT_LANDER[0], DEFAULT_LANDER[1], radius_m=MOON_RADIUS_M)
    rng = random.Random(seed)
    home = grid.cell(*DEFAULT_LANDER)
    ring = [c for k in range(4, 10) for c in grid.ring(home, k)]
    out = []
    for cell in rng.sample(ring, n):
        lat, lon = grid.centre(cell)
        e = plane.to_enu([lat], [lon])[0]
        a = rng.uniform(0, 2 * math.pi)
        ll = plane.from_enu(
            [float(e[0]) + robot_distance_m * math.cos(a)],
            [float(e[1]) + robot_distance_m * math.sin(a)],
        )[0]
        start = (round(float(ll[0]), 8), round(float(ll[1]), 8))
        out.append(Placement(cell, start, (float(e[0]), float(e[1]))))
    return out


# -- one robot daemon ------------------------------------------------------------------------------


@dataclass(kw_only=True)
class RobotProc(DaemonProcess):
    """The cell's daemon, in a session of its own; `killed` tells the harness's SIGKILL from a
    daemon that died on its own."""

    own_session: bool = True
    killed: bool = False  # by the harness

    def start(self) -> None:
        super().start()
        self.killed = False

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.killed = True
            _killpg(self.proc.pid)
            self.proc.wait(timeout=10)

    def exited(self) -> int | None:
        """The exit status when the daemon died on its own (not killed by the harness)."""
        if self.proc is None or self.killed:
            return None
        return self.proc.poll()


# -- one cell --------------------------------------------------------------------------------------


class CellFailed(Exception):
    """A cell that cannot reach its final state (the first reason is kept)."""


class Cell:
    """One order, one robot, one fault (or none, for the baseline)."""

    def __init__(
        self,
        matrix: FaultMatrix,
        component: str,
        phase: str,
        place: Placement,
    ) -> None:
        self.m = matrix
        self.opts = matrix.opts
        self.component = component
        self.phase = phase
        self.place = place
        self.dir = matrix.root / "cells" / f"{component}-{phase}"
        self.res = CellResult(component=component, phase=phase, cell=place.cell, logs=str(self.dir))
        self.t0 = 0.0
        self.robot: RobotProc | None = None
        self.tc: Any = None
        self.client: Signer | None = None
        self.order_dir = self.dir / "order"
        self.job_app = 0
        self._log_dir: Path | None = None
        self.job_no = 1  # the Template's job of the current order (a repeat order is job 2)
        self.earned = 0  # what the robot was paid for the earlier orders of this cell
        # the in-process client
        self._thread: threading.Thread | None = None
        self._out: dict[str, Any] = {}
        self._hooked = threading.Event()  # the client reached the phase and holds
        self._injected = threading.Event()  # the fault is in: the client may carry on
        self._release = threading.Event()  # the held review decision may be made
        self._mesh: Any = None
        self._ipfs: Any = None
        self._buyer: Any = None
        self._calls: dict[str, Any] = {}
        # the `mob order run` / `resume` process
        self._proc: subprocess.Popen[bytes] | None = None
        self._proc_logs: list[Path] = []
        self.own: Services | None = None  # the private IPFS node / router of an ipfs/router cell

    @property
    def faulty(self) -> Services:
        """Where the component this cell takes away runs: its own, or the shared services."""
        return self.own if self.own is not None else self.m.services

    @property
    def ipfs_api(self) -> str:
        return self.faulty.ipfs_api if self.component == "ipfs" else self.m.services.ipfs_api

    @property
    def router_ep(self) -> str:
        return self.faulty.router_ep if self.component == "router" else self.m.services.router_ep

    # -- set-up ----------------------------------------------------------------------------------
    def setup(self) -> None:
        from algosdk import account

        from mob.contracts.clients.template_client import TemplateClient, TemplateParams
        from mob.core.keys import write_key
        from mob.robot_client.robot.config import DaemonConfig

        self.dir.mkdir(parents=True, exist_ok=True)
        if self.component in PRIVATE:
            self.own = Services(self.dir / "own")
            self.own.restore(self.component)
        algod = self.m.services.algod()
        rsk, raddr = account.generate_account()  # type: ignore[no-untyped-call]
        csk, caddr = account.generate_account()  # type: ignore[no-untyped-call]
        self.m.fund({str(raddr): ROBOT_FUNDS, str(caddr): CLIENT_FUNDS})
        self.client = Signer(str(caddr), str(csk))
        # a Template per cell: its robot follows no other job, so every outcome is this cell's
        self.tc = TemplateClient.deploy(algod, self.client, TemplateParams(min_duration=2))
        rdir = self.dir / "robot"
        rdir.mkdir(parents=True, exist_ok=True)
        key = write_key(rdir / "owner.key", str(rsk))
        write_key(self.dir / "client.key", str(csk))
        svc = self.m.services
        cfg = DaemonConfig(
            datasheet="j100_0003",
            key_file=key,
            state_dir=rdir,
            start=self.place.robot_start,
            app_id=self.tc.app_id,
            algod_server=svc.algod_server,
            algod_token=svc.token,
            ipfs_api=self.ipfs_api,
            mesh_connect=[self.router_ep],
            time_scale=self._time_scale(),
            poll_s=0.3,
            award_grace_s=2.0,
            terrain_seed=self.opts.seed,
        )
        self.robot = RobotProc(cfg=cfg, address=str(raddr), log_dir=self._log_dir, env=_env())
        self.robot.start()
        if not _wait(self.robot.ready, 60.0, 0.1):
            raise CellFailed(f"the robot daemon was not ready in 60 s:\n{self.robot.log_text()}")

    def _time_scale(self) -> float:
        # status.json is rewritten once a second, and at the matrix's pace the coverage of the
        # cell (status `mapping`, right before the pin and the mint) lasts less than that: the
        # publishing cells drive slower so that the harness sees the robot arrive
        if self.phase == "publishing":
            return min(self.opts.time_scale, PUBLISH_TIME_SCALE)
        return self.opts.time_scale

    # -- the order -------------------------------------------------------------------------------
    def order_args(self) -> list[str]:
        o = self.opts
        return [
            "--cell", self.place.cell, "--reserve", str(RESERVE / 1e6),
            "--bid-window", str(o.bid_window_s), "--exec-window", str(o.exec_window_s),
            "--review-window", str(o.review_window_s),
        ]  # fmt: skip

    def start_order(self) -> None:
        self.t0 = time.monotonic()
        if self.component == "client":
            crash = CLIENT_CRASH_AT.get(self.phase)
            self._spawn(
                ["order", "run", *self.order_args(), "--auto", "--policy", "verify",
                 "--app-id", str(self.tc.app_id), "--name", "order"],
                {"MOB_ORDER_CRASH_AT": crash} if crash else {},
            )  # fmt: skip
            return
        from mob.robot_client.customer import Buyer, OrderRequest
        from mob.robot_client.ipfs.client import IpfsClient
        from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

        assert self.client is not None
        svc = self.m.services
        self._mesh = MeshTransport(
            MeshConfig(connect=[self.router_ep]), self.client.private_key
        ).__enter__()
        self._ipfs = IpfsClient(self.ipfs_api)
        buyer = Buyer(svc.algod(), self.tc.app_id, self.client, ipfs=self._ipfs, mesh=self._mesh)
        order = OrderRequest(
            cell=self.place.cell,
            reserve_microalgo=RESERVE,
            bid_window_s=self.opts.bid_window_s,
            exec_window_s=self.opts.exec_window_s,
            review_window_s=self.opts.review_window_s,
        )
        hook = HOOK_STEP.get(self.phase) if self.component != "none" else None

        def progress(step: str, _res: Any) -> None:
            if hook is not None and step == hook and not self._hooked.is_set():
                self._hooked.set()
                self._injected.wait(timeout=60)

        def decide(_res: Any, report: Any) -> tuple[bool, str]:
            if self.phase == "review" and self.component != "none":
                self._hooked.set()
                self._release.wait(timeout=60)
            return bool(report.ok), "" if report.ok else f"failed {list(report.failed)}"

        self._calls = {"policy": None, "decide": decide, "progress": progress}
        self._buyer = buyer
        self._in_thread(
            lambda: buyer.run(order, state_dir=self.order_dir, name="order", **self._calls)
        )

    def _in_thread(self, call: Callable[[], Any]) -> None:
        def run() -> None:
            try:
                self._out["result"] = call()
            except BaseException as exc:
                self._out["error"] = exc
                self._out["traceback"] = traceback.format_exc()

        self._thread = threading.Thread(target=run, name=f"order-{self.component}-{self.phase}")
        self._thread.daemon = True
        self._thread.start()

    def _resume_in_process(self) -> None:
        """`Buyer.resume`, as `mob order resume` would (the first error's traceback kept)."""
        self._out = {"first_traceback": self._out.get("traceback", "")}
        buyer = self._buyer
        self._in_thread(lambda: buyer.resume(self.order_dir, **self._calls))

    def _spawn(self, args: list[str], env: dict[str, str]) -> None:
        svc = self.m.services
        log_path = self.dir / f"client-{len(self._proc_logs)}.log"
        self._proc_logs.append(log_path)
        cmd = [
            sys.executable, "-m", "mob", *args, "--key", str(self.dir / "client.key"),
            "--ipfs-api", self.ipfs_api, "--connect", self.router_ep,
            "--state-dir", str(self.order_dir), "--json",
        ]  # fmt: skip
        with open(log_path, "wb") as fh:
            self._proc = subprocess.Popen(
                cmd,
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=_env(
                    {
                        "ALGOD_SERVER": svc.algod_server,
                        "ALGOD_TOKEN": svc.token,
                        "MOB_HOME": str(self.m.root / "mob-home"),
                        "COLUMNS": "200",
                        **env,
                    }
                ),
            )

    def client_log(self) -> str:
        return "\n".join(p.read_text(errors="replace") for p in self._proc_logs if p.exists())

    def client_done(self) -> bool:
        if self.component == "client":
            return self._proc is not None and self._proc.poll() is not None
        return self._thread is not None and not self._thread.is_alive()

    def client_error(self) -> str | None:
        """Why the client stopped without finishing, when it did."""
        if self.component == "client":
            if self._proc is None or self._proc.poll() in (None, 0):
                return None
            return f"`mob order` exited {self._proc.returncode}"
        err = self._out.get("error")
        return None if err is None else f"client raised {type(err).__name__}: {err}"

    # -- chain probes ----------------------------------------------------------------------------
    def job(self) -> Any:
        return self.tc.job(self.job_no)

    def job_status(self) -> Status | None:
        """The Job app's status (None before the award). The Job app id is remembered: once
        the client closes the finished job, its box and app are gone."""
        from mob.contracts.clients.job_client import JobClient

        if not self.job_app:
            self.job_app = int(self.job().job_app)
            if not self.job_app:
                return None
        return JobClient(self.tc.algod, self.job_app).state().status

    def reached(self) -> bool:
        """Has the job reached this cell's phase (for the probes the harness polls)?"""
        p = self.phase
        assert self.robot is not None
        if p == "bidding":
            j = self.job()
            return bool(j.status == Status.OPEN and j.bid_count >= 1)
        if p == "driving":
            return bool(self.robot.status().state == "driving")
        if p == "publishing":
            return self._arriving()
        if self.component == "client":
            if p in CLIENT_CRASH_AT:
                return self.client_done()  # it killed itself at the crash point
            if p == "delivered":
                return self.job_status() == Status.DELIVERED
        return self._hooked.is_set()

    def _arriving(self) -> bool:
        """The robot is in its cell (covering it: the pin and the mint come next). status.json
        shows a drive once a second and the publish step not at all, so the last position shown
        before the end of the drive is the cue."""
        import math

        assert self.robot is not None
        st = self.robot.status()
        if st.state in ("mapping", "delivering"):
            return True
        dx, dy = st.x_m - self.place.cell_xy[0], st.y_m - self.place.cell_xy[1]
        return bool(st.state == "driving" and math.hypot(dx, dy) < ARRIVING_M)

    # -- the fault -------------------------------------------------------------------------------
    def inject(self) -> None:
        c = self.component
        assert self.robot is not None
        if c == "robot":
            self.robot.kill()
        elif c == "client":
            if self._proc is not None and self._proc.poll() is None:
                _killpg(self._proc.pid)
                self._proc.wait(timeout=10)
        else:
            self.faulty.kill(c)
        if self.phase == "review" and c != "client":
            threading.Timer(self.opts.outage_s / 2, self._release.set).start()
        self._injected.set()

    def clear(self) -> None:
        c = self.component
        assert self.robot is not None
        if c == "robot":
            self.robot.start()
            if not _wait(self.robot.ready, 60.0, 0.1):
                raise CellFailed("the restarted robot daemon was not ready in 60 s")
        elif c == "client":
            self._spawn(["order", "resume", "--auto"], {})
        else:
            self.faulty.restore(c)

    # -- the run ---------------------------------------------------------------------------------
    def run(self) -> CellResult:
        t_start = time.monotonic()
        try:
            self.setup()
            self.start_order()
            if self.component != "none":
                self._fault()
            try:
                self._wait_final()
            except CellFailed as exc:
                self._help(str(exc).splitlines()[0])
            else:
                self._check()
        except CellFailed as exc:
            self.res.reason = str(exc).splitlines()[0]
            self.res.checks.insert(0, str(exc).splitlines()[0])
        except Exception as exc:
            log.exception("cell %s/%s", self.component, self.phase)
            self.res.reason = f"harness: {type(exc).__name__}: {exc}"
        finally:
            self._release.set()
            self._injected.set()
            self._teardown()
            if self.component in ("localnet", "ipfs", "router") and self.own is None:
                self.m.services.ensure(self.component)
            self.res.wall_s = round(time.monotonic() - t_start, 2)
        self.res.ok = not self.res.checks and not self.res.reason
        if self.res.checks and not self.res.reason:
            self.res.reason = self.res.checks[0]
        if not self.res.ok:
            self.res.excerpt = self._excerpt()
        return self.res

    def _help(self, why: str) -> None:
        """The cell failed: note why, then do what one operator would - restart the daemon
        that exited, resume the order whose client raised - and note what that gives, so that
        a report tells a dead process from a lost job."""
        assert self.robot is not None
        if self.res.cleared_s is None:
            raise CellFailed(why)
        self.res.reason = why
        if self.robot.exited() is not None:
            what = "robot restarted"
            self.robot.start()
            if not _wait(self.robot.ready, 60.0, 0.1):
                self.res.helped = f"{what}: not ready in 60 s"
                return
        elif self.component != "client" and self._out.get("error") is not None:
            what = "order resumed"
            self._resume_in_process()
        else:
            raise CellFailed(why)
        try:
            self._wait_final()
            self._check()
            self.res.helped = f"{what}: " + (self.res.checks[0] if self.res.checks else "settled")
        except CellFailed as exc:
            self.res.helped = f"{what}: {str(exc).splitlines()[0]}"
        except Exception as exc:
            self.res.helped = f"{what}: {type(exc).__name__}: {exc}"

    def since(self) -> float:
        return round(time.monotonic() - self.t0, 2)

    def _fault(self) -> None:
        limit = self.opts.bid_window_s + 90.0
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            try:
                if self.reached():
                    break
            except Exception:
                pass
            self._fail_fast()
            if self.client_done():
                raise CellFailed(f"the order finished before reaching {self.phase}")
            time.sleep(POLL_S)
        else:
            raise CellFailed(f"phase {self.phase} not reached in {limit:.0f} s")
        self.res.phase_reached = True
        self.inject()
        self.res.fault_s = self.since()
        log.info("%s/%s: fault in at %.1fs", self.component, self.phase, self.res.fault_s)
        time.sleep(self.opts.outage_s)
        self.clear()
        self.res.cleared_s = self.since()

    def _fail_fast(self) -> None:
        assert self.robot is not None
        rc = self.robot.exited()
        if rc is not None:
            raise CellFailed(f"robot daemon exited {rc}")
        err = self.client_error()
        if err is not None and not (
            self.component == "client" and self.res.cleared_s is None  # killed by the harness
        ):
            raise CellFailed(err)

    def _wait_final(self) -> None:
        from mob.robot_client.customer import read_order

        deadline = time.monotonic() + self.opts.cell_timeout_s
        final = ""
        while time.monotonic() < deadline:
            self._fail_fast()
            if not final:
                with contextlib.suppress(Exception):
                    st = self.job_status()
                    if st in FINAL_STATUSES:
                        assert st is not None
                        final = st.name.lower()
                        self.res.final_s = self.since()
            if self.client_done():
                if not final:  # closed between two polls: the client's journal says how
                    order = read_order(self.order_dir)
                    final = order.outcome if order is not None else "no order journal"
                    self.res.final_s = self.since()
                break
            time.sleep(POLL_S)
        else:
            raise CellFailed(
                f"no final state in {self.opts.cell_timeout_s:.0f} s (job {self._status_name()})"
            )
        self.res.outcome = final
        if self.res.cleared_s is not None and self.res.final_s is not None:
            self.res.recover_s = round(max(0.0, self.res.final_s - self.res.cleared_s), 2)
        if final != "settled":
            raise CellFailed(final)

    def _status_name(self) -> str:
        try:
            st = self.job_status()
        except Exception as exc:
            return f"unreadable: {type(exc).__name__}"
        return "OPEN" if st is None else st.name

    # -- the checks ------------------------------------------------------------------------------
    def _check(self, last: bool = True) -> None:
        """The checks after the current order's final state (`last`: stop the robot first)."""
        from mob.robot_client.chain.journal import TxnJournal
        from mob.robot_client.customer import read_order

        assert self.robot is not None and self.client is not None
        fail = self.res.checks.append
        algod = self.m.services.algod()
        robot = self.robot
        n = self.job_no
        # a robot restarted late in the job (killed at `delivered`) first recovers its journal
        # and follows the chain up: on a loaded 2-core CI machine that took more than 15 s
        if not _wait(lambda: robot.status().jobs[n].outcome == "settled", SETTLE_SEEN_S, 0.1):
            fail("the robot never saw the job settle")
        if last:
            robot.stop()
        order = read_order(self.order_dir)
        res = order.result if order is not None else None
        if order is None or res is None:
            raise CellFailed("the order journal holds no result")
        if res.outcome != "settled":
            fail(f"the client reports {res.outcome}")
        if order.pending_intents:
            fail(f"{order.pending_intents} intents pending in the order journal")
        if self.tc.job_counter() != n:
            fail(f"{self.tc.job_counter()} jobs posted on the Template ({n} orders)")
        info: Any = algod.account_info(robot.address)
        created = list(info.get("created-assets", []) or [])
        if len(created) != n:  # every make job mints its own map
            fail(f"the robot created {len(created)} assets in {n} jobs")
        if not res.asset_id or asset_holding(algod, self.client.address, res.asset_id) != 1:
            fail(f"the client does not hold NFT {res.asset_id}")
        rep = self.tc.reputation(robot.address)
        want = (n, self.earned + res.price_microalgo)
        self.earned = want[1]
        if rep is None or (rep.completed, rep.earned) != want:
            got = None if rep is None else (rep.completed, rep.earned)
            fail(f"reputation (completed, earned) {got}, want {want}")
        j = TxnJournal(robot.cfg.state_dir / "journal.sqlite")
        try:
            pending = j.intents("pending")
            if pending:
                fail(f"{len(pending)} intents pending in the robot journal")
            delivered = [i.state for i in j.intents(purpose="deliver")]
            if delivered != ["confirmed"] * n:
                fail(f"robot deliveries {delivered}, want {n} confirmed")
            bids = [i for i in j.intents(purpose="bid") if i.state == "confirmed"]
            if len(bids) != len({i.meta.get("price") for i in bids}):
                fail("the robot confirmed two bids at one price")
        finally:
            j.close()
        self.res.checks.extend(self.m.audit(self, res.job_app, res.escrow))

    # -- the end ---------------------------------------------------------------------------------
    def _teardown(self) -> None:
        if self.robot is not None:
            with contextlib.suppress(Exception):
                self.robot.stop()
        if self._proc is not None and self._proc.poll() is None:
            _killpg(self._proc.pid)
        if self._mesh is not None:
            with contextlib.suppress(Exception):
                self._mesh.close()
        if self._ipfs is not None:
            with contextlib.suppress(Exception):
                self._ipfs.close()
        if self.own is not None:
            self.own.close()

    def _excerpt(self, lines: int = 8) -> str:
        """The log lines that tell why: the project's frames of a client traceback, then each
        log's errors and warnings (repeats counted, not repeated) and its last words."""
        out: list[str] = []
        tb = self._out.get("first_traceback") or self._out.get("traceback")
        if tb:
            out.append("client (in process):")
            out += ["  " + x for x in _project_frames(str(tb), lines)]
        texts = [("client process", self.client_log())]
        if self.robot is not None:
            texts.append(("robot daemon", self.robot.log_text()))
        for name, text in texts:
            if not text:
                continue
            all_lines = text.splitlines()
            picked = [
                x
                for x in all_lines
                if any(k in x for k in (" ERROR ", " WARNING ", "Error:", "Traceback"))
            ]
            frames = _project_frames(text, lines) if "Traceback" in text else []
            out.append(f"{name}:")
            out += ["  " + x[:240] for x in _counted(picked)[-lines:]]
            out += ["  " + x for x in frames]
            out += ["  " + x[:240] for x in all_lines[-3:] if x not in picked]
        return "\n".join(out)


def _message(line: str) -> str:
    """A log line without its timestamp (so that repeats compare equal)."""
    parts = line.split(" ", 2)
    return parts[2] if len(parts) == 3 and parts[0][:2] == "20" else line


def _counted(lines: list[str]) -> list[str]:
    """Consecutive lines with the same message as one, `(xN)` when repeated."""
    out: list[tuple[str, int]] = []
    for x in lines:
        if out and _message(out[-1][0]) == _message(x):
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((x, 1))
    return [x if n == 1 else f"{x}  (x{n})" for x, n in out]


def _project_frames(tb: str, limit: int) -> list[str]:
    """The frames of the project's own code in the last traceback of `tb`, and its error."""
    text = tb[tb.rindex("Traceback") :] if "Traceback" in tb else tb
    lines = text.splitlines()
    frames = []
    for i, x in enumerate(lines):
        if x.strip().startswith("File ") and "/mob/" in x:
            code = lines[i + 1].strip() if i + 1 < len(lines) else ""
            where = x.strip().split("/mob/", 1)[1].replace('", line ', ":")
            frames.append(f"{where}: {code}"[:200])
    tail = [x for x in lines if x and not x.startswith(" ")][-1:]
    return frames[-limit:] + tail


class RepeatCell(Cell):
    """A repeat order on a mapped cell: the cell's first job settles, then the same client
    orders the same cell again from the same robot; the second job settles too."""

    def _fault(self) -> None:
        return  # no fault: the second order is the test

    def _wait_final(self) -> None:
        super()._wait_final()
        if self.job_no > 1:
            return
        self._check(last=False)
        if self.res.checks:
            raise CellFailed(f"first order: {self.res.checks[0]}")
        self.job_no, self.job_app = 2, 0
        self.order_dir = self.dir / "order-2"
        if self._mesh is not None:
            self._mesh.close()
        self.start_order()
        super()._wait_final()


def _as_root() -> list[str]:
    """The prefix that runs a command as root: none for root, else passwordless sudo (CI)."""
    return [] if os.geteuid() == 0 else ["sudo", "-n"]


#: how long a robot daemon may take to exit once its disk is full, s
DISK_EXIT_S = 15.0


class DiskFullCell(Cell):
    """The robot's state directory fills up while it drives (its own small tmpfs): the daemon
    must exit cleanly - an error line, no traceback, no hang - and, restarted once there is
    room again, finish the job."""

    def setup(self) -> None:
        rdir = self.dir / "robot"
        rdir.mkdir(parents=True, exist_ok=True)
        opts = f"size=8m,uid={os.getuid()},gid={os.getgid()},mode=0700"
        done = subprocess.run(
            [*_as_root(), "mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(rdir)],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise CellFailed(f"cannot mount a tmpfs (root or sudo -n): {done.stderr.strip()}")
        self._mounted = rdir
        self._log_dir = self.dir  # the logs outside the disk that fills: they tell why
        super().setup()

    def _fault(self) -> None:
        assert self.robot is not None
        if not _wait(lambda: self.robot is not None and self.robot.status().state == "driving",
                     self.opts.bid_window_s + 60.0):  # fmt: skip
            raise CellFailed("the robot never drove")
        self.res.phase_reached = True
        filler = self.robot.cfg.state_dir / "filler"
        with contextlib.suppress(OSError), open(filler, "wb") as fh:
            while True:
                fh.write(b"\0" * 65536)
        self.res.fault_s = self.since()
        robot = self.robot
        exited = _wait(lambda: robot.proc is not None and robot.proc.poll() is not None,
                       DISK_EXIT_S)  # fmt: skip
        filler.unlink()
        if not exited:
            self.res.checks.append(
                f"the daemon was still up {DISK_EXIT_S:g} s after its disk filled"
            )
            robot.kill()
        elif "Traceback" in robot.log_text():
            self.res.checks.append(
                f"the daemon exited {robot.proc.returncode if robot.proc else '?'} with a traceback"
            )
        robot.start()
        if not _wait(robot.ready, 60.0, 0.1):
            raise CellFailed("the restarted robot daemon was not ready in 60 s")
        self.res.cleared_s = self.since()

    def _teardown(self) -> None:
        super()._teardown()
        mounted = getattr(self, "_mounted", None)
        if mounted is not None:
            subprocess.run([*_as_root(), "umount", "-l", str(mounted)], capture_output=True)


#: the fake messages of the flood cell: bid notices, job announcements, robot statuses
FLOOD_SENDERS = 40
FLOOD_PER_SENDER = 5


class FloodCell(Cell):
    """A flood of validly signed fake messages while the auction runs - bid notices for the job
    from keys that never bid, announcements of jobs that do not exist or with another cell,
    statuses - must change nothing the client reports (winner, price, the bids it lists)."""

    def _fault(self) -> None:
        from algosdk import account

        from mob.robot_client.mesh.transport import (
            BidNotice,
            JobAnnouncement,
            MeshConfig,
            MeshTransport,
            RobotStatus,
            key_expr,
            sign_message,
        )

        if not _wait(self._bidding, self.opts.bid_window_s + 30.0):
            raise CellFailed("the auction never had a bid")
        self.res.phase_reached = True
        self.res.fault_s = self.since()
        app = self.tc.app_id
        rng = random.Random(self.opts.seed)
        sk0, _ = account.generate_account()  # type: ignore[no-untyped-call]
        with MeshTransport(MeshConfig(connect=[self.m.services.router_ep]), str(sk0)) as mesh:
            for _ in range(FLOOD_SENDERS):
                sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
                for k in range(FLOOD_PER_SENDER):
                    price = rng.randint(RESERVE // 20, RESERVE // 4)
                    notice = BidNotice(market=app, job_id=1, price_microalgo=price)
                    mesh.session.put(
                        key_expr(app, "bid", 1, str(addr)), sign_message("bid", notice, str(sk))
                    )
                    ann = JobAnnouncement(
                        market=app, job_id=1 + k, kind="map", cell=self.place.cell[:-1] + "0",
                        reserve_microalgo=RESERVE * 10, bid_deadline=int(time.time()) + 60,
                    )  # fmt: skip
                    mesh.session.put(key_expr(app, "job", 1 + k), sign_message("job", ann, str(sk)))
                    st = RobotStatus(market=app, state="idle", lat=0.0, lon=0.0)
                    mesh.session.put(
                        key_expr(app, "status", str(addr)), sign_message("status", st, str(sk))
                    )
        self.res.cleared_s = self.since()

    def _bidding(self) -> bool:
        j = self.job()
        return bool(j.status == Status.OPEN and j.bid_count >= 1)

    def _check(self, last: bool = True) -> None:
        from mob.robot_client.customer import read_order

        super()._check(last)
        assert self.robot is not None
        order = read_order(self.order_dir)
        res = order.result if order is not None else None
        if res is None:
            return
        if res.winner != self.robot.address:
            self.res.checks.append(f"the client reports winner {res.winner}, not the robot")
        strangers = {b.bidder for b in res.bids if b.bidder != self.robot.address}
        if strangers:
            n = sum(1 for b in res.bids if b.bidder in strangers)
            self.res.checks.append(
                f"the client reports {n} bids from {len(strangers)} senders that never bid on chain"
            )


#: the cells beside the matrix (component "extra"): their phase names them
EXTRAS: dict[str, type[Cell]] = {
    "repeat": RepeatCell,
    "full-disk": DiskFullCell,
    "flood": FloodCell,
}

# -- the matrix ------------------------------------------------------------------------------------


class FaultMatrix:
    """The shared services, the funding, the audit, and the schedule of the cells."""

    def __init__(self, opts: MatrixOptions, root: Path) -> None:
        self.opts = opts
        self.root = root
        self.services = Services(root)
        self._fund_lock = threading.Lock()
        self._audit_lock = threading.Lock()

    def fund(self, amounts: dict[str, int]) -> None:
        from algosdk import transaction
        from algosdk.atomic_transaction_composer import AtomicTransactionComposer

        from mob.contracts.clients.client_base import execute, suggested, twsig

        with self._fund_lock:  # one sender: one group at a time
            algod = self.services.algod()
            disp = self.services.dispenser()
            atc = AtomicTransactionComposer()
            for addr, amount in amounts.items():
                pay = transaction.PaymentTxn(disp.address, suggested(algod), addr, amount)
                atc.add_transaction(twsig(pay, disp))
            execute(algod, atc)

    def audit(self, cell: Cell, job_app: int, escrow: str | None) -> list[str]:
        """The whole chain balances, and each account of the cell holds its audited net flow."""
        from algosdk.logic import get_application_address

        from mob.robot_client.audit.flows import balance_report
        from mob.robot_client.audit.indexer import AuditIndex

        assert cell.robot is not None and cell.client is not None
        with self._audit_lock:
            algod = self.services.algod()
            # opened per check (cells run on several threads; sqlite objects stay in theirs);
            # the sync is incremental, so each check reads only the blocks since the last
            index = AuditIndex(self.root / "audit.sqlite")
            try:
                index.sync(algod)
                rep = balance_report(index)
            finally:
                index.close()
            out = []
            if not rep.balanced:
                out.append(f"audit: the chain's flows sum to {rep.total} µAlgo, not 0")
            parties = {
                "robot": cell.robot.address,
                "client": cell.client.address,
                "Job app": get_application_address(job_app) if job_app else None,
                "escrow": escrow,
            }
            for name, addr in parties.items():
                if not addr:
                    continue
                flow = rep.parties.get(addr)
                net = flow.net if flow is not None else 0
                held = int(cast(dict[str, Any], algod.account_info(addr, exclude="all"))["amount"])
                if held != net:
                    out.append(f"audit: the {name} holds {held} µAlgo, its flows say {net}")
            return out

    def cells(self) -> list[tuple[str, str]]:
        return [(c, p) for c in self.opts.components for p in self.opts.phases]

    def run(self, progress: Callable[[str], None] | None = None) -> list[CellResult]:
        say = progress or (lambda _m: None)
        plan = self.cells()
        extras = list(EXTRAS) if self.opts.extras else []
        places = placements(self.opts.seed, len(plan) + len(extras) + 1)
        say("starting localnet, IPFS node, Zenoh router")
        self.services.start()
        results: list[CellResult] = []
        if self.opts.baseline:
            say("baseline (no fault)")
            results.append(Cell(self, "none", "baseline", places[-1]).run())
        everything = plan + [("extra", e) for e in extras]
        local = [(i, cp) for i, cp in enumerate(everything) if cp[0] in LOCAL | {"extra"}]
        shared = [(i, cp) for i, cp in enumerate(everything) if cp[0] not in LOCAL | {"extra"}]
        done: dict[int, CellResult] = {}

        def one(i: int, cp: tuple[str, str]) -> None:
            kind = EXTRAS.get(cp[1], Cell) if cp[0] == "extra" else Cell
            r = kind(self, cp[0], cp[1], places[i]).run()
            done[i] = r
            say(f"{cp[0]} x {cp[1]}: {r.label} ({len(done)}/{len(everything)})")

        with ThreadPoolExecutor(max_workers=self.opts.workers) as pool:
            for f in [pool.submit(one, i, cp) for i, cp in local]:
                f.result()
        for i, cp in shared:  # alone: the outage hits every job in flight
            one(i, cp)
        results += [done[i] for i in sorted(done)]
        return results

    def close(self) -> None:
        self.services.close()


def command_line(opts: MatrixOptions) -> str:
    cmd = f"mob bench faults --seed {opts.seed} --outage-s {opts.outage_s:g}"
    if opts.components != COMPONENTS:
        cmd += f" --components {','.join(opts.components)}"
    if opts.phases != PHASES:
        cmd += f" --phases {','.join(opts.phases)}"
    if opts.workers != MatrixOptions().workers:
        cmd += f" --workers {opts.workers}"
    if not opts.extras:
        cmd += " --no-extras"
    return cmd


def run_fault_matrix(
    opts: MatrixOptions, progress: Callable[[str], None] | None = None
) -> MatrixReport:
    """Run the matrix of `opts`; every process it starts is stopped, also on failure."""
    t0 = time.monotonic()
    load = os.getloadavg()[0]
    made = opts.root is None
    root = Path(tempfile.mkdtemp(prefix="mob-faults-")) if opts.root is None else opts.root
    root.mkdir(parents=True, exist_ok=True)
    # the daemons' and clients' own retries while a service is away are the point here
    logging.getLogger("mob.robot_client.chain.journal").setLevel(logging.ERROR)
    matrix = FaultMatrix(opts, root)
    try:
        results = matrix.run(progress)
    finally:
        matrix.close()
    base = next((r for r in results if r.component == "none"), None)
    report = MatrixReport(
        seed=opts.seed,
        command=command_line(opts),
        outage_s=opts.outage_s,
        baseline_s=base.final_s if base is not None and base.ok else None,
        cells=results,
        wall_s=round(time.monotonic() - t0, 1),
        load_average_1m=round(load, 2),
        green=all(r.ok for r in results),
        root=str(root) if (opts.keep or not made) else "",
    )
    if made and not opts.keep:
        shutil.rmtree(root, ignore_errors=True)
    return report


def summary_json(report: MatrixReport) -> str:
    return json.dumps(report.model_dump(mode="json"), indent=2)
