"""Greedy construction: regret insertion for the min-max objective, in milliseconds.

Targets are inserted one at a time, each at the position of the drone where the drone's new time
is smallest; the target inserted next is the one with the largest regret (how much worse its
second-best drone would be), so that targets with one good option get it before it is taken.
It gives the LNS its start and the exact method its first incumbent, is the ``greedy`` method of
:func:`.solve.solve` (a plan at once), and is the feasibility test of the generated benchmark
instances. (The reactive rule is not built on it: it is :func:`patrol.agents.decision.soonest_target`.)
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..timing import TimeTable


def insertion_costs(table: TimeTable, k: int, matrix: np.ndarray, route: list[int], cost: float,
                    candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each candidate target: drone k's new time with it at its best place, and that place."""
    n = table.n_targets
    seq = np.array([n, *route, n + 1])
    prev, nxt = seq[:-1], seq[1:]
    delta = matrix[prev][:, candidates] + matrix[candidates][:, nxt].T - matrix[prev, nxt][:, None]
    pos = np.argmin(delta, axis=0)
    return cost + delta[pos, np.arange(len(candidates))], pos


def insert_all(table: TimeTable, routes: list[list[int]], targets: Iterable[int],
               matrices: list[np.ndarray] | None = None) -> list[list[int]] | None:
    """Insert ``targets`` into ``routes`` (modified in place) by regret; None if one does not fit."""
    m = table.n_drones
    matrices = matrices or [table.matrix(k) for k in range(m)]
    costs = np.array([table.route_cost(k, r) for k, r in enumerate(routes)])
    drops = np.array([int(table.is_drop[r].sum()) if r else 0 for r in routes])
    left = np.array(sorted(targets), dtype=int)
    while len(left):
        new = np.full((m, len(left)), np.inf)
        where = np.zeros((m, len(left)), int)
        for k in range(m):
            ok = table.allowed[k, left] & (~table.is_drop[left] | (drops[k] < table.balls[k]))
            if not ok.any():
                continue
            c, p = insertion_costs(table, k, matrices[k], routes[k], costs[k], left)
            c[~ok | (c > table.endurance[k] + 1e-9)] = np.inf
            new[k], where[k] = c, p
        if m == 1:
            best, second = new[0], np.full(len(left), np.inf)
        else:
            two = np.partition(new, 1, axis=0)
            best, second = two[0], two[1]
        if not np.isfinite(best).all():
            return None
        # Largest regret first; an option lost (second = inf) is the most urgent of all.
        regret = np.where(np.isfinite(second), second - best, np.inf)
        u = int(np.lexsort((-best, -regret))[0])
        k = int(np.argmin(new[:, u]))
        t = int(left[u])
        routes[k].insert(int(where[k, u]), t)
        costs[k] = new[k, u]
        drops[k] += int(table.is_drop[t])
        left = np.delete(left, u)
    return routes


def greedy(table: TimeTable) -> list[list[int]] | None:
    """A first plan (target positions per drone), or None if greedy cannot place every target."""
    return insert_all(table, [[] for _ in range(table.n_drones)], range(table.n_targets))
