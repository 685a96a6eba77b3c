"""The environment agent as the bus sees it (link and tracker together), fed with Paparazzi ground lines."""

import pytest

from patrol.agents.environment.core import Environment
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (AP_STATUS, CONFIG, EVENT, FLIGHT_PARAM, JUMP_TO_BLOCK, MOVE_WAYPOINT, NAV_STATUS,
                                    ORDER, STATE, format_answer)
from patrol.agents.vocabulary import Event, Order, Phase

MISSION = default_mission()
EPOCH = 1_000_000.0


def names(lines):
    return [l.split()[1] for l in lines]


def events(lines):
    return [(e.ac_id, e.event, e.target) for e in (EVENT.parse(l) for l in lines if l.split()[1] == EVENT.name)]


@pytest.fixture
def env(tmp_path):
    plan = write_flight_plan(MISSION, tmp_path / "flight_plan.xml")
    e = Environment(MISSION, request_prefix="42", lost_after=10.0, flight_plans=(tmp_path,))
    first = e.start(0.0)
    assert first == ["patrol_env 42_1 AIRCRAFTS_REQ"]
    out = e.handle("42_1 ground AIRCRAFTS 1,2,3,99,", 0.0)
    assert [l.split()[2] for l in out] == ["CONFIG_REQ"] * 3  # 99 is not in the mission: left alone
    for i, line in enumerate(out, 2):
        ac = line.split()[-1]
        e.handle(format_answer(f"42_{i}", "ground", CONFIG, ac, f"file://{plan}", "file:///dev/null",
                               "file:///dev/null", "file:///dev/null", "#ff0000", f"ac{ac}"), 0.0)
    assert all(e.carries_out(n) for n in (1, 2, 3))
    return e


def telemetry(e, ac, t, block, mode="AUTO2", kill="OFF"):
    lat, lon = MISSION.frame.to_latlon(MISSION.home.x, MISSION.home.y)
    out = e.handle(FLIGHT_PARAM.format(str(ac), 0, 0, 90, lat, lon, 0, 90, 175, 0, 0, EPOCH + t, 0, 0), t)
    out += e.handle(AP_STATUS.format(str(ac), mode, "COURSE", "WAYPOINT", "ALT", "3D", kill, int(t), "OK"), t)
    out += e.handle(NAV_STATUS.format(str(ac), block, 0, t, t, lat, lon, 0, 225, 0, 0), t)
    return out


def test_ready_then_takeoff_order_becomes_ground_commands(env):
    out = telemetry(env, 1, 0.0, 0)  # block 0: Holding point
    assert events(out) == [(1, Event.READY, "-")]
    order = ORDER.format(1, 1, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0)
    cmds = env.handle(order, 0.0)
    assert names(cmds)[-1] == STATE.name and "JUMP_TO_BLOCK" in names(cmds)
    jump = JUMP_TO_BLOCK.parse([c for c in cmds if " JUMP_TO_BLOCK " in c][0])
    assert (jump.ac_id, jump.block_id) == ("1", 1)  # Takeoff is block 1 of the patrol plan
    moves = [MOVE_WAYPOINT.parse(c) for c in cmds if " MOVE_WAYPOINT " in c]
    assert {m.wp_id for m in moves} == {2, 3}  # STDBY and CLIMB
    assert env.handle(order, 0.0) == []  # the same order again (a repeat): carried out once
    out = telemetry(env, 1, 30.0, 2)  # Standby: take-off done
    assert events(out) == [(1, Event.FLYING, "-")]


def test_an_event_is_repeated_until_an_order_answers_it(env):
    first = [l for l in telemetry(env, 2, 0.0, 0) if l.split()[1] == EVENT.name]
    telemetry(env, 2, 2.0, 0)
    assert events(env.tick(2.0)) == []
    telemetry(env, 2, 5.5, 0)
    again = [l for l in env.tick(5.5) if l.split()[1] == EVENT.name]
    assert again == first  # nobody answered within 5 s: the same line, same seq
    env.handle(ORDER.format(1, 2, Order.TOFF, "-", 0, 0, 0, 0, 0, 6.0), 6.0)
    telemetry(env, 2, 9.0, 1)
    assert events(env.tick(12.0)) == []  # answered: no more repeats


def test_silence_and_kill_make_an_aircraft_lost(env):
    telemetry(env, 1, 0.0, 0)
    telemetry(env, 3, 0.0, 0)
    telemetry(env, 3, 9.5, 0)
    assert all(e != Event.LOST_AC for _, e, _ in events(env.tick(9.5)))
    telemetry(env, 3, 12.0, 0)
    lost = [e for e in events(env.tick(12.0)) if e[1] == Event.LOST_AC]
    assert lost == [(1, Event.LOST_AC, "-")]
    out = telemetry(env, 3, 12.5, 0, kill="ON")
    assert (3, Event.LOST_AC, "-") in events(out)


def test_a_stalled_feed_loses_nobody_until_it_has_been_silent_long(env):
    telemetry(env, 1, 0.0, 0)
    assert all(e != Event.LOST_AC for _, e, _ in events(env.tick(25.0)))  # the simulator may just be slow
    assert (1, Event.LOST_AC, "-") in events(env.tick(31.0))  # 3 x lost_after of silence from everyone


def test_bad_lines_are_logged_and_ignored(env):
    telemetry(env, 1, 0.0, 0)
    for bad in ("ground FLIGHT_PARAM 1 2 3",  # too few fields
                "ground FLIGHT_PARAM 1 0 0 90 nan 1.2 0 90 175 0 0 1000000 0 0",  # NaN
                "ground NAV_STATUS 1 99 0 0 0 43.5 1.2 0 225 0 0",  # no block 99
                "intruder PATROL_ORDER 1 1 TOFF - 0 0 0 0 0 0",  # not from the reactive agent
                "patrol_reactive PATROL_ORDER 2 7 TOFF - 0 0 0 0 0 0",  # not a drone of the mission
                "patrol_reactive PATROL_ORDER 3 1 BARREL_ROLL - 0 0 0 0 0 0",
                "ground FLIGHT_PARAM replay1 0 0 90 43.5 1.2 0 90 175 0 0 1000000 0 0",
                "nonsense"):
        assert events(env.handle(bad, 1.0)) == []
    assert env.tracker.aircraft[1].phase is Phase.READY
    telemetry(env, 1, 2.0, 0)
    state = STATE.parse([l for l in env.tick(2.0) if l.split()[1] == STATE.name][-1])
    assert state.ac_id == 1 and state.status == Phase.READY


def test_a_ground_station_that_joins_again_is_sent_the_orders_under_way(env):
    """A server or simulator restarted mid-mission has lost our waypoints and blocks."""
    assert env.joined("Paparazzi server", 0.0) == []  # nothing ordered yet
    telemetry(env, 1, 0.0, 0)
    first = [c for c in env.handle(ORDER.format(1, 1, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0), 0.0)
             if " JUMP_TO_BLOCK " in c or " MOVE_WAYPOINT " in c]
    assert env.joined("patrol_deliberative", 1.0) == []  # only the ground station lost them
    assert env.joined("Paparazzi server", 1.0) == first


def test_a_ground_station_that_joins_before_the_flight_plans_are_read_is_sent_nothing_yet():
    """A restarted environment resumes orders under way from the journal before the server has
    named their flight plans: nothing can be sent again yet, and nothing fails (kill -9 showed it)."""
    from patrol.agents.environment.tracker import Command

    e = Environment(MISSION, request_prefix="43")
    ac = e.tracker.aircraft[1]
    ac.order, ac.command = Order.TOFF, Command(1, Order.TOFF, MISSION.wind)
    assert e.joined("Paparazzi server", 0.0) == []
