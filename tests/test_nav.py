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


def test_a_survey_that_can_never_cover_its_rectangle_ends_once_it_would_fly_its_sweeps_again():
    """119 m wide on a 60 m grid, begun at the east: Paparazzi sweeps 30 m and 60 m inside the east
    edge, and its half-grid returns bring it back to them for ever (the western 29 m never swept).
    The simulator's survey ends its lap there, and the timing model's sweeps are the same ones;
    before, the simulator flew on until its battery ran out while the model counted 40 sweeps."""
    from patrol.agents.timing import Survey as ModelSurvey

    sw, ne = Point(-595.4, -406.6), Point(-476.4, -241.7)
    xs, south = ModelSurvey(sw, ne, 60.0).flown_from(-480.0, -450.0, math.pi / 2, P.carrot_distance)
    assert xs == pytest.approx([-506.4, -536.4]) and not south
    s = Survey(P, sw, ne, 60.0, -480.0, -450.0, math.pi / 2)
    swept = []
    for _ in range(6):  # each sweep flown edge to edge, the U-turn left to the course
        swept.append(s.x0)
        assert s.update(s.x0, sw.y + 1 if s.going_north else ne.y - 1) in ([], [("entry", 1.0)])
        events = s.update(s.x0, ne.y + 1 if s.going_north else sw.y - 1)
        if ("lap", 1.0) in events:
            break
        s.uturn = False
    assert swept == pytest.approx(xs) and s.laps == 1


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


def _fly_oval(radius, wind, seconds=500.0, dt=0.1):
    """An oval (p1 (0, 0), p2 (300, 0)) flown from (-100, 100): the navigator, its lap times and the track."""
    from patrol.agents.mission import Wind
    from patrol.sim.flight import Airframe
    from patrol.sim.nav import Oval

    oval = Oval(P, Point(0, 0), Point(300, 0), radius)
    air = Airframe(-100.0, 100.0, 100.0, heading=0.0, airspeed=DRONE.airspeed)
    w = Wind(*wind)
    t, laps, track = 0.0, [], []
    while t < seconds:
        course, speed = air.course_and_speed(w)
        air.bank = oval.bank(air.x, air.y, course, speed, air.bank, dt)
        air.step(dt, w)
        t += dt
        laps += [t for what, _ in oval.update(air.x, air.y) if what == "lap"]
        track.append((t, air.x, air.y))
    return oval, laps, track


def _off_oval(oval, x, y):
    """Distance (m) of (x, y) from the oval's figure: the two half circles and the two sides round the centres."""
    a, b = oval.c1, oval.c2
    lx, ly = b.x - a.x, b.y - a.y
    u = max(0.0, min(1.0, ((x - a.x) * lx + (y - a.y) * ly) / (lx * lx + ly * ly)))
    return abs(math.hypot(x - a.x - u * lx, y - a.y - u * ly) - oval.radius)


@pytest.mark.parametrize("radius", [60.0, -60.0, 100.0])
def test_oval_is_two_half_circles_and_two_sides_with_p1_p2_one_side(radius):
    oval, laps, track = _fly_oval(radius, (0.0, 0.0))
    # nav_oval's centres are a radius beside p1 and p2, on the side the turn goes (right when clockwise).
    side = -1.0 if radius > 0 else 1.0
    assert (oval.c1, oval.c2) == (Point(0, side * abs(radius)), Point(300, side * abs(radius)))
    assert len(laps) >= 4 and oval.laps == len(laps)
    after = [(x, y) for t, x, y in track if t > laps[0]]
    assert max(_off_oval(oval, x, y) for x, y in after) < 4.0
    assert min(math.hypot(x, y) for x, y in after) < 4.0 and min(math.hypot(x - 300, y) for x, y in after) < 4.0
    perimeter = 2 * 300 + 2 * math.pi * abs(radius)
    lap = laps[2] - laps[1]
    assert lap == pytest.approx(perimeter / DRONE.airspeed, rel=0.02)


def test_oval_laps_in_wind_take_the_same_time_and_longer_than_in_calm():
    _, calm, _ = _fly_oval(60.0, (0.0, 0.0))
    oval, laps, track = _fly_oval(60.0, (5.0, 3.0), seconds=700.0)
    times = [b - a for a, b in zip(laps, laps[1:])]
    assert len(times) >= 4 and max(times) - min(times) < 0.01 * min(times)
    assert min(times) > calm[2] - calm[1]
    assert max(_off_oval(oval, x, y) for t, x, y in track if t > laps[0]) < 6.0


def test_real_plan_oval_flies_paparazzis_oval(shared):
    from dataclasses import replace

    from patrol.agents.flightplan import read_flight_plan
    from patrol.agents.missionfile import default_mission
    from patrol.sim.nav import Oval

    path = shared / "data/paparazzi/flight_plans/recent/basic.xml"
    fp = read_flight_plan(path)
    home = fp.waypoint("HOME")
    mission = replace(default_mission(), lat0=fp.lat0, lon0=fp.lon0, ground_alt=fp.ground_alt,
                      home=Point(home.x, home.y))
    sim = Simulator(mission, None, path, nav="paparazzi")
    sim.advance(11.0)
    assert sim.handle(f"gcs JUMP_TO_BLOCK 1 {fp.block_id('Takeoff')}") == []
    sim.advance(sim.now + 150.0)
    assert sim.handle(f"gcs JUMP_TO_BLOCK 1 {fp.block_id('Oval 1-2')}") == []
    a = sim.aircraft["1"].aircraft
    laps: list[float] = []
    track = []
    t0 = sim.now
    while sim.now < t0 + 500.0:
        sim.advance(sim.now + 0.5)
        oval = a.motion.follower
        assert isinstance(oval, Oval)
        if oval.laps > len(laps):
            laps.append(sim.now)
        if laps:
            track.append((a.air.x, a.air.y))
    assert len(laps) >= 3
    times = [b - a for a, b in zip(laps, laps[1:])]
    assert max(times) - min(times) < 0.03 * min(times)
    assert max(_off_oval(oval, x, y) for x, y in track) < 8.0  # in the mission's wind


def test_auto_throttle_airspeed_drops_in_a_climb_rises_in_a_descent_and_comes_back_level(tmp_path):
    from patrol.sim.nav import AutoThrottle

    at = AutoThrottle.of(DRONE)
    speed = DRONE.airspeed
    for _ in range(300):
        speed = at.airspeed(speed, DRONE.climb_rate, None, 0.1)
    assert speed < DRONE.airspeed - 1.0
    assert at.throttle == pytest.approx(0.45 + 0.15 * DRONE.climb_rate)
    assert at.pitch == pytest.approx(0.05 * DRONE.climb_rate)
    for _ in range(300):
        speed = at.airspeed(speed, -DRONE.descent_rate, None, 0.1)
    assert speed > DRONE.airspeed + 1.0
    for _ in range(300):
        speed = at.airspeed(speed, 0.0, None, 0.1)
    assert speed == pytest.approx(DRONE.airspeed, abs=0.05) and at.throttle == pytest.approx(0.45)
    # Full throttle pays for the drone's climb rate: the airspeed holds.
    assert at.airspeed(DRONE.airspeed, DRONE.climb_rate, 1.0, 0.1) == pytest.approx(DRONE.airspeed)
    f = tmp_path / "a.xml"
    f.write_text('<airframe name="x"><section name="VERTICAL CONTROL" prefix="V_CTL_">'
                 '<define name="AUTO_THROTTLE_NOMINAL_CRUISE_THROTTLE" value="0.6"/>'
                 '<define name="AUTO_THROTTLE_CLIMB_THROTTLE_INCREMENT" value="0.1"/>'
                 '<define name="AUTO_THROTTLE_PITCH_OF_VZ_PGAIN" value="0.08"/></section></airframe>')
    tuned = AutoThrottle.of(DRONE, read_airframe(f))
    assert (tuned.cruise_throttle, tuned.climb_throttle_increment, tuned.pitch_of_vz) == (0.6, 0.1, 0.08)
    f.write_text('<airframe name="x"><section name="VERTICAL CONTROL" prefix="V_CTL_">'
                 '<define name="AIRSPEED_PGAIN" value="0.15"/></section></airframe>')
    held = AutoThrottle.of(DRONE, read_airframe(f))
    assert held.held and held.airspeed(13.0, DRONE.climb_rate, None, 0.1) == 13.0


def test_flight_param_airspeed_varies_with_climb_under_paparazzi_only(shared):
    from dataclasses import replace

    from patrol.agents.flightplan import read_flight_plan
    from patrol.agents.missionfile import default_mission

    path = shared / "data/paparazzi/flight_plans/recent/basic.xml"
    fp = read_flight_plan(path)
    home = fp.waypoint("HOME")
    mission = replace(default_mission(), lat0=fp.lat0, lon0=fp.lon0, ground_alt=fp.ground_alt,
                      home=Point(home.x, home.y))
    nominal = mission.drones[0].airspeed
    for nav in ("paparazzi", "model"):
        sim = Simulator(mission, None, path, nav=nav)
        sim.advance(11.0)
        sim.handle(f"gcs JUMP_TO_BLOCK 1 {fp.block_id('Takeoff')}")
        lines = sim.advance(sim.now + 150.0)
        last = [line.split() for _, line in lines if " FLIGHT_PARAM 1 " in line][-1]
        stdby = fp.waypoint("STDBY").id  # Standby is circled 25 m lower: a descent
        assert sim.handle(f"gcs MOVE_WAYPOINT 1 {stdby} {last[6]} {last[7]} {fp.ground_alt + 25}")[0].split()[1] \
            == "WAYPOINT_MOVED"
        lines += sim.advance(sim.now + 200.0)
        params = [line.split() for _, line in lines if " FLIGHT_PARAM 1 " in line]
        flown = [(float(p[11]), float(p[15])) for p in params if float(p[15]) > 0]  # (climb, airspeed) aloft
        climbs = [v for c, v in flown if c > 0.5]
        descents = [v for c, v in flown if c < -0.5]
        assert climbs and descents
        if nav == "model":
            assert {v for _, v in flown} == {nominal}
            continue
        assert max(climbs[len(climbs) // 2:]) < nominal - 0.5
        assert min(descents[len(descents) // 2:]) > nominal + 0.5
        level = [v for c, v in flown if c == 0.0]
        assert level and abs(level[len(level) // 2] - nominal) < 0.1
