"""Scenarios of the allocation experiments: hexagon sets, task files, fleets and the site.

Both experiments live in a flat east-north frame around a lander (as `mob.goldberg.local_frame`
defines it). Tasks sit on flat hexagons of 4 m edge (thesis 4.5.2) laid out flat-top, so
neighbouring centres are sqrt(3) x edge apart; each hexagon also gets the H3 cell of the Moon
grid under its centre, so a task can be ordered on chain or looked up by cell.

- 4.5.2 (mapping): a fixed set T of 7 hexagons (one and its ring, the most compact set, which
  the thesis chose to favour the random baseline) and random subsets tau of T.
- 4.5.3 (heterogeneous): task files of five tasks (exploration, imaging with its processing
  part, processing) with uniform 20-60 s gaps, spread over three clients and over the
  hexagons within `task_rings` rings of the lander; the Table 4.7 robots spawn at fixed
  positions on a circle around the lander at their datasheet spawn times.
"""

from __future__ import annotations

import itertools
import logging
import math
from functools import lru_cache
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mob.engine.datasheet import Datasheet, get_datasheet, table_4_7
from mob.engine.task import Task, TaskKind
from mob.goldberg.coverage import hexagon_coverage
from mob.goldberg.local_frame import LocalTangentPlane
from mob.goldberg.moon_grid import MoonGrid
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.terrain import Terrain, TerrainParams, generate_terrain

log = logging.getLogger(__name__)

Point = tuple[float, float]
OrderKind = Literal["exploration", "imaging", "processing"]

HEX_EDGE_M = 4.0  # thesis 4.5.2: "Each hexagon has an edge length of 4 meters"
# Landing site of the local frame (near Shackleton's rim; any non-pentagon site works).
SITE_LAT, SITE_LON = -89.45, 222.69
SITE_SIZE_M = 160.0
MAX_SITE_SLOPE_DEG = 15.0


def hex_centres(rings: int, edge_m: float = HEX_EDGE_M, centre: Point = (0.0, 0.0)) -> list[Point]:
    """Centres of the flat-top hexagons within `rings` rings of `centre` (1 + 3r(r+1) cells)."""
    if rings < 0:
        raise AllocationConfigError(f"rings must be >= 0 (got {rings})")
    out: list[Point] = []
    for q in range(-rings, rings + 1):
        for r in range(max(-rings, -q - rings), min(rings, -q + rings) + 1):
            # Axial -> Cartesian for flat-top hexagons of edge a.
            x = edge_m * 1.5 * q
            y = edge_m * math.sqrt(3) * (r + q / 2)
            out.append((centre[0] + x, centre[1] + y))
    out.sort(key=lambda p: (round(math.hypot(p[0] - centre[0], p[1] - centre[1]), 6), p))
    return out


class Hexagon(BaseModel):
    """One task location: a flat hexagon, its H3 cell and its coverage waypoints."""

    model_config = ConfigDict(frozen=True)

    index: int
    centre: Point
    cell: str
    edge_m: float
    waypoints: tuple[Point, ...]  # six triangle centroids, counter-clockwise
    exec_distance_m: float  # open coverage path through the centroids (D_exec)

    def coverage_from(self, start: Point) -> list[Point]:
        """The centroids in visiting order, starting with the one closest to `start`."""
        wps = list(self.waypoints)
        k = min(range(len(wps)), key=lambda i: math.dist(wps[i], start))
        return wps[k:] + wps[:k]


class Site:
    """The local frame: lander at (0, 0), its Moon-grid cells, and a cached DEM."""

    def __init__(self, lat: float = SITE_LAT, lon: float = SITE_LON) -> None:
        self.frame = LocalTangentPlane(lat, lon)
        self.grid = MoonGrid()

    def cell_of(self, xy: Point) -> str:
        lat, lon, _ = self.frame.from_enu(xy[0], xy[1])[0]
        return self.grid.cell(float(lat), float(lon))

    def hexagon(self, index: int, centre: Point, edge_m: float = HEX_EDGE_M) -> Hexagon:
        plan = hexagon_coverage(edge_m, centre)
        return Hexagon(
            index=index,
            centre=centre,
            cell=self.cell_of(centre),
            edge_m=edge_m,
            waypoints=tuple(plan.waypoints),
            exec_distance_m=plan.path_length_m,
        )

    def hexagons(
        self, rings: int, edge_m: float = HEX_EDGE_M, centre: Point = (0.0, 0.0)
    ) -> list[Hexagon]:
        return [
            self.hexagon(i, c, edge_m) for i, c in enumerate(hex_centres(rings, edge_m, centre))
        ]


@lru_cache(maxsize=8)
def site_terrain(seed: int, size_m: float = SITE_SIZE_M) -> Terrain:
    """Gentle procedural DEM of the site (1 m/px; craters 20-80 m, slopes at most 15 deg).

    The thesis drove in Gazebo on a DEM; here the DEM changes surface distance and energy and
    the planner routes around anything steeper than a robot's slope limit.
    """
    params = TerrainParams(
        seed=seed, resolution_m=1.0, roughness_m=0.1, crater_d_min_m=20.0, crater_d_max_m=80.0
    )
    t = generate_terrain(size_m, params)
    # Some seeds put a fresh crater with walls steeper than the robots' 20 deg limit on the
    # site; flatten the relief until every point is reachable (the thesis's site was driven).
    for _ in range(20):
        if float(t.slope_deg.max()) <= MAX_SITE_SLOPE_DEG:
            break
        t = Terrain(t.heights * 0.8, t.resolution_m, t.x0, t.y0)
    return t


# --- 4.5.2 mapping ---------------------------------------------------------------------------
class MappingScenario(BaseModel):
    """Two robots of different owners and one random subset tau of the 7-hexagon set T."""

    model_config = ConfigDict(frozen=True)

    index: int
    subset: tuple[int, ...]  # indices into T, in the order the user selects them
    robot_starts: tuple[Point, Point]


MAPPING_T_CENTRE: Point = (0.0, 20.0)
MAPPING_STARTS: tuple[Point, Point] = ((-14.0, 4.0), (14.0, 4.0))


def mapping_subsets(
    n: int, rng: np.random.Generator, exhaustive: bool = False
) -> list[tuple[int, ...]]:
    """`n` random non-empty subsets of the 7 hexagons (sizes uniform 1..7), or all 127."""
    if exhaustive:
        return [s for k in range(1, 8) for s in itertools.combinations(range(7), k)]
    out = []
    for _ in range(n):
        k = int(rng.integers(1, 8))
        out.append(tuple(int(i) for i in rng.choice(7, size=k, replace=False)))
    return out


# --- 4.5.3 heterogeneous -----------------------------------------------------------------------
class Order(BaseModel):
    """One line of a task file: what a client orders, where and when."""

    model_config = ConfigDict(frozen=True)

    order_id: str
    kind: OrderKind
    client: str
    arrival_s: float = Field(ge=0)
    hexagon: Hexagon | None  # None for processing of data already gathered

    @property
    def xy(self) -> Point | None:
        return None if self.hexagon is None else self.hexagon.centre

    def task(self) -> Task:
        """The job request the market sees (imaging carries its processing part)."""
        cell = None if self.hexagon is None else self.hexagon.cell
        if self.kind == "exploration":
            return Task(task_id=self.order_id, kind=TaskKind.MAP, cell=cell, client=self.client)
        if self.kind == "processing":
            return Task(task_id=self.order_id, kind=TaskKind.PROCESS, client=self.client)
        part = Task(task_id=f"{self.order_id}/proc", kind=TaskKind.PROCESS, client=self.client)
        return Task(
            task_id=self.order_id, kind=TaskKind.IMAGE, cell=cell, client=self.client, parts=(part,)
        )


class KindWeights(BaseModel):
    """Probabilities of the three order kinds in a task file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    exploration: float = Field(default=0.4, ge=0)
    imaging: float = Field(default=0.4, ge=0)
    processing: float = Field(default=0.2, ge=0)

    @model_validator(mode="after")
    def _positive(self) -> KindWeights:
        if self.exploration + self.imaging + self.processing <= 0:
            raise ValueError("kind weights must not all be 0")
        return self

    def probabilities(self) -> tuple[list[OrderKind], list[float]]:
        kinds: list[OrderKind] = ["exploration", "imaging", "processing"]
        w = [self.exploration, self.imaging, self.processing]
        s = sum(w)
        return kinds, [x / s for x in w]


class TaskFile(BaseModel):
    """One 4.5.3 scenario: a random sequence of orders."""

    model_config = ConfigDict(frozen=True)

    index: int
    orders: tuple[Order, ...]


def make_task_file(
    index: int,
    rng: np.random.Generator,
    hexagons: list[Hexagon],
    n_tasks: int = 5,
    gap_s: tuple[float, float] = (20.0, 60.0),
    clients: int = 3,
    weights: KindWeights | None = None,
    first_s: tuple[float, float] = (0.0, 20.0),
) -> TaskFile:
    """Five orders with uniform 20-60 s gaps, each from one of three clients at random."""
    if n_tasks < 1 or clients < 1:
        raise AllocationConfigError(f"n_tasks and clients must be >= 1 (got {n_tasks}, {clients})")
    if not 0 <= gap_s[0] <= gap_s[1]:
        raise AllocationConfigError(f"gap_s must be 0 <= low <= high (got {gap_s})")
    kinds, probs = (weights or KindWeights()).probabilities()
    t = float(rng.uniform(*first_s))
    orders = []
    for k in range(n_tasks):
        if k:
            t += float(rng.uniform(*gap_s))
        kind: OrderKind = kinds[int(rng.choice(3, p=probs))]
        hexagon = None if kind == "processing" else hexagons[int(rng.integers(len(hexagons)))]
        orders.append(
            Order(
                order_id=f"s{index}-t{k}",
                kind=kind,
                client=f"client{int(rng.integers(clients))}",
                arrival_s=t,
                hexagon=hexagon,
            )
        )
    return TaskFile(index=index, orders=tuple(orders))


class FleetMember(BaseModel):
    """A robot of the heterogeneous fleet: datasheet, spawn time and spawn position."""

    model_config = ConfigDict(frozen=True)

    datasheet: Datasheet
    spawn_s: float
    start: Point

    @property
    def name(self) -> str:
        return self.datasheet.name


def table_4_7_fleet(n_robots: int = 9, radius_m: float = 14.0) -> list[FleetMember]:
    """The first `n_robots` of Table 4.7, spawning at their datasheet times on a circle."""
    sheets = table_4_7()
    if not 1 <= n_robots <= len(sheets):
        raise AllocationConfigError(f"n_robots must be 1..{len(sheets)} (got {n_robots})")
    out = []
    for i, ds in enumerate(sheets[:n_robots]):
        ang = 2 * math.pi * i / n_robots
        start = (round(radius_m * math.cos(ang), 3), round(radius_m * math.sin(ang), 3))
        out.append(FleetMember(datasheet=ds, spawn_s=ds.spawn_s, start=start))
    return out


def mapping_robots(datasheet: str = "j100_0002") -> list[Datasheet]:
    """Two identical robots of two owners (4.5.2 used two TurtleBot3 of different companies)."""
    base = get_datasheet(datasheet)
    return [
        base.model_copy(update={"name": f"spA_{datasheet}", "spawn_s": 0.0}),
        base.model_copy(update={"name": f"spB_{datasheet}", "spawn_s": 0.0}),
    ]
