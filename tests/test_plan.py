from patrol.agents.missionfile import default_mission
from patrol.agents.plan import Plan, route_time, validate
from patrol.agents.problem import DroneState, Problem
from patrol.agents.timing import time_table

ROUTES = {1: ("T4", "T5", "D2"), 2: ("T7", "T6", "T2", "D1"), 3: ("T1", "T3", "S1")}


def _problem():
    return Problem.initial(default_mission())


def test_a_good_plan_is_valid_and_its_times_come_from_the_timing_model():
    p = _problem()
    plan = Plan.of(p, ROUTES)
    assert validate(p, plan) == []
    table = time_table(p)
    for k, d in enumerate(table.drone_ids):
        idx = [table.target_ids.index(t) for t in ROUTES[d]]
        assert plan.drone_times[d] == table.route_cost(k, idx)
        assert abs(route_time(p, d, ROUTES[d]) - plan.drone_times[d]) < 1e-6
    assert plan.makespan == max(plan.drone_times.values())


def test_validator_finds_each_broken_constraint():
    p = _problem()
    missing = Plan.of(p, {1: ("T4", "T5"), 2: ROUTES[2], 3: ROUTES[3]})
    assert "target D2 is not in any route" in validate(p, missing)
    twice = Plan.of(p, {1: ("T4", "T5", "D2", "T1"), 2: ROUTES[2], 3: ROUTES[3]})
    assert "target T1 is planned 2 times" in validate(p, twice)
    balls = Plan.of(p, {1: ("T4", "T5", "D2", "D1"), 2: ("T7", "T6", "T2"), 3: ROUTES[3]})
    assert "drone 1 has 1 ball(s) left for 2 drops" in validate(p, balls)
    lied = Plan(ROUTES, {1: 1.0, 2: 2.0, 3: 3.0})
    assert any("the geometry gives" in e for e in validate(p, lied))


def test_validator_checks_camera_and_endurance():
    from dataclasses import replace

    m = default_mission()
    m = replace(m, drones=(m.drones[0], replace(m.drones[1], camera=False), m.drones[2]))
    p = Problem.initial(m)
    plan = Plan.of(p, ROUTES)
    assert "drone 2 has no camera for T7, T6, T2" in validate(p, plan)
    short = Problem(m, (DroneState(1, m.home, 1, endurance=100.0), *p.drones[1:]), p.pending)
    assert any("needs" in e and "endurance" in e for e in validate(short, Plan.of(short, ROUTES)))


def test_validator_rejects_lost_drones_and_unknown_targets():
    p = _problem()
    gone = Problem(p.mission, p.drones[:2], p.pending[:-1])
    plan = Plan(ROUTES, {1: 0.0, 2: 0.0, 3: 0.0})
    errors = validate(gone, plan)
    assert "drone 3 is not in the patrol but has a route" in errors
