"""Running solvers for benchmarks: ours and OR-Tools routing side by side, one core each."""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..agents.deliberative import solve
from ..agents.mission import Mission
from ..agents.plan import Plan, validate
from ..agents.problem import Problem
from ..agents.timing import time_table
from .baseline import ortools_routing


@dataclass
class Run:
    """One solver on one instance: the makespan it reached and when."""

    makespan: float
    first: float
    """Seconds to the first valid plan."""
    best_at: float
    """Seconds to the best plan."""
    runtime: float
    lower_bound: float = 0.0
    optimal: bool = False
    trace: list | None = None


def run_patrol(mission: Mission, method: str, time_limit: float, seed: int = 0) -> Run:
    problem = Problem.initial(mission)
    started = time.perf_counter()
    table = time_table(problem)
    result = solve(table, method=method, time_limit=time_limit, seed=seed)
    runtime = time.perf_counter() - started
    if result.plan is None:
        raise RuntimeError(f"{mission.name}: {method} found no plan ({result.message})")
    errors = validate(problem, result.plan)
    if errors:
        raise RuntimeError(f"{mission.name}: {method} gave an invalid plan: {errors}")
    setup = runtime - result.runtime
    trace = [(t + setup, m) for t, m in result.trace]
    return Run(result.makespan, trace[0][0], trace[-1][0], runtime, result.lower_bound, result.optimal, trace)


def run_ortools(mission: Mission, time_limit: float) -> Run:
    problem = Problem.initial(mission)
    started = time.perf_counter()
    table = time_table(problem)
    routes = ortools_routing(table, time_limit)
    runtime = time.perf_counter() - started
    if routes is None:
        raise RuntimeError(f"{mission.name}: OR-Tools routing found no plan")
    plan = Plan.from_indices(table, routes)
    errors = validate(problem, plan)
    if errors:
        raise RuntimeError(f"{mission.name}: OR-Tools routing gave an invalid plan: {errors}")
    return Run(plan.makespan, float("nan"), float("nan"), runtime)


@contextmanager
def pool(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """Worker processes (spawned: OR-Tools keeps threads a fork would not carry over), all stopped on
    the way out, also when the bench is interrupted."""
    executor = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=multiprocessing.get_context("spawn"))
    try:
        yield executor
    except BaseException:
        workers = list(getattr(executor, "_processes", {}).values())
        executor.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            w.terminate()
        raise
    executor.shutdown()


def find_shared(*parts: str) -> Path | None:
    """A folder of the team's shared data (``shared/...`` beside the checkout), if it is there."""
    env = os.environ.get("PATROL_SHARED")
    candidates = [Path(env)] if env else []
    for start in (Path.cwd(), Path(__file__).resolve()):
        for parent in [start, *start.parents]:
            candidates.append(parent / "shared")
            candidates.append(parent.parent / "shared")
    for c in candidates:
        p = c.joinpath(*parts)
        if p.exists():
            return p
    return None
