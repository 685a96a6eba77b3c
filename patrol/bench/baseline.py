"""The baseline to beat: OR-Tools routing with a global span cost and guided local search.

The same TIME_{k,i,j} (one transit matrix per drone), endurance as the capacity of a time
dimension, balls as a capacity dimension, camera targets restricted to camera drones; the makespan
is the global span of the time dimension. This is how the min-max vehicle routing problem is
usually put to OR-Tools.
"""

from __future__ import annotations

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from ..agents.timing import TimeTable

SCALE = 1000.0
BIG = 10**12


def ortools_routing(table: TimeTable, time_limit: float, span_coefficient: int = 100) -> list[list[int]] | None:
    """Target positions per drone found by OR-Tools routing in ``time_limit`` s (None if none)."""
    n, m = table.n_targets, table.n_drones
    manager = pywrapcp.RoutingIndexManager(n + 2, m, [n] * m, [n + 1] * m)
    routing = pywrapcp.RoutingModel(manager)
    transits = []
    for k in range(m):
        mat = table.matrix(k)
        mat = np.where(np.isfinite(mat), np.rint(mat * SCALE), BIG).astype(np.int64)
        np.fill_diagonal(mat, 0)
        index = routing.RegisterTransitMatrix(mat.tolist())
        routing.SetArcCostEvaluatorOfVehicle(index, k)
        transits.append(index)
    capacity = [int(e * SCALE) for e in table.endurance]
    routing.AddDimensionWithVehicleTransitAndCapacity(transits, 0, capacity, True, "time")
    time = routing.GetDimensionOrDie("time")
    time.SetGlobalSpanCostCoefficient(span_coefficient)
    if table.is_drop.any():
        demand = routing.RegisterUnaryTransitVector([int(d) for d in table.is_drop] + [0, 0])
        routing.AddDimensionWithVehicleCapacity(demand, 0, [int(b) for b in table.balls], True, "balls")
    for j in range(n):
        for k in range(m):
            if not table.allowed[k, j]:
                routing.VehicleVar(manager.NodeToIndex(j)).RemoveValue(k)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(time_limit * 1000))
    solution = routing.SolveWithParameters(params)
    if solution is None:
        return None
    routes = []
    for k in range(m):
        route, index = [], solution.Value(routing.NextVar(routing.Start(k)))
        while not routing.IsEnd(index):
            route.append(manager.IndexToNode(index))
            index = solution.Value(routing.NextVar(index))
        routes.append(route)
    return routes
