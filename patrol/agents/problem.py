"""The planning problem at one moment of the mission: who is left, where they start, what is pending.

Before take-off every drone waits at HOME with its full battery and balls. In flight, a drone's
start is the end of its current task: a place, the time until it gets there (``ready_in``), and the
balls and endurance it will have left. Lost and landed drones are simply not in the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .mission import MAX_BALLS, MAX_ENDURANCE, Drone, Mission, MissionError, Point, Wind, wind_problems


@dataclass(frozen=True)
class DroneState:
    """A drone as the planner sees it: where and when it is free, and what it has left."""

    id: int
    position: Point
    balls: int
    endurance: float
    """Flight time left from now, s."""
    ready_in: float = 0.0
    """Seconds from now until the drone is free at ``position`` (the rest of its current task)."""
    airborne: bool = False
    course: float | None = None
    """Course (rad, counter-clockwise from east) it will be flying then; None: free to leave any way."""

    def __post_init__(self) -> None:
        problems = []
        if isinstance(self.balls, bool) or not isinstance(self.balls, int) or not 0 <= self.balls <= MAX_BALLS:
            problems.append(("balls", f"must be an integer in 0..{MAX_BALLS}, got {self.balls!r}"))
        for name in ("endurance", "ready_in"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v <= MAX_ENDURANCE:
                problems.append((name, f"must be a number of seconds in 0..{MAX_ENDURANCE:g}, got {v!r}"))
        if problems:
            raise MissionError(problems).within(f"drone {self.id}")

    @classmethod
    def at_home(cls, mission: Mission, drone: Drone) -> DroneState:
        """Before take-off: on the ground at HOME, with its full battery and balls."""
        return cls(drone.id, mission.home, balls=drone.balls, endurance=drone.endurance)


@dataclass(frozen=True)
class Problem:
    """Targets ``pending`` to share among ``drones``, in ``wind`` (the mission's unless it changed)."""

    mission: Mission
    drones: tuple[DroneState, ...]
    pending: tuple[str, ...]
    wind: Wind = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.wind is None:
            object.__setattr__(self, "wind", self.mission.wind)
        problems = []
        known_drones = {d.id for d in self.mission.drones}
        seen: set = set()
        for d in self.drones:
            if d.id not in known_drones:
                problems.append(("drones", f"drone {d.id} is not in the mission"))
            if d.id in seen:
                problems.append(("drones", f"drone {d.id} appears twice"))
            seen.add(d.id)
        flying = [self.mission.drone(d.id) for d in self.drones if d.id in known_drones]
        problems += [("wind", reason) for _, reason in wind_problems(flying, self.wind)]
        known_targets = {t.id for t in self.mission.targets}
        seen = set()
        for t in self.pending:
            if t not in known_targets:
                problems.append(("pending", f"target {t!r} is not in the mission"))
            if t in seen:
                problems.append(("pending", f"target {t!r} appears twice"))
            seen.add(t)
        if problems:
            raise MissionError(problems)

    @classmethod
    def initial(cls, mission: Mission) -> Problem:
        """Before take-off: every drone at HOME, full, every target pending."""
        drones = tuple(DroneState.at_home(mission, d) for d in mission.drones)
        return cls(mission, drones, tuple(t.id for t in mission.targets))

    def state(self, drone_id: int) -> DroneState:
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(f"drone {drone_id} is not in the problem")
