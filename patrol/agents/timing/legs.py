"""Legs: ground speed in wind, the time along straight lines and arcs, and turn-straight-turn legs.

Each computation comes twice, side by side: for arrays (the time tables, the simulator) and for plain
floats (the agents time one leg or one task at a time, and numpy spends ten times longer on a 0-d
array than plain floats do). The two compute the same, to rounding; a property test holds them equal.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from ..mission import Drone, Point, Wind

TURN_SAMPLES = 32
"""Points along a go's turn where Paparazzi may find itself approaching the waypoint already."""
QUADRATURE = 16
"""Gauss-Legendre nodes per arc: the time along an arc in wind is an integral of 1 / ground speed."""
TURN_SLACK = 1e-9
"""rad: a turn this little short of a whole circle is none (the course came back a rounding off)."""
TANGENT = 1e-9
"""A word's (r1 - r0) / distance this close to +-1 is +-1: its two circles touch, and the line between
them is none. asin turns a rounding of 1e-16 there into 1e-8 rad, which the array and the float
versions round apart (a whole circle in one, none in the other)."""
WORD_TIE = 1e-9
"""m: words this close in length are a tie, and the first one tried wins (mirror-image legs are
exact ties: rounding must not pick one in one version and the other in the other)."""


@lru_cache(maxsize=64)
def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


@lru_cache(maxsize=8)
def _gauss_lists(n: int) -> tuple[list[float], list[float]]:
    nodes, weights = _gauss(n)
    return nodes.tolist(), weights.tolist()


# ------------------------------------------------------------------------------------------------
# Ground speed, and the time along a line and along an arc: arrays, then single values.


def ground_speed(airspeed: float, wind: Wind, ux: ArrayLike, uy: ArrayLike) -> np.ndarray:
    """Ground speed along unit direction(s) u: ``w.u + sqrt(va^2 - (w x u)^2)``; 0 where not flyable."""
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    along = wind.east * ux + wind.north * uy
    cross = wind.east * uy - wind.north * ux
    disc = airspeed * airspeed - cross * cross
    gs = along + np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc > 0.0) & (gs > 0.0), gs, 0.0)


def ground_speed_one(airspeed: float, wind: Wind, ux: float, uy: float) -> float:
    """:func:`ground_speed` along one direction."""
    along = wind.east * ux + wind.north * uy
    cross = wind.east * uy - wind.north * ux
    disc = airspeed * airspeed - cross * cross
    gs = along + math.sqrt(max(disc, 0.0))
    return gs if disc > 0.0 and gs > 0.0 else 0.0


def line_times(airspeed: float, wind: Wind, length: ArrayLike, course: ArrayLike) -> np.ndarray:
    """Time(s) of straight lines of ``length`` flown on ``course``."""
    gs = ground_speed(airspeed, wind, np.cos(course), np.sin(course))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(gs > 0, length / np.where(gs > 0, gs, 1.0), np.inf)
    return np.where(np.asarray(length) > 0, t, 0.0)


def line_time_one(airspeed: float, wind: Wind, length: float, course: float) -> float:
    """:func:`line_times` for one line."""
    if not length > 0:
        return 0.0
    gs = ground_speed_one(airspeed, wind, math.cos(course), math.sin(course))
    return length / gs if gs > 0 else math.inf


def arc_times(airspeed: float, wind: Wind, radius: ArrayLike, course: ArrayLike, sweep: ArrayLike) -> np.ndarray:
    """Time(s) along arcs of ``radius`` starting on ``course`` and turning by ``sweep`` (rad, > 0 left)."""
    nodes, weights = _gauss(QUADRATURE)
    course, sweep, radius = np.asarray(course, float), np.asarray(sweep, float), np.asarray(radius, float)
    psi = course[..., None] + sweep[..., None] * (nodes + 1.0) / 2.0
    gs = ground_speed(airspeed, wind, np.cos(psi), np.sin(psi))
    with np.errstate(divide="ignore"):
        inv = np.where(gs > 0, 1.0 / np.where(gs > 0, gs, 1.0), np.inf)
    total = np.abs(sweep) * radius / 2.0 * np.sum(weights * inv, axis=-1)
    return np.where((np.abs(sweep) * radius) > 0, total, 0.0)


def arc_time_one(airspeed: float, wind: Wind, radius: float, course: float, sweep: float) -> float:
    """:func:`arc_times` for one arc."""
    length = abs(sweep) * radius
    if not length > 0:
        return 0.0
    nodes, weights = _gauss_lists(QUADRATURE)
    total = 0.0
    for x, w in zip(nodes, weights):
        psi = course + sweep * (x + 1.0) / 2.0
        gs = ground_speed_one(airspeed, wind, math.cos(psi), math.sin(psi))
        if gs <= 0:
            return math.inf
        total += w / gs
    return length / 2.0 * total


def leg_time(airspeed: float, wind: Wind, p: Point, q: Point) -> float:
    """Flight time of the straight leg p -> q; inf where not flyable."""
    dx, dy = q.x - p.x, q.y - p.y
    return line_time_one(airspeed, wind, math.hypot(dx, dy), math.atan2(dy, dx))


# ------------------------------------------------------------------------------------------------
# Legs: turn, straight, turn (CSC Dubins paths in wind): arrays, then single values.


def _left(h):
    return -np.sin(h), np.cos(h)


def _turn(angle):
    """The turn (rad, in [0, 2 pi)) that changes the course by ``angle`` the way the word turns."""
    turn = np.mod(angle, 2.0 * math.pi)
    return np.where(turn > 2.0 * math.pi - TURN_SLACK, 0.0, turn)


def _turn_one(angle: float) -> float:
    turn = angle % (2.0 * math.pi)
    return 0.0 if turn > 2.0 * math.pi - TURN_SLACK else turn


def dubins(airspeed: float, wind: Wind, radius: float, px: ArrayLike, py: ArrayLike, h0: ArrayLike,
           qx: ArrayLike, qy: ArrayLike, h1: ArrayLike,
           end_turn: ArrayLike = math.nan) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Shortest turn-straight-turn path from (p, course h0) to (q, course h1) and its time in wind,
    broadcasting arrays.

    A course that is NaN is free: no turn at that end. ``end_turn`` (signed radius, > 0 left; NaN:
    the drone's ``radius`` either way) fixes the last turn: the leg ends round that very circle (the
    eight's first loop, which Paparazzi joins before crossing the centre). Returns (time, geometry)
    where geometry holds the signed radii ``r0``, ``r1`` (> 0: a left turn), the straight course
    ``gamma``, its length ``line`` and the two turns ``sweep0``, ``sweep1`` (rad).
    """
    px, py, h0, qx, qy, h1, et = np.broadcast_arrays(*(np.asarray(a, float)
                                                       for a in (px, py, h0, qx, qy, h1, end_turn)))
    fixed1 = ~np.isnan(et)
    free0, free1 = np.isnan(h0), np.isnan(h1) & ~fixed1
    h0z, h1z = np.where(free0, 0.0, h0), np.where(free1, 0.0, h1)
    l0x, l0y = _left(h0z)
    l1x, l1y = _left(h1z)
    best = np.full(px.shape, np.inf)
    geo = {k: np.zeros(px.shape) for k in ("r0", "r1", "gamma", "line", "sweep0", "sweep1")}
    words = [(1.0, 1.0)] if radius == 0.0 and not fixed1.any() else [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0),
                                                                     (-1.0, 1.0)]
    for s0, s1 in words:
        r0 = np.where(free0, 0.0, s0 * radius)
        r1 = np.where(free1, 0.0, np.where(fixed1, et, s1 * radius))
        dx, dy = qx + r1 * l1x - px - r0 * l0x, qy + r1 * l1y - py - r0 * l0y
        dist = np.hypot(dx, dy)
        beta = np.arctan2(dy, dx)
        same = dist < 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(same, 0.0, (r1 - r0) / np.where(same, 1.0, dist))
        x = np.where(np.abs(np.abs(x) - 1.0) < TANGENT, np.sign(x), x)
        ok = (np.abs(x) <= 1.0) & ~(same & (np.abs(r1 - r0) > 1e-9)) & (~fixed1 | (np.sign(et) == s1))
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
    time = (arc_times(airspeed, wind, np.abs(geo["r0"]), start, geo["sweep0"])
            + line_times(airspeed, wind, geo["line"], geo["gamma"])
            + arc_times(airspeed, wind, np.abs(geo["r1"]), geo["gamma"], geo["sweep1"]))
    return time, geo


def dubins_one(airspeed: float, wind: Wind, radius: float, px: float, py: float, h0: float, qx: float, qy: float,
               h1: float, end_turn: float = math.nan) -> tuple[float, tuple[float, float, float, float, float, float]]:
    """:func:`dubins` for a single leg, in plain floats (the agents time one leg per order).
    Returns (time, (r0, r1, gamma, line, sweep0, sweep1)); the two agree to rounding."""
    fixed1 = not math.isnan(end_turn)
    free0, free1 = math.isnan(h0), math.isnan(h1) and not fixed1
    h0z, h1z = (0.0 if free0 else h0), (0.0 if free1 else h1)
    l0x, l0y = -math.sin(h0z), math.cos(h0z)
    l1x, l1y = -math.sin(h1z), math.cos(h1z)
    best, geo = math.inf, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for s0, s1 in ((1.0, 1.0),) if radius == 0.0 and not fixed1 else ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0),
                                                                       (-1.0, 1.0)):
        if fixed1 and math.copysign(1.0, end_turn) != s1:
            continue
        r0 = 0.0 if free0 else s0 * radius
        r1 = 0.0 if free1 else (end_turn if fixed1 else s1 * radius)
        dx, dy = qx + r1 * l1x - px - r0 * l0x, qy + r1 * l1y - py - r0 * l0y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            if abs(r1 - r0) > 1e-9:
                continue
            x, gamma, line = 0.0, h1z, 0.0
        else:
            x = (r1 - r0) / dist
            if abs(abs(x) - 1.0) < TANGENT:
                x = math.copysign(1.0, x)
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
    time = (arc_time_one(airspeed, wind, abs(r0), gamma if free0 else h0z, sweep0)
            + line_time_one(airspeed, wind, line, gamma)
            + arc_time_one(airspeed, wind, abs(r1), gamma, sweep1))
    return time, geo


def dubins_course(course: float | None) -> float:
    """A course as :func:`dubins` takes it: NaN for a free one (None)."""
    return math.nan if course is None else course


def turn_radius(drone: Drone, wind: Wind) -> float:
    """The radius of every turn of a leg (see :meth:`Drone.turn_radius`)."""
    return drone.turn_radius(wind)


def leg_duration(drone: Drone, wind: Wind, p: Point, course0: float | None, q: Point,
                 course1: float | None) -> float:
    """Flight time of the planner's leg from p (leaving on course0) to q (arriving on course1): the
    time :func:`dubins_one` gives the path :func:`~patrol.agents.timing.paths.leg_path` builds. A
    drone with a carrot flies a go instead (:func:`go_one`, which Paparazzi ends early)."""
    time, _ = dubins_one(drone.airspeed, wind, turn_radius(drone, wind), p.x, p.y, dubins_course(course0), q.x, q.y,
                         dubins_course(course1))
    return time


def go_one(drone: Drone, wind: Wind, px: float, py: float, course: float | None, wx: float,
           wy: float) -> tuple[float, float, float, float]:
    """A ``go`` to the waypoint (wx, wy) from p, as Paparazzi ends it: the turn and the straight at it
    (any arrival course), left when approaching, a carrot (``drone.carrot`` s of ground speed) before
    it, or at once when it is that near already. When the straight is shorter than that, the go
    ends in the turn, at the first of ``TURN_SAMPLES`` points along it within a carrot. Returns
    (time, x, y, course) where the go ends."""
    time, (r0, _, gamma, line, sweep0, _) = dubins_one(drone.airspeed, wind, turn_radius(drone, wind), px, py,
                                                       dubins_course(course), wx, wy, math.nan)
    if not drone.carrot:
        return time, wx, wy, gamma
    now = gamma if course is None else course
    near = drone.carrot * ground_speed_one(drone.airspeed, wind, math.cos(now), math.sin(now))
    d0 = math.hypot(wx - px, wy - py)
    if d0 < near:
        return 0.0, px, py, now
    ux, uy = math.cos(gamma), math.sin(gamma)
    gs = ground_speed_one(drone.airspeed, wind, ux, uy)
    reach = drone.carrot * gs
    if line >= reach or gs <= 0:
        cut = min(line, reach)
        return time - (cut / gs if gs > 0 else 0.0), wx - cut * ux, wy - cut * uy, gamma
    turn = time - line / gs
    h0 = now
    cx, cy = px - r0 * math.sin(h0), py + r0 * math.cos(h0)
    for i in range(1, TURN_SAMPLES + 1):
        f = i / TURN_SAMPLES
        h = h0 + sweep0 * f
        x, y = cx + r0 * math.sin(h), cy - r0 * math.cos(h)
        if math.hypot(wx - x, wy - y) < drone.carrot * ground_speed_one(drone.airspeed, wind, math.cos(h),
                                                                          math.sin(h)):
            return turn * f, x, y, h
    return turn, wx - line * ux, wy - line * uy, gamma


def route_one(drone: Drone, wind: Wind, px: float, py: float, course: float | None, ax: float, ay: float,
              wx: float, wy: float) -> tuple[float, float, float, float]:
    """A ``go from a to w hmode=route`` from p, as Paparazzi ends it: its carrot is on the segment, so
    the aircraft joins the line and flies it (turn-straight-turn onto it), leaving it a carrot before
    ``w``; at once when it is that near already. Returns (time, x, y, course) where the go ends: on
    the line whatever the way in."""
    d, ex, ey = _route_end(drone, wind, ax, ay, wx, wy)
    now = d if course is None else course
    if math.hypot(wx - px, wy - py) < drone.carrot * ground_speed_one(drone.airspeed, wind, math.cos(now),
                                                                        math.sin(now)):
        return 0.0, px, py, now
    time, _ = dubins_one(drone.airspeed, wind, turn_radius(drone, wind), px, py, dubins_course(course), ex, ey, d)
    return time, ex, ey, d


def _route_end(drone: Drone, wind: Wind, ax: float, ay: float, wx: float, wy: float) -> tuple[float, float, float]:
    """The course of the segment a -> w and where a route go along it ends: a carrot before w."""
    d = math.atan2(wy - ay, wx - ax)
    ux, uy = math.cos(d), math.sin(d)
    back = drone.carrot * ground_speed_one(drone.airspeed, wind, ux, uy)
    return d, wx - back * ux, wy - back * uy


def route_many(drone: Drone, wind: Wind, px: np.ndarray, py: np.ndarray, course: np.ndarray, ax: ArrayLike,
               ay: ArrayLike, wx: ArrayLike, wy: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`route_one` for arrays of starts (a NaN course is free), broadcasting; the segment a -> w
    may be one per task (arrays along the starts' last axis: every task's chain at once)."""
    ax, ay, wx, wy = np.broadcast_arrays(*(np.asarray(v, float) for v in (ax, ay, wx, wy)))
    ends = [_route_end(drone, wind, *map(float, one)) for one in zip(ax.ravel(), ay.ravel(), wx.ravel(), wy.ravel())]
    d, ex, ey = (np.reshape([e[i] for e in ends], ax.shape) for i in range(3))
    px, py, course = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float), np.asarray(course, float))
    now = np.where(np.isnan(course), d, course)
    near = np.hypot(wx - px, wy - py) < drone.carrot * ground_speed(drone.airspeed, wind, np.cos(now), np.sin(now))
    time, _ = dubins(drone.airspeed, wind, turn_radius(drone, wind), px, py, course, ex, ey, d)
    return (np.where(near, 0.0, time), np.where(near, px, ex), np.where(near, py, ey), np.where(near, now, d))


def go_many(drone: Drone, wind: Wind, px: np.ndarray, py: np.ndarray, course: np.ndarray, wx: ArrayLike,
            wy: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`go_one` for arrays (a NaN course is free), broadcasting."""
    time, geo = dubins(drone.airspeed, wind, turn_radius(drone, wind), px, py, course, wx, wy, math.nan)
    gamma, line = geo["gamma"], geo["line"]
    wx, wy = np.broadcast_to(np.asarray(wx, float), time.shape), np.broadcast_to(np.asarray(wy, float), time.shape)
    if not drone.carrot:
        return time, wx, wy, gamma
    course = np.broadcast_to(np.asarray(course, float), time.shape)
    px, py = np.broadcast_to(px, time.shape), np.broadcast_to(py, time.shape)
    now = np.where(np.isnan(course), gamma, course)
    near = np.hypot(wx - px, wy - py) < drone.carrot * ground_speed(drone.airspeed, wind, np.cos(now), np.sin(now))
    ux, uy = np.cos(gamma), np.sin(gamma)
    gs = ground_speed(drone.airspeed, wind, ux, uy)
    reach = drone.carrot * gs
    cut = np.minimum(line, reach)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(gs > 0, gs, 1.0)
        straight = time - np.where(gs > 0, cut / safe, 0.0)
        turn = time - line / safe
    r0, sweep0 = geo["r0"], geo["sweep0"]
    cx, cy = px - r0 * np.sin(now), py + r0 * np.cos(now)
    into = np.ones(time.shape)
    ex, ey, eh = wx - line * ux, wy - line * uy, gamma
    found = np.zeros(time.shape, bool)
    for i in range(1, TURN_SAMPLES + 1):
        f = i / TURN_SAMPLES
        h = now + sweep0 * f
        x, y = cx + r0 * np.sin(h), cy - r0 * np.cos(h)
        hit = ~found & (np.hypot(wx - x, wy - y) < drone.carrot * ground_speed(drone.airspeed, wind, np.cos(h),
                                                                                  np.sin(h)))
        into, ex, ey, eh = (np.where(hit, f, into), np.where(hit, x, ex), np.where(hit, y, ey), np.where(hit, h, eh))
        found |= hit
    in_turn = (line < reach) & (gs > 0)
    time = np.where(in_turn, turn * into, straight)
    ex, ey = np.where(in_turn, ex, wx - cut * ux), np.where(in_turn, ey, wy - cut * uy)
    eh = np.where(in_turn, eh, gamma)
    return np.where(near, 0.0, time), np.where(near, px, ex), np.where(near, py, ey), np.where(near, now, eh)

