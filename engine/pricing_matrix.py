"""Vectorised pricing: the cost and price of R robots x T tasks in numpy.

`price_matrix` evaluates exactly the operations of `CostModel.breakdown`, in the same order,
so every cost is bit-identical to the scalar implementation and so is every price (tested).
Speed comes from walking the matrix one robot row at a time over runs of tasks of the same
kind: each numpy call then runs over a long contiguous slice with plain scalars (no gathers,
no broadcasting), with preallocated buffers. Sort tasks with `TaskArrays.sorted()` first.

Capability checks are vectorised too: a robot that cannot do a task (kind, sensors,
resolution) or is busy gets price `NO_BID` (-1) and cost `inf`.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from functools import cached_property

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from mob.engine.cost_model import CostModel, CostParams, stationary_profile
from mob.engine.datasheet import Datasheet
from mob.engine.errors import PricingError
from mob.engine.make_or_buy import check_capability
from mob.engine.task import Task, TaskKind, TaskSpec

log = logging.getLogger(__name__)

NO_BID = -1
FAST_ROW_BLOCK = 8  # robots per numpy call in the fast path
KINDS: tuple[TaskKind, ...] = tuple(TaskKind)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PriceMatrix(BaseModel):
    """Costs ($) and prices (µAlgo, NO_BID where the robot cannot or will not bid)."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    robots: tuple[str, ...]
    task_ids: tuple[str, ...]
    cost_usd: FloatArray | None  # None when priced with with_cost=False
    price_microalgo: IntArray

    def best(self) -> tuple[IntArray, IntArray]:
        """Per task: index of the cheapest robot (-1 if none) and its price."""
        p = np.where(self.price_microalgo < 0, np.iinfo(np.int64).max, self.price_microalgo)
        idx = p.argmin(axis=0)
        price = p[idx, np.arange(p.shape[1])]
        none = price == np.iinfo(np.int64).max
        return np.where(none, -1, idx), np.where(none, NO_BID, price)


class TaskArrays(BaseModel):
    """Tasks as columns: kind codes, stationary-time overrides (nan = datasheet), D_exec."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    task_ids: tuple[str, ...]
    kind: IntArray
    t_override: FloatArray
    d_exec_m: FloatArray
    specs: tuple[TaskSpec, ...]

    @cached_property
    def has_specs(self) -> bool:
        """Does any task require sensors or a resolution (else kind decides capability)?"""
        return any(s.sensors or s.resolution_m is not None for s in self.specs)

    @classmethod
    def from_tasks(
        cls, tasks: Sequence[Task], d_exec_m: Sequence[float] | FloatArray | None = None
    ) -> TaskArrays:
        n = len(tasks)
        d_exec = np.zeros(n) if d_exec_m is None else np.asarray(d_exec_m, dtype=float)
        if d_exec.shape != (n,):
            raise PricingError(f"d_exec_m must have one value per task ({n}), got {d_exec.shape}")
        t = np.array(
            [
                np.nan if x.spec.stationary_time_s is None else x.spec.stationary_time_s
                for x in tasks
            ],
            dtype=float,
        )
        return cls(
            task_ids=tuple(x.task_id for x in tasks),
            kind=np.array([KINDS.index(x.kind) for x in tasks], dtype=np.int64),
            t_override=t,
            d_exec_m=d_exec,
            specs=tuple(x.spec for x in tasks),
        )

    def sorted(self) -> tuple[TaskArrays, IntArray]:
        """Tasks sorted by (kind, stationary time) and the permutation used (new -> old)."""
        t_key = np.where(np.isnan(self.t_override), -1.0, self.t_override)
        perm = np.lexsort((t_key, self.kind)).astype(np.int64)
        return (
            TaskArrays(
                task_ids=tuple(self.task_ids[i] for i in perm),
                kind=self.kind[perm],
                t_override=self.t_override[perm],
                d_exec_m=self.d_exec_m[perm],
                specs=tuple(self.specs[i] for i in perm),
            ),
            perm,
        )


def distance_matrix(robots_xy: FloatArray, tasks_xy: FloatArray) -> FloatArray:
    """(R, T) Euclidean distances in a local plane (ENU metres)."""
    r = np.asarray(robots_xy, dtype=float)
    t = np.asarray(tasks_xy, dtype=float)
    if r.ndim != 2 or t.ndim != 2 or r.shape[1] != 2 or t.shape[1] != 2:
        raise PricingError("robots_xy and tasks_xy must be (N, 2) arrays of metres")
    return np.hypot(r[:, :1] - t[:, 0], r[:, 1:] - t[:, 1])


def _capability(sheets: Sequence[Datasheet], ta: TaskArrays) -> NDArray[np.bool_] | None:
    """(R, T) mask when some task has a sensor/resolution spec, else None (kind-only)."""
    if not ta.has_specs:
        return None
    # Few distinct (spec, kind) pairs in practice: check each once per robot, then gather.
    uniq: dict[tuple[TaskSpec, int], int] = {}
    col = np.empty(len(ta.specs), dtype=np.int64)
    for j, (spec, k) in enumerate(zip(ta.specs, ta.kind.tolist(), strict=True)):
        col[j] = uniq.setdefault((spec, k), len(uniq))
    table = np.empty((len(sheets), len(uniq)), dtype=bool)
    for (spec, k), u in uniq.items():
        probe = Task(task_id="probe", kind=KINDS[k], spec=spec)
        table[:, u] = [check_capability(ds, probe) is None for ds in sheets]
    return table[:, col]


Scalar = float | FloatArray


def _check_rows(d_blk: FloatArray, r0: int) -> None:
    # Block by block while it is in cache; NaN fails both comparisons, inf the second.
    if d_blk.size and not (float(d_blk.min()) >= 0.0 and float(d_blk.max()) < np.inf):
        bad = int(np.flatnonzero(~((d_blk >= 0) & (d_blk < np.inf)).all(axis=1))[0])
        raise PricingError(f"d_task_m row {r0 + bad} must be finite and >= 0")


def _check_row(d_row: FloatArray, i: int) -> None:
    # Row by row while the row is in cache; NaN fails both comparisons, inf the second.
    if len(d_row) and not (float(d_row.min()) >= 0.0 and float(d_row.max()) < np.inf):
        raise PricingError(f"d_task_m row {i} must be finite and >= 0")


def _runs(key: FloatArray, max_runs: int) -> list[tuple[int, int]] | None:
    """Contiguous runs of equal columns in `key` (2, T); None when there are too many."""
    change = np.flatnonzero((np.diff(key, axis=1) != 0).any(axis=0)) + 1
    if len(change) + 1 > max_runs:
        return None
    edges = [0, *change.tolist(), key.shape[1]]
    return list(itertools.pairwise(edges))


class _Row:
    """Per-robot scalars of the cost function (as the scalar code derives them)."""

    def __init__(self, ds: Datasheet, model: CostModel) -> None:
        p = model.params
        self.v = ds.speed_m_s
        self.e_d = ds.energy_per_m
        self.life = ds.lifetime_s
        self.f_e = ds.f_e if p.f_e is None else p.f_e
        self.f_t = ds.f_t if p.f_t is None else p.f_t
        self.p_u = model.p_u(ds)


def _exact_kernel(
    d: FloatArray, x: FloatArray, row: _Row, t: Scalar, es: Scalar, fee: Scalar,
    p: CostParams, cost: FloatArray, price: IntArray, buf: tuple[FloatArray, ...],
) -> None:  # fmt: skip
    """Eq. 4.4 / 4.5 term by term, in the order of CostModel.breakdown (bit-identical)."""
    dist, dt, e, lu = buf
    np.add(d, x, out=dist)
    np.divide(dist, row.v, out=dt)
    dt += t
    np.multiply(dist, row.e_d, out=e)
    if p.model == "v2" and p.stationary_energy:
        e += es
    np.divide(dt, row.life, out=lu)
    if p.lifetime_form == "plus-one":
        lu += 1.0
    np.multiply(e, row.f_e, out=cost)
    if p.model == "v2":
        dt *= row.f_t
        cost += dt
    cost *= lu
    cost *= row.p_u
    if p.model == "v2":
        cost += fee
    np.multiply(cost, 1.0 + p.pricing.margin, out=e)
    e *= p.pricing.microalgo_per_usd
    np.ceil(e, out=price, casting="unsafe")


def _fast_runs(
    d: FloatArray, x: FloatArray, sheets: Sequence[Datasheet], model: CostModel,
    runs: list[tuple[int, int]], t_run: FloatArray, es_run: FloatArray, fee_run: FloatArray,
    can_run: NDArray[np.bool_], cost_m: FloatArray | None, price: IntArray,
    perm: IntArray | None = None,
) -> None:  # fmt: skip
    """The cost as a quadratic in the distance u, A u^2 + B u + C, evaluated by Horner.

    With dt = u / V + t, E = u E_d + E_stat and LU = dt / L + k:
    (E F_E + dt F_T) = alpha u + beta and LU = gamma u + delta, so
    C = P_u (alpha u + beta)(gamma u + delta) + fees. Coefficients are computed for all
    robots x runs at once; the loop body is then six numpy calls on contiguous slices.
    """
    p = model.params
    v2 = p.model == "v2"
    cache: dict[int, _Row] = {}  # fleets share datasheets
    rows = []
    for ds in sheets:
        row = cache.get(id(ds))
        if row is None:
            row = cache[id(ds)] = _Row(ds, model)
        rows.append(row)
    v = np.array([r.v for r in rows])[:, None]
    e_d = np.array([r.e_d for r in rows])[:, None]
    life = np.array([r.life for r in rows])[:, None]
    f_e = np.array([r.f_e for r in rows])[:, None]
    f_t = np.array([r.f_t for r in rows])[:, None]
    p_u = np.array([r.p_u for r in rows])[:, None]
    stat = es_run if (v2 and p.stationary_energy) else np.zeros_like(es_run)
    alpha = e_d * f_e + (f_t / v if v2 else 0.0)
    beta = stat * f_e + (t_run * f_t if v2 else 0.0)
    gamma = 1.0 / (v * life)
    delta = t_run / life + (1.0 if p.lifetime_form == "plus-one" else 0.0)
    s = (1.0 + p.pricing.margin) * p.pricing.microalgo_per_usd
    a_co = np.broadcast_to(p_u * alpha * gamma, t_run.shape)
    b_co = p_u * (alpha * delta + beta * gamma)
    c_co = p_u * beta * delta + (fee_run[None, :] if v2 else 0.0)
    # Runs whose D_exec is one constant x0 (e.g. map tasks on equal cells, every stationary
    # task) fold it in: A (d + x0)^2 + B (d + x0) + C = A d^2 + (2 A x0 + B) d + (A x0^2 +
    # B x0 + C), which saves the d + x pass.
    const = [bool((x[a:b] == x[a]).all()) for a, b in runs]
    x0 = np.array([x[a] if c else 0.0 for (a, _), c in zip(runs, const, strict=True)])
    a_co = np.array(a_co)
    b_co, c_co = b_co + 2.0 * a_co * x0, c_co + (a_co * x0 + b_co) * x0
    if cost_m is None:  # fold the $ -> µAlgo scale into the coefficients
        a_co, b_co, c_co = a_co * s, b_co * s, c_co * s
    a_co = np.ascontiguousarray(np.broadcast_to(a_co, t_run.shape))
    n_r, n_t = d.shape
    blk = FAST_ROW_BLOCK
    u = np.empty((blk, n_t))
    acc = np.empty((blk, n_t))
    inv: IntArray | None = None
    if perm is not None:  # block buffers in sorted column order
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        d_buf = np.empty((blk, n_t))
        p_buf = np.empty((blk, n_t), dtype=np.int64)
        c_buf = np.empty((blk, n_t)) if cost_m is not None else None
    any_var = not all(const)
    all_can = [bool(v) for v in np.asarray(can_run.all(axis=0)).tolist()]
    # Blocks of rows: one numpy call covers `blk` robots, each row scaled by its own
    # coefficient (an (blk, 1) column broadcast over a long contiguous run: cheap).
    for r0 in range(0, n_r, blk):
        r1 = min(n_r, r0 + blk)
        h = r1 - r0
        if perm is None:
            d_blk = d[r0:r1]
            p_blk = price[r0:r1]
            c_blk = cost_m[r0:r1] if cost_m is not None else None
        else:
            d_blk = np.take(d[r0:r1], perm, axis=1, out=d_buf[:h])
            p_blk = p_buf[:h]
            c_blk = c_buf[:h] if c_buf is not None else None
        _check_rows(d_blk, r0)
        if any_var:
            np.add(d_blk, x, out=u[:h])
        for j, (a, b) in enumerate(runs):
            uu = d_blk[:, a:b] if const[j] else u[:h, a:b]
            aa = acc[:h, a:b]
            np.multiply(uu, a_co[r0:r1, j : j + 1], out=aa)
            aa += b_co[r0:r1, j : j + 1]
            aa *= uu
            if c_blk is not None:
                cc = c_blk[:, a:b]
                np.add(aa, c_co[r0:r1, j : j + 1], out=cc)
                np.multiply(cc, s, out=aa)
            else:
                aa += c_co[r0:r1, j : j + 1]
            np.ceil(aa, out=p_blk[:, a:b], casting="unsafe")
            if all_can[j]:
                continue
            bad = ~can_run[r0:r1, j]
            if bad.any():
                p_blk[bad, a:b] = NO_BID
                if c_blk is not None:
                    c_blk[bad, a:b] = np.inf
        if inv is not None:  # scatter back = gather with the inverse permutation
            np.take(p_blk, inv, axis=1, out=price[r0:r1])
            if cost_m is not None and c_blk is not None:
                np.take(c_blk, inv, axis=1, out=cost_m[r0:r1])


def _exact_rows(
    d: FloatArray, x: FloatArray, sheets: Sequence[Datasheet], model: CostModel,
    runs: list[tuple[int, int]] | None, kind: IntArray, t_ovr: FloatArray,
    has_ovr: NDArray[np.bool_], t_def: FloatArray, power: FloatArray, fees: FloatArray,
    can: NDArray[np.bool_], cost_m: FloatArray, price: IntArray,
) -> None:  # fmt: skip
    p = model.params
    n_t = d.shape[1]
    bufs = tuple(np.empty(n_t) for _ in range(4))
    for i, ds in enumerate(sheets):
        row = _Row(ds, model)
        c_row, p_row = cost_m[i], price[i]
        _check_row(d[i], i)
        if runs is not None:
            for a, b in runs:
                k = int(kind[a])
                if not can[i, k]:
                    p_row[a:b] = NO_BID
                    c_row[a:b] = np.inf
                    continue
                t = float(t_ovr[a]) if has_ovr[a] else float(t_def[i, k])
                es = float(power[i, k]) * t
                view = tuple(buf[a:b] for buf in bufs)
                _exact_kernel(d[i, a:b], x[a:b], row, t, es, float(fees[k]), p, c_row[a:b],
                              p_row[a:b], view)  # fmt: skip
        else:
            t_arr = np.where(has_ovr, t_ovr, t_def[i][kind])
            es_arr = power[i][kind] * t_arr
            _exact_kernel(d[i], x, row, t_arr, es_arr, fees[kind], p, c_row, p_row, bufs)
            ok = can[i][kind]
            if not ok.all():
                p_row[~ok] = NO_BID
                c_row[~ok] = np.inf


def price_matrix(
    sheets: Sequence[Datasheet],
    tasks: TaskArrays,
    d_task_m: FloatArray,
    params: CostParams | None = None,
    busy: Sequence[bool] | None = None,
    *,
    method: str = "exact",
    with_cost: bool = True,
    max_runs: int = 64,
    out: tuple[FloatArray | None, IntArray] | None = None,
) -> PriceMatrix:
    """Cost and price of every (robot, task) pair.

    method 'exact' performs the scalar code's operations in its order: every cost and price
    equals `CostModel.breakdown` bit for bit. method 'fast' evaluates the same function as a
    quadratic in the distance (about half the operations); costs agree to ~1e-15 relative and
    a price can differ by 1 µAlgo when cost x rate falls within rounding of an integer.
    `with_cost=False` (fast only) skips the cost matrix. Tasks sorted by (kind, stationary
    time) run fastest (per-run scalars); any order is correct. `out` = (cost, price) arrays
    to write into (a caller pricing every tick avoids re-allocating 2 x R x T numbers).
    """
    if method not in ("exact", "fast"):
        raise PricingError(f"method must be 'exact' or 'fast' (got {method!r})")
    if method == "exact" and not with_cost:
        raise PricingError("with_cost=False needs method='fast'")
    p = params or CostParams()
    model = CostModel(p)
    n_r, n_t = len(sheets), len(tasks.task_ids)
    d = np.asarray(d_task_m, dtype=float)
    if d.shape != (n_r, n_t):
        raise PricingError(f"d_task_m must be (robots, tasks) = ({n_r}, {n_t}), got {d.shape}")
    busy_arr = np.zeros(n_r, dtype=bool) if busy is None else np.asarray(busy, dtype=bool)
    if busy_arr.shape != (n_r,):
        raise PricingError(f"busy must have one flag per robot ({n_r})")

    # Per (robot, kind) tables, built with the scalar code so defaults cannot drift.
    nk = len(KINDS)
    power = np.zeros((n_r, nk))
    t_def = np.zeros((n_r, nk))
    can = np.zeros((n_r, nk), dtype=bool)
    probes = [Task(task_id="probe", kind=kind) for kind in KINDS]
    seen: dict[int, int] = {}  # fleets share datasheets: evaluate each one once
    for i, ds in enumerate(sheets):
        first = seen.setdefault(id(ds), i)
        if first != i:
            power[i], t_def[i], can[i] = power[first], t_def[first], can[first]
        else:
            for k, probe in enumerate(probes):
                power[i, k], t_def[i, k] = stationary_profile(ds, probe)
                can[i, k] = check_capability(ds, probe) is None
    can &= ~busy_arr[:, None]
    fees = np.array([model.fees_usd(k)[1] if p.model == "v2" else 0.0 for k in KINDS])
    has_ovr = ~np.isnan(tasks.t_override)
    key = np.vstack([tasks.kind.astype(float), np.where(has_ovr, tasks.t_override, -1.0)])
    runs = _runs(key, max_runs) if n_t else []

    if out is not None:
        cost_m, price = out
        if price.shape != (n_r, n_t) or price.dtype != np.int64:
            raise PricingError(f"out price must be an int64 array of shape ({n_r}, {n_t})")
        if with_cost and (cost_m is None or cost_m.shape != (n_r, n_t)):
            raise PricingError(f"out cost must be a float array of shape ({n_r}, {n_t})")
        if not with_cost:
            cost_m = None
    else:
        cost_m = np.empty((n_r, n_t)) if with_cost else None
        price = np.empty((n_r, n_t), dtype=np.int64)
    kind = tasks.kind
    x = tasks.d_exec_m
    spec_mask = _capability(sheets, tasks)
    if method == "fast":
        perm: IntArray | None = None
        if runs is None:
            # Unsorted tasks: walk them in sorted order; each block of rows is gathered into
            # a cache-sized buffer and its results scattered back (no full-matrix copies).
            order = np.lexsort((key[1], key[0])).astype(np.int64)
            runs = _runs(key[:, order], n_t + 1)
            assert runs is not None
            if not np.array_equal(order, np.arange(n_t)):
                perm = order
                kind, x = kind[order], x[order]
                t_ovr, has = tasks.t_override[order], has_ovr[order]
            else:
                t_ovr, has = tasks.t_override, has_ovr
        else:
            t_ovr, has = tasks.t_override, has_ovr
        starts = np.array([a for a, _ in runs], dtype=np.int64)
        k_run = kind[starts]
        t_run = np.where(has[starts], t_ovr[starts], t_def[:, k_run])
        _fast_runs(d, x, sheets, model, runs, t_run, power[:, k_run] * t_run,
                   fees[k_run], can[:, k_run], cost_m, price, perm)  # fmt: skip
    else:
        assert cost_m is not None
        _exact_rows(d, x, sheets, model, runs, kind, tasks.t_override, has_ovr, t_def, power,
                    fees, can, cost_m, price)  # fmt: skip
    if spec_mask is not None:
        price[~spec_mask] = NO_BID
        if cost_m is not None:
            cost_m[~spec_mask] = np.inf
    return PriceMatrix(
        robots=tuple(s.name for s in sheets),
        task_ids=tasks.task_ids,
        cost_usd=cost_m,
        price_microalgo=price,
    )
