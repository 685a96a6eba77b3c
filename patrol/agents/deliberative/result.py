"""What a solver returns, and the bookkeeping every anytime solver shares."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from collections.abc import Callable, Sequence

from ..plan import Plan
from ..timing import TimeTable


@dataclass
class Result:
    """The best plan found, what is known of the optimum, and how the search got there."""

    plan: Plan | None
    """None when no plan doing every pending target exists (or none was found in time)."""
    lower_bound: float
    optimal: bool
    trace: list[tuple[float, float]]
    """(elapsed s, makespan) at each improvement."""
    method: str
    runtime: float
    stats: dict = field(default_factory=dict)
    message: str = ""

    @property
    def makespan(self) -> float:
        return self.plan.makespan if self.plan is not None else math.inf

    @property
    def gap(self) -> float:
        """(makespan - lower bound) / makespan; 0 when proved optimal."""
        if self.plan is None or self.makespan == 0:
            return 0.0 if self.optimal else math.inf
        return max(0.0, (self.makespan - self.lower_bound) / self.makespan)

    def to_json(self) -> dict:
        out = {
            "method": self.method,
            "makespan": self.makespan if self.plan is not None else None,
            "lower_bound": self.lower_bound,
            "gap": self.gap if self.plan is not None else None,
            "optimal": self.optimal,
            "routes": {}, "drone_times": {},
            "trace": [[round(t, 6), m] for t, m in self.trace],
            "runtime": self.runtime,
            "stats": self.stats,
        }
        if self.plan is not None:
            out.update(self.plan.to_json())
        if self.message:
            out["message"] = self.message
        return out


OnImprovement = Callable[[Plan, float], None]
"""Called with each better plan and the current lower bound."""


class Infeasible(Exception):
    """No plan can do every pending target with the drones left."""


class Search:
    """The incumbent, the clock and the stop signal of one anytime solve."""

    def __init__(self, table: TimeTable, time_limit: float, stop: threading.Event | None,
                 on_improvement: OnImprovement | None):
        self.table = table
        self.started = time.perf_counter()
        self.deadline = self.started + max(0.0, time_limit)
        self.stop = stop
        self.on_improvement = on_improvement
        self.routes: list[list[int]] | None = None
        self.costs: list[float] = []
        self.best = math.inf
        self.lower_bound = 0.0
        self.trace: list[tuple[float, float]] = []

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    @property
    def remaining(self) -> float:
        return self.deadline - time.perf_counter()

    def should_stop(self) -> bool:
        return (self.stop is not None and self.stop.is_set()) or time.perf_counter() >= self.deadline

    def offer(self, routes: Sequence[Sequence[int]]) -> bool:
        """Keep ``routes`` if they beat the incumbent (makespan, then total time); True if kept."""
        table = self.table
        costs = [table.route_cost(k, list(r)) for k, r in enumerate(routes)]
        if any(c > e + 1e-9 for c, e in zip(costs, table.endurance)):
            return False
        makespan = max(costs, default=0.0)
        better = makespan < self.best - 1e-9 or (
            makespan <= self.best + 1e-9 and self.routes is not None and sum(costs) < sum(self.costs) - 1e-9)
        if not better:
            return False
        improved = makespan < self.best - 1e-9
        self.routes, self.costs = [list(r) for r in routes], costs
        self.best = min(self.best, makespan)
        if improved:
            self.trace.append((self.elapsed, makespan))
            if self.on_improvement is not None:
                self.on_improvement(Plan.from_indices(self.table, self.routes), self.lower_bound)
        return True

    def bound(self, value: float) -> None:
        self.lower_bound = max(self.lower_bound, value)

    def plan(self) -> Plan | None:
        return None if self.routes is None else Plan.from_indices(self.table, self.routes)

    def result(self, method: str, optimal: bool = False, message: str = "",
               stats: dict[str, int] | None = None) -> Result:
        plan = self.plan()
        lb = self.lower_bound
        if plan is not None and optimal:
            lb = plan.makespan
        return Result(plan=plan, lower_bound=min(lb, plan.makespan) if plan else lb, optimal=optimal,
                      trace=list(self.trace), method=method, runtime=self.elapsed, stats=dict(stats or {}),
                      message=message)
