"""The moves of the local search: what they predict is what the routes then cost."""

import numpy as np
import pytest

from patrol.agents.deliberative.greedy import greedy
from patrol.agents.deliberative.moves import Plans, _Others
from patrol.agents.problem import Problem
from patrol.agents.timing import time_table
from patrol.bench.instances import generate


def _plans(name: str, seed: int) -> Plans:
    table = time_table(Problem.initial(generate(name, seed)))
    nodes = np.stack([table.matrix(k) for k in range(table.n_drones)])
    return Plans(table, nodes, greedy(table))


@pytest.mark.parametrize("name,seed", [("MAV4-20", 1), ("MAV5-50", 0), ("MAV3-14", 2)])
def test_every_move_costs_what_it_predicts(name, seed):
    plans = _plans(name, seed)
    table = plans.table
    a = int(np.argmax(plans.costs))
    view = _Others(plans, [b for b in range(table.n_drones) if b != a])
    moves = [plans._or_opt(a), plans._relocate(a, view), plans._swap(a, view), plans._exchange_tails(a, view)]
    rng = np.random.default_rng(seed)
    checked = 0
    for move in moves:
        if move is None:
            continue
        new_a, new_b, drone, build = move
        feasible = np.flatnonzero(np.isfinite(new_a) & np.isfinite(new_b))
        for i in rng.choice(feasible, min(100, len(feasible)), replace=False):
            routes = build(int(i))
            assert table.route_cost(a, routes[a]) == pytest.approx(new_a[i], abs=1e-6)
            changed = [a] if drone is None else [a, int(drone[i])]
            if drone is not None:
                b = int(drone[i])
                assert table.route_cost(b, routes[b]) == pytest.approx(new_b[i], abs=1e-6)
            before = sorted(t for k in changed for t in plans.routes[k])
            assert sorted(t for k in changed for t in routes[k]) == before
            checked += 1
    assert checked > 100


def test_descent_lowers_the_critical_route_and_keeps_the_plan_valid():
    plans = _plans("MAV10-100", 0)
    table, before = plans.table, plans.makespan
    plans.descend()
    assert plans.makespan < before
    assert sorted(t for r in plans.routes for t in r) == list(range(table.n_targets))
    for k, route in enumerate(plans.routes):
        assert plans.costs[k] == pytest.approx(table.route_cost(k, route))
        assert table.allowed[k, route].all() and table.is_drop[route].sum() <= table.balls[k]
    assert plans.best_move() is None


@pytest.mark.parametrize("name,seed", [("MAV3-08", 0), ("MAV4-08", 1), ("MAV4-12", 2)])
def test_lns_reaches_the_exact_optimum_on_small_instances(name, seed):
    from patrol.agents.deliberative import solve

    table = time_table(Problem.initial(generate(name, seed)))
    exact = solve(table, "exact", time_limit=60)
    assert exact.optimal
    assert solve(table, "lns", time_limit=3.0, seed=seed).makespan == pytest.approx(exact.makespan, rel=1e-9)


def test_lns_stops_at_the_trivial_bound_and_says_it_is_optimal():
    from patrol.agents.deliberative import solve
    from patrol.bench.instances import mtsp_mission

    # The far target alone takes as long as the near ones together: one drone each is optimal.
    coords = [(0.0, 0.0), (100.0, 0.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-2.0, 0.0)]
    table = time_table(Problem.initial(mtsp_mission(coords, 2)))
    r = solve(table, "lns", time_limit=30.0)
    assert r.optimal and r.makespan == pytest.approx(200.0) and r.runtime < 30.0
