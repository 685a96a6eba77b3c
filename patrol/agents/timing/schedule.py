"""A drone's times along its route: to the end of one task from here, and the whole schedule.

The schedule is the one walk of a route through the timing model's geometry: the planner's
validator, the fidelity bench and the report's map all read it. It is not the
:class:`~.table.TimeTable` (the solvers' arrays), so the validator checks the table against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol
from collections.abc import Sequence

from ..mission import Drone, Mission, Point, Target, Wind
from .paths import (Segment, TaskPath, flown_duration, flown_exit, flown_task, landing_path, leg_into, leg_path_into,
                    takeoff_path, task_path)


def finish_time(drone: Drone, wind: Wind, here: Point, course: float | None, path: TaskPath) -> float:
    """Time to finish a task (or the landing) from here: the leg into it, then the task itself
    (the sum of a schedule's leg and task phases)."""
    return leg_into(drone, wind, here, course, path) + flown_task(drone, wind, here, course, path)


class PhaseKind(StrEnum):
    """What a drone flies in one phase of its schedule."""

    TAKEOFF = "takeoff"
    LEG = "leg"
    """From the end of one task (or the take-off) to the entry of the next (or of the landing)."""
    TASK = "task"
    LANDING = "landing"


@dataclass(frozen=True)
class PlannedPhase:
    """One phase of a drone's schedule: what, for which target, from when and for how long (s)."""

    kind: PhaseKind
    target: Target | None
    """The target of the task, or of the leg flown to it; None for the take-off and the landing and its leg."""
    start: float
    """Seconds from the moment of the drone's start (its ``ready_in`` included)."""
    duration: float
    segments: tuple[Segment, ...] | None = None
    """The ground path flown, when the schedule was asked for it (empty for an explicit duration)."""

    @property
    def end(self) -> float:
        return self.start + self.duration


class Start(Protocol):
    """Where and when a drone is free (a :class:`~patrol.agents.problem.DroneState` is one)."""

    @property
    def position(self) -> Point: ...

    @property
    def course(self) -> float | None: ...

    @property
    def ready_in(self) -> float: ...

    @property
    def airborne(self) -> bool: ...


def schedule(mission: Mission, wind: Wind, drone: Drone, start: Start, route: Sequence[str], *,
             segments: bool = False) -> tuple[PlannedPhase, ...]:
    """The phases of ``drone`` flying the target ids ``route`` in order from ``start``, back to back:
    the take-off if it is on the ground, a leg and a task per target, the leg to the landing and the
    landing. A drone on the ground with no target stays there: no phase. ``segments``: build each
    phase's ground path too."""
    if not route and not start.airborne:
        return ()
    phases: list[PlannedPhase] = []
    t = start.ready_in
    here, course = start.position, start.course

    def add(kind: PhaseKind, target: Target | None, duration: float, path: tuple[Segment, ...] | None) -> None:
        nonlocal t
        phases.append(PlannedPhase(kind, target, t, duration, path if segments else None))
        t += duration

    if not start.airborne:
        takeoff = takeoff_path(mission, drone, wind)
        add(PhaseKind.TAKEOFF, None, flown_duration(drone, wind, takeoff), takeoff.segments)
        here, course = flown_exit(drone, wind, takeoff)
    stops: list[tuple[PhaseKind, Target | None, TaskPath]] = [
        (PhaseKind.TASK, target, task_path(target, wind)) for target in map(mission.target, route)]
    stops.append((PhaseKind.LANDING, None, landing_path(mission, drone, wind)))
    for kind, target, path in stops:
        leg = leg_path_into(drone, wind, here, course, path) if segments else None
        add(PhaseKind.LEG, target, leg_into(drone, wind, here, course, path), leg)
        add(kind, target, flown_task(drone, wind, here, course, path), path.segments)
        here, course = flown_exit(drone, wind, path, mission.home)
    return tuple(phases)
