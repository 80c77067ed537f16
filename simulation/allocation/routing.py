"""Centralised allocation as a multi-vehicle routing problem solved by OR-Tools.

Vehicles are robots, each starting where it will be when its current job ends; routes are
open (every vehicle ends at a dummy node reached at zero cost), so a route is the ordered job
queue of one robot. Arc costs may differ per robot (the market cost depends on the datasheet):
robots sharing a cost class share one transit callback. A job a robot cannot do is closed to
it with `SetAllowedVehiclesForIndex`. Costs are integers (the caller scales them).

First solution: PATH_CHEAPEST_ARC; improvement: GREEDY_DESCENT (deterministic, stops at a
local optimum) for the in-simulation planner, GUIDED_LOCAL_SEARCH with a time limit when a
better answer is worth the time (optimality study).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from ortools.constraint_solver import pywrapcp, routing_enums_pb2
from pydantic import BaseModel, ConfigDict

from mob.simulation.allocation.errors import AllocationConfigError, SolverError

log = logging.getLogger(__name__)

Search = Literal["greedy", "guided"]


class RoutingSolution(BaseModel):
    """Routes (task indices per vehicle, in visiting order) and the solver's objective."""

    model_config = ConfigDict(frozen=True)

    routes: tuple[tuple[int, ...], ...]
    objective: int
    solve_ms: float


def solve_routes(
    cost_by_class: Sequence[NDArray[np.int64]],
    vehicle_class: Sequence[int],
    allowed: Sequence[Sequence[int]],
    *,
    search: Search = "greedy",
    time_limit_ms: int = 1000,
) -> RoutingSolution:
    """Assign and order `len(allowed)` tasks over `len(vehicle_class)` vehicles.

    Node numbering in every cost matrix: 0..V-1 vehicle starts, V..V+N-1 tasks, V+N the end.
    `cost_by_class[c][a, b]` is the integer cost of going from node a to node b and doing b.
    """
    n_v = len(vehicle_class)
    n_t = len(allowed)
    size = n_v + n_t + 1
    if n_v < 1:
        raise AllocationConfigError("vehicle_class: need at least one vehicle")
    for c, m in enumerate(cost_by_class):
        if m.shape != (size, size):
            raise AllocationConfigError(f"cost_by_class[{c}] must be {size}x{size}, got {m.shape}")
    for i, a in enumerate(allowed):
        if not a:
            raise SolverError(f"task {i} has no vehicle allowed to do it")
    t0 = time.perf_counter()
    if n_t == 0:
        return RoutingSolution(routes=tuple(() for _ in range(n_v)), objective=0, solve_ms=0.0)
    end = size - 1
    manager = pywrapcp.RoutingIndexManager(size, n_v, list(range(n_v)), [end] * n_v)
    routing = pywrapcp.RoutingModel(manager)
    # Python lists index faster than numpy scalars inside the callback.
    tables = [m.tolist() for m in cost_by_class]
    callbacks: dict[int, int] = {}
    for v, c in enumerate(vehicle_class):
        if c not in callbacks:
            table = tables[c]

            def cb(i: int, j: int, table: list[list[int]] = table) -> int:
                return table[manager.IndexToNode(i)][manager.IndexToNode(j)]

            callbacks[c] = routing.RegisterTransitCallback(cb)
        routing.SetArcCostEvaluatorOfVehicle(callbacks[c], v)
    for t, vehicles in enumerate(allowed):
        if len(vehicles) < n_v:
            # -1 keeps "unperformed" in the domain the solver expects.
            var = routing.VehicleVar(manager.NodeToIndex(n_v + t))
            var.SetValues([-1, *(int(v) for v in vehicles)])
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GREEDY_DESCENT
        if search == "greedy"
        else routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    if search != "greedy":
        # Greedy descent stops at its local optimum by itself; a time limit there would make the
        # answer depend on the machine's load (a busy machine cut the search, or even found no
        # first solution, so the same seed gave different tables). Only the guided search, which
        # never stops on its own, gets one.
        params.time_limit.FromMilliseconds(int(time_limit_ms))
    sol = routing.SolveWithParameters(params)
    if sol is None:
        raise SolverError(f"OR-Tools found no assignment for {n_t} tasks on {n_v} vehicles")
    routes = []
    for v in range(n_v):
        idx = routing.Start(v)
        route = []
        idx = sol.Value(routing.NextVar(idx))
        while not routing.IsEnd(idx):
            route.append(manager.IndexToNode(idx) - n_v)
            idx = sol.Value(routing.NextVar(idx))
        routes.append(tuple(route))
    ms = (time.perf_counter() - t0) * 1000
    log.debug("routing %d tasks x %d vehicles: objective %d in %.1f ms", n_t, n_v,
              sol.ObjectiveValue(), ms)  # fmt: skip
    return RoutingSolution(routes=tuple(routes), objective=int(sol.ObjectiveValue()), solve_ms=ms)
