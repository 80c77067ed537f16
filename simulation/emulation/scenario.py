"""A mesh-emulation scenario: who is on the Moon (and on Earth), where, and what the links are.

A scenario file (TOML or JSON) lists the hosts (the lander, the ground station, robots and
static relays) with their positions in the lander's ENU frame, the terrain the radio model
traces line of sight over, the 802.11s radio settings ns-3 uses, and the Earth-Moon link. It
is validated whole before anything is created; `resolve` then fixes every name and address a
run uses (namespaces, tap devices, IPs), so `mob mesh down` can undo exactly what `up` did.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import re
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from mob.simulation.errors import SimulationParameterError
from mob.simulation.terrain import TerrainParams
from mob.simulation.two_ray import Antenna, RadioParams

HostRole = Literal["lander", "ground", "robot", "relay"]
_NAME = re.compile(r"^[a-z][a-z0-9]{0,7}$")  # short: it goes into namespace and device names

MESH_SUBNET = "10.77.0"  # hosts on the Moon: 10.77.0.<index+1>/24
EARTH_SUBNET = "10.78.0"  # ground station 10.78.0.2, lander 10.78.0.1 (/30)
LANDER_EARTH_IP = f"{EARTH_SUBNET}.1"
GROUND_IP = f"{EARTH_SUBNET}.2"
MAX_HOSTS = 200  # 10.77.0.1 .. 10.77.0.200


class HostSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="short host name: a-z then a-z0-9, at most 8 characters")
    role: HostRole = "robot"
    x: float = Field(default=0.0, description="east of the lander, m")
    y: float = Field(default=0.0, description="north of the lander, m")
    antenna: Antenna = Field(default_factory=Antenna)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not _NAME.match(v):
            raise ValueError("must be a-z then a-z0-9, at most 8 characters")
        return v

    @field_validator("x", "y")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v


class Blackout(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    start_s: float = Field(ge=0, description="seconds after the link comes up")
    duration_s: float = Field(gt=0, le=86400)


def merge_intervals(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """(start, end) spans sorted, overlapping ones merged."""
    merged: list[tuple[float, float]] = []
    for s, e in sorted(spans):
        if merged and s <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], e))
        else:
            merged.append((s, e))
    return merged


class EarthLinkSpec(BaseModel):
    """The ground station <-> lander link (thesis 3.2.2: 2.5 s each way in the lab)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    delay_s: float = Field(default=2.5, ge=0, le=60, description="one-way delay, s")
    bandwidth_kbps: float = Field(
        default=2048.0, gt=0, le=1e6, description="cap per direction, kbit/s (our choice)"
    )
    queue_s: float = Field(
        default=4.0, gt=0, le=60, description="drop frames that would wait longer than this"
    )
    blackouts: list[Blackout] = Field(default_factory=list, description="scheduled outages")
    random_blackouts_per_hour: float = Field(default=0.0, ge=0, le=3600)
    random_blackout_mean_s: float = Field(default=20.0, gt=0, le=3600)

    def schedule(self, seed: int, horizon_s: float = 86400.0) -> list[tuple[float, float]]:
        """Every blackout (start, end) within the horizon: the scheduled ones and a seeded
        Poisson draw of random ones, merged where they overlap."""
        out = [(b.start_s, b.start_s + b.duration_s) for b in self.blackouts]
        if self.random_blackouts_per_hour > 0:
            rng = random.Random(seed)
            t = 0.0
            rate = self.random_blackouts_per_hour / 3600.0
            while True:
                t += rng.expovariate(rate)
                if t >= horizon_s:
                    break
                out.append((t, t + rng.expovariate(1.0 / self.random_blackout_mean_s)))
        return merge_intervals(out)


class TerrainSpec(BaseModel):
    """The DEM the radio model traces line of sight over (the same as the offline simulation)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["flat", "procedural", "dem"] = "procedural"
    size_m: float = Field(default=1000.0, gt=10, le=20000)
    params: TerrainParams = Field(default_factory=TerrainParams)
    path: Path | None = Field(default=None, description="DEM file (kind = dem)")
    ridges: list[Ridge] = Field(
        default_factory=list, description="walls added to the DEM (a crater rim, a ridge)"
    )

    @model_validator(mode="after")
    def _check(self) -> TerrainSpec:
        if self.kind == "dem" and self.path is None:
            raise ValueError("path is required when kind = dem")
        if self.path is not None and not self.path.is_file():
            raise ValueError(f"path: {self.path} is not a file")
        return self


class Ridge(BaseModel):
    """A straight ridge from (x0, y0) to (x1, y1), `height_m` above the surface."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x0: float
    y0: float
    x1: float
    y1: float
    height_m: float = Field(default=10.0, gt=0, le=500)
    width_m: float = Field(default=10.0, gt=0, le=500)


TerrainSpec.model_rebuild()


class WifiSpec(BaseModel):
    """ns-3's 802.11s radio: HWMP routing, one interface, a constant rate (REALMS2's Mikrotik
    radios ran HWMP). Rx power = tx power - path loss from our two-ray model."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    standard: Literal["80211a", "80211g"] = "80211a"
    data_mode: str = Field(default="OfdmRate24Mbps", pattern=r"^(Erp)?OfdmRate\d+(_5)?Mbps$")
    control_mode: str = Field(default="OfdmRate6Mbps", pattern=r"^(Erp)?OfdmRate\d+(_5)?Mbps$")
    nlos_loss_db: float = Field(
        default=300.0, ge=0, le=400, description="loss added when terrain blocks the ray"
    )
    update_hz: float = Field(default=5.0, ge=2, le=50, description="loss-matrix refresh rate")
    max_lag_s: float = Field(
        default=0.5, gt=0, le=60, description="fail when real time lags more than this"
    )
    pcap: bool = Field(default=True, description="write per-host pcaps (mob mesh stats)")
    peer_link_tolerance: int = Field(
        default=10,
        ge=1,
        le=255,
        description="lost beacons / failed frames before a peer link closes (ns-3: 2)",
    )


class MeshScenario(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(default="mesh", pattern=r"^[A-Za-z0-9_.-]{1,40}$")
    seed: int = Field(default=0, ge=0)
    hosts: list[HostSpec]
    terrain: TerrainSpec = Field(default_factory=TerrainSpec)
    radio: RadioParams = Field(default_factory=RadioParams)
    wifi: WifiSpec = Field(default_factory=WifiSpec)
    earth: EarthLinkSpec | None = Field(
        default_factory=EarthLinkSpec, description="None: no ground station link"
    )

    @model_validator(mode="after")
    def _check(self) -> MeshScenario:
        names = [h.name for h in self.hosts]
        if len(self.hosts) < 2:
            raise ValueError("hosts: a mesh needs at least two hosts")
        if len(self.hosts) > MAX_HOSTS:
            raise ValueError(f"hosts: at most {MAX_HOSTS}")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"hosts: duplicate name {dup[0]}")
        roles = [h.role for h in self.hosts]
        if roles.count("lander") > 1:
            raise ValueError("hosts: at most one lander")
        if roles.count("ground") > 1:
            raise ValueError("hosts: at most one ground station")
        if "ground" in roles and ("lander" not in roles or self.earth is None):
            raise ValueError("hosts: a ground station needs a lander and an earth link")
        wl = {h.antenna.wavelength_m for h in self.hosts if h.role != "ground"}
        if len(wl) > 1:
            raise ValueError("hosts: every antenna on the mesh must share one wavelength")
        return self

    @property
    def moon_hosts(self) -> list[HostSpec]:
        """Hosts with a radio on the mesh (everyone but the ground station)."""
        return [h for h in self.hosts if h.role != "ground"]

    def host(self, name: str) -> HostSpec:
        for h in self.hosts:
            if h.name == name:
                return h
        raise SimulationParameterError(f"host: no host named {name!r} in scenario {self.name}")


def load_scenario(path: Path) -> MeshScenario:
    """Parse a .toml or .json scenario file (pydantic errors name the field)."""
    if not path.is_file():
        raise SimulationParameterError(f"scenario: {path} is not a file")
    text = path.read_text()
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise SimulationParameterError(f"scenario: {path} does not parse: {exc}") from exc
    return MeshScenario.model_validate(data)


def line_scenario(
    spacing_m: float = 100.0, n: int = 3, earth: EarthLinkSpec | None = None, pcap: bool = True
) -> MeshScenario:
    """n hosts on a line, `spacing_m` apart on flat ground: each reaches only its neighbours
    (the default radio reaches ~144 m), so traffic from the first to the last takes n-1 hops."""
    hosts = [
        HostSpec(name=f"h{i}", role="lander" if i == 0 else "robot", x=spacing_m * i)
        for i in range(n)
    ]
    if earth is not None:
        hosts.append(HostSpec(name="ground", role="ground"))
    return MeshScenario(
        name=f"line{n}",
        hosts=hosts,
        terrain=TerrainSpec(kind="flat", size_m=max(1000.0, 2.5 * spacing_m * n)),
        wifi=WifiSpec(pcap=pcap),
        earth=earth,
    )


# -- the names and addresses of one run ------------------------------------------------------
class ResolvedHost(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    role: HostRole
    index: int  # ns-3 node index (-1: the ground station, which has no radio)
    netns: str
    mesh_tap: str | None  # in the root namespace until moved; `mesh0` inside the host
    mesh_ip: str | None
    earth_tap: str | None
    earth_ip: str | None


class ResolvedRun(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    run_id: str
    run_dir: Path
    scenario: MeshScenario
    hosts: list[ResolvedHost]

    def host(self, name: str) -> ResolvedHost:
        for h in self.hosts:
            if h.name == name:
                return h
        raise SimulationParameterError(f"host: no host named {name!r} in this mesh")

    @property
    def positions_socket(self) -> Path:
        return self.run_dir / "positions.sock"


def run_id_for(run_dir: Path) -> str:
    """Six hex digits from the run directory: distinct runs get distinct device names."""
    return hashlib.sha256(str(run_dir.resolve()).encode()).hexdigest()[:6]


def resolve(scenario: MeshScenario, run_dir: Path) -> ResolvedRun:
    rid = run_id_for(run_dir)
    out: list[ResolvedHost] = []
    index = 0
    for h in scenario.hosts:
        earth = scenario.earth is not None and h.role in ("lander", "ground")
        if h.role == "ground":
            out.append(
                ResolvedHost(
                    name=h.name,
                    role=h.role,
                    index=-1,
                    netns=f"mob-{rid}-{h.name}",
                    mesh_tap=None,
                    mesh_ip=None,
                    earth_tap=f"e{rid}g",
                    earth_ip=GROUND_IP,
                )
            )
            continue
        out.append(
            ResolvedHost(
                name=h.name,
                role=h.role,
                index=index,
                netns=f"mob-{rid}-{h.name}",
                mesh_tap=f"m{rid}{index:03d}",
                mesh_ip=f"{MESH_SUBNET}.{index + 1}",
                earth_tap=f"e{rid}l" if earth else None,
                earth_ip=LANDER_EARTH_IP if earth else None,
            )
        )
        index += 1
    return ResolvedRun(run_id=rid, run_dir=run_dir.resolve(), scenario=scenario, hosts=out)
