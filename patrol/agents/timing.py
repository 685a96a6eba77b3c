"""How long things take in wind: ground speed, legs, and the paths and durations of tasks.

This is the TIME_{k,i,j} of the model (mission-model.md, section 6): the time for drone k to fly
from the point where task i ends to the point where task j starts, at its ground speed on that
leg, plus the duration of task j for drone k. A task's duration is the time to fly its path (the
figure-eight, the drop approach, the survey lawnmower, the climb, the glide), unless the mission
gives it explicitly.

A fixed-wing cannot turn on the spot: a task ends with a course (the drop's heading into the wind,
the last sweep's) and the next one starts with one. A leg is therefore the shortest path of the
kind turn - straight - turn (a CSC Dubins path on the ground, the turns at the drone's turn radius
in this wind), flown at the ground speed of each of its courses; it is a straight line when
neither end has a course (point tasks, the mTSP mapping). The simulator flies these very paths, so
planned and flown times agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .mission import EIGHT_RADIUS, SURVEY_GRID, Drone, Kind, Mission, Point, Target, Wind

QUADRATURE = 16
"""Gauss-Legendre nodes per arc: the time along an arc in wind is an integral of 1 / ground speed."""
DROP_APPROACH = 120.0
"""Straight approach into the wind before the release point, m."""
DROP_CLIMBOUT = 40.0
"""Straight climb-out after the release point, m."""
SWEEP_SLACK = 0.05
"""m: a rectangle this little wider than whole sweeps needs no extra sweep (corners that went
through degrees on the bus come back a few millimetres off)."""


def ground_speed(airspeed: float, wind: Wind, ux, uy):
    """Ground speed along unit direction(s) u: ``w.u + sqrt(va^2 - (w x u)^2)``; 0 where not flyable."""
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    along = wind.east * ux + wind.north * uy
    cross = wind.east * uy - wind.north * ux
    disc = airspeed * airspeed - cross * cross
    gs = along + np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc > 0.0) & (gs > 0.0), gs, 0.0)


def leg_time(airspeed: float, wind: Wind, p: Point, q: Point) -> float:
    """Flight time of the straight leg p -> q; inf where not flyable."""
    dx, dy = q.x - p.x, q.y - p.y
    return _line_time_one(airspeed, wind, math.hypot(dx, dy), math.atan2(dy, dx))


# Single values: the agents time one leg or one task at a time, and numpy spends ten times longer on
# a 0-d array than plain floats do. The array functions (time tables, the simulator) compute the same.


def _ground_speed_one(airspeed: float, wind: Wind, ux: float, uy: float) -> float:
    along = wind.east * ux + wind.north * uy
    cross = wind.east * uy - wind.north * ux
    disc = airspeed * airspeed - cross * cross
    gs = along + math.sqrt(max(disc, 0.0))
    return gs if disc > 0.0 and gs > 0.0 else 0.0


def _line_time_one(airspeed: float, wind: Wind, length: float, course: float) -> float:
    if not length > 0:
        return 0.0
    gs = _ground_speed_one(airspeed, wind, math.cos(course), math.sin(course))
    return length / gs if gs > 0 else math.inf


def _arc_time_one(airspeed: float, wind: Wind, radius: float, course: float, sweep: float) -> float:
    length = abs(sweep) * radius
    if not length > 0:
        return 0.0
    nodes, weights = _gauss_lists(QUADRATURE)
    total = 0.0
    for x, w in zip(nodes, weights):
        psi = course + sweep * (x + 1.0) / 2.0
        gs = _ground_speed_one(airspeed, wind, math.cos(psi), math.sin(psi))
        if gs <= 0:
            return math.inf
        total += w / gs
    return length / 2.0 * total


# ------------------------------------------------------------------------------------------------
# Paths: straight lines and circular arcs, flown at constant airspeed with the ground track held.


@dataclass(frozen=True)
class Line:
    start: Point
    end: Point

    @property
    def length(self) -> float:
        return math.hypot(self.end.x - self.start.x, self.end.y - self.start.y)

    def duration(self, airspeed: float, wind: Wind) -> float:
        return leg_time(airspeed, wind, self.start, self.end)


@lru_cache(maxsize=64)
def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


@lru_cache(maxsize=8)
def _gauss_lists(n: int) -> tuple[list[float], list[float]]:
    nodes, weights = _gauss(n)
    return nodes.tolist(), weights.tolist()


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
        return _arc_time_one(airspeed, wind, self.radius, self.start_angle + side * math.pi / 2, self.sweep)


def _arc_times(airspeed: float, wind: Wind, radius, course, sweep):
    """Time(s) along arcs of ``radius`` starting on ``course`` and turning by ``sweep`` (rad, > 0 left)."""
    nodes, weights = _gauss(QUADRATURE)
    course, sweep, radius = np.asarray(course, float), np.asarray(sweep, float), np.asarray(radius, float)
    psi = course[..., None] + sweep[..., None] * (nodes + 1.0) / 2.0
    gs = ground_speed(airspeed, wind, np.cos(psi), np.sin(psi))
    with np.errstate(divide="ignore"):
        inv = np.where(gs > 0, 1.0 / np.where(gs > 0, gs, 1.0), np.inf)
    total = np.abs(sweep) * radius / 2.0 * np.sum(weights * inv, axis=-1)
    return np.where((np.abs(sweep) * radius) > 0, total, 0.0)


Segment = Line | Arc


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

    def duration(self, airspeed: float, wind: Wind) -> float:
        if self.fixed is not None:
            return self.fixed
        return _path_duration(self.segments, airspeed, wind)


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

    def path(self) -> tuple[Segment, ...]:
        """One whole figure, from the crossing point back to it with the same heading."""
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

    @property
    def start(self) -> Point:
        return Point(self.sweeps[0], self.sw.y)

    @property
    def end(self) -> Point:
        xs = self.sweeps
        return Point(xs[-1], self.ne.y if len(xs) % 2 == 1 else self.sw.y)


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
        path = eight.path()
        course = math.atan2(path[0].end.y - path[0].start.y, path[0].end.x - path[0].start.x)
        return TaskPath(eight.center, eight.center, path, None, course, course)
    if target.kind is Kind.DROP:
        drop = drop_of(target, wind)
        course = math.atan2(drop.direction[1], drop.direction[0])
        return TaskPath(drop.start, drop.end, drop.path(), None, course, course)
    survey = survey_of(target)
    last = math.pi / 2 if len(survey.sweeps) % 2 == 1 else -math.pi / 2
    return TaskPath(survey.start, survey.end, survey.path(), None, math.pi / 2, last)


def takeoff_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Take-off from HOME into the wind, climbing to cruise height (or the drone's explicit duration)."""
    home = mission.home
    if drone.takeoff is not None:
        return TaskPath(home, home, (), drone.takeoff)
    ux, uy = into_wind(wind)
    climb_time = mission.height / drone.climb_rate
    dist = _ground_speed_one(drone.airspeed, wind, ux, uy) * climb_time
    end = Point(home.x + dist * ux, home.y + dist * uy)
    return TaskPath(home, end, (Line(home, end),), None, None, math.atan2(uy, ux))


def landing_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Final glide into the wind from cruise height to touch down at HOME (or the explicit duration)."""
    home = mission.home
    if drone.landing is not None:
        return TaskPath(home, home, (), drone.landing)
    ux, uy = into_wind(wind)
    glide_time = mission.height / drone.descent_rate
    dist = _ground_speed_one(drone.airspeed, wind, ux, uy) * glide_time
    start = Point(home.x - dist * ux, home.y - dist * uy)
    return TaskPath(start, home, (Line(start, home),), None, math.atan2(uy, ux), None)


# ------------------------------------------------------------------------------------------------
# Legs: turn, straight, turn.


def turn_radius(drone: Drone, wind: Wind) -> float:
    """The radius of every turn of a leg (see :meth:`Drone.turn_radius`)."""
    return drone.turn_radius(wind)


def _left(h):
    return -np.sin(h), np.cos(h)


TURN_SLACK = 1e-9
"""rad: a turn this little short of a whole circle is none (the course came back a rounding off)."""
WORD_TIE = 1e-9
"""m: words this close in length are a tie, and the first one tried wins (mirror-image legs are
exact ties: rounding must not pick one in one version and the other in the other)."""


def _turn(angle):
    """The turn (rad, in [0, 2 pi)) that changes the course by ``angle`` the way the word turns."""
    turn = np.mod(angle, 2.0 * math.pi)
    return np.where(turn > 2.0 * math.pi - TURN_SLACK, 0.0, turn)


def _turn_one(angle: float) -> float:
    turn = angle % (2.0 * math.pi)
    return 0.0 if turn > 2.0 * math.pi - TURN_SLACK else turn


def dubins(airspeed: float, wind: Wind, radius: float, px, py, h0, qx, qy, h1):
    """Shortest turn-straight-turn path from (p, course h0) to (q, course h1) and its time in wind,
    broadcasting arrays.

    A course that is NaN is free: no turn at that end. Returns (time, geometry) where geometry holds
    the signed radii ``r0``, ``r1`` (> 0: a left turn), the straight course ``gamma``, its length
    ``line`` and the two turns ``sweep0``, ``sweep1`` (rad).
    """
    px, py, h0, qx, qy, h1 = np.broadcast_arrays(*(np.asarray(a, float) for a in (px, py, h0, qx, qy, h1)))
    free0, free1 = np.isnan(h0), np.isnan(h1)
    h0z, h1z = np.where(free0, 0.0, h0), np.where(free1, 0.0, h1)
    l0x, l0y = _left(h0z)
    l1x, l1y = _left(h1z)
    best = np.full(px.shape, np.inf)
    geo = {k: np.zeros(px.shape) for k in ("r0", "r1", "gamma", "line", "sweep0", "sweep1")}
    words = [(1.0, 1.0)] if radius == 0.0 else [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)]
    for s0, s1 in words:
        r0 = np.where(free0, 0.0, s0 * radius)
        r1 = np.where(free1, 0.0, s1 * radius)
        dx, dy = qx + r1 * l1x - px - r0 * l0x, qy + r1 * l1y - py - r0 * l0y
        dist = np.hypot(dx, dy)
        beta = np.arctan2(dy, dx)
        same = dist < 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(same, 0.0, (r1 - r0) / np.where(same, 1.0, dist))
        ok = (np.abs(x) <= 1.0) & ~(same & (np.abs(r1 - r0) > 1e-9))
        xc = np.clip(x, -1.0, 1.0)
        gamma = np.where(same, h1z, beta - np.arcsin(xc))
        gamma = np.where(free0 & free1, beta, gamma)
        line = np.where(same, 0.0, dist * np.sqrt(1.0 - xc * xc))
        sweep0 = np.where(free0, 0.0, s0 * _turn(s0 * (gamma - h0z)))
        sweep1 = np.where(free1, 0.0, s1 * _turn(s1 * (np.where(free1, gamma, h1z) - gamma)))
        length = np.where(ok, np.abs(r0 * sweep0) + line + np.abs(r1 * sweep1), np.inf)
        better = length < best - WORD_TIE
        best = np.where(better, length, best)
        for k, v in (("r0", r0), ("r1", r1), ("gamma", gamma), ("line", line), ("sweep0", sweep0),
                     ("sweep1", sweep1)):
            geo[k] = np.where(better, v, geo[k])
    start = np.where(free0, geo["gamma"], h0z)
    time = (_arc_times(airspeed, wind, np.abs(geo["r0"]), start, geo["sweep0"])
            + _line_times(airspeed, wind, geo["line"], geo["gamma"])
            + _arc_times(airspeed, wind, np.abs(geo["r1"]), geo["gamma"], geo["sweep1"]))
    return time, geo


def _line_times(airspeed: float, wind: Wind, length, course):
    """Time(s) of straight lines of ``length`` flown on ``course``."""
    gs = ground_speed(airspeed, wind, np.cos(course), np.sin(course))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(gs > 0, length / np.where(gs > 0, gs, 1.0), np.inf)
    return np.where(np.asarray(length) > 0, t, 0.0)


def _course(c: float | None) -> float:
    return math.nan if c is None else c


def dubins_one(airspeed: float, wind: Wind, radius: float, px: float, py: float, h0: float, qx: float, qy: float,
               h1: float) -> tuple[float, tuple[float, float, float, float, float, float]]:
    """:func:`dubins` for a single leg, in plain floats (the agents time one leg per order).
    Returns (time, (r0, r1, gamma, line, sweep0, sweep1)); the two agree to rounding."""
    free0, free1 = math.isnan(h0), math.isnan(h1)
    h0z, h1z = (0.0 if free0 else h0), (0.0 if free1 else h1)
    l0x, l0y = -math.sin(h0z), math.cos(h0z)
    l1x, l1y = -math.sin(h1z), math.cos(h1z)
    best, geo = math.inf, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for s0, s1 in ((1.0, 1.0),) if radius == 0.0 else ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)):
        r0 = 0.0 if free0 else s0 * radius
        r1 = 0.0 if free1 else s1 * radius
        dx, dy = qx + r1 * l1x - px - r0 * l0x, qy + r1 * l1y - py - r0 * l0y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            if abs(r1 - r0) > 1e-9:
                continue
            x, gamma, line = 0.0, h1z, 0.0
        else:
            x = (r1 - r0) / dist
            if abs(x) > 1.0:
                continue
            gamma, line = math.atan2(dy, dx) - math.asin(x), dist * math.sqrt(1.0 - x * x)
        if free0 and free1:
            gamma = math.atan2(dy, dx)
        sweep0 = 0.0 if free0 else s0 * _turn_one(s0 * (gamma - h0z))
        sweep1 = 0.0 if free1 else s1 * _turn_one(s1 * (h1z - gamma))
        length = abs(r0 * sweep0) + line + abs(r1 * sweep1)
        if length < best - WORD_TIE:
            best, geo = length, (r0, r1, gamma, line, sweep0, sweep1)
    r0, r1, gamma, line, sweep0, sweep1 = geo
    time = (_arc_time_one(airspeed, wind, abs(r0), gamma if free0 else h0z, sweep0)
            + _line_time_one(airspeed, wind, line, gamma)
            + _arc_time_one(airspeed, wind, abs(r1), gamma, sweep1))
    return time, geo


def leg_path(drone: Drone, wind: Wind, p: Point, course0: float | None, q: Point,
             course1: float | None) -> tuple[Segment, ...]:
    """The leg from p (leaving on course0) to q (arriving on course1), as arcs and a line."""
    radius = turn_radius(drone, wind)
    _, (r0, r1, gamma, line, sw0, sw1) = dubins_one(drone.airspeed, wind, radius, p.x, p.y, _course(course0),
                                                    q.x, q.y, _course(course1))
    segments: list[Segment] = []
    lx, ly = -math.sin(gamma), math.cos(gamma)
    if r0 and sw0:
        c0 = Point(p.x - r0 * math.sin(course0), p.y + r0 * math.cos(course0))
        segments.append(Arc(c0, abs(r0), math.atan2(p.y - c0.y, p.x - c0.x), sw0))
        a = Point(c0.x - r0 * lx, c0.y - r0 * ly)
    else:
        a = p
    if r1 and sw1:
        c1 = Point(q.x - r1 * math.sin(course1), q.y + r1 * math.cos(course1))
        b = Point(c1.x - r1 * lx, c1.y - r1 * ly)
    else:
        b = q
    if line > 0:
        segments.append(Line(a, b))
    if r1 and sw1:
        segments.append(Arc(c1, abs(r1), math.atan2(b.y - c1.y, b.x - c1.x), sw1))
    return tuple(segments)


def leg_duration(drone: Drone, wind: Wind, p: Point, course0: float | None, q: Point,
                 course1: float | None) -> float:
    """Flight time of :func:`leg_path` (the time :func:`dubins_one` gives it, without building it)."""
    time, _ = dubins_one(drone.airspeed, wind, turn_radius(drone, wind), p.x, p.y, _course(course0), q.x, q.y,
                         _course(course1))
    return time



def finish_time(drone: Drone, wind: Wind, here: Point, course: float | None, path: TaskPath) -> float:
    """Time to finish a task (or the landing) from here: the leg to its entry, then the task itself."""
    return leg_duration(drone, wind, here, course, path.entry, path.entry_course) + path.duration(drone.airspeed, wind)

# ------------------------------------------------------------------------------------------------
# The whole TIME_{k,i,j} of a problem, as arrays for the solvers.


@dataclass(frozen=True, eq=False)
class TimeTable:
    """TIME_{k,i,j} for a :class:`~patrol.agents.problem.Problem`, indexed by drone and target position.

    Drone k's cost for the route j1..jn is ``start[k,j1] + arc[k,j1,j2] + ... + land[k,jn]``
    (``empty[k]`` for no target: 0 on the ground, the way home in the air). Every entry includes the
    duration of the task it arrives at; ``start`` includes the rest of the current task and take-off.
    """

    drone_ids: tuple[int, ...]
    target_ids: tuple[str, ...]
    start: np.ndarray
    arc: np.ndarray
    land: np.ndarray
    empty: np.ndarray
    endurance: np.ndarray
    balls: np.ndarray
    allowed: np.ndarray
    """(M, N) bool: the drone's payload allows the target (camera; a drop needs a ball)."""
    is_drop: np.ndarray

    @property
    def n_drones(self) -> int:
        return len(self.drone_ids)

    @property
    def n_targets(self) -> int:
        return len(self.target_ids)

    def matrix(self, k: int) -> np.ndarray:
        """(N+2, N+2) times for drone k with node N its start and node N+1 its landing."""
        n = self.n_targets
        m = np.full((n + 2, n + 2), np.inf)
        m[:n, :n] = self.arc[k]
        m[n, :n] = self.start[k]
        m[:n, n + 1] = self.land[k]
        m[n, n + 1] = self.empty[k]
        return m

    def route_cost(self, k: int, route) -> float:
        """Cost of drone k flying target indices ``route`` in order."""
        if len(route) == 0:
            return float(self.empty[k])
        cost = self.start[k, route[0]]
        for a, b in zip(route[:-1], route[1:]):
            cost += self.arc[k, a, b]
        return float(cost + self.land[k, route[-1]])

    def groups(self) -> list[list[int]]:
        """Drones whose times are identical (same airspeed, same start), so work can be shared."""
        out: list[list[int]] = []
        for k in range(self.n_drones):
            for g in out:
                j = g[0]
                if (self.empty[j] == self.empty[k] and np.array_equal(self.start[j], self.start[k])
                        and np.array_equal(self.land[j], self.land[k]) and np.array_equal(self.arc[j], self.arc[k])):
                    g.append(k)
                    break
            else:
                out.append([k])
        return out


def time_table(problem) -> TimeTable:
    """Compute TIME_{k,i,j} for every drone of ``problem`` over its pending targets."""
    ends = task_ends(problem)
    mission, wind = problem.mission, problem.wind
    m, n = len(problem.drones), len(problem.pending)
    arc = np.empty((m, n, n))
    shared: dict[tuple[float, float], np.ndarray] = {}
    for k, state in enumerate(problem.drones):
        drone = mission.drone(state.id)
        key = (drone.airspeed, drone.max_bank)
        if key not in shared:
            legs, _ = dubins(drone.airspeed, wind, turn_radius(drone, wind), ends.exit_x[:, None],
                             ends.exit_y[:, None], ends.exit_course[:, None], ends.entry_x[None, :],
                             ends.entry_y[None, :], ends.entry_course[None, :])
            between = legs + ends.durations[k][None, :]
            np.fill_diagonal(between, np.inf)
            shared[key] = between
        arc[k] = shared[key]
    return TimeTable(
        drone_ids=tuple(d.id for d in problem.drones),
        target_ids=tuple(problem.pending),
        start=ends.start, arc=arc, land=ends.land, empty=ends.empty,
        endurance=np.array([d.endurance for d in problem.drones], float),
        balls=np.array([d.balls for d in problem.drones], int),
        allowed=ends.allowed, is_drop=ends.is_drop,
    )


@dataclass(frozen=True, eq=False)
class TaskEnds:
    """What a time table holds apart from the legs between targets: each drone's time to its first
    target and from its last one home (the reactive rule needs only these, for one drone)."""

    entry_x: np.ndarray
    entry_y: np.ndarray
    entry_course: np.ndarray
    exit_x: np.ndarray
    exit_y: np.ndarray
    exit_course: np.ndarray
    durations: np.ndarray
    """(M, N) each target's task duration for each drone."""
    start: np.ndarray
    land: np.ndarray
    empty: np.ndarray
    allowed: np.ndarray
    is_drop: np.ndarray


def task_ends(problem) -> TaskEnds:
    """:class:`TaskEnds` of every drone of ``problem`` over its pending targets (see :class:`TimeTable`)."""
    mission, wind = problem.mission, problem.wind
    targets = [mission.target(t) for t in problem.pending]
    paths = [task_path(t, wind) for t in targets]
    n, m = len(targets), len(problem.drones)
    ex = np.array([p.entry.x for p in paths]); ey = np.array([p.entry.y for p in paths])
    eh = np.array([_course(p.entry_course) for p in paths])
    xx = np.array([p.exit.x for p in paths]); xy = np.array([p.exit.y for p in paths])
    xh = np.array([_course(p.exit_course) for p in paths])
    start = np.empty((m, n)); land = np.empty((m, n)); empty = np.empty(m); durations = np.empty((m, n))
    allowed = np.zeros((m, n), bool)
    is_drop = np.array([t.kind is Kind.DROP for t in targets], bool)
    needs_camera = np.array([t.kind.needs_camera for t in targets], bool)
    for k, state in enumerate(problem.drones):
        drone = mission.drone(state.id)
        va = drone.airspeed
        radius = turn_radius(drone, wind)
        durations[k] = [p.duration(va, wind) for p in paths]
        lp = landing_path(mission, drone, wind)
        landing = lp.duration(va, wind)
        lh = _course(lp.entry_course)
        land[k] = dubins(va, wind, radius, xx, xy, xh, lp.entry.x, lp.entry.y, lh)[0] + landing
        if state.airborne:
            origin, course, head = state.position, _course(state.course), state.ready_in
            empty[k] = head + dubins_one(va, wind, radius, origin.x, origin.y, course, lp.entry.x, lp.entry.y,
                                         lh)[0] + landing
        else:
            tp = takeoff_path(mission, drone, wind)
            origin, course = tp.exit, _course(tp.exit_course)
            head = state.ready_in + tp.duration(va, wind)
            empty[k] = 0.0
        start[k] = head + dubins(va, wind, radius, origin.x, origin.y, course, ex, ey, eh)[0] + durations[k]
        allowed[k] = np.where(needs_camera, drone.camera, state.balls > 0)
    return TaskEnds(ex, ey, eh, xx, xy, xh, durations, start, land, empty, allowed, is_drop)
