"""Paths: the ground tracks a drone flies, as straight lines and circular arcs held at constant airspeed.

A task's path (the figure-eight, the drop approach, the survey lawnmower), the take-off's climb, the
landing's glide, and the turn-straight-turn leg between two of them; each knows its duration in wind
(:mod:`.legs` integrates the time along it). The simulator flies these very segments.
"""

from __future__ import annotations

from collections.abc import Sequence

import math
from typing import TypeVar
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from ..mission import EIGHT_RADIUS, SURVEY_GRID, Drone, Kind, Mission, Point, Target, Wind
from .legs import (arc_time_one, arc_times, dubins, dubins_course, dubins_one, go_one, ground_speed, ground_speed_one,
                   leg_time, route_one, turn_radius)

DROP_APPROACH = 120.0
"""Straight approach into the wind before the release point, m."""
DROP_CLIMBOUT = 40.0
"""Straight climb-out after the release point, m."""
SWEEP_SLACK = 0.05
"""m: a rectangle this little wider than whole sweeps needs no extra sweep (corners that went
through degrees on the bus come back a few millimetres off)."""


@dataclass(frozen=True)
class Line:
    start: Point
    end: Point

    @property
    def length(self) -> float:
        return math.hypot(self.end.x - self.start.x, self.end.y - self.start.y)

    def duration(self, airspeed: float, wind: Wind) -> float:
        return leg_time(airspeed, wind, self.start, self.end)


@dataclass(frozen=True)
class Arc:
    """An arc of circle; angles in radians counter-clockwise from east, ``sweep`` > 0 counter-clockwise."""

    center: Point
    radius: float
    start_angle: float
    sweep: float

    @property
    def length(self) -> float:
        return abs(self.sweep) * self.radius

    def point(self, angle: float) -> Point:
        return Point(self.center.x + self.radius * math.cos(angle), self.center.y + self.radius * math.sin(angle))

    @property
    def start(self) -> Point:
        return self.point(self.start_angle)

    @property
    def end(self) -> Point:
        return self.point(self.start_angle + self.sweep)

    def duration(self, airspeed: float, wind: Wind) -> float:
        """Integral of ds / ground speed along the arc."""
        side = math.copysign(1.0, self.sweep)
        # Course along a counter-clockwise arc is angle + 90 deg; clockwise, angle - 90 deg.
        return arc_time_one(airspeed, wind, self.radius, self.start_angle + side * math.pi / 2, self.sweep)


Segment = Line | Arc


@dataclass(frozen=True)
class Approach:
    """How a leg ends when it does not end on a free turn at the task's entry: round the circle of
    signed radius ``turn`` (> 0 left) to ``point`` on ``course``, then ``segments`` to the entry (the
    eight: Paparazzi joins its first loop and leaves it for the crossing at the centre)."""

    point: Point
    course: float
    turn: float
    segments: tuple[Segment, ...]
    loop: Point
    """The circle's centre (the eight's first loop)."""
    window: float
    """The bearing from ``loop`` at which Paparazzi leaves it for the crossing (within ``CLOSE``): met
    on the way in, before the loop is joined, the aircraft cuts across to the crossing at once."""


@dataclass(frozen=True)
class TaskPath:
    """Where a task starts and ends, and what is flown in between.

    ``fixed`` is an explicit duration (a point task: entry = exit, no geometry, no course).
    """

    entry: Point
    exit: Point
    segments: tuple[Segment, ...] = ()
    fixed: float | None = None
    entry_course: float | None = None
    """Course (rad, counter-clockwise from east) the task must be entered on; None: any."""
    exit_course: float | None = None
    approach: Approach | None = None
    goes: tuple[Point, ...] = ()
    """The waypoints of the ``go`` stages that fly it (a drop, the landing): the leg is the direct go
    to the first (any arrival course, :func:`~.legs.go_one`), the task the routes from each to the
    next (:func:`~.legs.route_one`), each ended a carrot early, so its time depends on how it is
    entered (:func:`flown_task`), not where it ends."""
    paparazzi: TaskPath | None = None
    """The task as Paparazzi's navigation flies it, where that differs (:func:`flown_path`)."""
    glide: float = 0.0
    """m: the height its last go descends (the landing's glide), which Paparazzi's auto-throttle flies
    faster than level (:func:`glide_excess`)."""
    survey: Survey | None = None
    """A survey begins where the aircraft is when it is ordered (:meth:`Survey.flown_from`): the leg
    and the task depend on where the leg starts (:func:`leg_into`, :func:`flown_task`)."""
    exit_go: bool = False
    """It ends on a ``go`` to its exit: Paparazzi leaves it a carrot before the exit (:func:`flown_exit`)."""

    def duration(self, airspeed: float, wind: Wind) -> float:
        if self.fixed is not None:
            return self.fixed
        return _path_duration(self.segments, airspeed, wind)


def flown_path(drone: Drone, path: TaskPath) -> TaskPath:
    """The task as the drone flies it: a drone with a carrot flies Paparazzi's navigation (its
    approaching times, its eight, its survey: :attr:`TaskPath.paparazzi`, ``goes``, ``survey``); one
    without flies the planner's paths themselves (the simulator's ``nav="model"``)."""
    return path.paparazzi if drone.carrot and path.paparazzi is not None else path


def flown_duration(drone: Drone, wind: Wind, path: TaskPath) -> float:
    """A task's duration as the drone flies it: its arcs (loops, turns) take ``drone.circle_factor``
    times their geometric time (a real aircraft circles wider than the radius asked), and it begins
    a carrot early when the leg into it ends a carrot early (``goes``), ends a carrot early when
    it ends on a go (``exit_go``): its time entered on its course (see :func:`flown_task`). At the
    defaults (factor 1, carrot 0), :meth:`TaskPath.duration`."""
    path = flown_path(drone, path)
    if drone.circle_factor == 1.0 or path.fixed is not None:
        time = path.duration(drone.airspeed, wind)
    else:
        time = sum(circle_time(drone, wind, s) if isinstance(s, Arc) else s.duration(drone.airspeed, wind)
                   for s in path.segments)
    if path.fixed is None and drone.carrot:
        time = max(0.0, time + drone.carrot * (bool(path.goes) - path.exit_go))
    return time


def flown_task(drone: Drone, wind: Wind, here: Point, course: float | None, path: TaskPath) -> float:
    """The task's time when the leg into it starts from ``here`` on ``course``: a task flown by gos
    (``goes``) begins where the leg's go ended, on its course, and each go turns at its waypoint from
    there; any other task takes :func:`flown_duration` (each of these with a carrot only)."""
    path = flown_path(drone, path)
    if path.survey is not None and drone.carrot:
        return _survey_path(drone, path.survey, here, course)[2](drone, wind)
    if not (path.goes and drone.carrot):
        return flown_duration(drone, wind, path)
    _, x, y, h = go_one(drone, wind, here.x, here.y, course, path.goes[0].x, path.goes[0].y)
    total = 0.0
    for a, w in zip(path.goes, path.goes[1:]):
        t, x, y, h = route_one(drone, wind, x, y, h, a.x, a.y, w.x, w.y)
        total += t
    return total + glide_excess(drone, wind, path)


CRUISE_THROTTLE = 0.45
"""``AUTO_THROTTLE_NOMINAL_CRUISE_THROTTLE``'s default: the throttle of level flight at the nominal airspeed."""
CLIMB_THROTTLE_INCREMENT = 0.15
"""``AUTO_THROTTLE_CLIMB_THROTTLE_INCREMENT``'s default: throttle added per m/s of climb setpoint."""
DRAG_SLOPE = 0.375
"""m/s of specific excess power lost per m/s of airspeed above the nominal: 3 / (L/D), drag power
growing as the cube of the airspeed at constant propeller power, L/D = 8 (an assumption); it brings
the airspeed back to the nominal in level flight in a few seconds."""
AIRSPEED_BOUNDS = (0.7, 1.5)
"""The airspeed stays within these fractions of the nominal unless the airframe gives
``MINIMUM_AIRSPEED`` / ``MAXIMUM_AIRSPEED``."""


def settled_airspeed(drone: Drone, climb: float) -> float:
    """The airspeed Paparazzi's auto-throttle settles to in a steady ``climb`` (m/s, < 0 a descent):
    the throttle is the cruise one plus the climb increment times the climb, full throttle climbs at
    the drone's climb rate at its airspeed, the rest of the climb is paid from (or into) the airspeed
    against the drag."""
    throttle = min(1.0, max(0.0, CRUISE_THROTTLE + CLIMB_THROTTLE_INCREMENT * climb))
    power = drone.climb_rate / (1.0 - CRUISE_THROTTLE) * (throttle - CRUISE_THROTTLE)
    speed = drone.airspeed + (power - climb) / DRAG_SLOPE
    return min(AIRSPEED_BOUNDS[1] * drone.airspeed, max(AIRSPEED_BOUNDS[0] * drone.airspeed, speed))


def glide_excess(drone: Drone, wind: Wind, path: TaskPath) -> float:
    """How much longer (< 0: shorter) the task's glide (its last go, ``glide`` m down from its start)
    takes than at the drone's airspeed: Paparazzi's auto-throttle flies it at the airspeed it settles
    to in the descent the glide makes at that airspeed (a few rounds of it converge), reached from
    the level airspeed with the drag's time constant; and it touches down once the height left when
    the go ends, a carrot early, is lost. 0 without a carrot (the planner's paths)."""
    if not (path.glide and drone.carrot and len(path.goes) >= 2):
        return 0.0
    a, w = path.goes[-2], path.goes[-1]
    length = math.hypot(w.x - a.x, w.y - a.y)
    ux, uy = (w.x - a.x) / length, (w.y - a.y) / length
    level = ground_speed_one(drone.airspeed, wind, ux, uy)
    speed, gs = drone.airspeed, level
    for _ in range(8):
        speed = settled_airspeed(drone, -path.glide * gs / length)
        gs = ground_speed_one(speed, wind, ux, uy)
    lag = (speed - drone.airspeed) * drone.airspeed / (9.81 * DRAG_SLOPE) / gs
    # The go ends a carrot early, that much of the glide's height still to lose, engine off (the
    # flight plan's Landed block) at the drone's descent rate.
    left = path.glide * min(1.0, drone.carrot * gs / length)
    return length / gs - length / level + lag + left / drone.descent_rate


def flown_exit(drone: Drone, wind: Wind, path: TaskPath, home: Point | None = None) -> tuple[Point, float | None]:
    """Where, and on which course, the drone leaves the task: its exit, or a carrot before it on its
    exit course when the task ends on a go (``exit_go``: Paparazzi's stage ends when approaching).
    Where a survey ends depends on where it began: a time table cannot know that, so it is taken
    as begun from ``home`` (the side of the field the patrol comes from), in the table and the
    schedule alike."""
    path = flown_path(drone, path)
    if path.survey is not None and drone.carrot and home is not None:
        last = _survey_path(drone, path.survey, home, None)[2].segments[-1]
        assert isinstance(last, Line)
        return last.end, _course(last)
    if not (path.exit_go and drone.carrot and path.exit_course is not None):
        return path.exit, path.exit_course
    c = path.exit_course
    ux, uy = math.cos(c), math.sin(c)
    back = drone.carrot * ground_speed_one(drone.airspeed, wind, ux, uy)
    return Point(path.exit.x - back * ux, path.exit.y - back * uy), c


def circle_time(drone: Drone, wind: Wind, arc: Arc) -> float:
    """The time the drone takes round ``arc`` (its geometric time times ``drone.circle_factor``)."""
    return arc.duration(drone.airspeed, wind) * drone.circle_factor


@lru_cache(maxsize=8192)
def _path_duration(segments: tuple, airspeed: float, wind: Wind) -> float:
    """Agents ask for the same task's duration at every decision: computed once."""
    return sum(s.duration(airspeed, wind) for s in segments)


def _unit(dx: float, dy: float) -> tuple[float, float]:
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 0 else (0.0, 1.0)


def into_wind(wind: Wind) -> tuple[float, float]:
    """Unit direction facing the wind (where the air comes from); north when there is no wind."""
    if wind.speed < 1e-9:
        return 0.0, 1.0
    return _unit(-wind.east, -wind.north)


def eight_axis(wind: Wind) -> tuple[float, float]:
    """Direction from an eight's crossing point to its first loop: along the wind, east without wind."""
    if wind.speed < 1e-9:
        return 1.0, 0.0
    return _unit(wind.east, wind.north)


@dataclass(frozen=True)
class Eight:
    """A figure-eight as Paparazzi's ``eight`` places it: two loops of ``radius`` whose centres lie
    2 radius either side of the crossing point ``center`` (where ``turn_around`` is moved to), joined by
    the two lines tangent to both loops through the crossing point."""

    center: Point
    radius: float
    axis: tuple[float, float]

    @property
    def turn_around(self) -> Point:
        """The first loop's centre (Paparazzi's ``turn_around`` waypoint)."""
        ax, ay = self.axis
        return Point(self.center.x + 2 * self.radius * ax, self.center.y + 2 * self.radius * ay)

    @property
    def other_loop(self) -> Point:
        ax, ay = self.axis
        return Point(self.center.x - 2 * self.radius * ax, self.center.y - 2 * self.radius * ay)

    def path(self) -> tuple[Line, Arc, Line, Arc, Line]:
        """One whole figure, from the crossing point heading for the first loop back to it."""
        return self._parts()

    def flown_path(self) -> tuple[Line, Arc, Line, Arc, Line]:
        """One whole figure from the crossing point heading for the second loop, as Paparazzi's eight
        crosses it once its first loop is flown, back to it with the same heading."""
        a, c1, b, c2, d = self._parts()
        return Line(self.center, b.end), c2, Line(d.start, a.end), c1, Line(b.start, self.center)

    def approach(self) -> Approach:
        """The end of a leg into the eight: round its first loop to where the crossing line leaves it."""
        _, c1, b, _, _ = self._parts()
        ax, ay = self.axis
        clockwise = c1.sweep < 0
        side = self.radius if clockwise else -self.radius
        out = math.atan2(-side * ax, side * ay)  # Paparazzi's c1_out: c1 + radius (ay, -ax)
        window = out + (CLOSE if clockwise else -CLOSE)
        return Approach(b.start, _course(b), c1.radius * math.copysign(1.0, c1.sweep), (Line(b.start, self.center),),
                        c1.center, window)

    def _parts(self) -> tuple[Line, Arc, Line, Arc, Line]:
        """From the crossing point heading for the first loop: line, first loop, line across, second
        loop, line back."""
        r, (ax, ay) = self.radius, self.axis
        d = 2.0 * r
        alpha = math.asin(r / d)
        tangent = math.sqrt(d * d - r * r)
        theta = math.atan2(ay, ax)
        c1, c2 = self.turn_around, self.other_loop
        t = self.center

        def at(angle: float, dist: float) -> Point:
            return Point(t.x + dist * math.cos(angle), t.y + dist * math.sin(angle))

        p_in, p_out = at(theta + alpha, tangent), at(theta - alpha, tangent)
        q_in, q_out = at(theta + math.pi - alpha, tangent), at(theta + math.pi + alpha, tangent)
        sweep = math.pi + 2 * alpha
        # Heading theta+alpha, c1 lies on the right: clockwise round c1, then anticlockwise round c2.
        a1 = math.atan2(p_in.y - c1.y, p_in.x - c1.x)
        a2 = math.atan2(q_in.y - c2.y, q_in.x - c2.x)
        return (
            Line(t, p_in),
            Arc(c1, r, a1, -sweep),
            Line(p_out, q_in),
            Arc(c2, r, a2, sweep),
            Line(q_out, t),
        )


def _course(line: Line) -> float:
    return math.atan2(line.end.y - line.start.y, line.end.x - line.start.x)


def eight_of(target: Target, wind: Wind) -> Eight:
    return Eight(target.center, target.radius or EIGHT_RADIUS, eight_axis(wind))


@dataclass(frozen=True)
class Drop:
    """A paint-ball drop: a straight approach into the wind through the release point, then a climb-out."""

    target: Point
    direction: tuple[float, float]
    approach: float = DROP_APPROACH
    climbout: float = DROP_CLIMBOUT

    @property
    def start(self) -> Point:
        ux, uy = self.direction
        return Point(self.target.x - self.approach * ux, self.target.y - self.approach * uy)

    @property
    def end(self) -> Point:
        ux, uy = self.direction
        return Point(self.target.x + self.climbout * ux, self.target.y + self.climbout * uy)

    def path(self) -> tuple[Segment, ...]:
        return (Line(self.start, self.target), Line(self.target, self.end))


def drop_of(target: Target, wind: Wind) -> Drop:
    return Drop(target.center, into_wind(wind))


@dataclass(frozen=True)
class Survey:
    """A lawnmower over the rectangle sw-ne, as Paparazzi's ``survey_rectangle`` (orientation NS):
    north-south sweeps ``grid`` apart, the first ``grid/2`` inside the west edge, joined by
    half-circles of radius ``grid/2`` beyond the rectangle's edges."""

    sw: Point
    ne: Point
    grid: float

    @property
    def sweeps(self) -> list[float]:
        width = self.ne.x - self.sw.x
        n = max(1, math.ceil((width - SWEEP_SLACK) / self.grid))
        return [self.sw.x + self.grid * (i + 0.5) for i in range(n)]

    def path(self) -> tuple[Segment, ...]:
        segments: list[Segment] = []
        xs = self.sweeps
        half = self.grid / 2.0
        for i, x in enumerate(xs):
            north = i % 2 == 0
            y0, y1 = (self.sw.y, self.ne.y) if north else (self.ne.y, self.sw.y)
            segments.append(Line(Point(x, y0), Point(x, y1)))
            if i + 1 < len(xs):
                # Turn east: clockwise over the north edge, counter-clockwise under the south edge.
                center = Point(x + half, y1)
                segments.append(Arc(center, half, math.pi, -math.pi if north else math.pi))
        return tuple(segments)

    def flown_from(self, x: float, y: float, course: float | None, reach: float) -> tuple[list[float], bool]:
        """The sweeps Paparazzi's ``survey_rectangle`` flies begun with the aircraft at (x, y) on
        ``course``, until they cover the rectangle or the next would be one flown already (its
        half-grid returns skip the sweeps next to the edges, so a rectangle between one and two
        grids wide is never covered: its uncovered strip stays so), and whether the first goes south: it starts on
        the sweep through the aircraft (held grid/2 inside the edges), towards the far edge, shifts a
        grid each time and, at an edge, half a grid back the other way. An aircraft between the edges
        but away from that sweep heads for its carrot, ``reach`` metres past the far edge: when it
        crosses that edge before it is on the sweep, the sweep is over unflown (the survey checks
        only the edge), and the next one is the first."""
        g, west, east, south_y, north_y = self.grid, self.sw.x, self.ne.x, self.sw.y, self.ne.y
        x0 = min(max(x, west + g / 2), east - g / 2)
        south = y > north_y or (y > south_y and course is not None and math.sin(course) < 0)
        shift = g
        if south_y < y < north_y:
            to_y = south_y if south else north_y
            aim = to_y - reach if south else to_y + reach
            crossing = x + (x0 - x) * (to_y - y) / (aim - y)
            if abs(crossing - x0) >= g / 2:
                x0, shift = next_sweep(x0, shift, west, east)
                south = not south
        xs, seen = [x0], {sweep_state(x0, shift)}
        while not covered(xs, west, east, g) and len(xs) < MAX_SWEEPS:
            x0, shift = next_sweep(x0, shift, west, east)
            if sweep_state(x0, shift) in seen:
                break  # it would fly its sweeps again: all it ever sweeps is swept
            seen.add(sweep_state(x0, shift))
            xs.append(x0)
        return xs, south

    def sweep_path(self, xs: list[float], south: bool, drone: Drone) -> tuple[Segment, ...]:
        """The sweeps ``xs`` edge to edge, the first going south if ``south``, each joined to the next
        by a U-turn beyond the edge, as long as ``drone`` flies it (:func:`uturn_radius`)."""
        segments: list[Segment] = []
        for i, x in enumerate(xs):
            down = south != (i % 2 == 1)
            y0, y1 = (self.ne.y, self.sw.y) if down else (self.sw.y, self.ne.y)
            segments.append(Line(Point(x, y0), Point(x, y1)))
            if i + 1 < len(xs):
                nxt = xs[i + 1]
                half = uturn_radius(drone, max(abs(nxt - x) / 2, 1e-3))
                east = nxt > x
                # Going north, the turn is over the north edge: clockwise to the east, anticlockwise to the west.
                sweep = (-math.pi if east else math.pi) * (1.0 if not down else -1.0)
                segments.append(Arc(Point((x + nxt) / 2, y1), half, 0.0 if x > nxt else math.pi, sweep))
        return tuple(segments)

    @property
    def start(self) -> Point:
        return Point(self.sweeps[0], self.sw.y)

    @property
    def end(self) -> Point:
        xs = self.sweeps
        return Point(xs[-1], self.ne.y if len(xs) % 2 == 1 else self.sw.y)


COURSE_PGAIN = 1.0
"""rad of roll per rad of course error: Paparazzi's course loop (``H_CTL_COURSE_PGAIN``'s magnitude)."""
CLOSE = math.radians(10.0)
"""A U-turn is over when the course is this close to the next sweep's (``NavCourseCloseTo``)."""


def held_radius(drone: Drone, radius: float) -> float:
    """The radius the drone holds round a circle of ``radius``: Paparazzi banks into a circle ahead
    of time only within a carrot of it, so a circle narrower than half a carrot (the aircraft is
    always "inside") is flown by the course loop alone, and it holds the radius where the roll the
    course error towards the carrot (45 degrees ahead) asks for is the roll that circle needs."""
    reach = drone.carrot * drone.airspeed
    if not drone.carrot or radius >= reach / 2:
        return radius
    v2, limit = drone.airspeed ** 2, math.radians(drone.max_bank)
    lo, hi = radius, radius + 10 * reach
    for _ in range(50):
        rho = (lo + hi) / 2
        asked = min(limit, COURSE_PGAIN * math.atan((rho - radius) / radius))
        if asked < math.atan(v2 / (9.81 * rho)):
            lo = rho
        else:
            hi = rho
    return (lo + hi) / 2


def uturn_radius(drone: Drone, radius: float) -> float:
    """The radius of a half circle as long as the survey's U-turn round ``radius``: it spirals from
    the circle out to the radius it holds (:func:`held_radius`) in the first quarter, holds it to
    within ``CLOSE`` of the reversed course."""
    rho = held_radius(drone, radius)
    return ((math.pi / 2) * (radius + rho) / 2 + (math.pi / 2 - CLOSE) * rho) / math.pi


MAX_SWEEPS = 40
"""Sweeps after which a survey that has not covered its rectangle is counted done (a guard: it comes
back to a sweep it flew long before)."""


def sweep_state(x0: float, shift: float) -> tuple[float, float]:
    """A survey's sweep and shift, to the centimetre: the same twice, and it flies on in a loop."""
    return round(x0, 2), round(shift, 2)


def next_sweep(x0: float, shift: float, west: float, east: float) -> tuple[float, float]:
    """Paparazzi's next sweep: a shift on, or half a shift back the other way at an edge."""
    if not west <= x0 + shift <= east:
        x0 += shift / 2
        shift = -shift
    return x0 + shift, shift


def covered(xs: list[float], west: float, east: float, grid: float) -> bool:
    """The sweeps cover the rectangle: every point within grid/2 of one (half a metre of slack)."""
    s = sorted(xs)
    half = grid / 2 + 0.5
    return s[0] - half <= west and s[-1] + half >= east and all(b - a <= grid + 1.0 for a, b in zip(s, s[1:]))


def survey_of(target: Target) -> Survey:
    assert target.sw is not None and target.ne is not None
    return Survey(target.sw, target.ne, target.grid or SURVEY_GRID)


@lru_cache(maxsize=4096)
def task_path(target: Target, wind: Wind) -> TaskPath:
    """The entry, exit (with their courses) and path of a target's task in this wind (computed once
    per target and wind: frozen values in, a frozen value out)."""
    if target.duration is not None:
        c = target.center
        return TaskPath(c, c, (), target.duration)
    if target.kind is Kind.IDENTIFY:
        eight = eight_of(target, wind)
        path, flown = eight.path(), eight.flown_path()
        course, crossing = _course(path[0]), _course(flown[0])
        return TaskPath(eight.center, eight.center, path, None, course, course,
                        paparazzi=TaskPath(eight.center, eight.center, flown, None, crossing, crossing,
                                           eight.approach()))
    if target.kind is Kind.DROP:
        drop = drop_of(target, wind)
        course = math.atan2(drop.direction[1], drop.direction[0])
        return TaskPath(drop.start, drop.end, drop.path(), None, course, course,
                        goes=(drop.start, drop.target, drop.end), exit_go=True)
    survey = survey_of(target)
    last = math.pi / 2 if len(survey.sweeps) % 2 == 1 else -math.pi / 2
    return TaskPath(survey.start, survey.end, survey.path(), None, math.pi / 2, last, survey=survey)


def takeoff_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Take-off from HOME into the wind, climbing to cruise height (or the drone's explicit duration)."""
    home = mission.home
    if drone.takeoff is not None:
        return TaskPath(home, home, (), drone.takeoff)
    ux, uy = into_wind(wind)
    climb_time = mission.height / drone.climb_rate
    dist = ground_speed_one(drone.airspeed, wind, ux, uy) * climb_time
    end = Point(home.x + dist * ux, home.y + dist * uy)
    return TaskPath(home, end, (Line(home, end),), None, None, math.atan2(uy, ux), exit_go=True)


def landing_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Final glide into the wind from cruise height to touch down at HOME (or the explicit duration)."""
    home = mission.home
    if drone.landing is not None:
        return TaskPath(home, home, (), drone.landing)
    ux, uy = into_wind(wind)
    glide_time = mission.height / drone.descent_rate
    dist = ground_speed_one(drone.airspeed, wind, ux, uy) * glide_time
    start = Point(home.x - dist * ux, home.y - dist * uy)
    return TaskPath(start, home, (Line(start, home),), None, math.atan2(uy, ux), None, goes=(start, home),
                    glide=mission.height, exit_go=True)


APPROACH_SAMPLES = 32
"""Points along a leg's straight where Paparazzi's eight may find itself in its exit window."""


def approach_legs(drone: Drone, wind: Wind, ox: ArrayLike, oy: ArrayLike, oh: ArrayLike,
                  paths: Sequence[TaskPath]) -> np.ndarray:
    """Legs from the origins (course NaN: free) into tasks entered round an approach circle, the last
    axis of the origins going with ``paths`` (all the tasks at once: the agents ask at every
    decision): the turn-straight-turn onto the circle, round it and on to the entry; or, when the
    aircraft meets the circle's exit window on its way in (at its start or along the straight), from
    there straight to the entry on its course, as Paparazzi's eight cuts across to its crossing."""
    approaches = [p.approach for p in paths]
    assert all(a is not None for a in approaches) and all(p.entry_course is not None for p in paths)

    def each(value) -> np.ndarray:
        return np.array([value(a, p) for a, p in zip(approaches, paths)], float)

    va, radius = drone.airspeed, turn_radius(drone, wind)
    ox, oy, oh = np.broadcast_arrays(*(np.asarray(v, float) for v in (ox, oy, oh)), np.empty(len(paths)))[:3]
    loop_x, loop_y, window = each(lambda a, p: a.loop.x), each(lambda a, p: a.loop.y), each(lambda a, p: a.window)
    full, geo = dubins(va, wind, radius, ox, oy, oh, each(lambda a, p: a.point.x), each(lambda a, p: a.point.y),
                       each(lambda a, p: a.course), each(lambda a, p: a.turn))
    full = full + each(lambda a, p: _path_duration(a.segments, va, wind))
    r0, gamma, line, sweep0 = geo["r0"], geo["gamma"], geo["line"], geo["sweep0"]
    h0 = np.where(np.isnan(oh), gamma, oh)
    arc0 = arc_times(va, wind, np.abs(r0), h0, sweep0)
    ax_, ay_ = ox - r0 * np.sin(h0) + r0 * np.sin(h0 + sweep0), oy + r0 * np.cos(h0) - r0 * np.cos(h0 + sweep0)
    ux, uy = np.cos(gamma), np.sin(gamma)
    gs = ground_speed(va, wind, ux, uy)
    hx, hy, hh, to_h = ox.copy(), oy.copy(), h0.copy(), np.zeros(full.shape)
    found = np.abs(_wrap(np.arctan2(oy - loop_y, ox - loop_x) - window)) < CLOSE
    for i in range(1, APPROACH_SAMPLES + 1):
        d = line * i / APPROACH_SAMPLES
        x, y = ax_ + d * ux, ay_ + d * uy
        hit = ~found & (np.abs(_wrap(np.arctan2(y - loop_y, x - loop_x) - window)) < CLOSE)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = arc0 + np.where(gs > 0, d / np.where(gs > 0, gs, 1.0), np.inf)
        hx, hy, hh, to_h = np.where(hit, x, hx), np.where(hit, y, hy), np.where(hit, gamma, hh), np.where(hit, t, to_h)
        found |= hit
    if not found.any():
        return full
    across, _ = dubins(va, wind, radius, hx, hy, hh, each(lambda a, p: p.entry.x), each(lambda a, p: p.entry.y),
                       each(lambda a, p: p.entry_course))
    return np.where(found, np.minimum(full, to_h + across), full)


def approach_leg_one(drone: Drone, wind: Wind, px: float, py: float, course: float | None, path: TaskPath) -> float:
    """:func:`approach_legs` for one leg, in plain floats: the reactive agent times the task it orders
    at every event, and the array version spent about 1 ms on numpy's overheads for it (a FLYING
    burst of 20 drones on the bus waited behind 20 of them). The two agree to rounding."""
    a = path.approach
    assert a is not None and path.entry_course is not None
    va, radius = drone.airspeed, turn_radius(drone, wind)
    oh = dubins_course(course)
    full, (r0, _, gamma, line, sweep0, _) = dubins_one(va, wind, radius, px, py, oh, a.point.x, a.point.y, a.course,
                                                       a.turn)
    full += _path_duration(a.segments, va, wind)
    h0 = gamma if math.isnan(oh) else oh
    if abs(_wrap(math.atan2(py - a.loop.y, px - a.loop.x) - a.window)) < CLOSE:
        hx, hy, hh, to_h = px, py, h0, 0.0
    else:
        arc0 = arc_time_one(va, wind, abs(r0), h0, sweep0)
        ax = px - r0 * math.sin(h0) + r0 * math.sin(h0 + sweep0)
        ay = py + r0 * math.cos(h0) - r0 * math.cos(h0 + sweep0)
        ux, uy = math.cos(gamma), math.sin(gamma)
        gs = ground_speed_one(va, wind, ux, uy)
        for i in range(1, APPROACH_SAMPLES + 1):
            d = line * i / APPROACH_SAMPLES
            x, y = ax + d * ux, ay + d * uy
            if abs(_wrap(math.atan2(y - a.loop.y, x - a.loop.x) - a.window)) < CLOSE:
                hx, hy, hh, to_h = x, y, gamma, arc0 + (d / gs if gs > 0 else math.inf)
                break
        else:
            return full
    across, _ = dubins_one(va, wind, radius, hx, hy, hh, path.entry.x, path.entry.y, path.entry_course)
    return min(full, to_h + across)


Angle = TypeVar("Angle", float, np.ndarray)


def _wrap(angle: Angle) -> Angle:
    """The angle in [-pi, pi) (arrays or floats)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def leg_into(drone: Drone, wind: Wind, p: Point, course: float | None, path: TaskPath) -> float:
    """Time of the leg from p (leaving on ``course``) into the task ``path``: to its entry on its entry
    course, or round its approach circle and on to the entry; or the go to its first waypoint
    (``goes``, :func:`~.legs.go_one`)."""
    path = flown_path(drone, path)
    a, va = path.approach, drone.airspeed
    if path.survey is not None and drone.carrot:
        entry, entry_course, _ = _survey_path(drone, path.survey, p, course)
        if entry is None:
            return 0.0
        return dubins_one(va, wind, turn_radius(drone, wind), p.x, p.y, dubins_course(course), entry.x, entry.y,
                          entry_course)[0]
    if path.goes and drone.carrot:
        return go_one(drone, wind, p.x, p.y, course, path.goes[0].x, path.goes[0].y)[0]
    radius = turn_radius(drone, wind)
    if a is None:
        time, _ = dubins_one(va, wind, radius, p.x, p.y, dubins_course(course), path.entry.x, path.entry.y,
                             dubins_course(path.entry_course))
    else:
        time = approach_leg_one(drone, wind, p.x, p.y, course, path)
    return time


def leg_path_into(drone: Drone, wind: Wind, p: Point, course: float | None, path: TaskPath) -> tuple[Segment, ...]:
    """The ground path :func:`leg_into` times."""
    path = flown_path(drone, path)
    a = path.approach
    if path.survey is not None and drone.carrot:
        entry, entry_course, _ = _survey_path(drone, path.survey, p, course)
        return () if entry is None else leg_path(drone, wind, p, course, entry, entry_course)
    if path.goes and drone.carrot:
        return go_path(drone, wind, p, course, path.goes[0])
    if a is None:
        return leg_path(drone, wind, p, course, path.entry, path.entry_course)
    return leg_path(drone, wind, p, course, a.point, a.course, a.turn) + a.segments


@dataclass(frozen=True)
class _Flown:
    """A survey's sweeps as flown: timed like a task's arcs and lines."""

    segments: tuple[Segment, ...]

    def __call__(self, drone: Drone, wind: Wind) -> float:
        return flown_duration(drone, wind, TaskPath(self.segments[0].start, self.segments[-1].end, self.segments))


@lru_cache(maxsize=4096)  # the leg into a survey and the survey itself both ask, for the same start
def _survey_path(drone: Drone, survey: Survey, p: Point, course: float | None) -> tuple[Point | None, float, _Flown]:
    """The entry (None: the aircraft is on its first sweep already), entry course and sweeps of
    ``survey`` begun at p by ``drone`` (its carrot, ``carrot`` s of airspeed ahead)."""
    xs, south = survey.flown_from(p.x, p.y, course, drone.carrot * drone.airspeed)
    segments = survey.sweep_path(xs, south, drone)
    first = segments[0]
    assert isinstance(first, Line)
    c = -math.pi / 2 if south else math.pi / 2
    inside = (survey.sw.y < p.y < survey.ne.y and course is not None and (math.sin(course) < 0) == south
              and abs(p.x - xs[0]) < survey.grid / 2)
    if inside:
        first = Line(Point(first.start.x, p.y), first.end)
        segments = (first,) + segments[1:]
    return (None if inside else first.start), c, _Flown(segments)


def go_path(drone: Drone, wind: Wind, p: Point, course: float | None, wp: Point) -> tuple[Segment, ...]:
    """The ground path of a go to ``wp`` (:func:`~.legs.go_one`): the leg at it, its straight cut where
    Paparazzi ends it (nothing when it is that near already)."""
    time, x, y, _ = go_one(drone, wind, p.x, p.y, course, wp.x, wp.y)
    if time == 0.0 and (x, y) == (p.x, p.y):
        return ()
    segments = leg_path(drone, wind, p, course, wp, None)
    if segments and isinstance(segments[-1], Line):
        end = Point(x, y)
        last = segments[-1]
        kept = math.hypot(end.x - last.start.x, end.y - last.start.y) > 1e-9
        segments = segments[:-1] + ((Line(last.start, end),) if kept else ())
    return segments


def leg_path(drone: Drone, wind: Wind, p: Point, course0: float | None, q: Point,
             course1: float | None, end_turn: float = math.nan) -> tuple[Segment, ...]:
    """The leg from p (leaving on course0) to q (arriving on course1, round the circle of signed radius
    ``end_turn`` if given), as arcs and a line (the path :func:`~.legs.leg_duration` times)."""
    radius = turn_radius(drone, wind)
    _, (r0, r1, gamma, line, sw0, sw1) = dubins_one(drone.airspeed, wind, radius, p.x, p.y, dubins_course(course0),
                                                    q.x, q.y, dubins_course(course1), end_turn)
    segments: list[Segment] = []
    lx, ly = -math.sin(gamma), math.cos(gamma)
    if r0 and sw0 and course0 is not None:  # a free course has no turn (r0 = 0)
        c0 = Point(p.x - r0 * math.sin(course0), p.y + r0 * math.cos(course0))
        segments.append(Arc(c0, abs(r0), math.atan2(p.y - c0.y, p.x - c0.x), sw0))
        a = Point(c0.x - r0 * lx, c0.y - r0 * ly)
    else:
        a = p
    if r1 and sw1 and course1 is not None:
        c1 = Point(q.x - r1 * math.sin(course1), q.y + r1 * math.cos(course1))
        b = Point(c1.x - r1 * lx, c1.y - r1 * ly)
    else:
        b = q
    if line > 0:
        segments.append(Line(a, b))
    if r1 and sw1:
        segments.append(Arc(c1, abs(r1), math.atan2(b.y - c1.y, b.x - c1.x), sw1))
    return tuple(segments)
