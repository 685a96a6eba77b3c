"""Orders become the ground lines that place a task's waypoints with the timing model's geometry."""

import math

import pytest

from patrol.agents import protocol as P
from patrol.agents.environment.orders import OrderNames, commands
from patrol.agents.flightplan import patrol_plan_path, read_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.agents.timing import drop_of, eight_of, landing_path, takeoff_path


@pytest.fixture(scope="module")
def world():
    mission = default_mission()
    return mission, read_flight_plan(patrol_plan_path())


def _moves(mission, lines):
    """wp_id -> (x, y, alt) of the MOVE_WAYPOINT lines, back in the mission's frame."""
    out = {}
    for line in lines:
        if " MOVE_WAYPOINT " in line:
            m = P.MOVE_WAYPOINT.parse(line)
            out[m.wp_id] = (*mission.frame.to_xy(m.lat, m.long), m.alt)
    return out


def _close(got, point, alt):
    assert got[0] == pytest.approx(point.x, abs=0.02) and got[1] == pytest.approx(point.y, abs=0.02)
    assert got[2] == pytest.approx(alt)


def test_takeoff(world):
    mission, fp = world
    drone = mission.drone(2)
    lines = commands("TOFF", 2, mission, mission.wind, drone, fp)
    assert all(line.startswith("patrol_env ") for line in lines)
    assert P.JUMP_TO_BLOCK.parse(lines[-1]) == {"ac_id": "2", "block_id": 1}
    moves = _moves(mission, lines)
    cruise = mission.ground_alt + mission.height
    path = takeoff_path(mission, drone, mission.wind)
    _close(moves[3], path.exit, cruise)  # CLIMB
    sx, sy, _ = moves[2]  # STDBY: centre of a clockwise circle tangent to the climb's end
    assert math.dist((sx, sy), (path.exit.x, path.exit.y)) == pytest.approx(60.0, abs=0.05)
    c = path.exit_course
    assert (sx - path.exit.x) * math.cos(c) + (sy - path.exit.y) * math.sin(c) == pytest.approx(0.0, abs=0.05)


def test_eight_drop_scan_land(world):
    mission, fp = world
    drone, wind = mission.drone(1), mission.wind
    cruise = mission.ground_alt + mission.height

    t4 = mission.target("T4")
    lines = commands("EIGHT", 1, mission, wind, drone, fp, t4, sender="me")
    eight = eight_of(t4, wind)
    moves = _moves(mission, lines)
    _close(moves[4], eight.center, cruise)
    _close(moves[5], eight.turn_around, cruise)
    assert P.DL_SETTING.parse(lines[-2]) == {"ac_id": "1", "index": 0, "value": 50.0}
    assert lines[-1] == "me JUMP_TO_BLOCK 1 3"

    d1 = mission.target("D1")
    lines = commands("DROP", 1, mission, wind, drone, fp, d1)
    drop, moves = drop_of(d1, wind), _moves(mission, lines)
    _close(moves[6], drop.start, cruise)
    _close(moves[7], drop.target, cruise)
    _close(moves[8], drop.end, cruise)
    assert lines[-1] == "patrol_env JUMP_TO_BLOCK 1 4"

    s1 = mission.target("S1")
    lines = commands("SCAN", 1, mission, wind, drone, fp, s1)
    moves = _moves(mission, lines)
    _close(moves[9], s1.sw, cruise)
    _close(moves[10], s1.ne, cruise)
    assert P.DL_SETTING.parse(lines[-2]).index == 1 and P.DL_SETTING.parse(lines[-2]).value == 50.0
    assert lines[-1].endswith("JUMP_TO_BLOCK 1 5")

    lines = commands("LAND", 1, mission, wind, drone, fp)
    moves = _moves(mission, lines)
    _close(moves[11], landing_path(mission, drone, wind).entry, cruise)
    _close(moves[12], mission.home, mission.ground_alt)
    assert lines[-1].endswith("JUMP_TO_BLOCK 1 6")


def test_bad_orders(world):
    mission, fp = world
    drone = mission.drone(1)
    with pytest.raises(ValueError, match="unknown order"):
        commands("LOOP", 1, mission, mission.wind, drone, fp)
    with pytest.raises(ValueError, match="needs a target"):
        commands("EIGHT", 1, mission, mission.wind, drone, fp)
    with pytest.raises(ValueError, match="identify target, D1 is a drop"):
        commands("EIGHT", 1, mission, mission.wind, drone, fp, mission.target("D1"))
    with pytest.raises(ValueError, match="no block 'Lift'"):
        commands("TOFF", 1, mission, mission.wind, drone, fp, names=OrderNames(takeoff="Lift"))


def test_a_teams_own_plan_through_its_names(world, shared):
    mission, _ = world
    emav = read_flight_plan(shared / "data/paparazzi/flight_plans/EMAV2008.xml")
    lines = commands("TOFF", 1, mission, mission.wind, mission.drone(1), emav, sender="gcs")
    assert [line.split()[3] for line in lines[:-1]] == ["11", "2"]  # CLIMB, STDBY in EMAV2008's numbering
    assert lines[-1] == "gcs JUMP_TO_BLOCK 1 2"
    names = OrderNames(identify="Figure 8 around wp 1", eight_center="1", eight_turn="2")
    with pytest.raises(ValueError, match="no setting 'eight_radius'"):  # EMAV2008 has no such setting
        commands("EIGHT", 1, mission, mission.wind, mission.drone(1), emav, mission.target("T1"), names=names)
