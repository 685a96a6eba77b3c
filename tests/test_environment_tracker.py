"""The environment's link-neutral tracker, driven with aircraft states (no ground line, no bus)."""

import pytest

from patrol.agents.environment.tracker import (FINAL_REPEATS, TAMPER_GRACE, AircraftState, Command, Dropped,
                                               EventReport, PatrolState, Stage, Tracker, WindReport)
from patrol.agents.mission import Point, Wind
from patrol.agents.missionfile import default_mission
from patrol.agents.timing import finish_time, takeoff_path, task_path
from patrol.agents.vocabulary import Event, Order, Phase, Verdict

MISSION = default_mission()
HOME = MISSION.frame.to_latlon(MISSION.home.x, MISSION.home.y)


def state(ac, t, stage, *, automatic=True, killed=False, at=HOME, course=90.0):
    return AircraftState(ac, time=t, lat=at[0], lon=at[1], alt=175.0, course=course, speed=15.0, stage=stage,
                         automatic=automatic, killed=killed, flight_time=t)


def seen(tracker, s):
    """The state, told as the shell does: its estimate of mission time has kept up with the wall clock."""
    tracker.now = max(tracker.now, s.time or 0.0)
    return tracker.observe(s)


def events(out):
    return [(o.ac_id, o.event, o.target) for o in out if isinstance(o, EventReport)]


def last_state(out):
    return [o for o in out if isinstance(o, PatrolState)][-1]


@pytest.fixture
def tracker():
    return Tracker(MISSION, lost_after=10.0, repeat_after=5.0, outcome_grace=120.0)


def fly(tracker, ac, t=0.0):
    """Ready, ordered off, take-off done: in standby at ``t + 30``."""
    assert events(seen(tracker, state(ac, t, Stage.HOLDING))) == [(ac, Event.READY, None)]
    tracker.order(ac, ac, Order.TOFF)
    assert events(seen(tracker, state(ac, t + 30.0, Stage.STANDBY))) == [(ac, Event.FLYING, None)]


def test_ready_needs_a_fix_the_holding_stage_automatic_mode_and_no_kill(tracker):
    assert seen(tracker, AircraftState(1, time=None, stage=Stage.HOLDING, automatic=True)) == []  # no fix yet
    assert seen(tracker, state(1, 0.0, stage=None)) == []  # stage unknown (no flight plan yet)
    assert seen(tracker, state(1, 0.0, Stage.HOLDING, automatic=False)) == []  # a pilot's sticks
    assert seen(tracker, state(1, 0.0, Stage.HOLDING, killed=True)) == []
    out = seen(tracker, state(1, 1.0, Stage.HOLDING))
    assert events(out) == [(1, Event.READY, None)]
    assert last_state(out).phase is Phase.READY and tracker.clock == 1.0
    assert seen(tracker, state(1, 1.5, Stage.HOLDING)) == []  # said once


def test_take_off_is_a_command_and_ends_in_standby(tracker):
    seen(tracker, state(2, 4.0, Stage.HOLDING))
    out = tracker.order(7, 2, Order.TOFF)
    assert out[0] == Command(2, Order.TOFF, MISSION.wind)
    drone = MISSION.drone(2)
    s = last_state(out)
    assert (s.phase, s.order, s.target) == (Phase.TAKING_OFF, Order.TOFF, None)
    takeoff = takeoff_path(MISSION, drone, MISSION.wind)
    # Paparazzi's climb route ends a carrot before CLIMB (the default mission's drones carry one).
    assert s.task_end == pytest.approx(4.0 + takeoff.duration(drone.airspeed, MISSION.wind) - drone.carrot)
    assert tracker.order(7, 2, Order.TOFF) == []  # the same order again: carried out once
    assert seen(tracker, state(2, 20.0, Stage.TAKING_OFF)) == []
    assert events(seen(tracker, state(2, 30.0, Stage.STANDBY))) == [(2, Event.FLYING, None)]


def test_a_task_ends_when_flown_from_here_and_its_verdict_is_the_event(tracker):
    fly(tracker, 1)
    d1 = MISSION.target("D1")
    here = Point(*MISSION.frame.to_xy(*HOME))
    out = tracker.order(10, 1, Order.DROP, d1)
    drone, wind = MISSION.drone(1), MISSION.wind
    east = 0.0  # course 90 degrees from north, in the frame's radians from east
    expected = 30.0 + finish_time(drone, wind, here, east, task_path(d1, wind))
    s = last_state(out)
    assert (s.phase, s.order, s.target) == (Phase.TASK, Order.DROP, "D1") and s.task_end == pytest.approx(expected)
    assert tracker.verdict(1, "T4", Verdict.SUCCESS) == []  # not the target it is doing
    out = tracker.verdict(1, "D1", Verdict.SUCCESS)
    assert events(out) == [(1, Event.SUCCESS, "D1")]
    assert last_state(out).balls == drone.balls - 1 and last_state(out).phase is Phase.FLYING
    assert tracker.verdict(1, "D1", Verdict.SUCCESS) == []  # no task under way any more


def test_a_task_without_a_verdict_long_after_its_end_fails(tracker):
    fly(tracker, 1)
    tracker.order(10, 1, Order.EIGHT, MISSION.target("T4"))
    end = tracker.aircraft[1].task_end
    seen(tracker, state(1, end + 119.0, Stage.TASK))
    assert events(tracker.tick(end + 119.0)) == []
    seen(tracker, state(1, end + 121.0, Stage.TASK))
    assert events(tracker.tick(end + 121.0)) == [(1, Event.FAIL, "T4")]


def test_silence_a_kill_or_the_link_dropping_it_loses_an_aircraft(tracker):
    for ac in (1, 2, 3):
        fly(tracker, ac)
    tracker.order(20, 1, Order.EIGHT, MISSION.target("T1"))
    seen(tracker, state(2, 45.0, Stage.STANDBY))
    seen(tracker, state(3, 45.0, Stage.STANDBY))
    lost = [e for e in events(tracker.tick(45.0)) if e[1] is Event.LOST_AC]
    assert lost == [(1, Event.LOST_AC, "T1")]  # 15 s silent while the others go on
    assert events(seen(tracker, state(2, 46.0, Stage.STANDBY, killed=True))) == [(2, Event.LOST_AC, None)]
    assert tracker.dropped(Dropped(3)) == []  # lost only if its telemetry stops too
    assert events(tracker.tick(46.0 + TAMPER_GRACE + 0.5)) == [(3, Event.LOST_AC, None)]
    assert tracker.order(21, 3, Order.LAND) == []  # lost: no more orders


def test_an_unanswered_event_is_said_again_and_a_final_one_only_a_few_times(tracker):
    first = seen(tracker, state(1, 0.0, Stage.HOLDING))[0]
    seen(tracker, state(1, 4.0, Stage.HOLDING))
    assert events(tracker.tick(4.0)) == []
    seen(tracker, state(1, 5.0, Stage.HOLDING))
    assert [o for o in tracker.tick(5.0) if isinstance(o, EventReport)] == [first]  # same seq
    tracker.order(1, 1, Order.TOFF)
    seen(tracker, state(1, 30.0, Stage.STANDBY))
    tracker.order(2, 1, Order.LAND)
    landed = seen(tracker, state(1, 60.0, Stage.LANDED))
    assert events(landed) == [(1, Event.LANDED, None)]
    repeats = 0
    for t in range(61, 120):
        seen(tracker, state(1, float(t), Stage.LANDED))
        repeats += len(events(tracker.tick(float(t))))
    assert repeats == FINAL_REPEATS


def test_a_wind_estimate_is_reported_only_when_it_changes_the_wind(tracker):
    w = MISSION.wind
    assert tracker.wind_seen(Wind(w.east + 0.1, w.north)) == []
    out = tracker.wind_seen(Wind(w.east + 2.0, w.north))
    assert out == [WindReport(Wind(w.east + 2.0, w.north), 0.0)] and tracker.wind == Wind(w.east + 2.0, w.north)
    fly(tracker, 1)
    assert tracker.order(5, 1, Order.LAND)[0].wind == tracker.wind  # commands placed in that wind


def test_a_task_order_needs_its_target(tracker):
    fly(tracker, 1)
    with pytest.raises(ValueError, match="EIGHT needs a target"):
        tracker.order(9, 1, Order.EIGHT)
    assert tracker.aircraft[1].phase is Phase.FLYING and tracker.aircraft[1].last_order == 1
