"""The solvers against brute force and each other, their anytime contract (improvements, stop) and errors."""

import itertools
import math
import threading

import pytest
from hypothesis import HealthCheck, given, settings

from patrol.agents.deliberative import solve
from patrol.agents.deliberative.exact import held_karp
from patrol.agents.plan import validate
from patrol.agents.problem import Problem
from patrol.agents.timing import time_table
from patrol.bench.instances import generate

from .strategies import problems


def brute_force(table) -> float:
    """Min over every assignment and every order of the max drone time (inf if none is valid)."""
    n, m = table.n_targets, table.n_drones
    best_order = {}

    def drone_best(k, subset):
        key = (k, subset)
        if key not in best_order:
            costs = [table.route_cost(k, list(p)) for p in itertools.permutations(subset)] or [float(table.empty[k])]
            best_order[key] = min(costs)
        return best_order[key]

    best = math.inf
    for assign in itertools.product(range(m), repeat=n):
        worst = 0.0
        for k in range(m):
            subset = tuple(j for j in range(n) if assign[j] == k)
            if not all(table.allowed[k, j] for j in subset) or sum(table.is_drop[list(subset)]) > table.balls[k]:
                worst = math.inf
                break
            c = drone_best(k, subset)
            if c > table.endurance[k] + 1e-9:
                worst = math.inf
                break
            worst = max(worst, c)
        best = min(best, worst)
    return best


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(max_targets=6, max_drones=3))
def test_exact_equals_brute_force_and_every_plan_is_valid(problem):
    table = time_table(problem)
    truth = brute_force(table)
    exact = solve(table, "exact", time_limit=30)
    if math.isinf(truth):
        assert exact.plan is None
        assert solve(table, "greedy").plan is None
        return
    assert exact.optimal and exact.plan is not None
    assert exact.makespan == pytest.approx(truth, rel=1e-9, abs=1e-9)
    assert exact.lower_bound == pytest.approx(truth, rel=1e-9, abs=1e-9)
    assert validate(problem, exact.plan) == []
    for method in ("greedy", "lns"):
        r = solve(table, method, time_limit=0.05)  # validity and bounds, not quality: a short budget
        if r.plan is not None:
            assert validate(problem, r.plan) == []
            assert r.makespan >= truth - 1e-6
            assert r.lower_bound <= truth + 1e-6


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(max_targets=12, max_drones=4))
def test_solvers_and_validator_agree_on_bigger_problems(problem):
    table = time_table(problem)
    results = {m: solve(table, m, time_limit=0.3) for m in ("greedy", "exact", "lns")}
    exact = results["exact"]
    for method, r in results.items():
        if r.plan is None:
            continue
        assert validate(problem, r.plan) == [], method
        assert r.trace == sorted(r.trace, key=lambda x: x[0])
        assert all(b[1] < a[1] for a, b in zip(r.trace, r.trace[1:]))  # each entry an improvement
        assert r.trace[-1][1] == pytest.approx(r.makespan)
        if exact.optimal and exact.plan is not None:
            assert r.makespan >= exact.makespan - 1e-6
    if results["greedy"].plan is not None:
        assert exact.plan is not None and results["lns"].plan is not None
        assert exact.makespan <= results["greedy"].makespan + 1e-9
        assert results["lns"].makespan <= results["greedy"].makespan + 1e-9


def test_held_karp_matches_permutations():
    table = time_table(Problem.initial(generate("MAV2-07", 3)))
    f = held_karp(table.start[0], table.arc[0], table.land[0], float(table.empty[0]))
    for mask in (0b1, 0b1011, 0b1111111, 0b1010101):
        subset = [j for j in range(7) if mask >> j & 1]
        best = min(table.route_cost(0, list(p)) for p in itertools.permutations(subset))
        assert f[mask] == pytest.approx(best, rel=1e-12)


class StopAfter:
    """A stop signal that turns on at its (n + 1)-th reading; the LNS reads it before every step."""

    def __init__(self, n: int):
        self.readings_left = n

    def is_set(self) -> bool:
        self.readings_left -= 1
        return self.readings_left < 0


def test_lns_improves_step_by_step_and_reports_each_plan():
    # A budget of steps, not of seconds: what the search does does not depend on the machine's speed.
    table = time_table(Problem.initial(generate("MAV4-30", 1)))
    seen = []
    r = solve(table, "lns", time_limit=600.0, stop=StopAfter(150),
              on_improvement=lambda plan, bound: seen.append(plan.makespan))
    assert r.stats["steps"] == 150
    assert 0 < r.stats["accepted"] <= r.stats["steps"]
    assert len(seen) >= 2 and seen == sorted(seen, reverse=True)
    assert seen[-1] == pytest.approx(r.makespan)
    assert r.makespan < solve(table, "greedy").makespan


@pytest.mark.parametrize("method", ["exact", "lns"])
def test_stop_signal_interrupts_with_the_best_plan_so_far(method):
    problem = Problem.initial(generate("MAV4-20", 0))
    stop = threading.Event()
    got = []

    def on_improvement(plan, bound):
        got.append(plan)
        stop.set()  # interrupt at the first plan

    r = solve(problem, method, time_limit=600.0, stop=stop, on_improvement=on_improvement)
    assert r.runtime < 600.0  # it returned on the stop, not at the limit
    assert r.plan is not None and not r.optimal
    assert validate(problem, r.plan) == []
    assert r.makespan <= got[0].makespan
    if method == "lns":
        assert r.stats["steps"] == 0  # the stop came with the first plan, before the first step
    else:
        assert r.message.startswith("stopped")


def test_time_limit_zero_still_gives_the_greedy_plan(problem, table):
    for method in ("exact", "lns"):
        r = solve(table, method, time_limit=0.0)
        assert r.plan is not None and validate(problem, r.plan) == []


def test_exact_proves_the_default_mission(table):
    r = solve(table, "exact", time_limit=30)
    assert r.optimal and r.gap == 0.0 and r.lower_bound == pytest.approx(r.makespan)
    assert r.makespan < solve(table, "greedy").makespan


def test_unknown_method_and_bad_time_limit(problem):
    with pytest.raises(ValueError, match="unknown method"):
        solve(problem, "magic")
    with pytest.raises(ValueError, match="time limit"):
        solve(problem, "greedy", time_limit=float("nan"))


def test_infeasible_problem_has_no_plan_and_says_why(mission):
    from dataclasses import replace

    m = replace(mission, drones=tuple(replace(d, endurance=200.0) for d in mission.drones))
    r = solve(Problem.initial(m), "exact", time_limit=10)
    assert r.plan is None and "endurance" in r.message


def test_exact_when_subset_times_are_not_monotone():
    # A point task (explicit duration, no course) lets a drone change course for free: visiting it can
    # shorten a route, so covers are not partitions. The exact method must still be exact.
    from patrol.agents.deliberative.exact import _Families
    from patrol.agents.deliberative.result import Search
    from patrol.agents.mission import Drone, Kind, Mission, Point, Target, Wind

    m = Mission(lat0=43.5, lon0=1.2, home=Point(0, 0), drones=(Drone(1, 11.0, 400.0, True, 0),),
                targets=(Target("I0", Kind.IDENTIFY, position=Point(0, 0)),
                         Target("I1", Kind.IDENTIFY, position=Point(0, 0)),
                         Target("I2", Kind.IDENTIFY, position=Point(0, 0), duration=0.0)),
                wind=Wind(1.0, 0.0))
    table = time_table(Problem.initial(m))
    assert not _Families(table, Search(table, 10, None, None)).monotone
    r = solve(table, "exact", time_limit=30)
    assert r.optimal and r.makespan == pytest.approx(brute_force(table), rel=1e-12)
