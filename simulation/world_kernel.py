"""The compiled step of a small world: many `World.step`s in one call, same arithmetic.

A connectivity run is 6 000 steps of a 5-node world, and in most of them no controller does
anything but wait: R_o drives, relays hold, the mesh keeps its links. `WorldKernel.advance`
(`World.kernel()`) runs those steps here, in one numba-compiled loop, and hands control back
to the controller at the first step where it may act (its `Watch` says when): a time (a
message is due, a control period starts, a fail-safe timer ends), a change of who is
reachable or who is moving, R_o reaching its goal, BP+'s rate gate flipping or its look-ahead
answer changing. What a controller does in a skipped step without acting (remembering the last
connected position, refreshing BP+'s look-ahead) is done here too. `fba_control` is FBA's
control period (forces and straight-line goals); detours stay with the Python planner.

Every operation repeats `Fleet._step_small`, `RadioMesh._links_small`, `line_of_sight`,
`World._union_find` and the knowledge freeze of `World.update_radio` operation for operation,
in the same order (bilinear heights as `ndimage.map_coordinates(order=1, mode="nearest")`
computes them, LOS batches sampled at the spacing of their longest ray), so a run gives the
same floats as the plain-Python step: tests/simulation/test_world_kernel.py compares whole
runs of every approach bit for bit, and `mob bench sim` measures the speed-up in the same run.

The 1 Hz log of a run (`RunLog`) is filled in the loop; capacities are derived from the logged
link powers afterwards with the same numpy expression as `LinkTable.capacity_bps`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mob.simulation.errors import SimulationParameterError
from mob.simulation.los_kernel import los_rays
from mob.simulation.mesh import SMALL_LIMIT, LinkTable
from mob.simulation.watch import AHEAD_FRESH_S, AHEAD_M, Watch

if TYPE_CHECKING:
    from mob.simulation.world import World

# Float scalars (`fs`) and integer scalars (`ints`) passed to the kernel, by index.
F_T, F_DT, F_X0, F_Y0, F_INV, F_LOS_STEP, F_RMAX, F_CMAX = range(8)
F_FRIIS, F_THR, F_Q, F_WAKE, F_GX, F_GY, F_GTOL = range(8, 15)
F_RATE_SCALE, F_NOISE, F_SLOW_BPS, F_AHEAD_T, F_ATX, F_ATY, F_WL = range(15, 22)
N_FS = 22
I_STEP, I_EVERY, I_NLOG, I_K, I_IDLE, I_ZEXACT, I_LASTP, I_TASKS = range(8)
I_WATCH_GOAL, I_STEPS_DONE, I_WATCH_SLOW, I_SLOW, I_AHEAD_ON, I_AHEAD_OK = range(8, 14)
I_AHEAD_UPD = 14
N_INTS = 15


@njit(cache=True, nogil=True)
def _heights_small(h: NDArray[np.float64], fs: NDArray[np.float64], x: float, y: float) -> float:
    """`Terrain.height_at_points` for one point (its clamping and its operation order)."""
    inv, x0, y0 = fs[F_INV], fs[F_X0], fs[F_Y0]
    r = min(max((y - y0) * inv, 0.0), fs[F_RMAX])
    c = min(max((x - x0) * inv, 0.0), fs[F_CMAX])
    r0 = int(r)
    c0 = int(c)
    fr = r - r0
    fc = c - c0
    top = h[r0, c0] * (1.0 - fc) + h[r0, c0 + 1] * fc
    bot = h[r0 + 1, c0] * (1.0 - fc) + h[r0 + 1, c0 + 1] * fc
    return top * (1.0 - fr) + bot * fr


@njit(cache=True, nogil=True)
def _fleet_step(
    h: NDArray[np.float64],
    fs: NDArray[np.float64],
    ints: NDArray[np.int64],
    pos: NDArray[np.float64],
    tgt: NDArray[np.float64],
    moving: NDArray[np.bool_],
    vmax: NDArray[np.float64],
    cap: NDArray[np.float64],
    epm: NDArray[np.float64],
    odo: NDArray[np.float64],
    sodo: NDArray[np.float64],
    energy: NDArray[np.float64],
    z_old: NDArray[np.float64],
    pbuf: NDArray[np.float64],
    phead: NDArray[np.int64],
    plen: NDArray[np.int64],
) -> None:
    """`Fleet.step` of a small fleet (`Fleet._step_small`)."""
    nr = pos.shape[0]
    anym = False
    for i in range(nr):
        if moving[i]:
            anym = True
    if not anym:
        return
    dt = fs[F_DT]
    moved = np.zeros(nr, dtype=np.bool_)
    trav = np.zeros(nr)
    for i in range(nr):
        if not moving[i]:
            continue
        budget = (vmax[i] if vmax[i] < cap[i] else cap[i]) * dt
        x = pos[i, 0]
        y = pos[i, 1]
        tx = tgt[i, 0]
        ty = tgt[i, 1]
        travelled = 0.0
        for _ in range(8):
            dx = tx - x
            dy = ty - y
            dist = math.sqrt(dx * dx + dy * dy)
            if dist > budget + 1e-12:
                if dist > 0:
                    f = budget / dist
                    x += dx * f
                    y += dy * f
                travelled += budget
                break
            x = tx
            y = ty
            travelled += dist
            budget -= dist
            if phead[i] < plen[i]:
                tx = pbuf[i, phead[i], 0]
                ty = pbuf[i, phead[i], 1]
                phead[i] += 1
            else:
                moving[i] = False
                break
            if budget <= 1e-12:
                break
        pos[i, 0] = x
        pos[i, 1] = y
        tgt[i, 0] = tx
        tgt[i, 1] = ty
        moved[i] = True
        trav[i] = travelled
    if ints[I_ZEXACT] == 0:
        # The first step re-reads every robot's height (idle ones too), as `_step_small` does.
        for i in range(nr):
            moved[i] = True
        ints[I_ZEXACT] = 1
    for i in range(nr):
        if not moved[i]:
            continue
        zi = _heights_small(h, fs, pos[i, 0], pos[i, 1])
        t = trav[i]
        dz = zi - z_old[i]
        surf = math.sqrt(t * t + dz * dz)
        z_old[i] = zi
        if t != 0.0 or surf != 0.0:
            odo[i] += t
            sodo[i] += surf
            energy[i] += epm[i] * surf


@njit(cache=True, nogil=True)
def _links(
    h: NDArray[np.float64],
    fs: NDArray[np.float64],
    ints: NDArray[np.int64],
    p: NDArray[np.float64],
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    base: NDArray[np.float64],
    hh2: NDArray[np.float64],
    dc: NDArray[np.float64],
    hant: NDArray[np.float64],
    cells: NDArray[np.int64],
    valid: NDArray[np.bool_],
    val: NDArray[np.bool_],
    d_l: NDArray[np.float64],
    pw_l: NDArray[np.float64],
    strong: NDArray[np.bool_],
    last_p: NDArray[np.float64],
    up: NDArray[np.bool_],
) -> None:
    """`RadioMesh._links_small`: distances, powers, the LOS cache per 1 m cell, links up."""
    n = p.shape[0]
    npairs = iu.shape[0]
    q = fs[F_Q]
    moved = np.zeros(n, dtype=np.bool_)
    anymoved = False
    for a in range(n):
        cx = math.floor(p[a, 0] / q)
        cy = math.floor(p[a, 1] / q)
        if cx != cells[a, 0] or cy != cells[a, 1]:
            moved[a] = True
            anymoved = True
            cells[a, 0] = cx
            cells[a, 1] = cy
    if anymoved:
        for k in range(npairs):
            if moved[iu[k]] or moved[ju[k]]:
                valid[k] = False
    same = np.zeros(n, dtype=np.bool_)
    if ints[I_LASTP] == 1:
        for a in range(n):
            same[a] = p[a, 0] == last_p[a, 0] and p[a, 1] == last_p[a, 1]
    friis, thr = fs[F_FRIIS], fs[F_THR]
    redo = np.zeros(npairs, dtype=np.int64)
    nredo = 0
    for k in range(npairs):
        a = iu[k]
        b = ju[k]
        if same[a] and same[b]:
            if strong[k] and not valid[k]:
                redo[nredo] = k
                nredo += 1
            continue
        dx = p[b, 0] - p[a, 0]
        dy = p[b, 1] - p[a, 1]
        d = math.sqrt(dx * dx + dy * dy)
        ds = d if d > 1e-2 else 1e-2
        d2 = ds * ds
        pw = base[k] * (hh2[k] / (d2 * d2) if ds >= dc[k] else friis / d2)
        st = pw >= thr
        d_l[k] = d
        pw_l[k] = pw
        strong[k] = st
        if st and not valid[k]:
            redo[nredo] = k
            nredo += 1
    if nredo > 0:
        pa = np.empty((nredo, 2))
        pb = np.empty((nredo, 2))
        ha = np.empty(nredo)
        hb = np.empty(nredo)
        for r in range(nredo):
            k = redo[r]
            a = iu[k]
            b = ju[k]
            pa[r, 0] = (cells[a, 0] + 0.5) * q
            pa[r, 1] = (cells[a, 1] + 0.5) * q
            pb[r, 0] = (cells[b, 0] + 0.5) * q
            pb[r, 1] = (cells[b, 1] + 0.5) * q
            ha[r] = hant[a]
            hb[r] = hant[b]
        res = np.empty(nredo, dtype=np.bool_)
        los_rays(h, fs[F_X0], fs[F_Y0], fs[F_INV], fs[F_LOS_STEP], pa, pb, ha, hb, res)
        for r in range(nredo):
            val[redo[r]] = res[r]
            valid[redo[r]] = True
    for k in range(npairs):
        up[k] = val[k] and strong[k]
    for a in range(n):
        last_p[a, 0] = p[a, 0]
        last_p[a, 1] = p[a, 1]
    ints[I_LASTP] = 1


@njit(cache=True, nogil=True)
def _components(
    n: int, iu: NDArray[np.int64], ju: NDArray[np.int64], up: NDArray[np.bool_],
    comp: NDArray[np.int64],
) -> None:  # fmt: skip
    """`World._union_find`: every node's label is the smallest node of its component."""
    parent = np.arange(n)
    for k in range(iu.shape[0]):
        if not up[k]:
            continue
        ra = iu[k]
        while parent[ra] != ra:
            parent[ra] = parent[parent[ra]]
            ra = parent[ra]
        rb = ju[k]
        while parent[rb] != rb:
            parent[rb] = parent[parent[rb]]
            rb = parent[rb]
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    for x in range(n):
        r = x
        while parent[r] != r:
            r = parent[r]
        comp[x] = r


@njit(cache=True, nogil=True)
def advance_steps(
    max_steps: int,
    h: NDArray[np.float64],
    fs: NDArray[np.float64],
    ints: NDArray[np.int64],
    # fleet
    fpos: NDArray[np.float64],
    tgt: NDArray[np.float64],
    moving: NDArray[np.bool_],
    vmax: NDArray[np.float64],
    cap: NDArray[np.float64],
    epm: NDArray[np.float64],
    odo: NDArray[np.float64],
    sodo: NDArray[np.float64],
    energy: NDArray[np.float64],
    z_old: NDArray[np.float64],
    pbuf: NDArray[np.float64],
    phead: NDArray[np.int64],
    plen: NDArray[np.int64],
    # mesh
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    base: NDArray[np.float64],
    hh2: NDArray[np.float64],
    dc: NDArray[np.float64],
    hant: NDArray[np.float64],
    cells: NDArray[np.int64],
    valid: NDArray[np.bool_],
    val: NDArray[np.bool_],
    d_l: NDArray[np.float64],
    pw_l: NDArray[np.float64],
    strong: NDArray[np.bool_],
    last_p: NDArray[np.float64],
    up: NDArray[np.bool_],
    # world
    wpos: NDArray[np.float64],
    comp: NDArray[np.int64],
    reach: NDArray[np.bool_],
    prev_comp: NDArray[np.int64],
    prev_pos: NDArray[np.float64],
    seen: NDArray[np.float64],
    # watch
    reach_watch: NDArray[np.bool_],
    reach_snap: NDArray[np.bool_],
    moving_watch: NDArray[np.bool_],
    moving_snap: NDArray[np.bool_],
    lc_mask: NDArray[np.bool_],
    lc: NDArray[np.float64],
    ahead: NDArray[np.float64],
    # log
    log_t: NDArray[np.float64],
    log_reach: NDArray[np.bool_],
    log_odo: NDArray[np.float64],
    log_pw: NDArray[np.float64],
    log_up: NDArray[np.bool_],
    log_tasks: NDArray[np.int64],
) -> None:
    """Up to `max_steps` steps; the first one always, each further one only while the watch
    says the controller would not act. `ints[I_STEPS_DONE]` tells how many were run."""
    n = wpos.shape[0]
    nr = fpos.shape[0]
    done = 0
    for j in range(max_steps):
        if j > 0:
            # The controller's on_step before this step: would it act?
            if fs[F_T] >= fs[F_WAKE] - 1e-6:
                break
            stop = False
            for a in range(n):
                if reach_watch[a] and reach[a] != reach_snap[a]:
                    stop = True
            for i in range(nr):
                if moving_watch[i] and moving[i] != moving_snap[i]:
                    stop = True
            if ints[I_WATCH_GOAL] == 1:
                gx = fpos[0, 0] - fs[F_GX]
                gy = fpos[0, 1] - fs[F_GY]
                if math.sqrt(gx * gx + gy * gy) <= fs[F_GTOL] + 1e-6:
                    stop = True
            if ints[I_WATCH_SLOW] == 1 and not stop:
                # Is R_o's route below the desired rate (BP+'s gate)? Too close to call with
                # another log2 than numpy's: let the controller decide.
                c = _widest(n, iu, ju, up, pw_l, fs[F_RATE_SCALE], fs[F_NOISE]) if reach[1] else 0.0
                want = fs[F_SLOW_BPS]
                if abs(c - want) <= 1e-9 * want or int(c < want) != ints[I_SLOW]:
                    stop = True
            if stop:
                break
            if ints[I_AHEAD_ON] == 1 and (
                not (fs[F_T] - fs[F_AHEAD_T] < AHEAD_FRESH_S)
                or tgt[0, 0] != fs[F_ATX]
                or tgt[0, 1] != fs[F_ATY]
            ):
                # BP+'s gate refreshes R_o's look-ahead here; a new answer is for on_step.
                ok = _ahead_ok(h, fs, fpos, tgt, wpos, reach, ahead, hant)
                if ok != (ints[I_AHEAD_OK] == 1):
                    break
                fs[F_AHEAD_T] = fs[F_T]
                fs[F_ATX] = tgt[0, 0]
                fs[F_ATY] = tgt[0, 1]
                ints[I_AHEAD_UPD] = 1
            # What the skipped on_step does without acting: remember where robots had a link.
            for i in range(nr):
                if lc_mask[i]:
                    lc[i, 0] = fpos[i, 0]
                    lc[i, 1] = fpos[i, 1]
        if not moving[0] or cap[0] <= 0.0:
            ints[I_IDLE] += 1
        _fleet_step(h, fs, ints, fpos, tgt, moving, vmax, cap, epm, odo, sodo, energy, z_old,
                    pbuf, phead, plen)  # fmt: skip
        fs[F_T] += fs[F_DT]
        for i in range(nr):
            wpos[i + 1, 0] = fpos[i, 0]
            wpos[i + 1, 1] = fpos[i, 1]
        _links(h, fs, ints, wpos, iu, ju, base, hh2, dc, hant, cells, valid, val, d_l, pw_l,
               strong, last_p, up)  # fmt: skip
        _components(n, iu, ju, up, comp)
        for a in range(n):
            reach[a] = comp[a] == comp[0]
        changed = False
        for a in range(n):
            if comp[a] != prev_comp[a]:
                changed = True
        if changed:
            # Topology changed: freeze what each node last heard of the nodes it just lost.
            for a in range(n):
                for b in range(n):
                    if prev_comp[a] == prev_comp[b] and comp[a] != comp[b]:
                        seen[a, b, 0] = prev_pos[b, 0]
                        seen[a, b, 1] = prev_pos[b, 1]
            for a in range(n):
                prev_comp[a] = comp[a]
        for a in range(n):
            prev_pos[a, 0] = wpos[a, 0]
            prev_pos[a, 1] = wpos[a, 1]
        ints[I_STEP] += 1
        done += 1
        k = ints[I_K]
        if ints[I_STEP] % ints[I_EVERY] == 0 and k < ints[I_NLOG]:
            log_t[k] = fs[F_T]
            log_reach[k] = reach[1]
            for i in range(nr):
                log_odo[k, i] = odo[i]
            for p in range(iu.shape[0]):
                log_pw[k, p] = pw_l[p]
                log_up[k, p] = up[p]
            log_tasks[k] = ints[I_TASKS]
            ints[I_K] = k + 1
    ints[I_STEPS_DONE] = done


@njit(cache=True, nogil=True)
def _ahead_ok(
    h: NDArray[np.float64],
    fs: NDArray[np.float64],
    fpos: NDArray[np.float64],
    tgt: NDArray[np.float64],
    wpos: NDArray[np.float64],
    reach: NDArray[np.bool_],
    ahead: NDArray[np.float64],
    hant: NDArray[np.float64],
) -> bool:
    """`ScienceAgent._ahead_check`: would R_o, `AHEAD_M` further along its path, still have
    a sufficient-rate link to a connected node? (`RadioMesh._link_ok_one`'s arithmetic.)"""
    mx = fpos[0, 0]
    my = fpos[0, 1]
    dx = tgt[0, 0] - mx
    dy = tgt[0, 1] - my
    nn = np.hypot(dx, dy)
    if nn < 1e-9:
        return True
    m = AHEAD_M if nn >= AHEAD_M else nn
    ax = mx + dx / nn * m
    ay = my + dy / nn * m
    q, thr, wl = fs[F_Q], fs[F_THR], fs[F_WL]
    pa = np.empty((1, 2))
    pb = np.empty((1, 2))
    ha = np.empty(1)
    hb = np.empty(1)
    out = np.empty(1, dtype=np.bool_)
    for k in range(wpos.shape[0]):
        if k == 1 or not reach[k]:
            continue
        base, ht2, hr2, dc, need = ahead[k, 0], ahead[k, 1], ahead[k, 2], ahead[k, 3], ahead[k, 4]
        bx = wpos[k, 0]
        by = wpos[k, 1]
        d = np.hypot(bx - ax, by - ay)
        ds = d if d > 1e-2 else 1e-2
        if ds >= dc:
            power = base * ht2 * hr2 / ds**4.0
        else:
            x = wl / (4.0 * math.pi * ds)
            power = base * (x * x)
        if not power >= need or not power >= thr:
            continue
        pa[0, 0] = (math.floor(ax / q) + 0.5) * q
        pa[0, 1] = (math.floor(ay / q) + 0.5) * q
        pb[0, 0] = (math.floor(bx / q) + 0.5) * q
        pb[0, 1] = (math.floor(by / q) + 0.5) * q
        ha[0] = hant[1]
        hb[0] = hant[k]
        los_rays(h, fs[F_X0], fs[F_Y0], fs[F_INV], fs[F_LOS_STEP], pa, pb, ha, hb, out)
        if out[0]:
            return True
    return False


@njit(cache=True, nogil=True)
def _bottleneck(
    n: int,
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    up: NDArray[np.bool_],
    caps: NDArray[np.float64],
) -> float:
    """Capacity of the widest route L -> R_o: the max over routes of the weakest hop (only
    min and max, so the same float as `mesh.widest_capacity`)."""
    best = np.zeros(n)
    best[0] = math.inf
    for _ in range(n):
        for k in range(iu.shape[0]):
            if not up[k]:
                continue
            a, b, c = iu[k], ju[k], caps[k]
            va = best[a] if best[a] < c else c
            if va > best[b]:
                best[b] = va
            vb = best[b] if best[b] < c else c
            if vb > best[a]:
                best[a] = vb
    return best[1]


@njit(cache=True, nogil=True)
def _widest(
    n: int,
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    up: NDArray[np.bool_],
    pw: NDArray[np.float64],
    rate_scale: float,
    noise: float,
) -> float:
    """Bottleneck capacity (bit/s) of the widest route L -> R_o over the links up."""
    caps = np.empty(iu.shape[0])
    for k in range(iu.shape[0]):
        caps[k] = rate_scale * math.log2(1.0 + pw[k] / noise) if up[k] else 0.0
    return _bottleneck(n, iu, ju, up, caps)


class RunLog:
    """The 1 Hz samples the kernel writes (`run_controller`'s log rows 1..n-1)."""

    def __init__(self, n_log: int, n_robots: int, n_pairs: int) -> None:
        self.t = np.zeros(n_log)
        self.reach = np.zeros(n_log, dtype=np.bool_)
        self.odo = np.zeros((n_log, n_robots))
        self.power = np.zeros((n_log, n_pairs))
        self.up = np.zeros((n_log, n_pairs), dtype=np.bool_)
        self.tasks = np.zeros(n_log, dtype=np.int64)


class WorldKernel:
    """Steps one `World` with the compiled loop; the world's Python objects stay current.

    After every `advance` the world's link table, components, reachability, time and the
    fleet are those the Python steps would have left; the mesh's plain-Python LOS cache is
    written back by `release` (called by `World.step` before a Python step)."""

    def __init__(self, world: World, every: int = 10, n_log: int = 0) -> None:
        if not world.kernel_eligible:
            raise SimulationParameterError(
                f"the world kernel covers up to {SMALL_LIMIT} nodes, this world has {world.n}"
            )
        self.w = world
        m, f, t = world.mesh, world.fleet, world.terrain
        self.h = np.ascontiguousarray(t.heights, dtype=np.float64)
        ny, nx = t.shape
        fs = np.zeros(N_FS)
        fs[F_T], fs[F_DT] = world.t, world.dt
        fs[F_X0], fs[F_Y0], fs[F_INV] = t.x0, t.y0, 1.0 / t.resolution_m
        fs[F_LOS_STEP] = t.resolution_m / 2.0
        fs[F_RMAX], fs[F_CMAX] = ny - 1.000001, nx - 1.000001
        fs[F_FRIIS], fs[F_THR], fs[F_Q] = m._friis, m.threshold_w, m.los_tolerance_m
        fs[F_RATE_SCALE], fs[F_NOISE] = m._rate_scale, m._noise_w
        fs[F_WL] = m.wavelength
        # R_o's (node 1) sufficient-rate link constants to every node, for the look-ahead.
        self.ahead = np.array([m.link_consts(1, k, need_rate=True) for k in range(world.n)])
        self.fs = fs
        self.ints = np.zeros(N_INTS, dtype=np.int64)
        self.ints[I_EVERY] = max(every, 1)
        self.ints[I_NLOG] = n_log
        self.ints[I_K] = 1  # row 0 is the start, logged by the caller
        self.log = RunLog(max(n_log, 1), f.n, len(m._iu))
        self.iu = m._iu.astype(np.int64)
        self.ju = m._ju.astype(np.int64)
        self.base = np.ascontiguousarray(m._base, dtype=np.float64)
        self.hh2 = np.ascontiguousarray(m._hh2, dtype=np.float64)
        self.dc = np.ascontiguousarray(m._dc, dtype=np.float64)
        self.hant = np.ascontiguousarray(m.height, dtype=np.float64)
        self.prev_comp = np.array(world._prev_comp, dtype=np.int64)
        self.prev_pos = np.array(world._prev_pos, dtype=np.float64)
        self.comp = np.array(world.comp, dtype=np.int64)
        self.reach = np.array(world.reach, dtype=np.bool_)
        self._from_mesh()
        self._path_gen = -1
        self.pbuf = np.zeros((f.n, 1, 2))
        self.phead = np.zeros(f.n, dtype=np.int64)
        self.plen = np.zeros(f.n, dtype=np.int64)
        self.no_mask = np.zeros(f.n, dtype=np.bool_)
        self.lc = np.zeros((f.n, 2))

    # --- the mesh's plain-Python state <-> arrays ----------------------------------------
    def _from_mesh(self) -> None:
        m = self.w.mesh
        self.cells = np.array(m._cells_l, dtype=np.int64).reshape(-1, 2)
        self.valid = np.array(m._valid_l, dtype=np.bool_)
        self.val = np.array(m._val_l, dtype=np.bool_)
        self.d_l = np.array(m._d_l, dtype=np.float64)
        self.pw_l = np.array(m._pw_l, dtype=np.float64)
        self.strong = np.array(m._strong_l, dtype=np.bool_)
        self.last_p = np.zeros((self.w.n, 2))
        if len(m._last_p) == self.w.n:
            self.last_p[:] = m._last_p
            self.ints[I_LASTP] = 1
        self.up = self.val & self.strong

    def release(self) -> None:
        """Write the LOS cache and the last positions back to the mesh (for a Python step)."""
        m = self.w.mesh
        m._cells_l = [(int(x), int(y)) for x, y in self.cells.tolist()]
        m._valid_l = self.valid.tolist()
        m._val_l = self.val.tolist()
        m._d_l = self.d_l.tolist()
        m._pw_l = self.pw_l.tolist()
        m._strong_l = self.strong.tolist()
        m._last_p = self.last_p.tolist() if self.ints[I_LASTP] else []
        m._last_table = None  # rebuilt by the next Python step from the same state
        self.w._prev_comp = self.prev_comp.copy()
        self.w._prev_pos = self.prev_pos.copy()
        self.w.fleet._z_exact = bool(self.ints[I_ZEXACT])

    def _paths_in(self) -> None:
        f = self.w.fleet
        if f.path_gen == self._path_gen:
            return
        paths = f._paths
        longest = max(1, *(len(p) for p in paths))
        self.pbuf = np.zeros((f.n, longest, 2))
        for i, p in enumerate(paths):
            if p:
                self.pbuf[i, : len(p)] = p
        self.phead[:] = 0
        self.plen[:] = [len(p) for p in paths]
        self._path_gen = f.path_gen

    def advance(self, max_steps: int, watch: Watch | None = None, tasks: int = 0) -> int:
        """Run the next step and, while `watch` says the controller would not act, the steps
        after it (at most `max_steps`); returns how many steps ran."""
        if max_steps < 1:
            return 0
        w, f = self.w, self.w.fleet
        self._paths_in()
        head0 = self.phead.copy()
        fs, ints = self.fs, self.ints
        fs[F_T] = w.t
        ints[I_ZEXACT] = int(f._z_exact)
        ints[I_TASKS] = tasks
        lc_mask = self.no_mask
        reach_watch = np.zeros(w.n, dtype=np.bool_)
        moving_watch = np.zeros(f.n, dtype=np.bool_)
        ints[I_WATCH_GOAL] = ints[I_WATCH_SLOW] = ints[I_AHEAD_ON] = ints[I_AHEAD_UPD] = 0
        if watch is None:
            steps = 1
            fs[F_WAKE] = -math.inf
        else:
            steps = max_steps
            fs[F_WAKE] = watch.wake_t
            if watch.reach:
                reach_watch[:] = True if watch.reach_mask is None else watch.reach_mask
            if watch.moving:
                moving_watch[:] = True if watch.moving_mask is None else watch.moving_mask
            if watch.goal is not None:
                ints[I_WATCH_GOAL] = 1
                fs[F_GX], fs[F_GY] = watch.goal
                fs[F_GTOL] = watch.goal_tol_m
            if watch.slow_bps is not None:
                ints[I_WATCH_SLOW] = 1
                fs[F_SLOW_BPS] = watch.slow_bps
                ints[I_SLOW] = int(w.capacity_to(1) < watch.slow_bps)
            if watch.ahead is not None:
                ints[I_AHEAD_ON] = 1
                fs[F_AHEAD_T], fs[F_ATX], fs[F_ATY] = watch.ahead[:3]
                ints[I_AHEAD_OK] = int(watch.ahead[3] != 0.0)
            if watch.last_connected_mask is not None and watch.last_connected is not None:
                lc_mask = watch.last_connected_mask
                self.lc[:] = watch.last_connected
        advance_steps(
            steps, self.h, fs, ints,
            f.pos, f.target, f.moving, f.max_speed, f.speed_cap, f.energy_per_m, f.odometer,
            f.surface_odometer, f.energy, f._z, self.pbuf, self.phead, self.plen,
            self.iu, self.ju, self.base, self.hh2, self.dc, self.hant, self.cells, self.valid,
            self.val, self.d_l, self.pw_l, self.strong, self.last_p, self.up,
            w._pos, self.comp, self.reach, self.prev_comp, self.prev_pos, w.seen_pos,
            reach_watch, self.reach.copy(), moving_watch, f.moving.copy(), lc_mask, self.lc,
            self.ahead,
            self.log.t, self.log.reach, self.log.odo, self.log.power, self.log.up,
            self.log.tasks,
        )  # fmt: skip
        done = int(ints[I_STEPS_DONE])
        for i in np.flatnonzero(self.phead != head0).tolist():
            del f._paths[i][: int(self.phead[i] - head0[i])]
        w.t = float(fs[F_T])
        f._z_exact = bool(ints[I_ZEXACT])
        self._publish()
        if watch is not None and watch.last_connected is not None and done > 1:
            watch.last_connected[:] = self.lc
        if watch is not None and watch.ahead is not None and ints[I_AHEAD_UPD]:
            watch.ahead[:3] = fs[F_AHEAD_T], fs[F_ATX], fs[F_ATY]
        return done

    def _publish(self) -> None:
        """The world's Python view of the state after the kernel's last step."""
        w = self.w
        m = w.mesh
        up = self.up.copy()  # LOS and up are one array, as `_links_small` makes them
        w.table = LinkTable(
            w.n, m._iu, m._ju, self.d_l.copy(), self.pw_l.copy(), up, up, m._rate_scale,
            m._noise_w,
        )  # fmt: skip
        w.comp = self.comp.copy()
        w.reach = self.reach.copy()
        w._cap_cache = None
        w._hops_cache = None

    @property
    def idle_steps(self) -> int:
        return int(self.ints[I_IDLE])

    @property
    def logged(self) -> int:
        """Log rows written so far (row 0 included)."""
        return int(self.ints[I_K])

    def capacities_mbps(self) -> NDArray[np.float64]:
        """R_o's widest-route capacity (Mb/s) of every logged row, 0 where unreachable: the
        same expression as `LinkTable.capacity_bps` and the same max-min as
        `widest_capacity`, for the whole log at once."""
        lg, m = self.log, self.w.mesh
        caps = np.where(lg.up, m._rate_scale * np.log2(1.0 + lg.power / m._noise_w), 0.0)
        out = np.zeros(len(lg.t))
        _widest_rows(self.w.n, self.iu, self.ju, lg.up, caps, lg.reach, out)
        return out / 1e6


@njit(cache=True, nogil=True)
def _widest_rows(
    n: int,
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    up: NDArray[np.bool_],
    caps: NDArray[np.float64],
    reach: NDArray[np.bool_],
    out: NDArray[np.float64],
) -> None:
    """Bottleneck capacity L -> R_o of each row, 0 where R_o is unreachable."""
    for r in range(caps.shape[0]):
        out[r] = _bottleneck(n, iu, ju, up[r], caps[r]) if reach[r] else 0.0


@njit(cache=True, nogil=True)
def _segment_clear(
    slope: NDArray[np.float64],
    bounds: NDArray[np.float64],
    lim: float,
    ax: float,
    ay: float,
    bx: float,
    by: float,
    n: int,
) -> bool:
    """`Planner._short_segment_clear`: every sample on the raster and within the slope limit.
    bounds = (x_min, y_min, x_max, y_max, x0, y0, resolution)."""
    x_min, y_min, x_max, y_max, x0, y0, res = (
        bounds[0], bounds[1], bounds[2], bounds[3], bounds[4], bounds[5], bounds[6],
    )  # fmt: skip
    ny, nx = slope.shape
    dx = bx - ax
    dy = by - ay
    step = 1.0 / n
    for i in range(n + 1):
        t = 1.0 if i == n else i * step + 0.0
        x = ax + dx * t
        y = ay + dy * t
        if not (x_min <= x <= x_max and y_min <= y <= y_max):
            return False
        r = min(max(round((y - y0) / res), 0), ny - 1)
        c = min(max(round((x - x0) / res), 0), nx - 1)
        if not slope[r, c] <= lim:
            return False
    return True


@njit(cache=True, nogil=True)
def fba_control(
    wpos: NDArray[np.float64],
    comp: NDArray[np.int64],
    seen: NDArray[np.float64],
    iu: NDArray[np.int64],
    ju: NDArray[np.int64],
    up: NDArray[np.bool_],
    reach: NDArray[np.bool_],
    last_force: NDArray[np.float64],
    consts: NDArray[np.float64],
    slope: NDArray[np.float64],
    bounds: NDArray[np.float64],
    goals: NDArray[np.float64],
    act: NDArray[np.int64],
) -> None:
    """One FBA control period (`ForceBased.force_on` and the relays' goals, same floats).

    consts = (k_a, k_r, OR, TR, 1/TR^2, 1/OR^2, goal box x_lo, y_lo, x_hi, y_hi, slope
    limit, half pixel, max short samples). act[k]: 0 no move (|f| < 5 cm), 1 straight path
    to goals[k] (clear), 2 the Python planner must plan it (a detour, or off the raster)."""
    n = wpos.shape[0]
    k_a, k_r, opt, reach_m, inv_reach2, inv_opt2 = (
        consts[0], consts[1], consts[2], consts[3], consts[4], consts[5],
    )  # fmt: skip
    lo_x, lo_y, hi_x, hi_y, lim, half_px = (
        consts[6], consts[7], consts[8], consts[9], consts[10], consts[11],
    )  # fmt: skip
    short = int(consts[12])
    nb = np.zeros(n, dtype=np.bool_)
    for k in range(2, n):
        if reach[k]:
            nb[:] = False
            nb[0] = True
            nb[1] = True
            for p in range(iu.shape[0]):
                if up[p] and (iu[p] == k or ju[p] == k):
                    nb[ju[p] if iu[p] == k else iu[p]] = True
            nb[k] = False
            me_x = wpos[k, 0]
            me_y = wpos[k, 1]
            fx = 0.0
            fy = 0.0
            first = True
            for j in range(n):
                if not nb[j]:
                    continue
                if comp[k] == comp[j]:
                    ox = wpos[j, 0]
                    oy = wpos[j, 1]
                else:
                    ox = seen[k, j, 0]
                    oy = seen[k, j, 1]
                dx = ox - me_x
                dy = oy - me_y
                d = np.hypot(dx, dy)
                dd = d if d > 1e-2 else 1e-2
                if dd > opt:
                    f = k_a * (1.0 / (dd * dd) - inv_reach2)
                else:
                    f = k_r * (inv_opt2 - 1.0 / (dd * dd))
                if d > reach_m:
                    f = abs(f)
                if d > 1e-9:
                    ux = dx / d
                    uy = dy / d
                else:
                    ux = 0.0
                    uy = 0.0
                if first:
                    fx = f * ux
                    fy = f * uy
                    first = False
                else:
                    fx += f * ux
                    fy += f * uy
            last_force[k, 0] = fx
            last_force[k, 1] = fy
        fx = last_force[k, 0]
        fy = last_force[k, 1]
        if np.hypot(fx, fy) < 0.05:
            act[k] = 0
            continue
        px = wpos[k, 0]
        py = wpos[k, 1]
        gx = min(max(px + fx, lo_x), hi_x)
        gy = min(max(py + fy, lo_y), hi_y)
        goals[k, 0] = gx
        goals[k, 1] = gy
        act[k] = 2
        inside = (
            bounds[0] <= px <= bounds[2] and bounds[1] <= py <= bounds[3]
            and bounds[0] <= gx <= bounds[2] and bounds[1] <= gy <= bounds[3]
        )  # fmt: skip
        if not inside:
            continue
        ns = max(math.ceil(np.hypot(gx - px, gy - py) / half_px), 1)
        if ns <= short and _segment_clear(slope, bounds, lim, px, py, gx, gy, ns):
            act[k] = 1
