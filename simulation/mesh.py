"""The radio mesh: a link table per step, the mesh graph, routes, bottleneck capacity, reach.

A link i-j is up when the received power (two-ray, eq. 6.1) in the weaker direction is at least
the sensitivity threshold and the antennas see each other over the DEM. Its capacity is the
Shannon rate (eq. 6.2-6.3) times the theoretical-to-real factor. A multi-hop route's capacity is
its bottleneck (weakest hop); the widest route between two nodes runs along the maximum spanning
tree of the capacity graph (a classic property of bottleneck paths), which scales to 1000 nodes.
Node 0 is, by convention of the experiments, the lander.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections import deque
from dataclasses import dataclass
from functools import cached_property

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from mob.simulation import two_ray
from mob.simulation.errors import SimulationParameterError
from mob.simulation.line_of_sight import line_of_sight
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams

log = logging.getLogger(__name__)

DENSE_LIMIT = 48  # below this many nodes all pairs are checked; above, a k-d tree prunes
SMALL_LIMIT = 8  # up to this many nodes the link table is computed in plain Python


@dataclass(frozen=True)
class LinkTable:
    """Every candidate pair of one step (i < j) with its radio state."""

    n: int
    i: NDArray[np.intp]
    j: NDArray[np.intp]
    distance_m: NDArray[np.float64]
    power_w: NDArray[np.float64]
    los: NDArray[np.bool_]
    up: NDArray[np.bool_]
    rate_scale: float  # theoretical-to-real factor x B
    noise_w: float

    @cached_property
    def capacity_bps(self) -> NDArray[np.float64]:
        """Eq. 6.2-6.3 per pair (0 where down), computed on first use only."""
        return np.where(self.up, self.rate_scale * np.log2(1.0 + self.power_w / self.noise_w), 0.0)

    def capacity_matrix(self) -> NDArray[np.float64]:
        """Dense (n, n) capacity, 0 where there is no link (small meshes)."""
        m = np.zeros((self.n, self.n))
        m[self.i, self.j] = self.capacity_bps
        m[self.j, self.i] = self.capacity_bps
        return m

    def adjacency(self) -> sparse.csr_matrix:
        k = self.up
        data = self.capacity_bps[k]
        a = sparse.coo_matrix((data, (self.i[k], self.j[k])), shape=(self.n, self.n))
        return (a + a.T).tocsr()

    def graph(self) -> nx.Graph:
        """The mesh as a networkx graph with distance, power and capacity on the edges."""
        g = nx.Graph()
        g.add_nodes_from(range(self.n))
        for a, b, d, p, c in zip(
            self.i[self.up],
            self.j[self.up],
            self.distance_m[self.up],
            self.power_w[self.up],
            self.capacity_bps[self.up],
            strict=True,
        ):
            g.add_edge(int(a), int(b), distance_m=float(d), power_w=float(p), capacity_bps=float(c))
        return g


class RadioMesh:
    """Computes the link table of a set of antennas on a terrain, step after step."""

    def __init__(self, terrain: Terrain, radio: RadioParams, antennas: list[Antenna]) -> None:
        if len(antennas) < 1:
            raise SimulationParameterError("antennas must not be empty")
        wl = {a.wavelength_m for a in antennas}
        if len(wl) != 1:
            raise SimulationParameterError(f"all antennas must share one wavelength, got {wl}")
        self.terrain = terrain
        self.radio = radio
        self.antennas = list(antennas)
        self.n = len(antennas)
        self.wavelength = wl.pop()
        self.p_t = np.array([a.transmit_power_w for a in antennas])
        self.gain = np.array([a.gain for a in antennas])
        self.height = np.array([a.height_m for a in antennas])
        self.threshold_w = radio.threshold_w
        self.max_range_m = max(
            two_ray.link_range_m(radio, a, b) for a in set(antennas) for b in set(antennas)
        )
        iu, ju = np.triu_indices(self.n, k=1)
        self._iu = iu.astype(np.intp)
        self._ju = ju.astype(np.intp)
        # LOS cache for dense meshes: a pair is re-traced only when one of its ends enters a new
        # `los_tolerance_m` cell (robots move ~0.1-0.2 m per step, so most steps reuse it).
        self.los_tolerance_m = 1.0
        npairs = len(iu)
        self._node_cells = np.full((self.n, 2), np.nan)
        self._los_valid = np.zeros(npairs, dtype=bool)
        self._los_val = np.zeros(npairs, dtype=bool)
        # Per-pair constants of eq. 6.1 for the dense fast path.
        self._base = np.minimum(self.p_t[iu], self.p_t[ju]) * self.gain[iu] * self.gain[ju]
        self._hh2 = (self.height[iu] * self.height[ju]) ** 2
        self._dc = 4.0 * np.pi * self.height[iu] * self.height[ju] / self.wavelength
        self._friis = (self.wavelength / (4.0 * np.pi)) ** 2
        # Plain-Python copies for `_links_small`.
        self._pairs_l = list(zip(iu.tolist(), ju.tolist(), strict=True))
        self._base_l = self._base.tolist()
        self._hh2_l = self._hh2.tolist()
        self._dc_l = self._dc.tolist()
        self._cells_l: list[tuple[int, int]] = [(-(2**62), 0)] * self.n
        self._valid_l = [False] * npairs
        self._val_l = [False] * npairs
        self._pair_consts = [
            (a, b, self._base_l[k], self._hh2_l[k], self._dc_l[k])
            for k, (a, b) in enumerate(self._pairs_l)
        ]
        self._last_p: list[list[float]] = []
        # Radio constants of every table (pydantic properties cost a few us per read).
        self._rate_scale = radio.theoretical_to_real * radio.bandwidth_hz
        self._noise_w = radio.noise_w
        self._d_l = [0.0] * npairs
        self._pw_l = [0.0] * npairs
        self._strong_l = [False] * npairs
        self._last_table: LinkTable | None = None
        self._one_consts: dict[tuple[int, int, bool], tuple[float, float, float, float, float]] = {}

    def _pairs(self, pos: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        if self.n <= DENSE_LIMIT:
            return self._iu, self._ju
        pairs = cKDTree(pos).query_pairs(self.max_range_m, output_type="ndarray")
        if len(pairs) == 0:
            e = np.zeros(0, dtype=np.intp)
            return e, e
        return pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)

    def links(self, positions: ArrayLike) -> LinkTable:
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (self.n, 2):
            raise SimulationParameterError(
                f"positions must have shape ({self.n}, 2), got {pos.shape}"
            )
        if self.n <= SMALL_LIMIT:
            return self._links_small(pos)
        i, j = self._pairs(pos)
        diff = pos[j] - pos[i]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        if self.n <= DENSE_LIMIT:
            # Same formula as two_ray.received_power_w with the pair constants precomputed.
            ds = np.maximum(d, 1e-2)
            d2 = ds * ds
            power = np.where(
                ds >= self._dc, self._base * self._hh2 / (d2 * d2), self._base * self._friis / d2
            )
        else:
            g2 = self.gain[i] * self.gain[j]
            # A link needs both directions: keep the weaker transmit power of the pair.
            pt = np.minimum(self.p_t[i], self.p_t[j])
            power = two_ray.received_power_w(
                d, pt, g2, 1.0, self.height[i], self.height[j], self.wavelength
            )
        strong = power >= self.threshold_w
        los = self._los(pos, i, j, strong)
        up = strong & los
        r = self.radio
        return LinkTable(
            self.n, i, j, d, power, los, up, r.theoretical_to_real * r.bandwidth_hz, r.noise_w
        )

    def _links_small(self, pos: NDArray[np.float64]) -> LinkTable:
        """Same table as the vectorised path, in plain Python: for a handful of nodes the
        per-call overhead of numpy (~1 us x ~60 calls) costs more than the arithmetic."""
        p = pos.tolist()
        if p == self._last_p and self._last_table is not None:
            # Nobody moved: the table is a pure function of the positions (and of the LOS
            # cache, whose entries for these cells are all valid already).
            return self._last_table
        q = self.los_tolerance_m
        floor = math.floor
        cells = [(floor(x / q), floor(y / q)) for x, y in p]
        valid = self._valid_l
        if cells != self._cells_l:
            moved = [c != o for c, o in zip(cells, self._cells_l, strict=True)]
            for k, (a, b) in enumerate(self._pairs_l):
                if moved[a] or moved[b]:
                    valid[k] = False
            self._cells_l = cells
        thr = self.threshold_w
        friis = self._friis
        sqrt = math.sqrt
        last = self._last_p
        # A pair whose two ends did not move keeps its distance and power (usually only R_o
        # moves: 4 of the 10 pairs of the experiment's mesh change).
        same = [len(last) == len(p) and q == o for q, o in zip(p, last or p, strict=True)]
        d_l, pw_l, strong_l = list(self._d_l), list(self._pw_l), list(self._strong_l)
        redo: list[int] = []
        for k, (a, b, base, hh2, dc) in enumerate(self._pair_consts):
            if same[a] and same[b]:
                if strong_l[k] and not valid[k]:
                    redo.append(k)
                continue
            pa, pb = p[a], p[b]
            dx = pb[0] - pa[0]
            dy = pb[1] - pa[1]
            d = sqrt(dx * dx + dy * dy)
            ds = d if d > 1e-2 else 1e-2
            d2 = ds * ds
            pw = base * (hh2 / (d2 * d2) if ds >= dc else friis / d2)
            st = pw >= thr
            d_l[k] = d
            pw_l[k] = pw
            strong_l[k] = st
            if st and not valid[k]:
                redo.append(k)
        self._d_l, self._pw_l, self._strong_l = d_l, pw_l, strong_l
        if redo:
            ka = np.array([self._pairs_l[k][0] for k in redo])
            kb = np.array([self._pairs_l[k][1] for k in redo])
            c = np.asarray(cells, dtype=np.float64)
            res = line_of_sight(
                self.terrain,
                (c[ka] + 0.5) * q,
                (c[kb] + 0.5) * q,
                self.height[ka],
                self.height[kb],
            ).tolist()
            for k, v in zip(redo, res, strict=True):
                self._val_l[k] = v
                valid[k] = True
        los_l = [v and st for v, st in zip(self._val_l, strong_l, strict=True)]
        los = np.array(los_l, dtype=bool)
        table = LinkTable(
            self.n,
            self._iu,
            self._ju,
            np.array(d_l),
            np.array(pw_l),
            los,
            los,
            self._rate_scale,
            self._noise_w,
        )
        self._last_p, self._last_table = p, table
        return table

    def _los(
        self,
        pos: NDArray[np.float64],
        i: NDArray[np.intp],
        j: NDArray[np.intp],
        strong: NDArray[np.bool_],
    ) -> NDArray[np.bool_]:
        if self.n > DENSE_LIMIT:
            los = np.zeros(len(i), dtype=bool)
            if strong.any():
                k = np.flatnonzero(strong)
                los[k] = line_of_sight(
                    self.terrain, pos[i[k]], pos[j[k]], self.height[i[k]], self.height[j[k]]
                )
            return los
        # Snap both ends to a grid of `los_tolerance_m`: LOS becomes a pure function of the
        # two cells (no history), so a robot returning to a cell gets the same answer.
        q = self.los_tolerance_m
        cells = np.floor(pos / q)
        moved = np.any(cells != self._node_cells, axis=1)
        if moved.any():
            self._node_cells = cells
            self._los_valid &= ~(moved[i] | moved[j])
        redo = strong & ~self._los_valid
        if redo.any():
            k = np.flatnonzero(redo)
            self._los_val[k] = line_of_sight(
                self.terrain,
                (cells[i[k]] + 0.5) * q,
                (cells[j[k]] + 0.5) * q,
                self.height[i[k]],
                self.height[j[k]],
            )
            self._los_valid[k] = True
        return self._los_val & strong

    def link_ok(
        self, a: ArrayLike, b: ArrayLike, ia: int, ib: int, *, need_rate: bool
    ) -> NDArray[np.bool_]:
        """Would antennas ia at points a and ib at points b be linked (and fast enough)?"""
        pa = np.atleast_2d(np.asarray(a, dtype=np.float64))
        pb = np.atleast_2d(np.asarray(b, dtype=np.float64))
        if len(pa) == 1 and len(pb) == 1 and self.n <= DENSE_LIMIT:
            ax, ay = pa[0].tolist()
            bx, by = pb[0].tolist()
            return np.array([self._link_ok_one(ax, ay, bx, by, ia, ib, need_rate)])
        n = max(len(pa), len(pb))
        pa = np.broadcast_to(pa, (n, 2))
        pb = np.broadcast_to(pb, (n, 2))
        d = np.hypot(*(pb - pa).T)
        pt = min(self.p_t[ia], self.p_t[ib])
        power = two_ray.received_power_w(
            d,
            pt,
            self.gain[ia] * self.gain[ib],
            1.0,
            self.height[ia],
            self.height[ib],
            self.wavelength,
        )
        need = self.radio.rate_power_w if need_rate else self.threshold_w
        ok = power >= min(need, float("inf"))
        if need_rate:
            ok &= power >= self.threshold_w
        if ok.any():
            k = np.flatnonzero(ok)
            qa, qb = pa[k], pb[k]
            if self.n <= DENSE_LIMIT:
                # Same snapping as `links`, so predictions agree with what the mesh will see.
                q = self.los_tolerance_m
                qa = (np.floor(qa / q) + 0.5) * q
                qb = (np.floor(qb / q) + 0.5) * q
                if len(k) == 1:
                    ok[k] = self._los_one(qa[0], qb[0], ia, ib)
                    return ok
            ok[k] = line_of_sight(self.terrain, qa, qb, self.height[ia], self.height[ib])
        return ok

    def link_consts(
        self, ia: int, ib: int, *, need_rate: bool
    ) -> tuple[float, float, float, float, float]:
        """(P_t G G, h_a^2, h_b^2, d_c, power needed) of the pair, as `link_ok` forms them."""
        ht, hr = float(self.height[ia]), float(self.height[ib])
        base = float(min(self.p_t[ia], self.p_t[ib])) * float(self.gain[ia] * self.gain[ib])
        need = self.radio.rate_power_w if need_rate else self.threshold_w
        return (base * 1.0, ht * ht, hr * hr, 4.0 * math.pi * ht * hr / self.wavelength, need)

    def _link_ok_one(
        self, ax: float, ay: float, bx: float, by: float, ia: int, ib: int, need_rate: bool
    ) -> bool:
        """`link_ok` of one pair of points in plain Python (R_o's look-ahead asks it every
        0.5 s): `two_ray.received_power_w`'s operations in its order, so the same answer."""
        key = (ia, ib, need_rate)
        c = self._one_consts.get(key)
        if c is None:
            c = self._one_consts[key] = self.link_consts(ia, ib, need_rate=need_rate)
        base, ht2, hr2, dc, need = c
        d = float(np.hypot(bx - ax, by - ay))  # numpy's hypot (math.hypot rounds differently)
        ds = d if d > 1e-2 else 1e-2
        if ds >= dc:
            power = base * ht2 * hr2 / ds**4
        else:
            x = self.wavelength / (4.0 * math.pi * ds)
            power = base * (x * x)
        if not power >= need or (need_rate and not power >= self.threshold_w):
            return False
        q = self.los_tolerance_m
        qa = np.array([(math.floor(ax / q) + 0.5) * q, (math.floor(ay / q) + 0.5) * q])
        qb = np.array([(math.floor(bx / q) + 0.5) * q, (math.floor(by / q) + 0.5) * q])
        return self._los_one(qa, qb, ia, ib)

    def _los_one(self, qa: NDArray[np.float64], qb: NDArray[np.float64], ia: int, ib: int) -> bool:
        """LOS of one pair of snapped points, remembered on the terrain.

        `line_of_sight` samples a batch at the spacing its longest ray needs, so a result is a
        pure function of its inputs only for a batch of one: those are shared by every run and
        approach on the same terrain (the science rover's look-ahead re-asks the same cells).
        """
        ha, hb = float(self.height[ia]), float(self.height[ib])
        key = (float(qa[0]), float(qa[1]), float(qb[0]), float(qb[1]), ha, hb)
        memo = self.terrain.los_memo
        hit = memo.get(key)
        if hit is None:
            hit = memo[key] = bool(line_of_sight(self.terrain, qa, qb, ha, hb)[0])
        return hit


def reachable_from(table: LinkTable, src: int = 0) -> NDArray[np.bool_]:
    """Nodes connected to `src` over up links (src itself included)."""
    if table.n <= DENSE_LIMIT:
        adj: list[list[int]] = [[] for _ in range(table.n)]
        for a, b in zip(table.i[table.up].tolist(), table.j[table.up].tolist(), strict=True):
            adj[a].append(b)
            adj[b].append(a)
        seen = np.zeros(table.n, dtype=bool)
        seen[src] = True
        q = deque([src])
        while q:
            u = q.popleft()
            for v in adj[u]:
                if not seen[v]:
                    seen[v] = True
                    q.append(v)
        return seen
    order = csgraph.breadth_first_order(
        table.adjacency(), src, directed=False, return_predecessors=False
    )
    out = np.zeros(table.n, dtype=bool)
    out[order] = True
    return out


def hops_from(table: LinkTable, src: int = 0) -> NDArray[np.float64]:
    """Hop count of every node from `src` (inf when unreachable), as a mesh protocol knows it."""
    adj = table.adjacency()
    adj.data[:] = 1.0
    return np.asarray(csgraph.shortest_path(adj, directed=False, unweighted=True, indices=src))


def widest_route(table: LinkTable, src: int, dst: int) -> tuple[list[int], float]:
    """Route maximising the bottleneck capacity, and that capacity (([], 0.0) if unreachable)."""
    if src == dst:
        return [src], float("inf")
    k = table.up
    if not k.any():
        return [], 0.0
    cmax = float(table.capacity_bps[k].max())
    # Maximum spanning tree = minimum spanning tree of (cmax + 1 - c), all weights > 0.
    w = sparse.coo_matrix(
        (cmax + 1.0 - table.capacity_bps[k], (table.i[k], table.j[k])), shape=(table.n, table.n)
    ).tocsr()
    tree = csgraph.minimum_spanning_tree(w)
    tree = tree + tree.T
    _, pred = csgraph.breadth_first_order(tree, src, directed=False, return_predecessors=True)
    if pred[dst] < 0:
        return [], 0.0
    path = [dst]
    while path[-1] != src:
        path.append(int(pred[path[-1]]))
    path.reverse()
    cap = table.capacity_matrix() if table.n <= DENSE_LIMIT else None
    if cap is not None:
        bott = min(cap[a, b] for a, b in itertools.pairwise(path))
    else:
        lookup = {
            (int(a), int(b)): float(c)
            for a, b, c in zip(table.i[k], table.j[k], table.capacity_bps[k], strict=True)
        }
        bott = min(lookup.get((min(a, b), max(a, b)), 0.0) for a, b in itertools.pairwise(path))
    return path, float(bott)


def bottleneck_capacity_small(cap: NDArray[np.float64], src: int, dst: int) -> float:
    """Widest-path capacity on a dense (n, n) matrix by max-min closure (n small, hot loop)."""
    w = cap.copy()
    n = len(w)
    for k in range(n):
        w = np.maximum(w, np.minimum(w[:, k : k + 1], w[k : k + 1, :]))
    return float(w[src, dst])


def widest_capacity(table: LinkTable, src: int, dst: int) -> float:
    """Bottleneck capacity of the widest route src -> dst (0 if unreachable): a max-min
    Dijkstra over the up links in plain Python, the cheapest form for a handful of nodes."""
    if src == dst:
        return math.inf
    up = table.up.tolist()
    if not any(up):
        return 0.0
    caps = table.capacity_bps.tolist()
    adj: list[list[tuple[int, float]]] = [[] for _ in range(table.n)]
    for a, b, u, c in zip(table.i.tolist(), table.j.tolist(), up, caps, strict=True):
        if u:
            adj[a].append((b, c))
            adj[b].append((a, c))
    best = [0.0] * table.n
    best[src] = math.inf
    heap = [(-math.inf, src)]
    while heap:
        negw, u = heapq.heappop(heap)
        w = -negw
        if u == dst:
            return w
        if w < best[u]:
            continue
        for v, c in adj[u]:
            nw = w if w < c else c
            if nw > best[v]:
                best[v] = nw
                heapq.heappush(heap, (-nw, v))
    return 0.0
