"""Executing a won task in the simulation: drive to the cell at the robot's speed, cover it (or
stand still for the picture / processing time), then build the map artefact.

Positions are ENU metres in the lander's local tangent plane. The drive is stepped by
`mob.simulation.kinematics.drive_waypoints` on the procedural terrain around the path (or on a
mesh scenario's DEM, around its ridges); its simulated
duration is played out in wall time divided by `time_scale`, so a 10-minute traverse can take
seconds in the demo while odometry and energy stay those of the full drive.
"""

from __future__ import annotations

import bisect
import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel

from mob.engine.cost_model import stationary_profile
from mob.engine.datasheet import Datasheet
from mob.engine.task import Task, TaskKind, TaskSpec
from mob.goldberg import MOON_RADIUS_M, LocalTangentPlane, MoonGrid
from mob.goldberg.coverage import cell_coverage

if TYPE_CHECKING:  # building the map (PIL, IPFS hashing) is only imported when a map is built
    from mob.robot_client.maps.artifact import MapArtifact
    from mob.simulation.terrain import Terrain

log = logging.getLogger(__name__)

TERRAIN_MARGIN_M = 25.0
DRIVE_DT_S = 0.5
TRACK_DT_S = 2.0  # simulated s between the recorded positions the progress is drawn from


class DriveResult(BaseModel):
    """What the simulated execution cost (persisted in the journal as a fact)."""

    distance_m: float
    time_s: float
    energy_j: float
    stationary_s: float
    start: tuple[float, float]
    end: tuple[float, float]
    simulated: bool  # False when the DEM refused the path and a straight line was assumed
    #: Unix time the survey ended (0: recorded before it was kept); journalled with the rest,
    #: so the map artefact's survey time is the same after a restart
    ended_at: float = 0.0

    def then(self, nxt: DriveResult) -> DriveResult:
        """This execution followed by `nxt` (a made part, then the task itself)."""
        return DriveResult(
            distance_m=self.distance_m + nxt.distance_m,
            time_s=self.time_s + nxt.time_s,
            energy_j=self.energy_j + nxt.energy_j,
            stationary_s=self.stationary_s + nxt.stationary_s,
            start=self.start,
            end=nxt.end,
            simulated=self.simulated and nxt.simulated,
            ended_at=nxt.ended_at,
        )

    def survey_time(self) -> str:
        """The survey's end as ISO-8601 UTC ('' when not recorded)."""
        if not self.ended_at:
            return ""
        return datetime.fromtimestamp(self.ended_at, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class Frame:
    """Lat/lon <-> lander ENU metres."""

    def __init__(self, lander: tuple[float, float]) -> None:
        self.lander = lander
        self.plane = LocalTangentPlane(lander[0], lander[1], radius_m=MOON_RADIUS_M)
        self.grid = MoonGrid()

    def to_xy(self, lat: float, lon: float) -> tuple[float, float]:
        """Lander metres of a point (kept per process: a fleet's agents place every peer's
        status position, the same few points, each time they hear it)."""
        return _to_xy((float(self.lander[0]), float(self.lander[1])), float(lat), float(lon))

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        out = self.plane.from_enu([x], [y], [0.0])
        arr = np.asarray(out, dtype=np.float64).reshape(-1)
        return float(arr[0]), float(arr[1])

    def centre_xy(self, cell: str) -> tuple[float, float]:
        """The cell centre in lander metres (a pure function of lander and cell: kept once
        per process, so a fleet's agents placing the same job compute it once)."""
        return _centre_xy((float(self.lander[0]), float(self.lander[1])), cell)

    def task_waypoints(self, cell: str, kind: TaskKind) -> list[tuple[float, float]]:
        """Cell centre, then (mapping) the centroids of its six triangles."""
        cx, cy = self.centre_xy(cell)
        wps = [(cx, cy)]
        if kind is TaskKind.MAP:
            wps += [(cx + x, cy + y) for x, y in cell_coverage(cell, self.grid).waypoints]
        return wps


@functools.lru_cache(maxsize=16)
def _frame(lander: tuple[float, float]) -> Frame:
    return Frame(lander)


@functools.lru_cache(maxsize=8192)
def _to_xy(lander: tuple[float, float], lat: float, lon: float) -> tuple[float, float]:
    e = _frame(lander).plane.to_enu([lat], [lon])[0]
    return float(e[0]), float(e[1])


@functools.lru_cache(maxsize=8192)
def _centre_xy(lander: tuple[float, float], cell: str) -> tuple[float, float]:
    frame = _frame(lander)
    c = frame.grid.centre(cell)
    return frame.to_xy(c[0], c[1])


@dataclass(frozen=True)
class SimulatedDrive:
    distance_m: float
    time_s: float
    energy_j: float
    end: tuple[float, float]
    simulated: bool  # False: the DEM refused the path and straight segments were assumed
    track: tuple[tuple[float, float, float], ...]  # (t s, x, y) along the planned path

    def position_at(self, t: float, start: tuple[float, float]) -> tuple[float, float]:
        """Where the robot is `t` simulated seconds into the drive (on its path, which bends
        around what the DEM makes impassable; a straight line when no track was recorded)."""
        tr = self.track
        if len(tr) < 2:
            frac = min(1.0, t / self.time_s) if self.time_s > 0 else 1.0
            return (
                start[0] + (self.end[0] - start[0]) * frac,
                start[1] + (self.end[1] - start[1]) * frac,
            )
        if t >= tr[-1][0]:
            return (tr[-1][1], tr[-1][2])
        k = max(0, bisect.bisect_right([p[0] for p in tr], t) - 1)
        (t0, x0, y0), (t1, x1, y1) = tr[k], tr[min(k + 1, len(tr) - 1)]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return (x0 + (x1 - x0) * f, y0 + (y1 - y0) * f)


def simulate_drive(
    ds: Datasheet,
    start: tuple[float, float],
    waypoints: list[tuple[float, float]],
    terrain_seed: int = 0,
    terrain: Terrain | None = None,
) -> SimulatedDrive:
    """Drive `waypoints` from `start` on `terrain` (default: the procedural DEM of
    `terrain_seed` around the path), each leg planned around what is too steep."""
    from mob.simulation.errors import SimulationError
    from mob.simulation.kinematics import RobotSpec, drive_waypoints
    from mob.simulation.terrain import ProceduralTerrain, TerrainParams

    pts = np.array([start, *waypoints], dtype=np.float64)
    try:
        if terrain is None:
            lo = pts.min(axis=0) - TERRAIN_MARGIN_M
            hi = pts.max(axis=0) + TERRAIN_MARGIN_M
            params = TerrainParams(seed=terrain_seed, resolution_m=2.0)
            r = params.resolution_m
            nx = max(math.ceil((hi[0] - lo[0]) / r) + 1, 2)
            ny = max(math.ceil((hi[1] - lo[1]) / r) + 1, 2)
            terrain = ProceduralTerrain(params).chunk(float(lo[0]), float(lo[1]), nx, ny)
        spec = RobotSpec.from_datasheet(ds, max_slope_deg=35.0)
        rep = drive_waypoints(terrain, spec, start, waypoints, dt=DRIVE_DT_S, track_dt_s=TRACK_DT_S)
        if rep.waypoints_reached == len(waypoints):
            return SimulatedDrive(
                rep.distance_m, rep.time_s, rep.energy_j, rep.final_position, True, rep.track
            )
        log.warning("DEM drive reached %d/%d waypoints", rep.waypoints_reached, len(waypoints))
    except SimulationError as exc:
        log.warning("DEM drive failed (%s); assuming straight segments", exc)
    dist = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    end = (float(pts[-1, 0]), float(pts[-1, 1]))
    return SimulatedDrive(dist, dist / ds.speed_m_s, dist * ds.energy_per_m, end, False, ())


def _play(
    drive: SimulatedDrive,
    start: tuple[float, float],
    t_stat: float,
    time_scale: float,
    on_progress: Callable[[str, tuple[float, float]], None] | None,
    stop: Callable[[], bool] | None,
) -> None:
    """Play the drive and the stationary part out in wall time (`time_scale` x faster),
    reporting where the robot is along its path."""
    total_wall = (drive.time_s + t_stat) / time_scale
    t0 = time.monotonic()
    while True:
        el = time.monotonic() - t0
        if el >= total_wall or (stop is not None and stop()):
            break
        t_sim = el * time_scale
        pos = drive.position_at(t_sim, start)
        if on_progress is not None:
            on_progress("driving" if t_sim < drive.time_s else "mapping", pos)
        time.sleep(min(0.25, max(0.0, total_wall - el)))


def drive_to(
    ds: Datasheet,
    start: tuple[float, float],
    goal: tuple[float, float],
    *,
    time_scale: float,
    terrain: Terrain | None = None,
    terrain_seed: int = 0,
    on_progress: Callable[[str, tuple[float, float]], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> SimulatedDrive:
    """Drive from `start` to `goal` (no task there), played out in wall time like a task's."""
    drive = simulate_drive(ds, start, [goal], terrain_seed, terrain)
    _play(drive, start, 0.0, time_scale, on_progress, stop)
    return drive


def execute_task(
    ds: Datasheet,
    frame: Frame,
    start: tuple[float, float],
    cell: str,
    kind: TaskKind,
    *,
    time_scale: float,
    terrain_seed: int = 0,
    terrain: Terrain | None = None,
    on_progress: Callable[[str, tuple[float, float]], None] | None = None,
    stop: Callable[[], bool] | None = None,
    spec: TaskSpec | None = None,
) -> DriveResult:
    """Drive and work in simulated time, played out at `time_scale` x real time; `spec`: the
    client's job spec (its hold time overrides the datasheet's, as it did in the price);
    `terrain`: the DEM to drive on (a mesh scenario's), default the procedural one."""
    wps = frame.task_waypoints(cell, kind)
    drive = simulate_drive(ds, start, wps, terrain_seed, terrain)
    t_drive = drive.time_s
    # the same stationary part (picture / processing time and power) the cost model priced
    p_stat, t_stat = stationary_profile(
        ds, Task(task_id="exec", kind=kind, cell=cell, spec=spec or TaskSpec())
    )
    _play(drive, start, t_stat, time_scale, on_progress, stop)
    return DriveResult(
        distance_m=drive.distance_m,
        time_s=t_drive,
        energy_j=drive.energy_j + t_stat * p_stat,
        stationary_s=t_stat,
        start=start,
        end=drive.end,
        simulated=drive.simulated,
        ended_at=round(time.time(), 3),
    )


def build_artifact(
    cell: str,
    kind: TaskKind,
    lander: tuple[float, float],
    terrain_seed: int,
    metres_per_pixel: float | None = None,
    *,
    job_app_id: int = 0,
    provider: str = "",
    survey_time: str = "",
    inputs: tuple[int, ...] = (),
) -> MapArtifact:
    """The deliverable of the task for the job `job_app_id`, surveyed by `provider` at
    `survey_time` (deterministic: a restart rebuilds the same bytes; another job of the same
    cell gets its own artefact); `inputs`: the NFTs it was made from (a sub-job's image)."""
    from mob.robot_client.maps.artifact import MapRequest, build_map

    art_kind = kind.value if kind.value in ("map", "image", "process", "relay") else "map"
    return build_map(
        MapRequest(
            cell=cell,
            kind=art_kind,  # type: ignore[arg-type]
            lander=lander,
            terrain_seed=terrain_seed,
            metres_per_pixel=metres_per_pixel,
            job_app_id=job_app_id,
            provider=provider,
            survey_time=survey_time,
            inputs=inputs,
        )
    )
