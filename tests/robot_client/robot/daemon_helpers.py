"""Helpers of the daemon / order / fault tests: robot daemon processes on the session localnet
and IPFS node, a Zenoh router thread, a fresh Template per test module."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import TemplateClient, TemplateParams
from mob.core.keys import write_key
from mob.core.net import free_port
from mob.goldberg import LocalTangentPlane, MoonGrid
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.maps.artifact import MOON_RADIUS_M
from mob.robot_client.robot.config import DEFAULT_LANDER, DaemonConfig
from mob.robot_client.robot.process import DaemonProcess
from mob.robot_client.robot.state import RobotStatusFile
from tests.waiting import port_open, wait_until

PLANE = LocalTangentPlane(DEFAULT_LANDER[0], DEFAULT_LANDER[1], radius_m=MOON_RADIUS_M)
GRID = MoonGrid()


def latlon(x_m: float, y_m: float) -> tuple[float, float]:
    """Lat/lon of a point `x_m` east, `y_m` north of the lander."""
    ll = PLANE.from_enu([x_m], [y_m])[0]
    return float(ll[0]), float(ll[1])


def cell_near(x_m: float, y_m: float) -> str:
    return GRID.cell(*latlon(x_m, y_m))


def cell_xy(cell: str) -> tuple[float, float]:
    """Metres east/north of the lander of the cell's centre."""
    lat, lon = GRID.centre(cell)
    e = PLANE.to_enu([lat], [lon])[0]
    return float(e[0]), float(e[1])


@contextmanager
def zenoh_router() -> Iterator[str]:
    from mob.robot_client.mesh.transport import run_router

    ep = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    t = threading.Thread(target=run_router, args=([ep], stop), daemon=True)
    t.start()
    wait_until(lambda: port_open(ep), 10, f"the Zenoh router on {ep}")
    try:
        yield ep
    finally:
        stop.set()
        t.join(timeout=5)


def new_market(ln: LocalnetHandle, **params: Any) -> tuple[TemplateClient, Signer]:
    """A fresh Template (short windows allowed) and a funded client."""
    algod = ln.algod()
    sk, addr = ln.new_account(100_000_000)
    tc = TemplateClient.deploy(
        algod, Signer(addr, sk), TemplateParams(**{"min_duration": 2, **params})
    )
    csk, caddr = ln.new_account(3_000_000_000)
    return tc, Signer(caddr, csk)


@dataclass(kw_only=True)
class Robot(DaemonProcess):
    """A test's daemon: its name names its logs; `kills` counts the SIGKILLs that landed."""

    name: str
    kills: int = 0

    def __post_init__(self) -> None:
        self.log_name = self.name

    def kill9(self) -> None:
        assert self.proc is not None
        if self.proc.poll() is None:
            self.kills += 1
        super().kill9()

    def wait_ready(self, timeout_s: float = 45.0) -> RobotStatusFile:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.proc is not None
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"{self.name} exited {self.proc.returncode}:\n{self.log_text()}"
                )
            try:
                if self.ready():
                    return self.status()
            except Exception:  # no status file yet, or one being replaced
                pass
            time.sleep(0.2)
        raise AssertionError(f"{self.name} not ready:\n{self.log_text()}")


def make_robot(
    ln: LocalnetHandle,
    root: Path,
    name: str,
    datasheet: str,
    app_id: int,
    ipfs_api: str,
    at_m: tuple[float, float],
    **over: Any,
) -> Robot:
    sk, addr = ln.new_account(1_000_000_000)
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    key = write_key(d / "owner.key", sk)
    fields: dict[str, Any] = {
        "datasheet": datasheet,
        "key_file": key,
        "state_dir": d,
        "start": latlon(*at_m),
        "app_id": app_id,
        "algod_server": ln.algod_server,
        "algod_token": ln.token,
        "ipfs_api": ipfs_api,
        "time_scale": 50.0,
        "poll_s": 0.3,
        "award_grace_s": 2.0,
    }
    fields.update(over)
    return Robot(name=name, cfg=DaemonConfig(**fields), address=addr)


def created_assets(ln: LocalnetHandle, address: str) -> list[dict[str, Any]]:
    info: Any = ln.algod().account_info(address)
    return list(info.get("created-assets", []) or [])
