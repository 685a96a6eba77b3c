"""Paparazzi's navigation (patrol.sim.nav): carrots, approaching, the course loop, and flights with it."""

import math

import pytest

from patrol.agents.mission import Drone, Point, Wind
from patrol.sim.nav import Circle, Goto, NavParams, Survey, approaching, read_airframe
from patrol.sim.simulator import Simulator

DRONE = Drone(1, airspeed=14.0, endurance=1800.0, max_bank=45.0)
P = NavParams.of(DRONE)


def test_params_come_from_the_drone_and_an_airframe_file_wins(tmp_path):
    assert P.airspeed == 14.0 and P.roll_max == pytest.approx(math.radians(45)) and P.carrot_distance == 70.0
    f = tmp_path / "a.xml"
    f.write_text('<airframe name="x"><section name="MISC"><define name="NOMINAL_AIRSPEED" value="12."/>'
                 '<define name="CARROT" value="4." unit="s"/></section><section name="HC">'
                 '<define name="ROLL_MAX_SETPOINT" value="35" unit="deg"/></section></airframe>')
    p = NavParams.of(DRONE, read_airframe(f))
    assert (p.airspeed, p.carrot) == (12.0, 4.0) and p.roll_max == pytest.approx(math.radians(35))
    bad = tmp_path / "b.xml"
    bad.write_text("<nothing/>")
    with pytest.raises(ValueError, match="no <airframe>"):
        read_airframe(bad)


def test_approaching_within_a_carrot_or_past_the_waypoint():
    wp, start = Point(100, 0), Point(0, 0)
    assert not approaching(20, 0, wp, start, 5.0, 14.0)   # 80 m to go > 70 m
    assert approaching(40, 0, wp, start, 5.0, 14.0)       # 60 m to go
    assert approaching(120, 50, wp, start, 0.0, 14.0)     # past it
    assert not approaching(110, 0, wp, start, -2.0, 14.0)  # a negative time flies beyond it
    assert approaching(130, 0, wp, start, -2.0, 14.0)


def test_route_carrot_is_ahead_on_the_segment_and_the_roll_is_limited_in_rate_and_size():
    g = Goto(P, Point(1000, 0), Point(0, 0), route=True, approaching_time=5.0)
    bank = g.bank(100, 50, 0.0, 14.0, 0.0, 0.1)
    assert g.carrot == Point(170, 0)
    assert bank == pytest.approx(-P.roll_rate * 0.1)  # right, towards the line, at the rate limit
    for _ in range(100):
        bank = g.bank(100, 50, math.pi / 2, 14.0, bank, 0.1)
    assert bank == pytest.approx(-P.roll_max)  # a course error of 90 deg saturates at the roll limit


def test_circle_carrot_leads_round_the_circle_with_the_turn_pre_banked():
    c = Circle(P, Point(0, 0), 60.0, clockwise=True)
    c.bank(60, 0, -math.pi / 2, 14.0, 0.0, 0.1)
    angle = math.atan2(c.carrot.y, c.carrot.x)
    assert angle == pytest.approx(-math.pi / 4)  # the carrot angle 70/60 rad held to pi/4, clockwise
    assert c.pre_bank == pytest.approx(-math.atan(14.0 ** 2 / (9.81 * 60)))


def test_survey_starts_on_the_nearest_sweep_and_turns_at_the_edge():
    s = Survey(P, Point(0, 0), Point(300, 200), 60.0, 140.0, -50.0, math.pi / 2)
    assert s.x0 == 140.0 and s.going_north
    assert s.update(140, 1) == [("entry", 1.0)]
    s.update(140, 201)
    assert s.uturn and s.x0 == 200.0 and not s.going_north


@pytest.fixture
def flown(tmp_path):
    from patrol.bench.fidelity import fly, plan_default

    mission, plan = plan_default(time_limit=2.0)
    navs = ("model", "paparazzi")
    return mission, plan, {nav: fly(mission, plan.routes, tmp_path / f"{nav}.xml", nav=nav)
                           for nav in navs}


def test_the_timing_model_times_paparazzi_s_navigation(flown):
    from patrol.agents.timing import PhaseKind

    mission, plan, flights = flown
    model, paparazzi = flights["model"], flights["paparazzi"]
    assert all(t is not None for t in paparazzi.landed.values())
    assert sum(p.flown is not None for p in paparazzi.phases) == len(paparazzi.phases)
    # The climb route ends a carrot (5 s) before its waypoint, and the model says so.
    takeoffs = [p for p in paparazzi.phases if p.label == "take-off"]
    assert [p.flown for p in takeoffs] == pytest.approx([25.0 - 5.0] * len(takeoffs), abs=0.2)
    assert [p.predicted for p in takeoffs] == pytest.approx([20.0] * len(takeoffs))
    # Legs and tasks within 5 % on average, 10 % each; a leg shorter than a carrot ends on an
    # approaching check that fires within a second either way: not a proportion to hold.
    carrot = mission.drones[0].carrot
    for what in (PhaseKind.LEG, PhaseKind.TASK):
        errors = [abs(p.error) for p in paparazzi.phases
                  if p.what is what and p.error is not None and p.predicted > carrot]
        assert sum(errors) / len(errors) < 0.05 and max(errors) < 0.10, what
    assert max(abs(p.error) for p in model.phases if p.error is not None) < 0.05


def test_nav_must_be_known(tmp_path):
    from patrol.agents.missionfile import default_mission

    with pytest.raises(ValueError, match="nav must be one of model, paparazzi"):
        Simulator(default_mission(), nav="autopilot")


def _fly_eight(start, heading):
    """The eight round (0, 0) with its first loop east (radius 40), flown from ``start``: its entry and
    first lap events with their times, and how far from the first loop's circle it left that loop."""
    from patrol.sim.flight import Airframe
    from patrol.sim.nav import Eight

    nav = Eight(NavParams.of(Drone(1, 14.0, 3600, carrot=5.0)), Point(0, 0), Point(80, 0), 40.0)
    air = Airframe(start.x, start.y, 100.0, heading=heading, airspeed=14.0)
    events, t, off, wind = [], 0.0, None, Wind(0.0, 0.0)
    while t < 300 and len(events) < 2:
        course, speed = air.course_and_speed(wind)
        air.bank = nav.bank(air.x, air.y, course, speed, air.bank, 0.1)
        air.step(0.1, wind)
        t += 0.1
        state = nav.state
        events += [(what, round(t, 1)) for what, _ in nav.update(air.x, air.y)]
        if off is None and state == Eight.C1 and nav.state == Eight.R1T:
            off = abs(math.hypot(air.x - 80, air.y) - 40)
    return events, off


def test_the_eight_begins_at_its_first_crossing_on_the_figure_round_its_first_loop_or_not():
    joined, off_joined = _fly_eight(Point(80, 300), -math.pi / 2)  # from the north: round c1 first
    cut, off_cut = _fly_eight(Point(120, -300), math.pi / 2)  # from the south-east: in c1's exit window
    assert off_joined < 10 and off_cut > 40  # the second left c1's state without going round it
    assert [w for w, _ in joined] == ["entry", "lap"] and [w for w, _ in cut] == ["entry", "lap"]
    # Its first crossing begins the figure all the same, and a figure takes as long either way.
    assert cut[1][1] - cut[0][1] == pytest.approx(joined[1][1] - joined[0][1], rel=0.05)
