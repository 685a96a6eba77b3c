"""The moves of the local search: what they predict is what the routes then cost."""

import threading

import numpy as np
import pytest

from patrol.agents.deliberative.greedy import greedy
from patrol.agents.deliberative.params import LNSParams
from patrol.agents.deliberative.moves import MOVES, Others, Plans
from patrol.agents.problem import Problem
from patrol.agents.timing import time_table
from patrol.bench.instances import generate


def _plans(name: str, seed: int) -> Plans:
    table = time_table(Problem.initial(generate(name, seed)))
    nodes = np.stack([table.matrix(k) for k in range(table.n_drones)])
    return Plans(table, nodes, greedy(table), LNSParams())


@pytest.mark.parametrize("name,seed", [("MAV4-20", 1), ("MAV5-50", 0), ("MAV3-14", 2)])
@pytest.mark.parametrize("move", MOVES, ids=lambda move: move.__name__)
def test_every_move_costs_what_it_predicts(name, seed, move):
    plans = _plans(name, seed)
    table = plans.table
    a = int(np.argmax(plans.costs))
    found = move(plans, a, Others(plans, [b for b in range(table.n_drones) if b != a]))
    assert found is not None
    rng = np.random.default_rng(seed)
    feasible = np.flatnonzero(np.isfinite(found.critical_time) & np.isfinite(found.other_time))
    assert len(feasible) > 0
    for i in rng.choice(feasible, min(100, len(feasible)), replace=False):
        routes = found.build(int(i))
        assert table.route_cost(a, routes[a]) == pytest.approx(found.critical_time[i], abs=1e-6)
        changed = [a]
        if found.other is not None:
            b = int(found.other[i])
            assert table.route_cost(b, routes[b]) == pytest.approx(found.other_time[i], abs=1e-6)
            changed.append(b)
        assert set(routes) == set(changed)
        before = sorted(t for k in changed for t in plans.routes[k])
        assert sorted(t for k in changed for t in routes[k]) == before


def test_moves_between_routes_need_other_routes():
    plans = _plans("MAV3-14", 0)
    a = int(np.argmax(plans.costs))
    assert [move.__name__ for move in MOVES if move(plans, a, None) is not None] == ["or_opt"]


def test_descent_lowers_the_critical_route_and_keeps_the_plan_valid():
    plans = _plans("MAV10-100", 0)
    table, before = plans.table, plans.makespan
    assert plans.descend() > 0
    assert plans.makespan < before
    assert sorted(t for r in plans.routes for t in r) == list(range(table.n_targets))
    for k, route in enumerate(plans.routes):
        assert plans.costs[k] == pytest.approx(table.route_cost(k, route))
        assert table.allowed[k, route].all() and table.is_drop[route].sum() <= table.balls[k]
    assert plans.best_move() is None


@pytest.mark.parametrize("bad, message", [
    (dict(t_start=0.001, t_end=0.002), "t_end <= t_start"),
    (dict(blink=1.5), "blink is a share"),
    (dict(shuffled=0.8, far_first=0.3), "shuffled \\+ far_first"),
    (dict(string_max=0), "string_max must be a whole number >= 1"),
    (dict(mean_freed=2.5), "mean_freed must be a whole number"),
    (dict(cpsat_freed_min=13), "cpsat_freed_min \\(13\\) must not exceed cpsat_freed_max"),
    (dict(sum_weight=float("inf")), "sum_weight must be a finite number"),
    (dict(strings=(2, 1)), "strings must be a tuple of increasing"),
    (dict(cpsat_limit=0.0), "cpsat_limit must be a positive"),
])
def test_bad_search_numbers_are_refused_by_name(bad, message):
    with pytest.raises(ValueError, match=message):
        LNSParams(**bad)


@pytest.mark.parametrize("name,seed", [("MAV3-08", 0), ("MAV4-08", 1), ("MAV4-12", 2)])
def test_lns_reaches_the_exact_optimum_on_small_instances(name, seed):
    from patrol.agents.deliberative import solve

    table = time_table(Problem.initial(generate(name, seed)))
    exact = solve(table, "exact", time_limit=60)
    assert exact.optimal
    stop = threading.Event()

    def on_improvement(plan, bound):
        if plan.makespan <= exact.makespan * (1 + 1e-9):
            stop.set()

    # No race with the clock: the search stops when it reaches the optimum, or fails at the limit.
    r = solve(table, "lns", time_limit=120.0, stop=stop, on_improvement=on_improvement, seed=seed)
    assert stop.is_set()
    assert r.makespan == pytest.approx(exact.makespan, rel=1e-9)


def test_lns_stops_at_the_trivial_bound_and_says_it_is_optimal():
    from patrol.agents.deliberative import solve
    from patrol.bench.instances import mtsp_mission

    # The far target alone takes as long as the near ones together: one drone each is optimal.
    coords = [(0.0, 0.0), (100.0, 0.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-2.0, 0.0)]
    table = time_table(Problem.initial(mtsp_mission(coords, 2)))
    r = solve(table, "lns", time_limit=600.0)
    assert r.optimal and r.makespan == pytest.approx(200.0) and r.runtime < 600.0
