"""Paparazzi's navigation (patrol.sim.nav): carrots, approaching, the course loop, and flights with it."""

import math

import pytest

from patrol.agents.mission import Drone, Point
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
