"""One entry point for every solver: ``solve(problem, method, time_limit, stop, on_improvement)``."""

from __future__ import annotations

import math
import threading

import numpy as np

from ..problem import Problem
from ..timing import TimeTable, time_table
from .exact import MAX_TARGETS, exact
from .greedy import greedy
from .lns import lns
from .result import Infeasible, OnImprovement, Result, Search

METHODS = ("greedy", "exact", "lns", "auto")
AUTO_EXACT_TARGETS = 18
"""Up to this many pending targets, ``auto`` proves the optimum (well under a second per drone group)."""


def trivial_bound(table: TimeTable) -> float:
    """Every airborne drone must land, and every target needs some drone to fly out to it and back."""
    bound = float(table.empty.max(initial=0.0))
    if table.n_targets:
        alone = np.where(table.allowed, table.start + table.land, np.inf)
        bound = max(bound, float(alone.min(axis=0).max()))
    return bound


def solve(problem: Problem | TimeTable, method: str = "auto", time_limit: float = 10.0,
          stop: threading.Event | None = None, on_improvement: OnImprovement | None = None,
          seed: int = 0) -> Result:
    """Plan ``problem`` within ``time_limit`` seconds or until ``stop`` is set.

    ``on_improvement(plan, lower_bound)`` is called with every better plan as it is found, so a
    caller can act on the best plan so far at any moment.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")
    if not (isinstance(time_limit, (int, float)) and time_limit >= 0 and not math.isnan(time_limit)):
        raise ValueError(f"time limit must be a number of seconds >= 0, got {time_limit!r}")
    table = problem if isinstance(problem, TimeTable) else time_table(problem)
    if method == "auto":
        method = "exact" if table.n_targets <= AUTO_EXACT_TARGETS else "lns"
    search = Search(table, time_limit, stop, on_improvement)
    if table.n_drones == 0:
        if table.n_targets:
            return search.result(method, message="no drone is left to do the pending targets")
        search.offer([])
        return search.result(method, optimal=True)
    search.bound(trivial_bound(table))
    try:
        if method == "greedy":
            routes = greedy(table)
            if routes is None:
                return search.result(method, message="greedy could not place every target")
            search.offer(routes)
            return search.result(method)
        if method == "exact":
            optimal, message = exact(search)
            return search.result(method, optimal=optimal, message=message)
        stats = lns(search, seed=seed)
        return search.result(method, optimal=search.best <= search.lower_bound + 1e-9, stats=stats)
    except Infeasible as e:
        return search.result(method, message=str(e))


__all__ = ["solve", "METHODS", "MAX_TARGETS", "Result"]
