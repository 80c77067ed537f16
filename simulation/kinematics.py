"""Robot kinematics: waypoint following at maximum speed, odometry and energy accounting.

A robot drives its planned path at its datasheet speed (capped per robot, e.g. by the slowest
robot of a BackPropagation link path) with a fixed time step. Odometry counts horizontal metres;
energy is E_d (J per metre, the datasheets' W/m) times the surface distance, so climbing a crater
wall costs more than crossing flat ground. `Fleet` steps every robot at once with numpy;
`drive_waypoints` is the one-robot API the allocation experiment and the robot daemons use.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from mob.simulation.errors import SimulationParameterError
from mob.simulation.planner import Planner, path_length
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna

log = logging.getLogger(__name__)

SMALL_FLEET = 8  # up to this many robots `Fleet.step` runs in plain Python


class DatasheetLike(Protocol):
    """The fields of `mob.engine.datasheet.Datasheet` the simulation needs."""

    name: str
    speed_m_s: float
    energy_per_m: float
    antenna: Any


class RobotSpec(BaseModel):
    """A simulated robot: speed, slope limit, energy per metre and antenna."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    speed_m_s: float = Field(gt=0, description="maximum speed, m/s")
    energy_per_m: float = Field(default=1.0, ge=0, description="E_d, J per metre driven")
    max_slope_deg: float = Field(default=20.0, gt=0, lt=90, description="slope limit, deg")
    antenna: Antenna = Field(default_factory=Antenna)

    @classmethod
    def from_datasheet(cls, ds: DatasheetLike, max_slope_deg: float = 20.0) -> RobotSpec:
        ant = ds.antenna
        antenna = Antenna.model_validate(ant.model_dump() if ant is not None else {})
        return cls(
            name=ds.name,
            speed_m_s=ds.speed_m_s,
            energy_per_m=ds.energy_per_m,
            max_slope_deg=max_slope_deg,
            antenna=antenna,
        )


class DriveReport(BaseModel):
    """What driving a list of waypoints cost."""

    model_config = ConfigDict(frozen=True)

    distance_m: float = Field(description="horizontal odometry, m")
    surface_distance_m: float = Field(description="distance along the terrain surface, m")
    time_s: float
    energy_j: float
    waypoints_reached: int
    final_position: tuple[float, float]
    #: (t s, x m, y m) every `track_dt_s` of the drive and at its end (empty unless asked):
    #: where the robot is at each moment when its path bends around an obstacle
    track: tuple[tuple[float, float, float], ...] = ()


class Fleet:
    """Positions and motion state of N robots, stepped together."""

    def __init__(self, terrain: Terrain, specs: list[RobotSpec], positions: ArrayLike) -> None:
        p = np.array(positions, dtype=np.float64).reshape(-1, 2)
        if len(p) != len(specs):
            raise SimulationParameterError(
                f"positions has {len(p)} rows but {len(specs)} robot specs were given"
            )
        self.terrain = terrain
        self.specs = list(specs)
        self.n = len(specs)
        self.pos = p
        self.max_speed = np.array([s.speed_m_s for s in specs], dtype=np.float64)
        self.speed_cap = np.full(self.n, np.inf)
        self.energy_per_m = np.array([s.energy_per_m for s in specs], dtype=np.float64)
        self.odometer = np.zeros(self.n)
        self.surface_odometer = np.zeros(self.n)
        self.energy = np.zeros(self.n)
        self.target = p.copy()
        self.moving = np.zeros(self.n, dtype=bool)
        self._paths: list[list[NDArray[np.float64]]] = [[] for _ in range(self.n)]
        # Bumped whenever a path is set, cleared or consumed here (the world kernel keeps
        # its own copy of the paths and re-reads them only when this changes).
        self.path_gen = 0
        self._z = terrain.height_at(p)
        self._z_exact = False  # `_step_small` has not yet re-read heights point by point
        self._planners: dict[float, Planner] = {}

    def planner(self, i: int) -> Planner:
        lim = self.specs[i].max_slope_deg
        if lim not in self._planners:
            self._planners[lim] = Planner(self.terrain, lim)
        return self._planners[lim]

    def set_path(self, i: int, path: ArrayLike) -> None:
        """Follow `path` (K, 2); its first row may be the current position."""
        pts = list(np.array(path, dtype=np.float64))
        self.path_gen += 1
        px, py = self.pos[i].tolist()
        while pts:
            qx, qy = pts[0].tolist()
            if float(np.hypot(qx - px, qy - py)) >= 1e-9:
                break
            pts.pop(0)
        self._paths[i] = pts
        if pts:
            self.target[i] = pts.pop(0)
            self.moving[i] = True
        else:
            self.moving[i] = False

    def set_goal(self, i: int, goal: ArrayLike) -> NDArray[np.float64]:
        """Plan from the current position to `goal` and follow it; returns the path."""
        path = self.planner(i).plan(self.pos[i], goal)
        self.set_path(i, path)
        return path

    def stop(self, i: int) -> None:
        self.path_gen += 1
        self._paths[i] = []
        self.moving[i] = False
        self.target[i] = self.pos[i]

    def goal_of(self, i: int) -> NDArray[np.float64]:
        """Final point of the current path (the current position when idle)."""
        if not self.moving[i]:
            return self.pos[i].copy()
        return self._paths[i][-1].copy() if self._paths[i] else self.target[i].copy()

    def step(self, dt: float) -> None:
        """Advance every moving robot by one time step (vectorised)."""
        if not self.moving.any():
            return
        self.path_gen += 1
        if self.n <= SMALL_FLEET:
            self._step_small(dt)
            return
        speed = np.minimum(self.max_speed, self.speed_cap)
        budget = np.where(self.moving, speed * dt, 0.0)
        travelled = None
        # Robots may pass several short path vertices within one step: spend the budget.
        for _ in range(8):
            delta = self.target - self.pos
            dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
            arrived = self.moving & (dist <= budget + 1e-12)
            if not arrived.any():
                # Common case: nobody reaches a vertex this step; each moves its full budget.
                with np.errstate(invalid="ignore", divide="ignore"):
                    frac = np.where(dist > 0, budget / dist, 0.0)
                self.pos += delta * frac[:, None]
                travelled = budget if travelled is None else travelled + budget
                break
            move = np.minimum(dist, budget)
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where(dist > 0, move / dist, 0.0)
            self.pos += delta * frac[:, None]
            travelled = move if travelled is None else travelled + move
            budget = budget - move
            for i in np.flatnonzero(arrived):
                self.pos[i] = self.target[i]
                if self._paths[i]:
                    self.target[i] = self._paths[i].pop(0)
                else:
                    self.moving[i] = False
                    budget[i] = 0.0
            if not (budget > 1e-12).any():
                break
        step_xy = travelled if travelled is not None else np.zeros(self.n)
        z = self.terrain.height_at(self.pos)
        dz = z - self._z
        step_surface = np.sqrt(step_xy * step_xy + dz * dz)
        self._z = z
        self.odometer += step_xy
        self.surface_odometer += step_surface
        self.energy += self.energy_per_m * step_surface

    def _step_small(self, dt: float) -> None:
        """`step` for a few robots in plain Python (numpy's per-call overhead dominates).

        Only the rows of robots that moved are written back (usually R_o alone), and heights
        are looked up for those only: a robot that did not move keeps its height and adds
        nothing to its odometers, exactly as the full update would."""
        moving = self.moving.tolist()
        vmax = self.max_speed.tolist()
        cap = self.speed_cap.tolist()
        pos, tgt, paths = self.pos, self.target, self._paths
        z_old = self._z
        moved: list[tuple[int, float, float, float]] = []  # (robot, x, y, horizontal m)
        for i in range(self.n):
            if not moving[i]:
                continue
            budget = (vmax[i] if vmax[i] < cap[i] else cap[i]) * dt
            x, y = pos[i].tolist()
            tx, ty = tgt[i].tolist()
            travelled = 0.0
            for _ in range(8):
                dx, dy = tx - x, ty - y
                dist = math.sqrt(dx * dx + dy * dy)
                if dist > budget + 1e-12:
                    if dist > 0:
                        f = budget / dist
                        x += dx * f
                        y += dy * f
                    travelled += budget
                    break
                # Reach the vertex, then spend what is left on the next one.
                x, y = tx, ty
                travelled += dist
                budget -= dist
                if paths[i]:
                    tx, ty = paths[i].pop(0).tolist()
                else:
                    self.moving[i] = False
                    break
                if budget <= 1e-12:
                    break
            pos[i, 0] = x
            pos[i, 1] = y
            tgt[i, 0] = tx
            tgt[i, 1] = ty
            moved.append((i, x, y, travelled))
        if not self._z_exact:
            # The first step re-reads every robot's height with `height_at_points` (the start
            # heights came from `height_at`, which may differ in the last bit): idle robots too.
            done = {m[0] for m in moved}
            p = pos.tolist()
            moved += [(i, p[i][0], p[i][1], 0.0) for i in range(self.n) if i not in done]
            moved.sort()
            self._z_exact = True
        if not moved:
            return
        z = self.terrain.height_at_points([m[1] for m in moved], [m[2] for m in moved])
        e_per_m = self.energy_per_m
        for (i, _x, _y, t), zi in zip(moved, z, strict=True):
            dz = zi - float(z_old[i])
            surf = math.sqrt(t * t + dz * dz)
            z_old[i] = zi
            if t or surf:
                self.odometer[i] += t
                self.surface_odometer[i] += surf
                self.energy[i] += e_per_m[i] * surf


def drive_waypoints(
    terrain: Terrain,
    spec: RobotSpec,
    start: ArrayLike,
    waypoints: ArrayLike,
    dt: float = 0.1,
    time_limit_s: float = math.inf,
    track_dt_s: float | None = None,
) -> DriveReport:
    """Drive `waypoints` in order from `start` at the robot's speed; report the cost.

    Each leg is planned on the DEM (straight when clear, minimum-cost otherwise); the drive is
    stepped at `dt` so odometry and energy are those the robot would log. With `track_dt_s`
    the report also lists the position every `track_dt_s` simulated seconds.
    """
    if dt <= 0:
        raise SimulationParameterError(f"dt must be > 0, got {dt}")
    if track_dt_s is not None and not track_dt_s > 0:
        raise SimulationParameterError(f"track_dt_s must be > 0, got {track_dt_s}")
    wps = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    fleet = Fleet(terrain, [spec], np.asarray(start, dtype=np.float64).reshape(1, 2))
    t = 0.0
    reached = 0
    track: list[tuple[float, float, float]] = []
    next_sample = 0.0

    def sample() -> None:
        track.append((round(t, 3), float(fleet.pos[0, 0]), float(fleet.pos[0, 1])))

    for wp in wps:
        fleet.set_goal(0, wp)
        while fleet.moving[0] and t < time_limit_s:
            if track_dt_s is not None and t >= next_sample:
                sample()
                next_sample += track_dt_s
            fleet.step(dt)
            t += dt
        if fleet.moving[0]:
            break
        reached += 1
    if track_dt_s is not None:
        sample()
    return DriveReport(
        distance_m=float(fleet.odometer[0]),
        surface_distance_m=float(fleet.surface_odometer[0]),
        time_s=t,
        energy_j=float(fleet.energy[0]),
        waypoints_reached=reached,
        final_position=(float(fleet.pos[0, 0]), float(fleet.pos[0, 1])),
        track=tuple(track),
    )


def estimate_drive(
    terrain: Terrain, spec: RobotSpec, start: ArrayLike, waypoints: ArrayLike
) -> DriveReport:
    """Planned (not stepped) cost of the same drive: path length / speed, for quick pricing."""
    planner = Planner(terrain, spec.max_slope_deg)
    pos = np.asarray(start, dtype=np.float64)
    dist = 0.0
    surf = 0.0
    wps = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    for wp in wps:
        path = planner.plan(pos, wp)
        dist += path_length(path)
        # Surface length from a dense resampling of the path.
        seg = np.diff(path, axis=0)
        for a, d in zip(path[:-1], seg, strict=True):
            n = max(int(np.ceil(np.hypot(*d) / (terrain.resolution_m / 2))), 1)
            pts = a + d * np.linspace(0, 1, n + 1)[:, None]
            z = terrain.height_at(pts)
            surf += float(np.hypot(np.hypot(*np.diff(pts, axis=0).T), np.diff(z)).sum())
        pos = wp
    return DriveReport(
        distance_m=dist,
        surface_distance_m=surf,
        time_s=dist / spec.speed_m_s,
        energy_j=surf * spec.energy_per_m,
        waypoints_reached=len(wps),
        final_position=(float(pos[0]), float(pos[1])),
    )


class LocalFrameLike(Protocol):
    """`mob.goldberg.local_frame.LocalTangentPlane`: selenographic degrees -> east/north/up metres."""

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, h: ArrayLike = 0.0) -> NDArray[np.float64]: ...


def drive_latlon(
    terrain: Terrain,
    spec: RobotSpec,
    frame: LocalFrameLike,
    start_latlon: tuple[float, float],
    waypoints_latlon: ArrayLike,
    dt: float = 0.1,
    time_limit_s: float = math.inf,
) -> DriveReport:
    """`drive_waypoints` with (lat, lon) degrees, mapped onto the terrain by the ENU frame whose
    origin is the terrain's (0, 0) (e.g. a Goldberg cell centre or the lander)."""
    wp = np.asarray(waypoints_latlon, dtype=np.float64).reshape(-1, 2)
    pts = np.vstack([np.asarray(start_latlon, dtype=np.float64).reshape(1, 2), wp])
    en = frame.to_enu(pts[:, 0], pts[:, 1])[:, :2]
    return drive_waypoints(terrain, spec, en[0], en[1:], dt=dt, time_limit_s=time_limit_s)
