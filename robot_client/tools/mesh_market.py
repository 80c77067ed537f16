"""The market on an emulated mesh: the lander's services on the lander host, every robot daemon
on a host of its own, reaching algod, IPFS and the Zenoh router only through ns-3's 802.11s
mesh.

This module runs *inside the lander's network namespace* (`mob mesh exec lander -- python -m
mob.robot_client.tools.mesh_market ...`): there the services bind 0.0.0.0 (the mesh reaches
them at the lander's mesh address) and this process talks to them over loopback, so it sees the
chain as the lander does while the robots see it through the radio.

    python -m mob.robot_client.tools.mesh_market link-loss RUN_DIR OUT.json [--cut-s S]

`link-loss`: one robot bids on a mapping job; right after its first bid is on chain its radio
link to the lander is cut (`mob mesh cut`) for `cut_s` seconds, across the award and the
funding; when the link returns the robot must carry on from its journal - drive, publish,
deliver - and be paid, with every transaction once. The result (JSON) is what the test checks.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from algosdk import account
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import TemplateClient, TemplateParams
from mob.core.net import free_port
from mob.engine.task import TaskKind
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.customer import Buyer, OrderRequest, OrderResult, Policy
from mob.robot_client.errors import DemoError
from mob.robot_client.robot.config import DEFAULT_LANDER, DaemonConfig
from mob.robot_client.robot.executor import Frame
from mob.robot_client.robot.process import DaemonProcess
from mob.robot_client.tools.market_demo import fund_accounts
from mob.simulation.emulation.netns import exec_argv
from mob.simulation.emulation.scenario import ResolvedRun

log = logging.getLogger(__name__)

ZENOH_PORT = 7447


class LanderServices:
    """algod (the embedded localnet), an IPFS node and a Zenoh router, bound to every address
    of the lander host."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._router_stop = threading.Event()
        self._router: threading.Thread | None = None
        self.algod_port = 0
        self.ipfs_port = 0
        self.token = ""
        self.ipfs: Any = None

    def start(self) -> AlgodClient:
        from mob.localnet.process import start as start_localnet
        from mob.robot_client.ipfs.client import IpfsClient
        from mob.robot_client.ipfs.node import start as start_ipfs
        from mob.robot_client.mesh.transport import run_router

        st = start_localnet(
            self.root / "localnet",
            port=free_port(),
            kmd_port=None,
            indexer_port=None,
            host="0.0.0.0",
        )
        assert st.port is not None
        self.algod_port, self.token = st.port, st.token
        node = start_ipfs(self.root / "ipfs", api_port=None, swarm_port=None, host="0.0.0.0")
        assert node.api and node.api_port
        self.ipfs_port = node.api_port
        self.ipfs = IpfsClient(node.api)
        self._router = threading.Thread(
            target=run_router,
            args=([f"tcp/0.0.0.0:{ZENOH_PORT}"], self._router_stop),
            daemon=True,
        )
        self._router.start()
        time.sleep(0.3)
        return AlgodClient(st.token, st.algod_server)

    def deploy(self, algod: AlgodClient) -> tuple[TemplateClient, Signer]:
        """A Template deployed by the localnet's dispenser (who also funds the accounts)."""
        from mob.localnet.funding import dispenser_key

        sk = dispenser_key(self.root / "localnet")
        disp = Signer(str(account.address_from_private_key(sk)), sk)  # type: ignore[no-untyped-call]
        return TemplateClient.deploy(algod, disp, TemplateParams(min_duration=3)), disp

    def urls(self, ip: str) -> dict[str, Any]:
        """How a host reaches these services at the lander address `ip`."""
        return {
            "algod_server": f"http://{ip}:{self.algod_port}",
            "algod_token": self.token,
            "ipfs_api": f"http://{ip}:{self.ipfs_port}",
            "mesh_connect": [f"tcp/{ip}:{ZENOH_PORT}"],
        }

    def stop(self) -> None:
        from mob.localnet.process import stop as stop_localnet
        from mob.robot_client.ipfs.node import stop as stop_ipfs

        self._router_stop.set()
        if self._router is not None:
            self._router.join(timeout=5)
        if self.ipfs is not None:
            self.ipfs.close()
        stop_ipfs(self.root / "ipfs")
        stop_localnet(self.root / "localnet")


def start_robot(
    run: ResolvedRun,
    host: str,
    services: LanderServices,
    owner: Signer,
    app_id: int,
    root: Path,
    datasheet: str = "j100_0003",
    **over: Any,
) -> DaemonProcess:
    """A robot daemon on mesh host `host`, reaching the lander over the radio, reporting its
    drive's position to the emulator."""
    from mob.core.keys import write_key

    lander = next(h for h in run.hosts if h.role == "lander")
    assert lander.mesh_ip is not None
    spec = run.scenario.host(host)
    frame = Frame(DEFAULT_LANDER)
    d = root / "robots" / host
    d.mkdir(parents=True, exist_ok=True)
    fields: dict[str, Any] = {
        "datasheet": datasheet,
        "key_file": write_key(d / "owner.key", owner.private_key),
        "state_dir": d,
        "start": frame.to_latlon(spec.x, spec.y),
        "lander": DEFAULT_LANDER,
        "app_id": app_id,
        "time_scale": 40.0,
        "poll_s": 0.3,
        "award_grace_s": 2.0,
        "position_socket": run.positions_socket,
        "mesh_host": host,
        **services.urls(lander.mesh_ip),
    }
    fields.update(over)
    proc = DaemonProcess(
        cfg=DaemonConfig(**fields),
        address=owner.address,
        own_session=True,
        prefix=exec_argv(run.host(host).netns, []),
    )
    proc.start()
    return proc


def wait_ready(proc: DaemonProcess, timeout_s: float = 90.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            if proc.ready():
                return
        except Exception:  # no status file yet, or one being replaced
            pass
        if proc.proc is not None and proc.proc.poll() is not None:
            raise DemoError(f"robot exited with {proc.proc.returncode}:\n{proc.log_text()[-1500:]}")
        time.sleep(0.2)
    raise DemoError(f"robot not ready in {timeout_s:g} s:\n{proc.log_text()[-1500:]}")


def _journal_facts(state_dir: Path) -> dict[str, Any]:
    """What the robot's journal sent: confirmed intents per purpose, and any transaction id
    that appears twice (a duplicate would be a double bid, delivery or claim)."""
    j = TxnJournal(state_dir / "journal.sqlite")
    try:
        done = j.intents(state="confirmed")
        purposes = Counter(str(i.purpose) for i in done)
        txids = [t for i in done for t in i.txids]
        dup = sorted(t for t, n in Counter(txids).items() if n > 1)
        pending = [i.key for i in j.intents(state="pending")]
    finally:
        j.close()
    return {"confirmed": dict(purposes), "duplicate_txids": dup, "pending": pending}


def run_link_loss(run: ResolvedRun, root: Path, cut_s: float = 15.0) -> dict[str, Any]:
    from mob.simulation.emulation.emulator import Mesh

    services = LanderServices(root)
    robot: DaemonProcess | None = None
    try:
        algod = services.start()
        tc, disp = services.deploy(algod)
        owner, client = fund_accounts(algod, disp, [1_000_000_000, 5_000_000_000])
        name = next(h.name for h in run.hosts if h.role == "robot")
        robot = start_robot(run, name, services, owner, tc.app_id, root)
        wait_ready(robot)
        spec = run.scenario.host(name)
        frame = Frame(DEFAULT_LANDER)
        cell = frame.grid.cell(*frame.to_latlon(spec.x + 8.0, spec.y + 3.0))
        from mob.robot_client.mesh.transport import MeshConfig, MeshTransport

        mesh = MeshTransport(
            MeshConfig(connect=[f"tcp/127.0.0.1:{ZENOH_PORT}"]), client.private_key
        )
        buyer = Buyer(
            algod, tc.app_id, client, ipfs=services.ipfs, mesh=mesh, orders_dir=root / "orders"
        )
        lander = next(h.name for h in run.hosts if h.role == "lander")
        emulator = Mesh(run.run_dir)
        events: dict[str, float] = {}
        waited: list[str] = []
        t0 = time.monotonic()

        def restore() -> None:
            time.sleep(cut_s)
            emulator.cut(lander, name, down=False)
            events["restored"] = time.monotonic() - t0

        def watch() -> None:  # what the robot said while it was cut off
            while "restored" not in events:
                try:
                    for w in robot.status().waiting if robot else []:
                        waited.append(w.service)
                except Exception:
                    pass
                time.sleep(0.3)

        def progress(step: str, r: OrderResult) -> None:
            if step == "bid" and "cut" not in events:
                emulator.cut(lander, name)  # returns once the emulator applied it
                events["cut"] = time.monotonic() - t0
                threading.Thread(target=restore, daemon=True).start()
                threading.Thread(target=watch, daemon=True).start()
            events.setdefault(step, time.monotonic() - t0)

        order = OrderRequest(
            kind=TaskKind.MAP,
            cell=cell,
            reserve_microalgo=400_000_000,
            bid_window_s=10,
            exec_window_s=150,
            review_window_s=20,
        )
        result = buyer.run(order, policy=Policy.VERIFY, progress=progress, name="link-loss")
        mesh.close()
        time.sleep(3.0)  # the robot withdraws its refunds
        status = robot.status()
        robot.stop()
        facts = _journal_facts(robot.cfg.state_dir)
        return {
            "job_id": result.job_id,
            "outcome": result.outcome,
            "winner_is_robot": result.winner == owner.address,
            "price_microalgo": result.price_microalgo,
            "asset_id": result.asset_id,
            "verify_ok": result.verify_ok,
            "bids": [b.model_dump(mode="json") for b in result.bids],
            "timeline_s": {k: round(v, 2) for k, v in events.items()},
            "robot_waited_for": sorted(set(waited)),
            "robot_state": status.state,
            "robot_jobs": {str(k): v.model_dump(mode="json") for k, v in status.jobs.items()},
            "journal": facts,
            "cut_s": cut_s,
        }
    finally:
        if robot is not None:
            robot.stop()
        services.stop()


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    p = argparse.ArgumentParser(prog="mesh_market")
    sp = p.add_subparsers(dest="cmd", required=True)
    q = sp.add_parser("link-loss")
    q.add_argument("run_dir", type=Path)
    q.add_argument("out", type=Path)
    q.add_argument("--cut-s", type=float, default=15.0)
    a = p.parse_args(argv)
    run = ResolvedRun.model_validate_json((a.run_dir / "run.json").read_text())
    root = a.run_dir / "market"
    root.mkdir(exist_ok=True)
    res = run_link_loss(run, root, a.cut_s)
    a.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


__all__ = ["LanderServices", "run_link_loss", "start_robot"]
