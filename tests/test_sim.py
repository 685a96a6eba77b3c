"""The simulator core in-process: what it publishes, what it obeys, what it ignores, how true it flies."""

import logging
import math
from dataclasses import replace

import pytest

from patrol.agents import protocol as P
from patrol.agents.environment.orders import commands
from patrol.agents.flightplan import read_flight_plan, write_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.bench.fidelity import fly, plan_default
from patrol.sim.aircraft import CompiledPlan
from patrol.sim.scenario import Scenario, load_scenario, scenario_from_dict
from patrol.sim.simulator import EPOCH, Simulator


@pytest.fixture(scope="module")
def mission():
    return default_mission()


@pytest.fixture
def plan_path(tmp_path, mission):
    return write_flight_plan(mission, tmp_path / "flight_plan.xml")


def _order(sim, mission, order, ac, target=None):
    lines = commands(order, ac, mission, mission.wind, mission.drone(ac), sim.plan,
                     mission.target(target) if target else None)
    return [out for line in lines for out in sim.handle(line)]


def _lines(out, name, ac=None):
    return [(t, line) for t, line in out if line.split()[1] == name and (ac is None or line.split()[2] == str(ac))]


def test_fidelity_against_the_timing_model(tmp_path):
    """Every take-off, leg, task and landing flown within 5 % of the prediction (the bench prints them)."""
    mission, plan = plan_default(time_limit=2.0)
    flight = fly(mission, plan.routes, tmp_path / "fp.xml")
    assert len(flight.phases) == sum(2 * len(r) + 3 for r in plan.routes.values() if r)
    for p in flight.phases:
        assert p.flown is not None, f"drone {p.drone} never flew {p.label}"
        assert abs(p.error) < 0.05, f"drone {p.drone} {p.label}: {p.predicted:.1f} s predicted, {p.flown:.1f} s flown"
    for k, landed in flight.landed.items():
        assert landed == pytest.approx(plan.drone_times[k], rel=0.01)
    results = [d for _, _, what, d in flight.sim.journal if what == "result"]
    assert sorted(r[1] for r in results) == sorted(t.id for t in mission.targets)
    assert all(r[2] == "SUCCESS" for r in results)


def test_ground_messages_fields_and_rates(mission, plan_path):
    sim = Simulator(mission, None, plan_path)
    out = sim.advance(10.0)
    assert [line for _, line in _lines(out, "NEW_AIRCRAFT")] == [f"ground NEW_AIRCRAFT {k}" for k in (1, 2, 3)]
    assert all(t == 0.0 for t, _ in _lines(out, "NEW_AIRCRAFT"))
    for name, definition in (("FLIGHT_PARAM", P.FLIGHT_PARAM), ("NAV_STATUS", P.NAV_STATUS),
                             ("AP_STATUS", P.AP_STATUS), ("ENGINE_STATUS", P.ENGINE_STATUS)):
        got = _lines(out, name, 2)
        assert [t for t, _ in got] == [0.5 * i for i in range(21)]  # every 500 ms
        for _, line in got:
            assert len(line.split()) == 2 + len(definition.fields)
            definition.parse(line)
    fp = P.FLIGHT_PARAM.parse(_lines(out, "FLIGHT_PARAM", 1)[-1][1])
    assert fp.unix_time == EPOCH + 10.0 and fp.alt == mission.ground_alt and fp.agl == 0.0 and fp.speed == 0.0
    assert (fp.lat, fp.long) == pytest.approx(mission.frame.to_latlon(mission.home.x, mission.home.y), abs=1e-7)
    nav = P.NAV_STATUS.parse(_lines(out, "NAV_STATUS", 1)[-1][1])
    assert (nav.cur_block, nav.cur_stage, nav.block_time) == (0, 0, 10.0)  # Holding point
    ap = P.AP_STATUS.parse(_lines(out, "AP_STATUS", 1)[-1][1])
    assert (ap.ap_mode, ap.kill_mode, ap.flight_time) == ("AUTO2", "OFF", 0)
    wind = [P.WIND.parse(line) for _, line in _lines(out, "WIND", 3)]
    assert [t for t, _ in _lines(out, "WIND", 3)] == [0.0, 5.0, 10.0]
    assert wind[0].dir == pytest.approx(293.2, abs=0.1)  # the mission's wind blows to the ESE: it comes from 293 deg
    assert wind[0].wspeed == pytest.approx(mission.wind.speed)


def test_requests_and_echoes(mission, plan_path):
    sim = Simulator(mission, None, plan_path)
    sim.advance(1.0)
    (answer,) = sim.handle("agent 42_1 AIRCRAFTS_REQ")
    assert answer == "42_1 ground AIRCRAFTS 1,2,3,"
    (answer,) = sim.handle("agent 42_2 CONFIG_REQ 2")
    _, config = P.parse_answer(answer, P.CONFIG)
    assert config.ac_id == "2" and config.flight_plan == plan_path.resolve().as_uri() and config.ac_name == "micro2"
    assert read_flight_plan(config.flight_plan.removeprefix("file://")).block_id("Scan") == 5
    echoes = _order(sim, mission, "EIGHT", 2, "T1")
    assert [P.WAYPOINT_MOVED.parse(e).wp_id for e in echoes] == [4, 5]
    out = sim.advance(2.0)
    assert sorted({P.WAYPOINT_MOVED.parse(line).wp_id for _, line in _lines(out, "WAYPOINT_MOVED", 2)}) == [4, 5]
    assert not _lines(out, "WAYPOINT_MOVED", 1)


def test_takeoff_exception_and_deroutes(mission, plan_path):
    sim = Simulator(mission, None, plan_path)
    sim.advance(0.0)
    _order(sim, mission, "TOFF", 1)
    out = sim.advance(30.0)
    blocks = [(round(t, 1), d[0]) for t, k, what, d in sim.journal if what == "block"]
    assert blocks == [(0.0, 1), (25.0, 2)]  # Takeoff, then the altitude exception derouted to Standby
    fp = P.FLIGHT_PARAM.parse(_lines(out, "FLIGHT_PARAM", 1)[-1][1])
    assert fp.alt == pytest.approx(mission.ground_alt + mission.height, abs=0.5) and fp.speed > 10
    ap = P.AP_STATUS.parse(_lines(out, "AP_STATUS", 1)[-1][1])
    assert ap.flight_time == 30 and ap.horiz_mode == "CIRCLE"
    _order(sim, mission, "DROP", 1, "D1")
    sim.advance(200.0)
    results = [d for _, _, what, d in sim.journal if what == "result"]
    assert results == [("drop", "D1", "SUCCESS")]
    assert [d[0] for _, _, what, d in sim.journal if what == "block"][-2:] == [4, 2]  # Drop derouted to Standby
    _order(sim, mission, "LAND", 1)
    out = sim.advance(400.0)
    assert [(what, d) for _, _, what, d in sim.journal][-3:] == [("landed", ()), ("stage", (6, 2)), ("block", (7,))]
    nav = P.NAV_STATUS.parse(_lines(out, "NAV_STATUS", 1)[-1][1])
    fp = P.FLIGHT_PARAM.parse(_lines(out, "FLIGHT_PARAM", 1)[-1][1])
    assert nav.cur_block == 7 and fp.agl == 0 and fp.speed == 0  # Landed, on the ground
    assert math.dist(mission.frame.to_xy(fp.lat, fp.long), (mission.home.x, mission.home.y)) < 1.0


BAD = [
    "x JUMP_TO_BLOCK 9 2",                       # unknown aircraft
    "x JUMP_TO_BLOCK 1 99",                      # unknown block
    "x JUMP_TO_BLOCK 1",                         # missing field
    "x JUMP_TO_BLOCK 1 two",                     # not a number
    "x MOVE_WAYPOINT 1 99 43.54 1.25 225",       # unknown waypoint
    "x MOVE_WAYPOINT 1 3 nan 1.25 225",          # NaN
    "x MOVE_WAYPOINT 1 3 43.54 inf 225",         # infinite
    "x MOVE_WAYPOINT 1 3 95.0 1.25 225",         # not a latitude
    "x MOVE_WAYPOINT 1 3 43.54 1.25",            # missing field
    "x DL_SETTING 1 7 50",                       # unknown setting
    "x DL_SETTING 1 0 nan",                      # NaN
    "x DL_SETTING 1 0 0",                        # eight_radius outside the setting's 10..200
    "x CONFIG_REQ",                              # malformed request
    "x 1_1 CONFIG_REQ 9",                        # unknown aircraft
    "",
    "garbage",
]


def test_bad_input_is_logged_and_ignored_and_it_keeps_flying(mission, plan_path, caplog):
    sim = Simulator(mission, None, plan_path)
    sim.advance(0.0)
    _order(sim, mission, "TOFF", 1)
    sim.advance(5.0)
    a = sim.aircraft["1"].aircraft
    before = (a.block, {k: list(v) for k, v in a.waypoints.items()}, dict(a.variables))
    caplog.set_level(logging.WARNING, logger="patrol.sim")
    for line in BAD:
        assert sim.handle(line) == []
    assert (a.block, a.waypoints, a.variables) == before
    assert sum("ignored" in r.getMessage() for r in caplog.records) == len(BAD) - 2  # blank and garbage: not for us
    alt = a.air.alt
    out = sim.advance(10.0)
    assert a.air.alt > alt + 9 and len(_lines(out, "FLIGHT_PARAM", 1)) == 10


def test_scenario_failures_crashes_link_losses_and_wind(mission, plan_path):
    scenario = scenario_from_dict({
        "fail": [{"target": "T7", "times": 2}],
        "crash": [{"drone": 2, "at": 40.0}, {"drone": 1, "after_tasks": 3}],
        "link_loss": [{"drone": 3, "at": 30.0, "duration": 20.0}],
        "wind": [{"at": 35.0, "east": -2.0, "north": 0.0}],
    })
    sim = Simulator(mission, scenario, plan_path)
    sim.advance(0.0)
    for k in (1, 2, 3):
        _order(sim, mission, "TOFF", k)
    sim.advance(26.0)
    _order(sim, mission, "EIGHT", 1, "T7")
    out = sim.advance(60.0)
    assert not [t for t, _ in _lines(out, "FLIGHT_PARAM", 2) if t > 40.0]        # crashed: silent
    assert _lines(out, "FLIGHT_PARAM", 2)
    assert not [t for t, _ in _lines(out, "FLIGHT_PARAM", 3) if 30.0 < t < 50.0]  # link lost, then back
    assert [t for t, _ in _lines(out, "FLIGHT_PARAM", 3) if t >= 50.0]
    a3 = sim.aircraft["3"].aircraft
    assert a3.block == 2 and not a3.on_ground                                    # it kept flying meanwhile
    assert sim.handle("agent 1_1 AIRCRAFTS_REQ") == ["1_1 ground AIRCRAFTS 1,3,"]
    winds = [P.WIND.parse(line) for t, line in _lines(out, "WIND", 1) if t >= 40.0]
    assert winds and all(w.dir == pytest.approx(90.0) and w.wspeed == pytest.approx(2.0) for w in winds)
    results = []
    for _ in range(3):
        out = sim.advance(sim.now + 120.0)
        results += [P.TASK_RESULT.parse(line) for _, line in _lines(out, "PATROL_TASK_RESULT")]
        _order(sim, mission, "EIGHT", 1, "T7")
    assert [(r.ac_id, r.target, r.kind, r.result) for r in results] == [
        ("1", "T7", "identify", "FAIL"), ("1", "T7", "identify", "FAIL"), ("1", "T7", "identify", "SUCCESS")]
    result_times = [j[0] for j in sim.journal if j[2] == "result"]
    assert all(r.time == pytest.approx(t, abs=1e-3) for r, t in zip(results, result_times))
    assert sim.aircraft["1"].crashed  # right after its 3rd task


def test_runs_are_deterministic(mission, plan_path):
    def run():
        sim = Simulator(mission, load_scenario("scenario4", mission), plan_path)
        out = sim.advance(0.0)
        _order(sim, mission, "TOFF", 3)
        out += sim.advance(27.3)
        _order(sim, mission, "SCAN", 3, "S1")
        return out + sim.advance(200.0)

    assert run() == run()


def test_battery_runs_out(mission, plan_path):
    short = replace(mission, drones=(replace(mission.drones[0], endurance=60.0), *mission.drones[1:]))
    sim = Simulator(short, None, plan_path)
    sim.advance(0.0)
    _order(sim, short, "TOFF", 1)
    out = sim.advance(90.0)
    assert [d for _, _, what, d in sim.journal if what == "crash"] == [("battery empty",)]
    assert max(t for t, _ in _lines(out, "FLIGHT_PARAM", 1)) <= 60.0
    engine = P.ENGINE_STATUS.parse(_lines(out, "ENGINE_STATUS", 1)[-1][1])
    assert engine.bat < 10.5 and engine.charge > 2.0


def test_what_a_real_plan_has_that_the_simulator_cannot_fly_is_listed(shared):
    compiled = CompiledPlan(read_flight_plan(shared / "data/paparazzi/flight_plans/EMAV2008.xml"))
    text = "\n".join(compiled.unsupported)
    assert "<while>" in text and "<oval>" in text and "nav_compute_baseleg" in text
    assert "<eight>" not in text and "<survey_rectangle>" not in text
    mav07 = CompiledPlan(read_flight_plan(shared / "data/paparazzi/flight_plans/mav07.xml"))
    assert any("InsideFonsorbes" in u and "never taken" in u for u in mav07.unsupported)


def test_a_scenario_that_does_not_fit_the_mission(mission, plan_path):
    with pytest.raises(ValueError, match="no drone 9"):
        Simulator(mission, Scenario(crashes=(replace(load_scenario("scenario3").crashes[0], drone=9),)), plan_path)
