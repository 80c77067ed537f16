"""One simulated world: terrain, the fleet, the lander, the radio mesh and a message bus.

Node 0 is the lander L (static), node k >= 1 is robot k - 1 of the fleet. Every step moves the
fleet, recomputes the link table and who is reachable from L. Robots only learn about each
other through the mesh: `seen_pos[a, b]` is where node a last heard node b (fresh while they
share a connected component, frozen otherwise), and messages between robots are delivered only
when sender and receiver are connected at delivery time.
"""

from __future__ import annotations

import heapq
import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csgraph

from mob.simulation.kinematics import SMALL_FLEET, Fleet, RobotSpec
from mob.simulation.mesh import DENSE_LIMIT, SMALL_LIMIT, LinkTable, RadioMesh, widest_capacity
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams

if TYPE_CHECKING:
    from mob.simulation.world_kernel import WorldKernel

log = logging.getLogger(__name__)

LANDER = 0


@dataclass(order=True)
class _Envelope:
    deliver_t: float
    seq: int
    src: int = field(compare=False)
    dst: int = field(compare=False)
    payload: Any = field(compare=False)


class MessageBus:
    """Mesh messages with a delivery delay; dropped when the two ends are not connected."""

    def __init__(self) -> None:
        self._q: list[_Envelope] = []
        self._seq = 0
        self.sent = 0
        self.dropped = 0

    def send(self, t: float, src: int, dst: int, payload: Any, delay_s: float = 0.0) -> None:
        self._seq += 1
        self.sent += 1
        heapq.heappush(self._q, _Envelope(t + delay_s, self._seq, src, dst, payload))

    def next_due(self) -> float:
        """Delivery time of the next message (inf when none is queued)."""
        return self._q[0].deliver_t if self._q else math.inf

    def due(self, t: float, comp: NDArray[np.int64]) -> list[tuple[int, int, Any]]:
        out = []
        while self._q and self._q[0].deliver_t <= t + 1e-9:
            e = heapq.heappop(self._q)
            if e.src == e.dst or comp[e.src] == comp[e.dst]:
                out.append((e.src, e.dst, e.payload))
            else:
                self.dropped += 1
                log.debug(
                    "dropped %s from %d to %d (not connected)",
                    type(e.payload).__name__,
                    e.src,
                    e.dst,
                )
        return out


class World:
    """Fleet + lander + mesh, stepped at a fixed dt."""

    def __init__(
        self,
        terrain: Terrain,
        radio: RadioParams,
        specs: list[RobotSpec],
        positions: ArrayLike,
        dt: float = 0.1,
        lander_xy: tuple[float, float] = (0.0, 0.0),
        lander_antenna: Antenna | None = None,
    ) -> None:
        self.terrain = terrain
        self.radio = radio
        self.dt = dt
        self.t = 0.0
        self.fleet = Fleet(terrain, specs, positions)
        self.lander_xy = np.asarray(lander_xy, dtype=np.float64)
        self.antennas = [lander_antenna or Antenna()] + [s.antenna for s in specs]
        self.mesh = RadioMesh(terrain, radio, self.antennas)
        self.n = len(self.antennas)
        self.bus = MessageBus()
        self._pos = np.zeros((self.n, 2))
        self._pos[0] = self.lander_xy
        # Knowledge model (who last heard whom where) for experiment-sized fleets only; large
        # scaling runs skip it (n^2 memory) and treat every position as known. Positions of
        # nodes in the same component are live; `seen_pos` keeps the frozen ones.
        self.seen_pos = np.zeros((self.n, self.n, 2) if self.n <= DENSE_LIMIT else (1, 1, 2))
        self._prev_comp = np.zeros(self.n, dtype=np.int64)
        self._prev_pos = self._pos.copy()
        self.table: LinkTable
        self.reach: NDArray[np.bool_]
        self._comp_memo: dict[bytes, NDArray[np.int64]] = {}
        self.comp = np.full(self.n, -1, dtype=np.int64)  # no labels yet
        self._cap_cache: float | None = None
        self._hops_cache: NDArray[np.float64] | None = None
        self._kernel: WorldKernel | None = None
        self.seen_pos[:] = self.positions()[None, :, :] if self.n <= DENSE_LIMIT else 0.0
        self._prev_pos = self.positions().copy()
        self.update_radio()

    def seen(self, a: int, b: int) -> NDArray[np.float64]:
        """Where node a last heard node b: live while connected, frozen since they split."""
        if self.n > DENSE_LIMIT or self.comp[a] == self.comp[b]:
            return self.positions()[b]
        return self.seen_pos[a, b]

    def positions(self) -> NDArray[np.float64]:
        self._pos[1:] = self.fleet.pos
        return self._pos

    def node_pos(self, k: int) -> NDArray[np.float64]:
        return self.lander_xy.copy() if k == LANDER else self.fleet.pos[k - 1].copy()

    def node_goal(self, k: int) -> NDArray[np.float64]:
        return self.lander_xy.copy() if k == LANDER else self.fleet.goal_of(k - 1)

    def speed(self, k: int) -> float:
        return float("inf") if k == LANDER else float(self.fleet.max_speed[k - 1])

    def update_radio(self) -> None:
        pos = self.positions()
        self.table = self.mesh.links(pos)
        comp = self._components()
        if comp is not self.comp:
            self.reach = comp == comp[LANDER]
        self.comp = comp
        if (
            self.n <= DENSE_LIMIT
            and self.comp is not self._prev_comp
            and not np.array_equal(self.comp, self._prev_comp)
        ):
            # Topology changed: freeze what each node last heard of the nodes it just lost.
            prev_same = self._prev_comp[:, None] == self._prev_comp[None, :]
            now_same = self.comp[:, None] == self.comp[None, :]
            lost = prev_same & ~now_same
            np.copyto(self.seen_pos, self._prev_pos[None, :, :], where=lost[:, :, None])
            self._prev_comp = self.comp if self.n <= 16 else self.comp.copy()
        self._prev_pos = pos.copy()
        self._cap_cache = None
        self._hops_cache = None

    def _components(self) -> NDArray[np.int64]:
        if self.n > DENSE_LIMIT:
            _, labels = csgraph.connected_components(self.table.adjacency(), directed=False)
            return np.asarray(labels, dtype=np.int64)
        if self.n <= 16:
            # The labels are a pure function of which links are up, and that set changes only
            # a few times a run: remember the labels of every set seen (the same array object,
            # so `update_radio` can tell "unchanged" by identity).
            key = self.table.up.tobytes()
            hit = self._comp_memo.get(key)
            if hit is None:
                hit = self._comp_memo[key] = self._union_find()
            return hit

        # Transitive closure of (I + A) by repeated boolean squaring; a node's label is the
        # smallest node it can reach.
        a = np.eye(self.n, dtype=np.int64)
        up = self.table.up
        a[self.table.i[up], self.table.j[up]] = 1
        a[self.table.j[up], self.table.i[up]] = 1
        span = 1
        while span < self.n - 1:
            a = np.minimum(a @ a, 1)
            span *= 2
        return np.asarray(np.argmax(a > 0, axis=1), dtype=np.int64)

    def _union_find(self) -> NDArray[np.int64]:
        """Component label (smallest member) of every node, union-find in plain Python."""
        parent = list(range(self.n))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        up = self.table.up
        for a, b in zip(self.table.i[up].tolist(), self.table.j[up].tolist(), strict=True):
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
        return np.array([find(x) for x in range(self.n)], dtype=np.int64)

    def hops(self) -> NDArray[np.float64]:
        """Hop count of every node from L over the current mesh (inf if unreachable)."""
        if self._hops_cache is None:
            h = np.full(self.n, np.inf)
            h[LANDER] = 0
            frontier = [LANDER]
            up = self.table.up
            pairs = list(zip(self.table.i[up].tolist(), self.table.j[up].tolist(), strict=True))
            d = 0
            while frontier:
                d += 1
                nxt = []
                for a, b in pairs:
                    for u, v in ((a, b), (b, a)):
                        if u in frontier and h[v] == np.inf:
                            h[v] = d
                            nxt.append(v)
                frontier = nxt
            self._hops_cache = h
        return self._hops_cache

    def capacity_to(self, k: int) -> float:
        """Bottleneck capacity (bit/s) of the widest route L -> node k (0 if unreachable)."""
        if not self.reach[k]:
            return 0.0
        if k == 1 and self._cap_cache is not None:
            return self._cap_cache
        cap = widest_capacity(self.table, LANDER, k)
        if k == 1:
            self._cap_cache = cap
        return cap

    @property
    def kernel_eligible(self) -> bool:
        """Small enough for `world_kernel` (the plain-Python small paths it repeats)."""
        return self.n <= SMALL_LIMIT and self.fleet.n <= SMALL_FLEET

    def kernel(self, every: int = 10, n_log: int = 0) -> WorldKernel:
        """The compiled stepper of this world (`world_kernel`), attached until `step`."""
        from mob.simulation.world_kernel import WorldKernel

        if self._kernel is None:
            self._kernel = WorldKernel(self, every, n_log)
        return self._kernel

    def step(self) -> None:
        if self._kernel is not None:
            # Back to the Python step: it continues from the kernel's state.
            self._kernel.release()
            self._kernel = None
        self.fleet.step(self.dt)
        self.t += self.dt
        self.update_radio()
