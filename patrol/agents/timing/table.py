"""The time table: the whole TIME_{k,i,j} of a problem, as arrays for the solvers.

TIME_{k,i,j} (mission-model.md, section 6) is the time for drone k to fly from the point where task
i ends to the point where task j starts, at its ground speed on that leg, plus the duration of task
j for drone k.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mission import Kind
from ..problem import Problem
from ..mission import Drone, Point, Wind
from .legs import dubins, dubins_course, go_many, route_many, turn_radius
from .paths import (TaskPath, _path_duration, approach_legs, flown_duration, flown_exit, flown_task, glide_excess,
                    landing_path, leg_into, takeoff_path, task_path)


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

    def route_cost(self, k: int, route: Sequence[int]) -> float:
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


def time_table(problem: Problem) -> TimeTable:
    """Compute TIME_{k,i,j} for every drone of ``problem`` over its pending targets."""
    ends = task_ends(problem)
    mission, wind = problem.mission, problem.wind
    m, n = len(problem.drones), len(problem.pending)
    arc = np.empty((m, n, n))
    shared: dict[tuple[float, ...], np.ndarray] = {}
    for k, state in enumerate(problem.drones):
        drone = mission.drone(state.id)
        key = (drone.airspeed, drone.max_bank, drone.carrot, drone.circle_factor)
        if key not in shared:
            legs = leg_times(ends, k, drone, wind, ends.exit_x[k][:, None], ends.exit_y[k][:, None],
                             ends.exit_course[k][:, None])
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
    """(N,) where each leg ends (a task's entry, or its approach point), and on which course."""
    entry_turn: np.ndarray
    """(N,) the signed radius of the leg's last turn where it is fixed (an approach), else NaN."""
    lead: np.ndarray
    """(M, N) the time from the approach point to the entry (0 without an approach)."""
    goes: tuple[tuple[Point, ...], ...]
    """(N,) the waypoints of the gos that fly each task (:attr:`~.paths.TaskPath.goes`)."""
    paths: tuple[TaskPath, ...]
    exit_x: np.ndarray
    exit_y: np.ndarray
    exit_course: np.ndarray
    """(M, N) where each drone leaves each task (:func:`~.paths.flown_exit`)."""
    durations: np.ndarray
    """(M, N) each target's task duration for each drone."""
    start: np.ndarray
    land: np.ndarray
    empty: np.ndarray
    allowed: np.ndarray
    is_drop: np.ndarray


def task_ends(problem: Problem) -> TaskEnds:
    """:class:`TaskEnds` of every drone of ``problem`` over its pending targets (see :class:`TimeTable`)."""
    mission, wind = problem.mission, problem.wind
    targets = [mission.target(t) for t in problem.pending]
    n, m = len(targets), len(problem.drones)
    lead = np.zeros((m, n))
    xx, xy, xh = np.empty((m, n)), np.empty((m, n)), np.empty((m, n))
    start, land, empty, durations = np.empty((m, n)), np.empty((m, n)), np.empty(m), np.empty((m, n))
    allowed = np.zeros((m, n), bool)
    starts: list[tuple[float, float, float, float]] = []
    is_drop = np.array([t.kind is Kind.DROP for t in targets], bool)
    needs_camera = np.array([t.kind.needs_camera for t in targets], bool)
    carrots = {mission.drone(s.id).carrot > 0 for s in problem.drones}
    if len(carrots) > 1:
        raise ValueError("the drones of a problem all fly Paparazzi's navigation (a carrot) or none does")
    flown = bool(carrots and carrots.pop())
    paths = [task_path(t, wind) for t in targets]
    if flown:
        paths = [p.paparazzi or p for p in paths]
    ex = np.array([(p.approach.point if p.approach else p.entry).x for p in paths])
    ey = np.array([(p.approach.point if p.approach else p.entry).y for p in paths])
    eh = np.array([p.approach.course if p.approach else dubins_course(p.entry_course) for p in paths])
    et = np.array([p.approach.turn if p.approach else np.nan for p in paths])
    go = tuple(p.goes if flown else () for p in paths)
    for k, state in enumerate(problem.drones):
        drone = mission.drone(state.id)
        va = drone.airspeed
        durations[k] = [flown_duration(drone, wind, p) for p in paths]
        lead[k] = [_path_duration(p.approach.segments, va, wind) if p.approach else 0.0 for p in paths]
        for j, p in enumerate(paths):
            point, course = flown_exit(drone, wind, p, mission.home)
            xx[k, j], xy[k, j], xh[k, j] = point.x, point.y, dubins_course(course)
        lp = landing_path(mission, drone, wind)
        landing = flown_duration(drone, wind, lp)
        land[k] = _legs_into(drone, wind, xx[k], xy[k], xh[k], lp) + landing
        if state.airborne:
            origin, course, head = state.position, state.course, state.ready_in
            empty[k] = head + leg_into(drone, wind, origin, course, lp) + flown_task(drone, wind, origin, course, lp)
        else:
            tp = takeoff_path(mission, drone, wind)
            origin, course = flown_exit(drone, wind, tp)
            head = state.ready_in + flown_duration(drone, wind, tp)
            empty[k] = 0.0
        start[k] = 0.0
        allowed[k] = np.where(needs_camera, drone.camera, state.balls > 0)
        start_legs = (origin.x, origin.y, dubins_course(course), head)
        starts.append(start_legs)
    ends = TaskEnds(ex, ey, eh, et, lead, go, tuple(paths), xx, xy, xh, durations, start, land, empty, allowed, is_drop)
    for k, state in enumerate(problem.drones):
        ox, oy, oh, head = starts[k]
        start[k] = head + leg_times(ends, k, mission.drone(state.id), wind, ox, oy, oh) + durations[k]
    return ends


def leg_times(ends: TaskEnds, k: int, drone: Drone, wind: Wind, ox: ArrayLike, oy: ArrayLike,
              oh: ArrayLike) -> np.ndarray:
    """Drone k's legs from the origins (ox, oy, leaving on course oh, NaN: free) into every task of
    ``ends``, broadcasting (the vectorised :func:`~.paths.leg_into`). For a task flown by gos, whose
    time depends on how it is entered, the leg also holds the difference between that time
    (:func:`~.paths.flown_task`) and its duration in ``ends``: leg + duration is the whole."""
    legs, _ = dubins(drone.airspeed, wind, turn_radius(drone, wind), ox, oy, oh, ends.entry_x, ends.entry_y,
                     ends.entry_course, ends.entry_turn)
    legs = legs + ends.lead[k]
    loops = [j for j, path in enumerate(ends.paths) if path.approach is not None]
    if loops:
        legs = np.array(legs)
        ox_, oy_, oh_ = (np.broadcast_to(np.asarray(a, float), legs.shape) for a in (ox, oy, oh))
        legs[..., loops] = approach_legs(drone, wind, ox_[..., loops], oy_[..., loops], oh_[..., loops],
                                         [ends.paths[j] for j in loops])
    chained = [j for j, goes in enumerate(ends.goes) if goes]
    surveys = [j for j, path in enumerate(ends.paths) if path.survey is not None] if drone.carrot else []
    if chained or surveys:
        legs = np.array(legs)
        shape = legs.shape
        ox, oy, oh = (np.broadcast_to(np.asarray(a, float), shape) for a in (ox, oy, oh))
        for length in sorted({len(ends.goes[j]) for j in chained}):  # the chains of one length at once
            cols = [j for j in chained if len(ends.goes[j]) == length]
            goes = [(np.array([ends.goes[j][i].x for j in cols]), np.array([ends.goes[j][i].y for j in cols]))
                    for i in range(length)]
            chain = _go_chain(drone, wind, ox[..., cols], oy[..., cols], oh[..., cols], goes)
            legs[..., cols] = chain - ends.durations[k, cols]
        for j in surveys:
            path = ends.paths[j]
            for i in np.ndindex(shape[:-1]):
                at = i + (j,)
                here, course = Point(float(ox[at]), float(oy[at])), float(oh[at])
                c = None if math.isnan(course) else course
                legs[at] = (leg_into(drone, wind, here, c, path) + flown_task(drone, wind, here, c, path)
                            - ends.durations[k, j])
    return legs


def _go_chain(drone: Drone, wind: Wind, ox: np.ndarray, oy: np.ndarray, oh: np.ndarray,
              goes: Sequence[tuple[ArrayLike, ArrayLike]]) -> np.ndarray:
    """Leg + task of a task flown by gos to the waypoints ``goes`` (x, y), from the origins (the
    vectorised leg_into + flown_task, the glide's excess aside); the waypoints may be one per task
    (arrays along the origins' last axis)."""
    total, x, y, h = go_many(drone, wind, ox, oy, oh, *goes[0])
    for a, w in zip(goes, goes[1:]):
        t, x, y, h = route_many(drone, wind, x, y, h, *a, *w)
        total = total + t
    return total


def _legs_into(drone: Drone, wind: Wind, ox: np.ndarray, oy: np.ndarray, oh: np.ndarray, path: TaskPath) -> np.ndarray:
    """Leg + task into one task (the landing) from many origins, less its duration."""
    if path.goes and drone.carrot:
        return (_go_chain(drone, wind, ox, oy, oh, [(p.x, p.y) for p in path.goes]) + glide_excess(drone, wind, path)
                - flown_duration(drone, wind, path))
    legs, _ = dubins(drone.airspeed, wind, turn_radius(drone, wind), ox, oy, oh, path.entry.x, path.entry.y,
                     dubins_course(path.entry_course))
    return legs
