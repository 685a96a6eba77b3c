"""Plans (each drone's ordered targets), their cost, and an independent validator.

A plan's times come from the timing model through the :class:`TimeTable`; :func:`validate`
recomputes them leg by leg from the geometry instead (the timing model's schedule), so a solver bug
in the table or in the bookkeeping of a route cannot hide behind the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from collections.abc import Mapping, Sequence

from .mission import Kind
from .problem import Problem
from .timing import TimeTable, schedule, time_table


@dataclass(frozen=True)
class Plan:
    """Each drone's ordered targets, with the per-drone times and the makespan they lead to."""

    routes: Mapping[int, tuple[str, ...]]
    drone_times: Mapping[int, float]

    @property
    def makespan(self) -> float:
        """The time of the drone that lands last (s from the problem's moment)."""
        return max(self.drone_times.values(), default=0.0)

    @classmethod
    def of(cls, problem: Problem, routes: Mapping[int, Sequence[str]], table: TimeTable | None = None) -> Plan:
        """The plan flying ``routes`` (drone id -> target ids); drones left out get no target."""
        table = table or time_table(problem)
        index = {t: i for i, t in enumerate(table.target_ids)}
        unknown = {d for d in routes} - set(table.drone_ids)
        if unknown:
            raise ValueError(f"routes for drones not in the problem: {sorted(unknown)}")
        full: dict[int, tuple[str, ...]] = {}
        times: dict[int, float] = {}
        for k, d in enumerate(table.drone_ids):
            route = tuple(routes.get(d, ()))
            missing = [t for t in route if t not in index]
            if missing:
                raise ValueError(f"drone {d}: targets not pending in the problem: {missing}")
            full[d] = route
            times[d] = table.route_cost(k, [index[t] for t in route])
        return cls(MappingProxyType(full), MappingProxyType(times))

    @classmethod
    def from_indices(cls, table: TimeTable, routes: Sequence[Sequence[int]]) -> Plan:
        """The plan from solver output: per drone position, the target positions in order."""
        full = {d: tuple(table.target_ids[i] for i in r) for d, r in zip(table.drone_ids, routes)}
        times = {d: table.route_cost(k, list(r)) for k, (d, r) in enumerate(zip(table.drone_ids, routes))}
        return cls(MappingProxyType(full), MappingProxyType(times))

    def indices(self, table: TimeTable) -> list[list[int]]:
        index = {t: i for i, t in enumerate(table.target_ids)}
        return [[index[t] for t in self.routes.get(d, ())] for d in table.drone_ids]

    def to_json(self) -> dict:
        return {
            "makespan": self.makespan,
            "routes": {str(d): list(r) for d, r in self.routes.items()},
            "drone_times": {str(d): t for d, t in self.drone_times.items()},
        }


def route_time(problem: Problem, drone_id: int, route: Sequence[str]) -> float:
    """A drone's time for ``route``, recomputed leg by leg from the geometry (the schedule, not a TimeTable)."""
    phases = schedule(problem.mission, problem.wind, problem.mission.drone(drone_id), problem.state(drone_id), route)
    return phases[-1].end if phases else 0.0


def validate(problem: Problem, plan: Plan, tol: float = 1e-6) -> list[str]:
    """Every broken constraint of the model (mission-model.md section 2), in words; [] when valid.

    Checks: every pending target exactly once and nothing else, camera for identify and scan, balls
    for drops, endurance, and that the plan's times and makespan are what the geometry gives.
    """
    errors: list[str] = []
    mission = problem.mission
    in_problem = {d.id for d in problem.drones}
    pending = set(problem.pending)
    count: dict[str, int] = {}
    for drone_id, route in plan.routes.items():
        if drone_id not in in_problem:
            errors.append(f"drone {drone_id} is not in the patrol but has a route")
            continue
        for t in route:
            count[t] = count.get(t, 0) + 1
    for t in sorted(pending):
        if count.get(t, 0) == 0:
            errors.append(f"target {t} is not in any route")
        elif count[t] > 1:
            errors.append(f"target {t} is planned {count[t]} times")
    for t in sorted(set(count) - pending):
        errors.append(f"target {t} is planned but not pending")
    for state in problem.drones:
        route = plan.routes.get(state.id, ())
        drone = mission.drone(state.id)
        targets = [mission.target(t) for t in route if t in pending]
        no_camera = [t.id for t in targets if t.kind.needs_camera and not drone.camera]
        if no_camera:
            errors.append(f"drone {state.id} has no camera for {', '.join(no_camera)}")
        drops = sum(t.kind is Kind.DROP for t in targets)
        if drops > state.balls:
            errors.append(f"drone {state.id} has {state.balls} ball(s) left for {drops} drops")
        if len(targets) != len(route):
            continue
        time = route_time(problem, state.id, route)
        if not math.isfinite(time):
            errors.append(f"drone {state.id}: a leg of its route cannot be flown in this wind")
            continue
        if time > state.endurance + tol:
            errors.append(f"drone {state.id} needs {time:.1f} s but has {state.endurance:.1f} s of endurance")
        claimed = plan.drone_times.get(state.id)
        if claimed is None or abs(claimed - time) > tol * max(1.0, time):
            errors.append(f"drone {state.id}: plan says {claimed} s, the geometry gives {time:.6f} s")
    expected = max((route_time(problem, d.id, plan.routes.get(d.id, ())) for d in problem.drones), default=0.0)
    if not errors and abs(plan.makespan - expected) > tol * max(1.0, expected):
        errors.append(f"makespan {plan.makespan} differs from the recomputed {expected}")
    return errors
