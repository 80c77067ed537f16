"""Goldberg polyhedra GP(l, m) on a sphere (thesis 4.3.3).

A GP(l, m) is the dual of the geodesic polyhedron obtained by laying a triangular lattice with
the "step" (l, m) on each face of an icosahedron. With T = l^2 + l m + m^2 it has 10 T + 2 faces
(12 pentagons, 10 (T - 1) hexagons), 30 T edges and 20 T vertices.

We build the geodesic points face by face (lattice points inside each icosahedron triangle,
mapped barycentrically and projected to the sphere), triangulate them with a convex hull, and
take the dual: a Goldberg face is a geodesic point, a Goldberg vertex is a (normalised)
geodesic triangle centroid, and Goldberg edges cross geodesic edges. This works for class I
(m = 0), class II (l = m) and class III (chiral) alike.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from mob.goldberg.constants import MOON_RADIUS_M
from mob.goldberg.errors import GoldbergParameterError

log = logging.getLogger(__name__)

# Geometry is built for real only up to this many faces (memory/time guard).
MAX_GEOMETRY_T = 200_000

FloatArray = NDArray[np.float64]


def triangulation_number(l: int, m: int) -> int:  # noqa: E741 - thesis notation
    """T = l^2 + l m + m^2."""
    return l * l + l * m + m * m


def face_counts(l: int, m: int) -> tuple[int, int, int]:  # noqa: E741
    """(faces, hexagons, pentagons) of GP(l, m)."""
    _check_lm(l, m)
    t = triangulation_number(l, m)
    return 10 * t + 2, 10 * (t - 1), 12


def polyhedron_class(l: int, m: int) -> str:  # noqa: E741
    """'I' (one of l, m is 0), 'II' (l == m) or 'III' (chiral)."""
    if l == 0 or m == 0:
        return "I"
    return "II" if l == m else "III"


def _check_lm(l: int, m: int) -> None:  # noqa: E741
    if not isinstance(l, int) or not isinstance(m, int):
        raise GoldbergParameterError("l and m must be integers")
    if l < 0 or m < 0 or l + m == 0:
        raise GoldbergParameterError(f"l and m must be >= 0 and not both 0 (got l={l}, m={m})")


def _icosahedron() -> tuple[FloatArray, list[tuple[int, int, int]]]:
    phi = (1 + math.sqrt(5)) / 2
    v = np.array(
        [
            [-1, phi, 0],
            [1, phi, 0],
            [-1, -phi, 0],
            [1, -phi, 0],
            [0, -1, phi],
            [0, 1, phi],
            [0, -1, -phi],
            [0, 1, -phi],
            [phi, 0, -1],
            [phi, 0, 1],
            [-phi, 0, -1],
            [-phi, 0, 1],
        ],
        dtype=float,
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    faces = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
        (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
        (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
        (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    return v, faces


def geodesic_points(l: int, m: int) -> FloatArray:  # noqa: E741
    """Unit vectors of the 10 T + 2 geodesic points (= Goldberg face centres)."""
    _check_lm(l, m)
    verts, faces = _icosahedron()
    # Triangular lattice basis in the plane; the face is (0, P1, P2) with P2 = P1 turned 60 deg.
    a = np.array([1.0, 0.0])
    b = np.array([0.5, math.sqrt(3) / 2])
    p1 = l * a + m * b
    c, s = math.cos(math.pi / 3), math.sin(math.pi / 3)
    p2 = np.array([c * p1[0] - s * p1[1], s * p1[0] + c * p1[1]])
    n = l + m
    ii, jj = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    pts = ii.reshape(-1, 1) * a + jj.reshape(-1, 1) * b
    # Barycentric coordinates of every lattice point w.r.t. (0, p1, p2).
    mat = np.column_stack([p1, p2])
    w12 = np.linalg.solve(mat, pts.T).T
    w0 = 1 - w12.sum(axis=1)
    bary = np.column_stack([w0, w12])
    inside = (bary >= -1e-9).all(axis=1)
    bary = bary[inside]
    chunks = []
    for f in faces:
        tri = verts[list(f)]
        xyz = bary @ tri
        chunks.append(xyz / np.linalg.norm(xyz, axis=1, keepdims=True))
    allp = np.vstack(chunks)
    # Points on shared face edges/vertices appear several times: merge them.
    _, idx = np.unique(np.round(allp, 9), axis=0, return_index=True)
    out = allp[np.sort(idx)]
    expected = 10 * triangulation_number(l, m) + 2
    if len(out) != expected:  # pragma: no cover - would be a bug in the construction
        raise GoldbergParameterError(f"built {len(out)} points for GP({l},{m}), want {expected}")
    return out


class GoldbergSummary(BaseModel):
    """Counts and sizes of one GP(l, m) on a sphere of a given radius."""

    model_config = ConfigDict(frozen=True)

    l: int  # noqa: E741 - thesis notation
    m: int
    T: int
    polyhedron_class: str
    radius_m: float
    faces: int
    hexagons: int
    pentagons: int
    edges: int
    vertices: int
    mean_edge_m: float
    mean_cell_area_m2: float
    edge_method: str


def mean_edge_from_area(t: int, radius_m: float) -> float:
    """Edge of a regular hexagon whose area is the sphere's area / (10 T + 2).

    For large T the cells are nearly regular, so this is the achieved mean edge to well under
    1 % (checked against real geometry in the tests); it is what the solver reports when T is
    too big to build.
    """
    area = 4 * math.pi * radius_m**2 / (10 * t + 2)
    return math.sqrt(2 * area / (3 * math.sqrt(3)))


@dataclass(frozen=True)
class GoldbergPolyhedron:
    """GP(l, m) on a sphere of radius `radius_m` (the Moon by default), with real geometry."""

    l: int  # noqa: E741 - thesis notation
    m: int
    radius_m: float = MOON_RADIUS_M

    def __post_init__(self) -> None:
        _check_lm(self.l, self.m)
        if not (self.radius_m > 0 and math.isfinite(self.radius_m)):
            raise GoldbergParameterError(
                f"radius_m must be a positive number (got {self.radius_m})"
            )

    @property
    def T(self) -> int:
        return triangulation_number(self.l, self.m)

    @property
    def n_faces(self) -> int:
        return 10 * self.T + 2

    @property
    def n_hexagons(self) -> int:
        return 10 * (self.T - 1)

    @property
    def n_pentagons(self) -> int:
        return 12

    @property
    def n_edges(self) -> int:
        return 30 * self.T

    @property
    def n_vertices(self) -> int:
        return 20 * self.T

    @property
    def polyhedron_class(self) -> str:
        return polyhedron_class(self.l, self.m)

    def _require_buildable(self) -> None:
        if self.T > MAX_GEOMETRY_T:
            raise GoldbergParameterError(
                f"GP({self.l},{self.m}) has T={self.T} > {MAX_GEOMETRY_T}: too big to build; "
                "use counts and mean_edge_from_area instead"
            )

    @cached_property
    def _unit_centres(self) -> FloatArray:
        self._require_buildable()
        return geodesic_points(self.l, self.m)

    @cached_property
    def _hull(self) -> tuple[FloatArray, NDArray[np.int64], list[list[int]]]:
        from scipy.spatial import ConvexHull  # here: the daemons import goldberg, never build

        pts = self._unit_centres
        hull = ConvexHull(pts)
        tris = np.asarray(hull.simplices, dtype=np.int64)
        cent = pts[tris].mean(axis=1)
        cent /= np.linalg.norm(cent, axis=1, keepdims=True)
        # Faces around each geodesic point, ordered by angle around its normal.
        around: list[list[int]] = [[] for _ in range(len(pts))]
        for k, tri in enumerate(tris):
            for v in tri:
                around[int(v)].append(k)
        ordered: list[list[int]] = []
        for i, ks in enumerate(around):
            n = pts[i]
            ref = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
            e1 = np.cross(n, ref)
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            d = cent[ks] - n
            ang = np.arctan2(d @ e2, d @ e1)
            ordered.append([ks[j] for j in np.argsort(ang)])
        return cent, tris, ordered

    @property
    def centres(self) -> FloatArray:
        """(F, 3) cell centres in metres (sphere centred at the origin)."""
        return self._unit_centres * self.radius_m

    @property
    def vertices(self) -> FloatArray:
        """(V, 3) polyhedron vertices in metres (on the sphere)."""
        return self._hull[0] * self.radius_m

    def cell_vertex_indices(self) -> list[list[int]]:
        """For each cell, its vertex indices in cyclic order (5 for pentagons, 6 for hexagons)."""
        return self._hull[2]

    def edges(self) -> NDArray[np.int64]:
        """(E, 2) vertex index pairs, each edge once."""
        seen: set[tuple[int, int]] = set()
        for ring in self.cell_vertex_indices():
            for a, b in zip(ring, ring[1:] + ring[:1], strict=True):
                seen.add((min(a, b), max(a, b)))
        return np.array(sorted(seen), dtype=np.int64)

    def edge_lengths_m(self) -> FloatArray:
        """Great-circle length of every edge, m."""
        v = self._hull[0]
        e = self.edges()
        dots = np.clip(np.einsum("ij,ij->i", v[e[:, 0]], v[e[:, 1]]), -1.0, 1.0)
        return np.arccos(dots) * self.radius_m

    def is_pentagon(self) -> NDArray[np.bool_]:
        return np.array([len(r) == 5 for r in self.cell_vertex_indices()])

    def euler_characteristic(self) -> int:
        """V - E + F (2 for any sphere-like polyhedron)."""
        return len(self.vertices) - len(self.edges()) + len(self.centres)

    def summary(self, geometry: bool | None = None) -> GoldbergSummary:
        """Counts and mean sizes; the mean edge is measured when the geometry is buildable."""
        build = self.T <= 2_000 if geometry is None else geometry
        if build:
            mean_edge = float(self.edge_lengths_m().mean())
            method = "measured (great-circle mean over all edges)"
        else:
            mean_edge = mean_edge_from_area(self.T, self.radius_m)
            method = "regular-hexagon edge of the mean cell area"
        return GoldbergSummary(
            l=self.l,
            m=self.m,
            T=self.T,
            polyhedron_class=self.polyhedron_class,
            radius_m=self.radius_m,
            faces=self.n_faces,
            hexagons=self.n_hexagons,
            pentagons=self.n_pentagons,
            edges=self.n_edges,
            vertices=self.n_vertices,
            mean_edge_m=mean_edge,
            mean_cell_area_m2=4 * math.pi * self.radius_m**2 / self.n_faces,
            edge_method=method,
        )


#: The largest triangulation number solve_for_edge searches (10^15 cells; ~12 cm cells on
#: the Moon): its candidate arrays stay under a few hundred MB.
MAX_T = 1e14


def solve_for_edge(
    edge_m: float,
    radius_m: float = MOON_RADIUS_M,
    polyhedron: str = "any",
) -> GoldbergSummary:
    """Pick (l, m) whose mean cell edge is closest to `edge_m` on a sphere of `radius_m`.

    `polyhedron` restricts the class: 'I' (m = 0), 'II' (l = m) or 'any'. Ties go to the
    smaller m. The reported `mean_edge_m` is the achieved one (measured for small T).
    """
    if not (edge_m > 0 and math.isfinite(edge_m)):
        raise GoldbergParameterError(f"edge_m must be a positive number (got {edge_m})")
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise GoldbergParameterError(f"radius_m must be a positive number (got {radius_m})")
    if polyhedron not in ("any", "I", "II"):
        raise GoldbergParameterError(f"polyhedron must be 'any', 'I' or 'II' (got {polyhedron!r})")
    # Invert mean_edge_from_area for the ideal (real-valued) T.
    area = 3 * math.sqrt(3) / 2 * edge_m**2
    t_ideal = max(1.0, (4 * math.pi * radius_m**2 / area - 2) / 10)
    if t_ideal > MAX_T:
        # the candidate search holds ~sqrt(T) numbers: refuse before asking for the memory
        raise GoldbergParameterError(
            f"edge_m {edge_m:g} m on a {radius_m:g} m body needs T = {t_ideal:.3g} "
            f"(more than {MAX_T:.0e}: about {10 * t_ideal:.3g} cells); ask for a larger edge"
        )
    if polyhedron == "I":
        cand_l = np.array([math.floor(math.sqrt(t_ideal)), math.ceil(math.sqrt(t_ideal))])
        cands = np.column_stack([np.maximum(cand_l, 1), np.zeros(2, dtype=np.int64)])
    elif polyhedron == "II":
        k = math.sqrt(t_ideal / 3)
        kk = np.maximum(np.array([math.floor(k), math.ceil(k)]), 1)
        cands = np.column_stack([kk, kk])
    else:
        # For every m <= l, the two integer l around the real root of l^2 + l m + m^2 = T.
        m_max = int(math.sqrt(t_ideal / 3)) + 1
        ms = np.arange(0, m_max + 1, dtype=np.float64)
        root = (-ms + np.sqrt(np.maximum(4 * t_ideal - 3 * ms**2, 0))) / 2
        ls = np.concatenate([np.floor(root), np.ceil(root)])
        ms2 = np.concatenate([ms, ms])
        ok = (ls >= ms2) & (ls >= 1)
        cands = np.column_stack([ls[ok], ms2[ok]]).astype(np.int64)
    t = cands[:, 0] ** 2 + cands[:, 0] * cands[:, 1] + cands[:, 1] ** 2
    faces = 10 * t.astype(np.float64) + 2
    edges = np.sqrt(2 * (4 * math.pi * radius_m**2 / faces) / (3 * math.sqrt(3)))
    err = np.abs(edges - edge_m)
    best = int(np.lexsort((cands[:, 1], err))[0])
    l, m = int(cands[best, 0]), int(cands[best, 1])  # noqa: E741
    log.debug("solve_for_edge(%s m, R=%s m) -> GP(%d,%d)", edge_m, radius_m, l, m)
    return GoldbergPolyhedron(l, m, radius_m).summary()
