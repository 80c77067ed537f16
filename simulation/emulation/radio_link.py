"""Per-pair path loss for ns-3 from the project's own radio model, so that the emulated mesh
and the offline simulation agree on which links exist.

`mob.simulation.mesh.RadioMesh` gives, for the hosts' current positions, the received power of
every pair (two-ray, eq. 6.1, with the weaker transmitter of the pair) and whether the terrain
blocks the ray. The loss handed to ns-3's `MatrixPropagationLossModel` is
`P_t,min(dBm) - P_r(dBm)` (antenna gains included, so ns-3's gains stay 0 dB), plus
`nlos_loss_db` where the DEM blocks line of sight. ns-3's receiver sensitivity is set to the
model's threshold, so a pair is in range in ns-3 exactly when the offline model says it is up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mob.simulation.mesh import LinkTable, RadioMesh
from mob.simulation.shannon import w_to_dbm
from mob.simulation.terrain import Terrain, generate_terrain, load_dem

from .scenario import MeshScenario, TerrainSpec


def build_terrain(spec: TerrainSpec) -> Terrain:
    """The scenario's DEM with its ridges raised (a ridge is a wall of `height_m` along a
    segment, `width_m` wide): the obstacle that cuts a robot off in the demo."""
    if spec.kind == "flat":
        t = Terrain.flat(spec.size_m, spec.params.resolution_m)
    elif spec.kind == "procedural":
        t = generate_terrain(spec.size_m, spec.params)
    else:
        assert spec.path is not None  # checked by TerrainSpec
        t = load_dem(spec.path)
    if not spec.ridges:
        return t
    h = t.heights.copy()
    ny, nx = h.shape
    ys, xs = np.mgrid[0:ny, 0:nx]
    px = t.x0 + xs * t.resolution_m
    py = t.y0 + ys * t.resolution_m
    for r in spec.ridges:
        ax, ay, bx, by = r.x0, r.y0, r.x1, r.y1
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        u = np.clip(((px - ax) * dx + (py - ay) * dy) / ll, 0.0, 1.0) if ll > 0 else 0.0
        d = np.hypot(px - (ax + u * dx), py - (ay + u * dy))
        h = h + np.where(d <= r.width_m / 2.0, r.height_m, 0.0)
    return Terrain(h, t.resolution_m, t.x0, t.y0)


@dataclass(frozen=True)
class PairLoss:
    a: int  # ns-3 node indices, a < b
    b: int
    loss_db: float
    rx_dbm: float  # the model's received power (line of sight or not)
    los: bool
    up: bool  # the offline model's verdict


class LinkModel:
    """Positions in, per-pair loss out, for the hosts with a radio (scenario order)."""

    def __init__(self, scenario: MeshScenario, terrain: Terrain | None = None) -> None:
        self.scenario = scenario
        self.hosts = scenario.moon_hosts
        self.terrain = terrain if terrain is not None else build_terrain(scenario.terrain)
        self.mesh = RadioMesh(self.terrain, scenario.radio, [h.antenna for h in self.hosts])
        self.nlos_loss_db = scenario.wifi.nlos_loss_db
        self.tx_dbm = [float(w_to_dbm(h.antenna.transmit_power_w)) for h in self.hosts]

    def clamp(self, xy: tuple[float, float]) -> tuple[float, float]:
        """Keep a position on the DEM (line of sight is only defined there)."""
        x0, y0, x1, y1 = self.terrain.bounds
        return (min(max(xy[0], x0), x1), min(max(xy[1], y0), y1))

    def table(self, positions: list[tuple[float, float]]) -> LinkTable:
        return self.mesh.links(np.asarray([self.clamp(p) for p in positions]))

    def losses(self, positions: list[tuple[float, float]]) -> list[PairLoss]:
        t = self.table(positions)
        out = []
        for k in range(len(t.i)):
            a, b = int(t.i[k]), int(t.j[k])
            p = float(t.power_w[k])
            rx = float(w_to_dbm(p)) if p > 0 else -math.inf
            pt = min(self.tx_dbm[a], self.tx_dbm[b])
            loss = pt - rx if math.isfinite(rx) else self.nlos_loss_db
            los = bool(t.los[k])
            if not los:
                loss += self.nlos_loss_db
            out.append(PairLoss(a, b, min(loss, 500.0), rx, los, bool(t.up[k])))
        return out
