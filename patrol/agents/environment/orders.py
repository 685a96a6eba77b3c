"""Orders to ground commands: what the environment sends a Paparazzi ground station for an order
(the command half of the Paparazzi link, :mod:`.paparazzi`).

An order (``TOFF``, ``EIGHT``, ``DROP``, ``SCAN``, ``LAND``) becomes ``MOVE_WAYPOINT`` lines that
place the task's waypoints with the timing model's geometry (so the drone flies what the planner
counted), ``DL_SETTING`` lines for its settings, then one ``JUMP_TO_BLOCK``. Which block and
waypoints serve which order is data (:class:`OrderNames`), so a team's own flight plan can be used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..flightplan import FlightPlan
from collections.abc import Callable

from ..mission import EIGHT_RADIUS, SURVEY_GRID, Drone, Mission, Point, Target, Wind
from ..protocol import DL_SETTING, ENVIRONMENT, JUMP_TO_BLOCK, MOVE_WAYPOINT
from ..timing import drop_of, eight_of, landing_path, takeoff_path
from ..vocabulary import KIND_OF_ORDER, Order

STANDBY_RADIUS = 60.0
"""Radius of the Standby circle when the plan's is not a plain number, m."""


@dataclass(frozen=True)
class OrderNames:
    """The flight plan's names for each order: blocks, waypoints and settings (our plan's by default)."""

    holding: str = "Holding point"
    """On the ground, waiting for take-off (READY is seen there)."""
    takeoff: str = "Takeoff"
    standby: str = "Standby"
    identify: str = "Identify"
    drop: str = "Drop"
    scan: str = "Scan"
    land: str = "Land"
    landed: str = "Landed"
    """On the ground after landing (LANDED is seen there)."""
    home: str = "HOME"
    standby_wp: str = "STDBY"
    climb: str = "CLIMB"
    eight_center: str = "EIGHT_C"
    eight_turn: str = "EIGHT_T"
    drop_start: str = "DROP_START"
    drop_target: str = "DROP_TARGET"
    drop_end: str = "DROP_END"
    survey_sw: str = "S1"
    survey_ne: str = "S2"
    approach: str = "AF"
    touchdown: str = "TD"
    eight_radius: str = "eight_radius"
    survey_grid: str = "survey_grid"


PATROL_NAMES = OrderNames()


def commands(order: Order | str, ac_id: int | str, mission: Mission, wind: Wind, drone: Drone, flight_plan: FlightPlan,
             target: Target | None = None, *, sender: str = ENVIRONMENT,
             names: OrderNames = PATROL_NAMES) -> list[str]:
    """The ground lines carrying ``order`` (an :class:`Order` or its word) out for aircraft ``ac_id``:
    waypoint moves, settings, jump.

    ``wind`` is the wind the environment believes (the mission's, or the ground station's estimate);
    ValueError for an unknown order, a missing or mismatched target, or a name the plan lacks.
    """
    try:
        order = Order(order)
    except ValueError:
        raise ValueError(f"unknown order {order!r} (expected one of {', '.join(Order)})") from None
    kind = KIND_OF_ORDER.get(order)
    if kind is not None:
        if target is None:
            raise ValueError(f"{order} needs a target")
        if target.kind is not kind:
            raise ValueError(f"{order} is for a {kind.value} target, {target.id} is a {target.kind.value}")
    cruise = mission.ground_alt + mission.height
    frame = mission.frame
    lines: list[str] = []

    def move(name: str, p: Point, alt: float = cruise) -> None:
        lat, lon = frame.to_latlon(p.x, p.y)
        lines.append(MOVE_WAYPOINT.format(ac_id, _id(flight_plan.waypoint_id, name), lat, lon, alt, sender=sender))

    def setting(name: str, value: float) -> None:
        lines.append(DL_SETTING.format(ac_id, _id(flight_plan.setting_index, name), value, sender=sender))

    if order is Order.TOFF:
        path = takeoff_path(mission, drone, wind)
        move(names.climb, path.exit)
        course = path.exit_course if path.exit_course is not None else math.pi / 2
        r = _standby_radius(flight_plan, names)
        # The Standby circle (clockwise) is tangent to the climb's end: no detour before the first task.
        move(names.standby_wp, Point(path.exit.x + r * math.sin(course), path.exit.y - r * math.cos(course)))
        block = names.takeoff
    elif order is Order.EIGHT:
        assert target is not None  # an order of a kind: its target was checked above
        eight = eight_of(target, wind)
        move(names.eight_center, eight.center)
        move(names.eight_turn, eight.turn_around)
        setting(names.eight_radius, target.radius or EIGHT_RADIUS)
        block = names.identify
    elif order is Order.DROP:
        assert target is not None  # an order of a kind: its target was checked above
        drop = drop_of(target, wind)
        move(names.drop_start, drop.start)
        move(names.drop_target, drop.target)
        move(names.drop_end, drop.end)
        block = names.drop
    elif order is Order.SCAN:
        # an order of a kind: its target was checked above; a scan has both corners (Target checks)
        assert target is not None and target.sw is not None and target.ne is not None
        move(names.survey_sw, target.sw)
        move(names.survey_ne, target.ne)
        setting(names.survey_grid, target.grid or SURVEY_GRID)
        block = names.scan
    else:
        move(names.approach, landing_path(mission, drone, wind).entry)
        move(names.touchdown, mission.home, mission.ground_alt)
        block = names.land
    lines.append(JUMP_TO_BLOCK.format(ac_id, _id(flight_plan.block_id, block), sender=sender))
    return lines


def _id(lookup: Callable[[str], int], name: str) -> int:
    try:
        return lookup(name)
    except KeyError as e:
        raise ValueError(str(e.args[0])) from None


def _standby_radius(flight_plan: FlightPlan, names: OrderNames) -> float:
    try:
        circle = next(s for s in flight_plan.block(names.standby).stages if s.kind == "circle")
        return abs(float(circle.attrs["radius"]))
    except (KeyError, StopIteration, ValueError):
        return STANDBY_RADIUS
