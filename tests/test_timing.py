import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol.agents.mission import EIGHT_RADIUS, Drone, Kind, Mission, Point, Target, Wind
from patrol.agents.missionfile import default_mission
from patrol.agents.problem import DroneState, Problem
from patrol.agents.plan import route_time
from patrol.agents.timing import (Arc, Eight, Line, PhaseKind, Survey, dubins, dubins_one, finish_time,
                                  ground_speed, into_wind, landing_path, leg_duration, leg_path, leg_time, schedule,
                                  takeoff_path, task_path, time_table)


def test_ground_speed_formula():
    w = Wind(3.0, 0.0)
    assert ground_speed(14.0, Wind(), 1, 0) == pytest.approx(14.0)
    assert ground_speed(14.0, w, 1, 0) == pytest.approx(17.0)   # tailwind
    assert ground_speed(14.0, w, -1, 0) == pytest.approx(11.0)  # headwind
    assert ground_speed(14.0, w, 0, 1) == pytest.approx(math.sqrt(14**2 - 9))  # crosswind, crabbing
    assert ground_speed(2.0, w, -1, 0) == 0.0  # cannot make way against the wind


def test_legs_are_asymmetric_in_wind():
    w = Wind(4.0, 1.0)
    p, q = Point(0, 0), Point(500, 200)
    there, back = leg_time(13.0, w, p, q), leg_time(13.0, w, q, p)
    assert there < back
    assert leg_time(13.0, Wind(), p, q) == pytest.approx(math.hypot(500, 200) / 13.0)


def _continuous(segments, tol=1e-6):
    for a, b in zip(segments, segments[1:]):
        assert math.dist((a.end.x, a.end.y), (b.start.x, b.start.y)) < tol


def _heading(seg, at_end):
    if isinstance(seg, Line):
        return math.atan2(seg.end.y - seg.start.y, seg.end.x - seg.start.x)
    angle = seg.start_angle + (seg.sweep if at_end else 0.0)
    return angle + math.copysign(math.pi / 2, seg.sweep)


def test_eight_is_a_smooth_closed_figure_through_its_centre():
    eight = Eight(Point(10, 20), 40.0, (0.6, 0.8))
    path = eight.path()
    _continuous(path)
    assert path[0].start == eight.center and path[-1].end == Point(10, 20) or \
        math.dist((path[-1].end.x, path[-1].end.y), (10, 20)) < 1e-9
    for a, b in zip(path, path[1:] + path[:1]):  # tangent everywhere, and closed with the same heading
        d = (_heading(a, True) - _heading(b, False) + math.pi) % (2 * math.pi) - math.pi
        assert abs(d) < 1e-9
    length = sum(s.length for s in path)
    assert length == pytest.approx((4 * math.sqrt(3) + 8 * math.pi / 3) * 40.0)
    # Paparazzi's turn_around (first loop centre) 2 radius from the crossing point.
    assert math.dist((eight.turn_around.x, eight.turn_around.y), (10, 20)) == pytest.approx(80.0)


def test_eight_duration_in_no_wind_is_length_over_airspeed_and_longer_in_wind():
    t = Target("A", Kind.IDENTIFY, position=Point(0, 0))
    calm = task_path(t, Wind()).duration(12.0, Wind())
    assert calm == pytest.approx((4 * math.sqrt(3) + 8 * math.pi / 3) * EIGHT_RADIUS / 12.0, rel=1e-9)
    windy = Wind(4.0, 0.0)
    assert task_path(t, windy).duration(12.0, windy) > calm  # a closed loop always loses in wind


def test_arc_time_matches_a_fine_numerical_integral():
    w = Wind(3.0, -2.0)
    arc = Arc(Point(0, 0), 30.0, 0.3, -4.0)
    angles = np.linspace(0.3, 0.3 - 4.0, 200001)
    mid = (angles[:-1] + angles[1:]) / 2
    ux, uy = np.sin(mid), -np.cos(mid)  # clockwise course
    exact = np.sum(30.0 * 4.0 / 200000 / ground_speed(13.0, w, ux, uy))
    assert arc.duration(13.0, w) == pytest.approx(exact, rel=1e-7)


def test_survey_lawnmower():
    s = Survey(Point(0, 0), Point(200, 100), 50.0)
    assert s.sweeps == [25.0, 75.0, 125.0, 175.0]
    path = s.path()
    _continuous(path)
    lines = [p for p in path if isinstance(p, Line)]
    turns = [p for p in path if isinstance(p, Arc)]
    assert len(lines) == 4 and len(turns) == 3 and all(abs(t.sweep) == pytest.approx(math.pi) for t in turns)
    assert sum(p.length for p in path) == pytest.approx(400 + 3 * math.pi * 25)
    assert s.start == Point(25.0, 0) and s.end == Point(175.0, 0)


def test_drop_approaches_into_the_wind():
    w = Wind(0.0, 5.0)  # air moving north: approach flying south
    t = Target("D", Kind.DROP, position=Point(100, 100))
    path = task_path(t, w)
    assert into_wind(w) == pytest.approx((0.0, -1.0))
    assert path.entry.y > 100 > path.exit.y
    assert path.duration(14.0, w) == pytest.approx((path.entry.y - path.exit.y) / 9.0)


def test_explicit_duration_wins_and_makes_a_point_task():
    t = Target("S", Kind.SCAN, sw=Point(0, 0), ne=Point(100, 60), duration=42.0)
    path = task_path(t, Wind(3, 3))
    assert path.entry == path.exit == Point(50, 30)
    assert path.duration(12.0, Wind(3, 3)) == 42.0


def _mission(**kw):
    d = dict(lat0=43.5, lon0=1.2, home=Point(0, 0), wind=Wind(2.0, 1.0),
             drones=(Drone(1, 13.0, 1800, True, 1), Drone(2, 15.0, 1800, False, 2, takeoff=20.0, landing=30.0)),
             targets=(Target("A", Kind.IDENTIFY, position=Point(300, 100)),
                      Target("B", Kind.DROP, position=Point(-200, 250)),
                      Target("C", Kind.SCAN, sw=Point(100, -300), ne=Point(250, -200))))
    d.update(kw)
    return Mission(**d)


def test_time_table_is_leg_plus_duration():
    m = _mission()
    table = time_table(Problem.initial(m))
    w = m.wind
    a, b = task_path(m.target("A"), w), task_path(m.target("B"), w)
    d1, d2 = m.drone(1), m.drone(2)
    expected = leg_duration(d1, w, a.exit, a.exit_course, b.entry, b.entry_course) + b.duration(13.0, w)
    assert table.arc[0, 0, 1] == pytest.approx(expected, rel=1e-9)
    assert table.arc[0, 0, 1] != pytest.approx(table.arc[0, 1, 0])  # asymmetric
    to = takeoff_path(m, d1, w)
    assert table.start[0, 0] == pytest.approx(
        to.duration(13.0, w) + leg_duration(d1, w, to.exit, to.exit_course, a.entry, a.entry_course)
        + a.duration(13.0, w), rel=1e-9)
    assert to.duration(13.0, w) == pytest.approx(m.height / d1.climb_rate)
    land = landing_path(m, d1, w)
    assert table.land[0, 0] == pytest.approx(
        leg_duration(d1, w, a.exit, a.exit_course, land.entry, land.entry_course) + m.height / d1.descent_rate)
    # explicit take-off and landing durations of drone 2: no course at HOME
    assert table.start[1, 1] == pytest.approx(
        20.0 + leg_duration(d2, w, m.home, None, b.entry, b.entry_course) + b.duration(15.0, w))
    assert table.land[1, 1] == pytest.approx(leg_duration(d2, w, b.exit, b.exit_course, m.home, None) + 30.0)
    assert table.allowed.tolist() == [[True, True, True], [False, True, False]]
    assert table.empty.tolist() == [0.0, 0.0]


def test_online_start_is_the_end_of_the_current_task():
    m = _mission()
    here = Point(500, 500)
    p = Problem(m, (DroneState(1, here, balls=0, endurance=900.0, ready_in=35.0, airborne=True, course=1.0),),
                ("A", "C"))
    table = time_table(p)
    a = task_path(m.target("A"), m.wind)
    d1 = m.drone(1)
    assert table.start[0, 0] == pytest.approx(
        35.0 + leg_duration(d1, m.wind, here, 1.0, a.entry, a.entry_course) + a.duration(13.0, m.wind))
    land = landing_path(m, d1, m.wind)
    assert table.empty[0] == pytest.approx(
        35.0 + leg_duration(d1, m.wind, here, 1.0, land.entry, land.entry_course) + m.height / 1.5)
    assert table.balls.tolist() == [0] and table.endurance.tolist() == [900.0]


def _problems(carrot=0.0):
    m = _mission()
    m = Mission(**{**vars(m), "drones": tuple(Drone(**{**vars(d), "carrot": carrot}) for d in m.drones)})
    online = Problem(m, (DroneState(1, Point(500, 500), balls=1, endurance=900.0, ready_in=35.0, airborne=True,
                                    course=1.0),
                         DroneState(2, Point(-100, 0), balls=2, endurance=900.0, ready_in=4.0, airborne=True)),
                     ("A", "B", "C"))
    return [Problem.initial(m), online]


@pytest.mark.parametrize("carrot", [0.0, 5.0])
@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("route", [(), ("B",), ("C", "A"), ("A", "B", "C"), ("B", "C", "A")])
def test_schedule_is_back_to_back_and_adds_up_to_the_route_time_and_the_table(which, route, carrot):
    p = _problems(carrot)[which]
    m, table = p.mission, time_table(p)
    for k, state in enumerate(p.drones):
        drone = m.drone(state.id)
        phases = schedule(m, p.wind, drone, state, route)
        if not route and not state.airborne:
            assert phases == () and route_time(p, state.id, route) == 0.0 == table.empty[k]
            continue
        kinds = [PhaseKind.LEG, PhaseKind.TASK] * len(route) + [PhaseKind.LEG, PhaseKind.LANDING]
        assert [ph.kind for ph in phases] == ([] if state.airborne else [PhaseKind.TAKEOFF]) + kinds
        assert [ph.target.id for ph in phases if ph.kind is PhaseKind.TASK] == list(route)
        assert phases[0].start == state.ready_in
        assert all(a.end == b.start for a, b in zip(phases, phases[1:]))
        total = state.ready_in + sum(ph.duration for ph in phases)
        assert total == pytest.approx(phases[-1].end, abs=1e-9)
        assert total == pytest.approx(route_time(p, state.id, route), abs=1e-9)
        cost = table.route_cost(k, [table.target_ids.index(t) for t in route])
        assert total == pytest.approx(cost, abs=1e-9)


def test_a_leg_and_its_task_take_the_finish_time():
    p = _problems()[1]
    m, state = p.mission, p.drones[0]
    drone = m.drone(state.id)
    leg, task = schedule(m, p.wind, drone, state, ("A",))[:2]
    assert leg.duration + task.duration == pytest.approx(
        finish_time(drone, p.wind, state.position, state.course, task_path(m.target("A"), p.wind)), abs=1e-9)


def test_the_schedule_s_ground_path_is_one_unbroken_track_timed_like_its_phases():
    m = _mission()
    drone = m.drone(1)
    start = DroneState.at_home(m, drone)
    phases = schedule(m, m.wind, drone, start, ("A", "B", "C"), segments=True)
    assert all(ph.segments is None for ph in schedule(m, m.wind, drone, start, ("A", "B", "C")))
    track = [seg for ph in phases for seg in ph.segments]
    _continuous(track)
    assert track[0].start == m.home and track[-1].end == m.home
    for ph in phases:
        assert sum(seg.duration(drone.airspeed, m.wind) for seg in ph.segments) == pytest.approx(ph.duration, rel=1e-9)


def _course_of(seg, at_end):
    return _heading(seg, at_end)


def _angle(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("c0,c1", [(0.3, 2.0), (0.0, math.pi), (-1.0, -1.0), (None, 1.2), (2.5, None), (None, None)])
@pytest.mark.parametrize("q", [Point(400, 100), Point(-300, 250), Point(30, -10), Point(0, 60)])
def test_leg_turn_straight_turn(c0, c1, q):
    drone, w = Drone(1, 14.0, 1800, True, 0), Wind(3.0, -2.0)
    p = Point(0, 0)
    path = leg_path(drone, w, p, c0, q, c1)
    if path:
        _continuous(path)
        assert math.dist((path[0].start.x, path[0].start.y), (0, 0)) < 1e-6
        assert math.dist((path[-1].end.x, path[-1].end.y), (q.x, q.y)) < 1e-6
        for a, b in zip(path, path[1:]):
            assert _angle(_course_of(a, True), _course_of(b, False)) < 1e-6
        if c0 is not None:
            assert _angle(_course_of(path[0], False), c0) < 1e-6
        if c1 is not None:
            assert _angle(_course_of(path[-1], True), c1) < 1e-6
        r = drone.turn_radius(w)
        assert all(abs(s.radius - r) < 1e-9 for s in path if isinstance(s, Arc))
    time = leg_duration(drone, w, p, c0, q, c1)
    vectorised, _ = dubins(14.0, w, drone.turn_radius(w), 0.0, 0.0, math.nan if c0 is None else c0,
                           q.x, q.y, math.nan if c1 is None else c1)
    assert float(vectorised) == pytest.approx(time, rel=1e-9)
    assert time >= leg_time(14.0, w, p, q) - 1e-9
    if c0 is None and c1 is None:
        assert time == pytest.approx(leg_time(14.0, w, p, q))


def test_turn_radius_from_bank_and_wind():
    d = Drone(1, 14.0, 1800, True, 0, max_bank=45.0)
    assert d.turn_radius(Wind()) == pytest.approx(14.0**2 / 9.81)
    assert d.turn_radius(Wind(3.0, 4.0)) == pytest.approx(19.0**2 / 9.81)


def test_problem_rejects_unknown_targets_and_drones():
    m = _mission()
    with pytest.raises(ValueError, match="not in the mission"):
        Problem(m, (DroneState(9, Point(0, 0), 0, 10.0),), ("A",))
    with pytest.raises(ValueError, match="not in the mission"):
        Problem(m, (DroneState(1, Point(0, 0), 0, 10.0),), ("Z",))


def test_changed_wind_changes_times():
    m = default_mission()
    calm = time_table(Problem(m, Problem.initial(m).drones, Problem.initial(m).pending, wind=Wind()))
    windy = time_table(Problem.initial(m))
    assert not np.allclose(calm.arc[0][np.isfinite(calm.arc[0])], windy.arc[0][np.isfinite(windy.arc[0])])


course_or_free = st.one_of(st.just(math.nan), st.floats(-7.0, 7.0))


@settings(max_examples=300, deadline=None)
@given(px=st.floats(-500, 500), py=st.floats(-500, 500), qx=st.floats(-500, 500), qy=st.floats(-500, 500),
       h0=course_or_free, h1=course_or_free, radius=st.sampled_from([0.0, 25.0, 60.0]),
       we=st.floats(-8, 8), wn=st.floats(-8, 8))
def test_single_leg_agrees_with_the_vectorised_one(px, py, qx, qy, h0, h1, radius, we, wn):
    w = Wind(we, wn)
    one, geo = dubins_one(14.0, w, radius, px, py, h0, qx, qy, h1)
    many, g = dubins(14.0, w, radius, np.array([px, 0.0]), py, h0, qx, qy, h1)
    assert one == pytest.approx(float(many[0]), rel=1e-9, abs=1e-9)
    assert geo == pytest.approx(tuple(float(g[k][0]) for k in ("r0", "r1", "gamma", "line", "sweep0", "sweep1")),
                                rel=1e-9, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(px=st.floats(-800, 800), py=st.floats(-800, 800), course=course_or_free,
       target=st.sampled_from([f"T{i}" for i in range(1, 8)]), we=st.floats(-6, 6), wn=st.floats(-6, 6))
def test_a_single_approach_leg_agrees_with_the_vectorised_one(px, py, course, target, we, wn):
    """The reactive agent's float version of the leg round an eight's approach circle (Paparazzi's
    navigation) against the array version the time tables use."""
    from patrol.agents.timing.paths import approach_leg_one, approach_legs, task_path

    m = default_mission()
    wind = Wind(we, wn)
    path = task_path(m.target(target), wind).paparazzi
    assert path is not None and path.approach is not None
    drone = dataclasses.replace(m.drones[0], carrot=5.0)
    one = approach_leg_one(drone, wind, px, py, None if math.isnan(course) else course, path)
    many = approach_legs(drone, wind, np.array([px, 0.0]), np.array([py, 0.0]), np.array([course, 0.0]),
                         (path, path))
    assert one == pytest.approx(float(many[0]), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("qx", [381.5510718359851, 100.0, 250.25])
def test_a_leg_already_on_course_makes_no_loop(qx):
    """Arriving on the course the straight line has: no turn, not a whole circle off a rounding."""
    one, _ = dubins_one(14.0, Wind(), 25.0, 0.0, 0.0, math.nan, qx, 0.0, 0.0)
    many, _ = dubins(14.0, Wind(), 25.0, 0.0, 0.0, math.nan, qx, 0.0, 0.0)
    assert one == pytest.approx(qx / 14.0)
    assert float(many) == pytest.approx(qx / 14.0)


def test_mirror_image_words_tie_the_same_way_in_both_versions():
    """Left-left and right-right are equally long here: both versions take the same one."""
    one, geo = dubins_one(14.0, Wind(), 60.0, 14.0, 14.0, 0.0, -0.5, 0.0, 0.0)
    many, g = dubins(14.0, Wind(), 60.0, 14.0, 14.0, 0.0, -0.5, 0.0, 0.0)
    assert one == pytest.approx(float(many))
    assert geo == pytest.approx(tuple(float(g[k]) for k in ("r0", "r1", "gamma", "line", "sweep0", "sweep1")))


# -- Paparazzi's navigation, as a drone with a carrot is timed ------------------------------------

def test_a_go_ends_a_carrot_before_its_waypoint_or_at_once_when_that_near():
    from patrol.agents.timing.legs import go_one

    d, w = Drone(1, 14.0, 1800, carrot=5.0), Wind()
    t, x, y, course = go_one(d, w, 0.0, 0.0, 0.0, 700.0, 0.0)
    assert t == pytest.approx(700.0 / 14.0 - 5.0) and (x, y) == pytest.approx((630.0, 0.0)) and course == 0.0
    assert go_one(d, w, 0.0, 0.0, 0.0, 60.0, 0.0)[0] == 0.0  # within 5 s x 14 m/s already
    assert go_one(Drone(1, 14.0, 1800), w, 0.0, 0.0, 0.0, 700.0, 0.0)[0] == pytest.approx(50.0)


def test_a_drone_with_a_carrot_is_timed_as_paparazzi_flies_one_without_as_before():
    from patrol.agents.timing import flown_duration, flown_exit, leg_into

    m = default_mission()
    w, paparazzi = m.wind, m.drones[0]
    plain = Drone(**{**vars(paparazzi), "carrot": 0.0})
    takeoff = takeoff_path(m, paparazzi, w)
    assert flown_duration(plain, w, takeoff) == pytest.approx(25.0)
    assert flown_duration(paparazzi, w, takeoff) == pytest.approx(20.0)  # the climb route ends 5 s early
    assert flown_exit(plain, w, takeoff) == (takeoff.exit, takeoff.exit_course)
    eight = task_path(m.target("T1"), w)
    # The same figure, timed from the crossing Paparazzi counts; the leg joins its first loop first.
    assert flown_duration(paparazzi, w, eight) == pytest.approx(flown_duration(plain, w, eight))
    assert eight.paparazzi is not None and eight.paparazzi.entry_course != eight.entry_course
    here = m.home
    assert leg_into(paparazzi, w, here, 0.0, eight) > leg_into(plain, w, here, 0.0, eight)
    assert leg_into(plain, w, here, 0.0, eight) == leg_duration(plain, w, here, 0.0, eight.entry, eight.entry_course)


def test_the_survey_starts_on_the_sweep_through_the_aircraft_and_covers_its_rectangle():
    s = Survey(Point(0, 0), Point(200, 150), 50.0)
    xs, south = s.flown_from(-100.0, 300.0, None, 70.0)  # north-west of it: the west sweep, southwards
    assert south and xs == [25.0, 75.0, 125.0, 175.0]
    xs, south = s.flown_from(400.0, -50.0, None, 70.0)  # south-east: the east sweep, then half a grid back
    assert not south and xs[:2] == [175.0, 150.0] and min(xs) <= 25.5
    # Between the edges but far from its sweep, heading south: it crosses the south edge before it
    # is on the sweep, which is then over unflown; the next one, northwards, is the first.
    xs, south = s.flown_from(-400.0, 100.0, -0.2, 70.0)
    assert not south and xs[0] == 75.0


def test_a_u_turn_narrower_than_half_a_carrot_is_flown_wider():
    from patrol.agents.timing.paths import held_radius

    d = Drone(1, 14.0, 1800, carrot=5.0)
    assert held_radius(d, 50.0) == 50.0  # within a carrot: pre-banked, held
    assert 30.0 < held_radius(d, 25.0) < 45.0  # the course loop alone holds about 38 m
    assert held_radius(Drone(1, 14.0, 1800), 25.0) == 25.0


def test_a_free_leg_to_the_point_it_leaves_from_is_none_in_the_table_and_the_schedule_alike():
    """Found by the solvers' property test: an identify of duration 0, then an eight over the same
    point. The leg between them starts where it ends (course free, arrival fixed): the circles of
    the turn touch, and asin's rounding there made the array version fly a whole circle (12 s)
    where the float one flew none, so the table and the schedule disagreed."""
    wind = Wind(4.285014710786285, 3.778577195529141)
    drone = Drone(1, 16.0, 400.0)
    radius = drone.turn_radius(wind)
    course = 1.2462738736913574
    array, _ = dubins(16.0, wind, radius, 0.0, 40.0, math.nan, np.array([0.0]), np.array([40.0]), np.array([course]))
    one, _ = dubins_one(16.0, wind, radius, 0.0, 40.0, math.nan, 0.0, 40.0, course)
    assert array.tolist() == [0.0] and one == 0.0
    zero = Target("C", Kind.IDENTIFY, position=Point(0.0, 40.0), duration=0.0)
    eight = Target("D", Kind.IDENTIFY, position=Point(0.0, 40.0))
    mission = Mission(lat0=43.5, lon0=1.2, home=Point(0.0, 0.0), drones=(drone,), targets=(zero, eight), wind=wind)
    problem = Problem.initial(mission)
    assert time_table(problem).route_cost(0, [0, 1]) == pytest.approx(route_time(problem, 1, ["C", "D"]), rel=1e-9)
