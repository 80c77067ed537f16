"""What a robot daemon shows about itself: `status.json` in its state directory.

The file is rewritten atomically (temp file + rename) on every tick, so `mob robot status` and
the demo can read it at any moment without locking; `pid` lets readers tell a live daemon from a
stale file.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field

from mob.robot_client.errors import DaemonError
from mob.robot_client.health.failure_policy import ServiceWait
from mob.robot_client.robot.record import JobRecord, RelayHireState

STATUS_FILE = "status.json"

__all__ = [
    "STATUS_FILE",
    "JobRecord",
    "RobotState",
    "RobotStatusFile",
    "read_status",
    "write_status",
]

RobotState = Literal[
    "starting", "idle", "bidding", "driving", "mapping", "buying", "delivering", "offline"
]


class RobotStatusFile(BaseModel):
    robot: str
    address: str
    datasheet: str
    pid: int
    market: int
    state: RobotState = "starting"
    lat: float = 0.0
    lon: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    job_id: int | None = None
    distance_m: float = 0.0
    bids_placed: int = 0
    jobs: dict[int, JobRecord] = Field(default_factory=dict)
    dropped_messages: int = 0
    dropped_reasons: list[str] = Field(default_factory=list)  # the last few, verbatim
    dropped_by_reason: dict[str, int] = Field(default_factory=dict)  # by class: sig, rate, hint
    announcements_heard: int = 0  # of jobs that checked out on chain
    announcements_dropped: int = 0  # of jobs not on chain (or not as announced)
    mesh: bool = False
    peers_heard: int = 0  # other robots' status messages (their positions) heard over Zenoh
    #: won jobs whose reach was checked (`relay_hire`): the decision and the RELAY order
    relays: dict[int, RelayHireState] = Field(default_factory=dict)
    waiting: list[ServiceWait] = Field(default_factory=list)  # services down right now
    started: float = Field(default_factory=time.time)
    updated: float = Field(default_factory=time.time)

    @property
    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except OSError:
            return False
        return True


def write_status(state_dir: Path, st: RobotStatusFile) -> None:
    st.updated = time.time()
    path = Path(state_dir) / STATUS_FILE
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(st.model_dump_json(indent=1))
    tmp.replace(path)


def read_status(state_dir: Path) -> RobotStatusFile:
    path = Path(state_dir) / STATUS_FILE
    try:
        return RobotStatusFile.model_validate(json.loads(path.read_text()))
    except FileNotFoundError:
        raise DaemonError(
            f"state_dir: no {STATUS_FILE} in {state_dir} (has `mob robot run` started there?)"
        ) from None
    except (ValueError, OSError) as exc:
        raise DaemonError(f"state_dir: cannot read {path}: {exc}") from exc
