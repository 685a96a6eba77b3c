"""A drone's times along its route: to the end of one task from here, and the whole schedule."""

from __future__ import annotations

from ..mission import Drone, Point, Wind
from .legs import leg_duration
from .paths import TaskPath


def finish_time(drone: Drone, wind: Wind, here: Point, course: float | None, path: TaskPath) -> float:
    """Time to finish a task (or the landing) from here: the leg to its entry, then the task itself."""
    return leg_duration(drone, wind, here, course, path.entry, path.entry_course) + path.duration(drone.airspeed, wind)
