"""How long things take in wind: ground speed, legs, and the paths and durations of tasks.

This is the TIME_{k,i,j} of the model (mission-model.md, section 6): the time for drone k to fly
from the point where task i ends to the point where task j starts, at its ground speed on that
leg, plus the duration of task j for drone k. A task's duration is the time to fly its path (the
figure-eight, the drop approach, the survey lawnmower, the climb, the glide), unless the mission
gives it explicitly. The simulator flies these same paths, so planned and flown times agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .mission import Drone, Kind, Mission, Point, Target, Wind

EIGHT_RADIUS = 40.0
"""Default radius of a figure-eight's loops, m."""
SURVEY_GRID = 40.0
"""Default distance between a survey's sweep lines, m (the turns between lines have half of it as radius)."""
DROP_APPROACH = 120.0
"""Straight approach into the wind before the release point, m."""
DROP_CLIMBOUT = 40.0
"""Straight climb-out after the release point, m."""


def ground_speed(airspeed: float, wind: Wind, ux, uy):
    """Ground speed along unit direction(s) u: ``w.u + sqrt(va^2 - (w x u)^2)``; 0 where not flyable."""
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    along = wind.east * ux + wind.north * uy
    cross = wind.east * uy - wind.north * ux
    disc = airspeed * airspeed - cross * cross
    gs = along + np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc > 0.0) & (gs > 0.0), gs, 0.0)


def leg_times(airspeed: float, wind: Wind, px, py, qx, qy):
    """Flight time(s) of straight legs p -> q (broadcasting numpy arrays); inf where not flyable."""
    dx, dy = np.asarray(qx, float) - px, np.asarray(qy, float) - py
    dist = np.hypot(dx, dy)
    safe = np.where(dist > 0.0, dist, 1.0)
    gs = ground_speed(airspeed, wind, dx / safe, dy / safe)
    with np.errstate(divide="ignore"):
        t = np.where(gs > 0.0, dist / np.where(gs > 0.0, gs, 1.0), np.inf)
    return np.where(dist > 0.0, t, 0.0)


def leg_time(airspeed: float, wind: Wind, p: Point, q: Point) -> float:
    """Flight time of the straight leg p -> q."""
    return float(leg_times(airspeed, wind, p.x, p.y, q.x, q.y))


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
        """Integral of ds / ground speed along the arc (Gauss-Legendre; the integrand is smooth)."""
        n = max(8, math.ceil(48 * abs(self.sweep) / (2 * math.pi)))
        nodes, weights = _gauss(n)
        angles = self.start_angle + self.sweep * (nodes + 1.0) / 2.0
        side = math.copysign(1.0, self.sweep)
        # Course along a counter-clockwise arc is angle + 90 deg; clockwise, angle - 90 deg.
        ux, uy = -side * np.sin(angles), side * np.cos(angles)
        gs = ground_speed(airspeed, wind, ux, uy)
        if np.any(gs <= 0.0):
            return math.inf
        return float(np.sum(weights / gs) * self.length / 2.0)


Segment = Line | Arc


@dataclass(frozen=True)
class TaskPath:
    """Where a task starts and ends, and what is flown in between.

    ``fixed`` is an explicit duration (a point task: entry = exit, no geometry).
    """

    entry: Point
    exit: Point
    segments: tuple[Segment, ...] = ()
    fixed: float | None = None

    def duration(self, airspeed: float, wind: Wind) -> float:
        if self.fixed is not None:
            return self.fixed
        return sum(s.duration(airspeed, wind) for s in self.segments)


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
        n = max(1, math.ceil(width / self.grid - 1e-9))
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


def task_path(target: Target, wind: Wind) -> TaskPath:
    """The entry, exit and path of a target's task in this wind."""
    if target.duration is not None:
        c = target.center
        return TaskPath(c, c, (), target.duration)
    if target.kind is Kind.IDENTIFY:
        eight = eight_of(target, wind)
        return TaskPath(eight.center, eight.center, eight.path())
    if target.kind is Kind.DROP:
        drop = drop_of(target, wind)
        return TaskPath(drop.start, drop.end, drop.path())
    survey = survey_of(target)
    return TaskPath(survey.start, survey.end, survey.path())


def takeoff_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Take-off from HOME into the wind, climbing to cruise height (or the drone's explicit duration)."""
    home = mission.home
    if drone.takeoff is not None:
        return TaskPath(home, home, (), drone.takeoff)
    ux, uy = into_wind(wind)
    climb_time = mission.height / drone.climb_rate
    dist = float(ground_speed(drone.airspeed, wind, ux, uy)) * climb_time
    end = Point(home.x + dist * ux, home.y + dist * uy)
    return TaskPath(home, end, (Line(home, end),))


def landing_path(mission: Mission, drone: Drone, wind: Wind) -> TaskPath:
    """Final glide into the wind from cruise height to touch down at HOME (or the explicit duration)."""
    home = mission.home
    if drone.landing is not None:
        return TaskPath(home, home, (), drone.landing)
    ux, uy = into_wind(wind)
    glide_time = mission.height / drone.descent_rate
    dist = float(ground_speed(drone.airspeed, wind, ux, uy)) * glide_time
    start = Point(home.x - dist * ux, home.y - dist * uy)
    return TaskPath(start, home, (Line(start, home),))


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
    mission, wind = problem.mission, problem.wind
    targets = [mission.target(t) for t in problem.pending]
    paths = [task_path(t, wind) for t in targets]
    n, m = len(targets), len(problem.drones)
    ex = np.array([p.entry.x for p in paths]); ey = np.array([p.entry.y for p in paths])
    xx = np.array([p.exit.x for p in paths]); xy = np.array([p.exit.y for p in paths])
    start = np.empty((m, n)); arc = np.empty((m, n, n)); land = np.empty((m, n)); empty = np.empty(m)
    allowed = np.zeros((m, n), bool)
    is_drop = np.array([t.kind is Kind.DROP for t in targets], bool)
    needs_camera = np.array([t.kind.needs_camera for t in targets], bool)
    by_airspeed: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for k, state in enumerate(problem.drones):
        drone = mission.drone(state.id)
        va = drone.airspeed
        if va not in by_airspeed:
            durations = np.array([p.duration(va, wind) for p in paths])
            legs = leg_times(va, wind, xx[:, None], xy[:, None], ex[None, :], ey[None, :])
            between = legs + durations[None, :]
            np.fill_diagonal(between, np.inf)
            by_airspeed[va] = durations, between
        durations, arc[k] = by_airspeed[va]
        lp = landing_path(mission, drone, wind)
        landing = lp.duration(va, wind)
        land[k] = leg_times(va, wind, xx, xy, lp.entry.x, lp.entry.y) + landing
        if state.airborne:
            origin, head = state.position, state.ready_in
            empty[k] = head + leg_time(va, wind, origin, lp.entry) + landing
        else:
            tp = takeoff_path(mission, drone, wind)
            origin, head = tp.exit, state.ready_in + tp.duration(va, wind)
            empty[k] = 0.0
        start[k] = head + leg_times(va, wind, origin.x, origin.y, ex, ey) + durations
        allowed[k] = np.where(needs_camera, drone.camera, state.balls > 0)
    return TimeTable(
        drone_ids=tuple(d.id for d in problem.drones),
        target_ids=tuple(problem.pending),
        start=start, arc=arc, land=land, empty=empty,
        endurance=np.array([d.endurance for d in problem.drones], float),
        balls=np.array([d.balls for d in problem.drones], int),
        allowed=allowed, is_drop=is_drop,
    )
