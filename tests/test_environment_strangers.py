"""The environment on a bus shared with strangers: implausible telemetry, tampering, files, restart."""

import os
import time

import pytest

from patrol.agents.environment.core import Environment, read_journal
from patrol.agents.environment.paparazzi import PaparazziLink
from patrol.agents.environment.tracker import (CEILING, TAMPER_GRACE, TIME_AHEAD, AircraftState, Command, Dropped,
                                               EventReport, Stage, Tracker)
from patrol.agents.flightplan import FlightPlanError, read_flight_plan, write_flight_plan
from patrol.agents.mission import Wind
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (CONFIG, EVENT, FLIGHT_PARAM, JUMP_TO_BLOCK, NAV_STATUS, ORDER, STATE,
                                    WAYPOINT_MOVED, format_answer)
from patrol.agents.vocabulary import Event, Order, Phase

MISSION = default_mission()
HOME = MISSION.frame.to_latlon(MISSION.home.x, MISSION.home.y)
EPOCH = 1_000_000.0


def state(t, stage=Stage.STANDBY, **kw):
    values = dict(lat=HOME[0], lon=HOME[1], alt=225.0, course=90.0, speed=15.0, stage=stage, automatic=True,
                  flight_time=t)
    values.update(kw)
    return AircraftState(1, time=t, **values)


def seen(tracker, s):
    """The state, told as the shell does: its estimate of mission time has kept up with the wall clock."""
    tracker.now = max(tracker.now, s.time)
    return tracker.observe(s)


@pytest.mark.parametrize("bad, reason", [
    (state(9.0), "time back"),
    (state(10.0 + TIME_AHEAD + 3600.0), "time ahead"),
    (state(11.0, speed=100.0), "speed"),
    (state(11.0, alt=MISSION.ground_alt + CEILING + 1.0), "altitude"),
    (state(11.0, alt=MISSION.ground_alt - 60.0), "altitude"),
])
def test_an_implausible_state_is_rejected_and_changes_nothing(bad, reason):
    tracker = Tracker(MISSION)
    tracker.now = 10.0
    tracker.observe(state(10.0))
    before = (tracker.clock, tracker.aircraft[1].state)
    assert tracker.observe(bad) == []
    assert tracker.rejected == {reason: 1}
    assert (tracker.clock, tracker.aircraft[1].state) == before
    tracker.tick(11.0)
    assert tracker.aircraft[1].phase is not Phase.LOST  # an hour-ahead fix lost nobody


def test_a_wind_no_drone_could_fly_in_is_rejected():
    tracker = Tracker(MISSION)
    assert tracker.wind_seen(Wind(40.0, 0.0)) == [] and tracker.rejected == {"wind": 1}
    assert tracker.wind == MISSION.wind


def test_a_fix_far_from_the_plans_field_is_rejected_before_the_clock_starts(tmp_path):
    link = PaparazziLink(MISSION, request_prefix="42", flight_plans=(tmp_path,))
    far = FLIGHT_PARAM.format("1", 0, 0, 90, HOME[0] + 1.0, HOME[1], 14, 90, 225, 0, 0, EPOCH + 3600, 0, 15)
    assert link.handle(far) == ([], []) and link.rejected == {"position": 1}
    assert link.t0 is None and 1 not in link.aircraft  # nothing of a refused fix is kept


def test_a_dropped_aircraft_still_talking_is_kept():
    tracker = Tracker(MISSION)
    seen(tracker, state(10.0, Stage.HOLDING))
    tracker.order(1, 1, Order.TOFF)
    seen(tracker, state(30.0, Stage.STANDBY))
    tracker.dropped(Dropped(1))
    seen(tracker, state(31.0))
    tracker.tick(31.0 + 3 * TAMPER_GRACE)
    assert tracker.aircraft[1].phase is Phase.FLYING


def test_a_lost_aircraft_heard_again_is_found_again_and_can_be_landed():
    tracker = Tracker(MISSION, lost_after=10.0)
    seen(tracker, state(0.0, Stage.HOLDING))
    tracker.order(1, 1, Order.TOFF)
    tracker.tick(40.0)  # 40 s of silence: the clock follows the shell and the aircraft is lost
    assert tracker.aircraft[1].phase is Phase.LOST
    out = seen(tracker, state(41.0))
    assert [o.event for o in out if isinstance(o, EventReport)] == [Event.FOUND_AC]
    assert tracker.aircraft[1].phase is Phase.FLYING and tracker.alarms["found again"] == 1
    assert seen(tracker, state(41.5)) == []  # said once
    assert tracker.order(2, 1, Order.LAND)  # the reactive agent's answer is carried out
    assert tracker.aircraft[1].phase is Phase.LANDING


def test_out_of_the_ordered_stage_beyond_the_grace_sends_the_order_again():
    tracker = Tracker(MISSION)
    seen(tracker, state(0.0, Stage.HOLDING))
    tracker.order(1, 1, Order.TOFF)
    seen(tracker, state(20.0, Stage.STANDBY))
    tracker.order(2, 1, Order.EIGHT, MISSION.target("T1"))
    seen(tracker, state(21.0, Stage.TASK))
    assert seen(tracker, state(22.0, Stage.LANDING)) == []  # a stranger's jump: within the grace
    out = seen(tracker, state(22.0 + TAMPER_GRACE + 0.5, Stage.LANDING))
    assert out == [Command(1, Order.EIGHT, MISSION.wind, target=MISSION.target("T1"))]
    assert tracker.alarms["stage"] == 1


@pytest.fixture
def env(tmp_path):
    plan = write_flight_plan(MISSION, tmp_path / "flight_plan.xml")
    e = Environment(MISSION, request_prefix="42", flight_plans=(tmp_path,))
    e.start(0.0)
    e.handle("42_1 ground AIRCRAFTS 1,", 0.0)
    e.handle(format_answer("42_2", "ground", CONFIG, "1", plan.as_uri(), "x", "x", "x", "#ff0000", "ac1"), 0.0)
    assert e.links["paparazzi"].carries_out(1)
    return e


def fix(e, t, block):
    out = e.handle(FLIGHT_PARAM.format("1", 0, 0, 90, HOME[0], HOME[1], 14, 90, 225, 0, 0, EPOCH + t, 0, 15), t)
    return out + e.handle(NAV_STATUS.format("1", block, 0, t, t, HOME[0], HOME[1], 0, 225, 0, 0), t)


def test_a_strangers_jump_to_another_task_block_is_answered_with_our_lines(env):
    fp = env.links["paparazzi"].aircraft[1].flight_plan
    fix(env, 0.0, fp.block_id("Standby"))
    env.tracker.aircraft[1].phase = Phase.FLYING
    sent = env.handle(ORDER.format(5, 1, "EIGHT", "T1", *MISSION.frame.to_latlon(MISSION.target("T1").center.x,
                                                                                   MISSION.target("T1").center.y),
                                   0, 0, 0, 1.0), 1.0)
    assert sent[-2].split()[1] == JUMP_TO_BLOCK.name
    ours = [l for l in sent if l.split()[1] != STATE.name]
    fix(env, 1.5, fp.block_id("Identify"))
    assert [l for l in fix(env, 2.0, fp.block_id("Scan")) if l.split()[1] != STATE.name] == []  # within the grace
    again = fix(env, 2.0 + TAMPER_GRACE + 0.5, fp.block_id("Scan"))
    assert [l for l in again if l.split()[1] != STATE.name] == ours and env.alarms["block"] == 1
    moved = next(l for l in ours if l.split()[1] == "MOVE_WAYPOINT").split()
    wp = int(moved[3])
    stranger = WAYPOINT_MOVED.format("1", wp, HOME[0], HOME[1], 225.0, 175.0)
    assert env.handle(stranger, 7.0) == []
    fix(env, 7.0 + TAMPER_GRACE + 0.5, fp.block_id("Identify"))
    assert env.handle(stranger, 7.0 + TAMPER_GRACE + 0.5) == [" ".join(moved)] and env.alarms["waypoint"] == 1


@pytest.mark.parametrize("make", ["fifo", "device", "outside", "symlink", "big"])
def test_a_flight_plan_from_anywhere_else_is_refused_at_once(tmp_path, make):
    folder = tmp_path / "plans"
    folder.mkdir()
    good = write_flight_plan(MISSION, tmp_path / "outside.xml")
    path = {"fifo": folder / "fifo.xml", "device": "/dev/null", "outside": good, "symlink": folder / "link.xml",
            "big": folder / "big.xml"}[make]
    if make == "fifo":
        os.mkfifo(path)
    elif make == "symlink":
        path.symlink_to(good)
    elif make == "big":
        path.write_bytes(b" " * 2000)
    started = time.monotonic()
    with pytest.raises(FlightPlanError):
        read_flight_plan(path, (folder,), max_bytes=1000)
    assert time.monotonic() - started < 1.0


def test_a_refused_flight_plan_leaves_the_aircraft_unconfigured_and_asked_again(tmp_path):
    link = PaparazziLink(MISSION, request_prefix="42", flight_plans=(tmp_path,))
    link.start(0.0)
    link.handle("42_1 ground AIRCRAFTS 1,")
    assert link.handle(format_answer("42_2", "ground", CONFIG, "1", "file:///dev/null", "x", "x", "x", "#f00", "a"))\
        == ([], [])
    assert not link.carries_out(1) and link.rejected == {"flight plan": 1}
    assert link.tick(5.0) == [] and link.tick(10.0) == ["patrol_env 42_3 CONFIG_REQ 1"]
    plan = write_flight_plan(MISSION, tmp_path / "flight_plan.xml")
    forged = format_answer("42_2", "ground", CONFIG, "1", plan.as_uri(), "x", "x", "x", "#f00", "a")
    assert link.handle(forged) == ([], []) and not link.carries_out(1)  # not the answer to our request
    link.handle(format_answer("42_3", "ground", CONFIG, "1", plan.as_uri(), "x", "x", "x", "#f00", "a"))
    assert link.carries_out(1)


def test_a_restarted_environment_resumes_from_the_journal(tmp_path):
    """The old agent took off drone 1 and carried out EIGHT T1; the new one, built from the journal and
    the telemetry, reports SUCCESS for T1 when the payload's verdict comes, with the next event number."""
    from patrol.agents.reactive.journal import Journal

    journal = Journal(tmp_path / "journal.sqlite")
    t1 = MISSION.target("T1")
    lat, lon = MISSION.frame.to_latlon(t1.center.x, t1.center.y)
    journal.write("in", 1.0, [EVENT.format(1, 1, "READY", "-", 1.0)],
                  then=[ORDER.format(1, 1, "TOFF", "-", 0, 0, 0, 0, 0, 1.0)])
    journal.write("in", 30.0, [EVENT.format(2, 1, "FLYING", "-", 30.0)],
                  then=[ORDER.format(2, 1, "EIGHT", "T1", lat, lon, 0, 0, 0, 30.0)])
    journal.write("in", 31.0, [STATE.format(1, "task", lat, lon, 225, 90, 14, "EIGHT", "T1", 90.0, 1, 1000, 31.0)])
    journal.close()
    view = read_journal(tmp_path / "journal.sqlite")
    plan = write_flight_plan(MISSION, tmp_path / "flight_plan.xml")
    e = Environment(MISSION, request_prefix="43", flight_plans=(tmp_path,), journal=view, clock=40.0)
    e.start(40.0)
    e.handle("43_1 ground AIRCRAFTS 1,", 40.0)
    e.handle(format_answer("43_2", "ground", CONFIG, "1", plan.as_uri(), "x", "x", "x", "#f00", "a"), 40.0)
    fp = e.links["paparazzi"].aircraft[1].flight_plan
    out = fix(e, 40.0, fp.block_id("Identify"))
    assert e.tracker.aircraft[1].phase is Phase.TASK and e.tracker.aircraft[1].target == "T1"
    assert [l for l in out if l.split()[1] == EVENT.name] == []
    [s] = [STATE.parse(l) for l in e.tick(40.0) if l.split()[1] == STATE.name]
    assert (s.time, s.task, s.target, s.task_end) == (40.0, Order.EIGHT, "T1", 90.0)  # the patrol's clock goes on
    out = e.handle("patrol_payload PATROL_TASK_RESULT 1 T1 identify SUCCESS 41.0", 41.0)
    [event] = [EVENT.parse(l) for l in out if l.split()[1] == EVENT.name]
    assert (event.seq, event.ac_id, event.event, event.target) == (3, 1, Event.SUCCESS, "T1")
