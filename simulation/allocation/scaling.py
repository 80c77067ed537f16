"""Beyond the thesis: allocation quality and decision time per task as the market grows.

Static instances as in `optimality` (robots drawn from Table 4.7 at random positions, mapping
and imaging tasks on the hexagons of a disc that grows with the fleet). MB runs its sequential
auctions with the engine (sealed bids here, `rebid=False`: with hundreds of bidders the
descending rounds only lower the price, not who wins); ORT_mb solves the whole batch at once
with GREEDY_DESCENT under a time cap. Quality = total market cost of the allocation; the
ratio MB / ORT_mb > 1 means MB's allocation costs more.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mob.simulation.allocation.optimality import mb_allocation, ort_allocation, random_instance

log = logging.getLogger(__name__)


class ScalingRow(BaseModel):
    model_config = ConfigDict(frozen=True)

    n_robots: int
    n_tasks: int
    mb_cost: float
    ort_cost: float
    mb_over_ort: float
    mb_ms_per_task: float
    ort_ms_per_task: float
    max_tasks_per_robot_mb: int
    max_tasks_per_robot_ort: int


class ScalingConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    sizes: tuple[tuple[int, int], ...] = ((5, 10), (10, 20), (20, 40))
    seed: int = Field(default=0, ge=0)
    ort_time_limit_ms: int = Field(default=2000, ge=10)


FULL_SIZES: tuple[tuple[int, int], ...] = ((10, 20), (25, 50), (50, 100), (100, 200), (200, 400))


def run_scaling(cfg: ScalingConfig,
                progress: Callable[[int, int], None] | None = None) -> list[ScalingRow]:  # fmt: skip
    rows = []
    for k, (n_r, n_t) in enumerate(cfg.sizes):
        rng = np.random.default_rng([cfg.seed, 11, k])
        rings = max(3, math.ceil(math.sqrt(n_t)))
        inst = random_instance(n_r, n_t, rng, rings=rings)
        t0 = time.perf_counter()
        q_mb = mb_allocation(inst, [int(x) for x in rng.permutation(n_t)], rebid=False)
        mb_ms = (time.perf_counter() - t0) * 1000
        t0 = time.perf_counter()
        q_ort, _ = ort_allocation(inst, "greedy", cfg.ort_time_limit_ms)
        ort_ms = (time.perf_counter() - t0) * 1000
        mb, ort = inst.allocation_cost(q_mb), inst.allocation_cost(q_ort)
        rows.append(ScalingRow(
            n_robots=n_r, n_tasks=n_t, mb_cost=mb, ort_cost=ort, mb_over_ort=mb / ort,
            mb_ms_per_task=mb_ms / n_t, ort_ms_per_task=ort_ms / n_t,
            max_tasks_per_robot_mb=max(len(q) for q in q_mb),
            max_tasks_per_robot_ort=max(len(q) for q in q_ort),
        ))  # fmt: skip
        if progress is not None:
            progress(k + 1, len(cfg.sizes))
    return rows
