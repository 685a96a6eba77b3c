"""CP-SAT as a neighbourhood solver: re-insert freed targets into a few routes, optimally.

The routes' targets that are not freed stay as fixed chains (the paper keeps route, prev and next of
the tasks it does not free); CP-SAT places the freed targets and re-orders the chains, one circuit
per drone (``add_circuit``), a makespan variable, the incumbent as hint.
"""

from __future__ import annotations

import math

from typing import TYPE_CHECKING

import numpy as np

from ..timing import TimeTable

if TYPE_CHECKING:
    from ortools.sat.python import cp_model

SCALE = 1000.0
"""CP-SAT works on integers: times in milliseconds."""


def relatedness(table: TimeTable) -> np.ndarray:
    """(N, N) flight time between two targets both ways, the fastest drone's: small = related."""
    both = table.arc + np.transpose(table.arc, (0, 2, 1))
    r = both.min(axis=0)
    np.fill_diagonal(r, 0.0)
    return r


def _chains(route: list[int], freed: set[int]) -> list[list[int]]:
    """The route's runs of kept targets."""
    out: list[list[int]] = []
    run: list[int] = []
    for t in route:
        if t in freed:
            if run:
                out.append(run)
            run = []
        else:
            run.append(t)
    if run:
        out.append(run)
    return out


def repair(table: TimeTable, routes: list[list[int]], drones: list[int], freed: set[int],
           floor: float, time_limit: float, seed: int = 0) -> dict[int, list[int]] | None:
    """Best re-insertion of ``freed`` into the routes of ``drones`` (CP-SAT), or None if none found.

    ``floor`` is the makespan of the drones left out: the objective is max(floor, their makespan),
    then their total time.
    """
    from ortools.sat.python import cp_model  # here: OR-Tools (and pandas) take a quarter second to import

    model = cp_model.CpModel()
    visits: dict[int, list] = {t: [] for t in freed}
    costs, graphs = [], {}
    horizon = int(math.ceil(float(table.endurance[drones].max()) * SCALE)) + 1
    z = model.new_int_var(int(math.floor(floor * SCALE)), horizon, "makespan")
    hint_arcs: set = set()
    for k in drones:
        chains = _chains(routes[k], freed)
        free = [t for t in sorted(freed) if table.allowed[k, t]]
        nodes = [(c[0], c[-1]) for c in chains] + [(t, t) for t in free]
        internal = sum(table.arc[k, a, b] for c in chains for a, b in zip(c[:-1], c[1:]))
        arcs: list[tuple[int, int, cp_model.IntVar]] = []
        terms: list[tuple[int, cp_model.IntVar]] = []

        def lit(u: int, v: int, cost: float, arcs: list = arcs, terms: list = terms) -> cp_model.IntVar:
            x = model.new_bool_var("")
            arcs.append((u, v, x))
            if cost:
                terms.append((int(round(cost * SCALE)), x))
            return x

        # Node 0 is the drone's start/landing; node i >= 1 is nodes[i - 1].
        succ = {}
        for i, (first, last) in enumerate(nodes, 1):
            succ[(0, i)] = lit(0, i, table.start[k, first])
            succ[(i, 0)] = lit(i, 0, table.land[k, last])
            for j, (first2, _) in enumerate(nodes, 1):
                if i != j and np.isfinite(table.arc[k, last, first2]):
                    succ[(i, j)] = lit(i, j, table.arc[k, last, first2])
        if not chains:
            succ[(0, 0)] = lit(0, 0, table.empty[k])
        skip = {}
        for i, t in enumerate(free, len(chains) + 1):
            skip[t] = lit(i, i, 0.0)
            visits[t].append(skip[t].negated())
        model.add_circuit(arcs)
        if not chains:  # an idle drone: its free targets must not make a circuit of their own
            for t in free:
                model.add_implication(succ[(0, 0)], skip[t])
        drops = [skip[t].negated() for t in free if table.is_drop[t]]
        kept_drops = int(sum(table.is_drop[t] for c in chains for t in c))
        if drops:
            model.add(sum(drops) <= int(table.balls[k]) - kept_drops)
        cost = model.new_int_var(0, horizon, f"cost{k}")
        model.add(cost == int(round(internal * SCALE)) + sum(c * x for c, x in terms))
        model.add(cost <= int(math.floor(float(table.endurance[k]) * SCALE)))
        model.add(z >= cost)
        costs.append(cost)
        graphs[k] = (nodes, succ, skip)
        # The incumbent, as a hint: follow the route through its chains and freed targets.
        index = {n: i for i, n in enumerate(nodes, 1)}
        prev = 0
        pos = 0
        route = routes[k]
        while pos < len(route):
            t = route[pos]
            if t in freed:
                node = index[(t, t)]
                pos += 1
            else:
                chain = next(c for c in chains if c[0] == t)
                node = index[(chain[0], chain[-1])]
                pos += len(chain)
            hint_arcs.add((k, prev, node))
            prev = node
        hint_arcs.add((k, prev, 0))
        for t in free:
            if t not in route:
                hint_arcs.add((k, index[(t, t)], index[(t, t)]))
    for options in visits.values():
        if not options:
            return None
        model.add_exactly_one(options)
    for k, (_nodes, succ, _skip) in graphs.items():
        for (u, v), x in succ.items():
            model.add_hint(x, (k, u, v) in hint_arcs)
    model.minimize((len(drones) + 1) * 10 * z + sum(costs))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.01, time_limit)
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = seed
    status = solver.solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return None
    out = {}
    for k, (nodes, succ, _skip) in graphs.items():
        chain_at = {c[0]: c for c in _chains(routes[k], freed)}
        nxt = {u: v for (u, v), x in succ.items() if u != v and solver.boolean_value(x)}
        route, node = [], nxt.get(0, 0)
        while node != 0:
            first, last = nodes[node - 1]
            route.extend(chain_at.get(first, [first]))
            node = nxt[node]
        out[k] = route
    return out


