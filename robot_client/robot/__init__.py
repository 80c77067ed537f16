"""Robot bidder daemons: follow the market on chain and over Zenoh, bid, execute, deliver.

The public surface: the configuration (`DaemonConfig`, `Fault`, `parse_latlon`), the daemon
(`RobotDaemon`, `run_daemon`, imported lazily: it pulls in the chain and engine), what a daemon
shows (`RobotStatusFile`, `read_status`) and its typed per-job record (`JobRecord` with its
`Decision`, `Mode`, `Outcome`), and the fault switch's names (`Failpoint`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mob.core.lazy import lazy_exports
from mob.robot_client.robot.config import DaemonConfig, Fault, parse_latlon
from mob.robot_client.robot.failpoints import Failpoint
from mob.robot_client.robot.record import Decision, JobRecord, Mode, Outcome
from mob.robot_client.robot.state import RobotStatusFile, read_status

if TYPE_CHECKING:
    from mob.robot_client.robot.daemon import RobotDaemon, run_daemon

__all__ = [
    "DaemonConfig",
    "Decision",
    "Failpoint",
    "Fault",
    "JobRecord",
    "Mode",
    "Outcome",
    "RobotDaemon",
    "RobotStatusFile",
    "parse_latlon",
    "read_status",
    "run_daemon",
]

__getattr__, __dir__ = lazy_exports(
    __name__, {n: "mob.robot_client.robot.daemon" for n in ("RobotDaemon", "run_daemon")}
)
