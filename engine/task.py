"""Tasks a client orders on a cell of the Moon (thesis 4.4.1, Algorithm 1 inputs).

A job is `(task, spec, loc, deadline, reserve)`: here `Task` carries all five. Times are in
the seconds of whatever clock runs the market (wall clock for daemons, simulated time for the
simulation); prices are integer µAlgo.
"""

from __future__ import annotations

from typing import Annotated

import h3
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

from mob.core.kinds import TaskKind


def _parse_kind(v: object) -> object:
    return TaskKind.parse(v) if isinstance(v, str) else v


def _h3_cell(v: str) -> str:
    if not h3.is_valid_cell(v.lower()):
        raise ValueError(f"{v!r} is not a valid H3 cell id")
    return v.lower()


#: field types shared by every model that names a task kind or a cell (names and codes accepted;
#: cells lower-cased and checked to be H3 indexes)
Kind = Annotated[TaskKind, BeforeValidator(_parse_kind)]
H3Cell = Annotated[str, AfterValidator(_h3_cell)]


#: the parts a job of each kind may be split into (SUBDIVIDE, between daemons): processing a
#: cell's hyperspectral image needs the image first, which a robot without a camera can buy
SPLITTABLE: dict[TaskKind, tuple[TaskKind, ...]] = {TaskKind.PROCESS: (TaskKind.IMAGE,)}


class TaskSpec(BaseModel):
    """Quality requirements the client will verify (Table 4.5 step 8)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    resolution_m: float | None = Field(
        default=None, gt=0, description="coarsest acceptable map resolution, m/pixel"
    )
    sensors: tuple[str, ...] = Field(default=(), description="sensors the robot must carry")
    stationary_time_s: float | None = Field(
        default=None, ge=0, description="t_task override; default from the robot's datasheet"
    )
    parts: tuple[Kind, ...] = Field(
        default=(),
        description="sub-tasks a robot may buy from another robot (Algorithm 1 SUBDIVIDE): a "
        "process job with an image part may be won by a robot without a camera",
    )


class Task(BaseModel):
    """One job request on one cell."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    task_id: str = Field(min_length=1, max_length=64)
    kind: Kind
    cell: H3Cell | None = Field(default=None, description="H3 cell id of the task location")
    spec: TaskSpec = TaskSpec()
    deadline_s: float | None = Field(default=None, description="latest completion time, s")
    reserve_microalgo: int | None = Field(default=None, ge=0, description="reserve price, µAlgo")
    client: str = ""
    # Composite jobs: parts that can be bought from others (Algorithm 1, SUBDIVIDE).
    parts: tuple[Task, ...] = ()

    @property
    def can_split(self) -> bool:
        return bool(self.parts)
