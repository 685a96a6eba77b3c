"""The simulator core in-process: what it publishes, what it obeys, what it ignores, how true it flies."""

import logging
import math
from dataclasses import replace

import pytest

from patrol.agents import protocol as P
from patrol.agents.environment.orders import commands
from patrol.agents.flightplan import read_flight_plan, write_flight_plan
from patrol.agents.mission import Point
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
    mission, plan = plan_default(time_limit=2.0, nav="model")
    flight = fly(mission, plan.routes, tmp_path / "fp.xml", nav="model")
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
    # Nobody has spoken yet (over Ivy, lines sent before a peer's handshake are lost): said again every 5 s.
    assert [(t, line) for t, line in _lines(out, "NEW_AIRCRAFT")] == [
        (t, f"ground NEW_AIRCRAFT {k}") for t in (0.0, 5.0, 10.0) for k in (1, 2, 3)]
    sim.handle("x 1_1 AIRCRAFTS_REQ")  # a peer is there: no more
    assert not _lines(sim.advance(30.0), "NEW_AIRCRAFT")
    values = [P.DL_VALUES.parse(line) for _, line in _lines(out, "DL_VALUES", 2)]
    assert len(values) == 21 and values[0]["values"] == "40.000000,60.000000,"  # eight_radius, survey_grid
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
    sim = Simulator(mission, None, plan_path, nav="model")  # Paparazzi's go would end a carrot before the exception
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


def test_a_drop_whose_gos_all_end_at_once_is_a_drop_all_the_same(mission, plan_path):
    """Paparazzi's navigation: a drone already within a carrot of each drop waypoint ends every go the
    moment it begins; the release and the climb-out still make the drop."""
    from patrol.agents.mission import Kind, Target

    sim = Simulator(mission, None, plan_path)
    sim.advance(0.0)
    _order(sim, mission, "TOFF", 1)
    sim.advance(40.0)
    air = sim.aircraft["1"].aircraft.air
    course, _ = air.course_and_speed(mission.wind)
    ahead = Point(air.x + 20 * math.cos(course), air.y + 20 * math.sin(course))
    # A drop whose approach, release and climb-out all lie a few metres ahead of the aircraft.
    near = Target("D1", Kind.DROP, position=ahead)
    lines = commands("DROP", 1, mission, mission.wind, mission.drone(1), sim.plan, near)
    drop = [line for line in lines if "JUMP_TO_BLOCK" in line]
    for line in lines:
        if "MOVE_WAYPOINT" in line:
            sim.handle(line)
    for name in ("DROP_START", "DROP_TARGET", "DROP_END"):  # all within a carrot of the aircraft
        sim.handle(P.MOVE_WAYPOINT.format(1, sim.plan.waypoint_id(name), *mission.frame.to_latlon(ahead.x, ahead.y),
                                          225.0, sender="patrol_env"))
    sim.handle(drop[0])
    sim.advance(41.0)
    assert [d[0] for _, _, what, d in sim.journal if what == "result"] == ["drop"]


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
    assert "nav_line_run() is not simulated: taken as FALSE" in text
    assert text.count("nav_line_run") == 1  # listed once, however often the plan calls it
    assert "nav_compute_baseleg" not in text  # nav.c's landing helpers are simulated
    assert not any(k in text for k in ("<while>", "<oval>", "<eight>", "<survey_rectangle>", "cannot parse"))
    mav07 = CompiledPlan(read_flight_plan(shared / "data/paparazzi/flight_plans/mav07.xml"))
    assert not any("InsideFonsorbes" in u for u in mav07.unsupported)  # its sector
    assert ("function", "NavDropUpdateRelease") in mav07.unknown


def test_a_scenario_that_does_not_fit_the_mission(mission, plan_path):
    with pytest.raises(ValueError, match="no drone 9"):
        Simulator(mission, Scenario(crashes=(replace(load_scenario("scenario3").crashes[0], drone=9),)), plan_path)


# ------------------------------------------------------------------------------------------------
# Flight-plan constructs executed, on small synthetic plans placed on the default mission's field.

@pytest.mark.parametrize("text, value", [
    ("2 @GT 1", True), ("1 @GT 1", False), ("1 @LT 2", True), ("2 @GEQ 2", True), ("3 @LEQ 2", False),
    ("1 @AND 0", False), ("0 @OR 1", True), ("@NOT 0", True), ("!(1 @GT 0) || FALSE", False),
    ("$i * 2 @GEQ 6", True), ("s @DEREF z @LT 1", True), ("s.z + 1", 1.0),
])
def test_every_at_operator(text, value):
    from patrol.sim.expr import compile_expr
    f = compile_expr(text, (), {"_var_i", "s.z"})
    assert f(({}, lambda name: {"_var_i": 3.0, "s.z": 0.0}[name])) == value


def test_unknown_names_and_functions_get_the_callers_constant():
    from patrol.sim.expr import ExprError, compile_expr
    seen = []
    f = compile_expr("payload_ready(WP_A) @OR gain", (), {"WP_A"}, lambda kind, name: seen.append((kind, name)) or 0)
    assert f(({}, lambda name: 1.0)) is False and seen == [("function", "payload_ready"), ("name", "gain")]
    with pytest.raises(ExprError, match="unknown function payload_ready"):
        compile_expr("payload_ready()", (), ())


FP = """<flight_plan name="t" lat0="43.539" lon0="1.245" alt="225" ground_alt="175" security_height="25"
 max_dist_from_home="1500">
  <waypoints><waypoint name="HOME" x="100" y="8.5"/><waypoint name="A" x="100" y="300"/></waypoints>
  VARIABLES
  <blocks>
    BLOCKS
  </blocks>
</flight_plan>"""


def _plan_sim(tmp_path, mission, blocks, variables=""):
    path = tmp_path / "t.xml"
    path.write_text(FP.replace("BLOCKS", blocks).replace("VARIABLES", variables))
    return Simulator(mission, None, path)


def test_while_waits_on_the_ground_until_its_condition(tmp_path, mission):
    sim = _plan_sim(tmp_path, mission, '<block name="wait"><while cond="NavBlockTime() @LT 7"/></block>'
                                       '<block name="go"><go wp="A"/></block>')
    sim.advance(20.0)
    takeoffs = [t for t, k, what, _ in sim.journal if what == "takeoff" and k == 1]
    assert takeoffs == [pytest.approx(7.0, abs=0.11)]


def test_for_runs_its_body_from_to(tmp_path, mission):
    sim = _plan_sim(tmp_path, mission, '<block name="b"><for var="i" from="2" to="4"><set var="n" value="n + $i"/>'
                                       '<go wp="HOME"/></for><set var="done" value="1"/>'
                                       '<attitude roll="0" throttle="0" vmode="throttle"/></block>',
                    '<variables><variable var="n" init="100"/><variable var="done"/></variables>')
    sim.advance(2.0)
    a = sim.aircraft["1"].aircraft
    assert a.variables["n"] == 109 and a.variables["done"] == 1 and a.variables["_var_i"] == 5


def test_call_repeats_while_true_call_once_does_not(tmp_path, mission):
    sim = _plan_sim(tmp_path, mission, '<block name="b"><call_once fun="NavSetWaypointHere(WP_A)"/>'
                                       '<call fun="LessThan(NavBlockTime(), 3)"/>'
                                       '<set var="after" value="NavBlockTime()"/>'
                                       '<attitude roll="0" throttle="0" vmode="throttle"/></block>',
                    '<variables><variable var="after" init="-1"/></variables>')
    sim.advance(10.0)
    a = sim.aircraft["1"].aircraft
    assert a.variables["after"] == pytest.approx(3.0, abs=0.11)
    assert a.waypoints[2][:2] == [mission.home.x, mission.home.y]  # moved once, where the aircraft stood


def test_a_killed_throttle_keeps_it_on_the_ground(tmp_path, mission):
    sim = _plan_sim(tmp_path, mission, '<block name="b"><set var="autopilot.kill_throttle" value="1"/><go wp="A"/>'
                                       '</block>')
    out = sim.advance(10.0)
    assert not any(what == "takeoff" for _, _, what, _ in sim.journal)
    assert P.AP_STATUS.parse(_lines(out, "AP_STATUS", 1)[-1][1]).kill_mode == "ON"


def test_move_waypoint_is_checked_against_the_plans_field(shared, mission):
    fp = read_flight_plan(shared / "data/paparazzi/flight_plans/EMAV2008.xml")
    home = fp.waypoint("HOME")
    on_field = replace(mission, lat0=fp.lat0, lon0=fp.lon0, home=Point(home.x, home.y), ground_alt=fp.ground_alt)
    sim = Simulator(on_field, None, shared / "data/paparazzi/flight_plans/EMAV2008.xml")
    lat, lon = fp.frame.to_latlon(home.x + 300.0, home.y)
    assert sim.handle(f"x MOVE_WAYPOINT 1 2 {lat:.7f} {lon:.7f} 150") != []  # echoed: accepted
    lat, lon = fp.frame.to_latlon(home.x + 40000.0, home.y)
    assert sim.handle(f"x MOVE_WAYPOINT 1 2 {lat:.7f} {lon:.7f} 150") == []  # 40 km: off its field


def test_a_drone_without_a_carrot_is_planned_for_the_navigation_it_flies():
    """Paparazzi's navigation flies its default CARROT (5 s) for a drone the mission file gives none;
    the patrol plans it so (with ``model``, the planner's paths, none). A generated MAV4-16 mission
    planned without one timed the planner's survey, and its scans ran past their outcome's grace."""
    from patrol.sim.aircraft import mission_for
    from patrol.sim.nav import CARROT

    mission = default_mission()
    bare = replace(mission, drones=(replace(mission.drones[0], carrot=0.0), *mission.drones[1:]))
    assert [d.carrot for d in mission_for(bare, "paparazzi").drones] == [CARROT] + [d.carrot for d in
                                                                                   mission.drones[1:]]
    assert {d.carrot for d in mission_for(mission, "model").drones} == {0.0}


def test_commands_to_a_crashed_aircraft_are_counted_and_their_log_stays_short(mission, plan_path, caplog):
    """An agent that keeps commanding a lost aircraft (the environment repeats its commands) must not
    fill the simulator's log: each is counted, the first ``LOGGED`` and then one in ``LOGGED`` logged."""
    from patrol.agents.core import LOGGED

    sim = Simulator(mission, scenario_from_dict({"crash": [{"drone": 2, "at": 1.0}]}), plan_path)
    sim.advance(5.0)
    assert sim.aircraft["2"].crashed
    block = P.JUMP_TO_BLOCK.format("2", 1, sender="patrol")
    with caplog.at_level(logging.WARNING, logger="patrol.sim"):
        for _ in range(3 * LOGGED):
            assert sim.handle(block) == []
    assert sim.ignored == {"crashed": 3 * LOGGED}
    logged = [r.getMessage() for r in caplog.records if "has crashed" in r.getMessage()]
    assert len(logged) == LOGGED + 2 and f"{3 * LOGGED} so far" in logged[-1]
