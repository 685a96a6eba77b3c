"""A solved plan as mission files a MAVLink ground station loads (docs/mavlink.md, "Plan files").

``patrol export PLAN``: PLAN is the output of ``patrol solve --json`` for the mission given with
``--mission``. Each drone with a target gets its whole patrol as one mission: take-off, each of its
targets in the plan's order, landing, each order as the environment's MAVLink adapter would upload
it (:func:`~patrol.agents.environment.mavlink.mission_items`, in the mission's wind). Two formats:

- ``plan``: QGroundControl's JSON ``.plan`` (fileType Plan, version 1; ArduPilot, fixed wing), home
  as ``plannedHomePosition`` (QGroundControl adds it as item 0 when it uploads to ArduPilot);
- ``waypoints``: the ``QGC WPL 110`` text of Mission Planner and MAVProxy (pymavlink's ``mavwp``),
  home as item 0.

One mission flown end to end has no next order to wait for, so the items that only wait for it are
left out: the standby loiter (``NAV_LOITER_UNLIM``) and the ``DO_JUMP`` that repeats a figure or a
survey for ever; each task is flown once, as the timing model times it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .agents.environment.mavlink import mission_items
from .agents.environment.tracker import Command
from .agents.mavmission import Item, mavlink
from .agents.mission import Mission
from .agents.plan import Plan, validate
from .agents.problem import Problem
from .agents.vocabulary import ORDER_OF_KIND, Order

FORMATS = {"plan": ".plan", "waypoints": ".waypoints"}
"""Each format's file name suffix."""
WAITING = frozenset({mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_DO_JUMP})
"""Commands that hold a drone until its next order: left out of a whole mission."""
PLAIN_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL}
"""The files' frames: lat/lon in degrees, not degE7 (MAV_FRAME_GLOBAL and MAV_FRAME_MISSION stay)."""
ARDUPILOT, FIXED_WING = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_FIXED_WING
ALTITUDE_RELATIVE = 1
"""QGroundControl's AltitudeMode: above home."""


@dataclass(frozen=True)
class DroneMission:
    """One drone's whole patrol as mission items, seq 0 home."""

    drone: int
    items: list[Item]
    airspeed: float


def read_plan(path: Path, mission: Mission) -> Plan:
    """The plan of a ``patrol solve --json`` file, checked against ``mission``; ValueError if it is not one."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{path} is not JSON: expected the output of patrol solve --json "
                         "(solve a mission file first)") from None
    routes = data.get("routes") if isinstance(data, dict) else None
    if not isinstance(routes, dict) or not all(isinstance(r, list) for r in routes.values()):
        raise ValueError(f"{path}: no routes: expected the output of patrol solve --json")
    if not routes and data.get("makespan") is None:
        raise ValueError(f"{path}: the solve found no plan")
    try:
        parsed = {int(d): [str(t) for t in r] for d, r in routes.items()}
    except ValueError:
        raise ValueError(f"{path}: drone ids must be numbers, got {sorted(routes)}") from None
    problem = Problem.initial(mission)
    plan = Plan.of(problem, parsed)  # ValueError for drones or targets the mission has not
    errors = validate(problem, plan)
    if errors:
        raise ValueError(f"{path} is not a plan of this mission: " + "; ".join(errors))
    return plan


def drone_missions(plan: Plan, mission: Mission) -> list[DroneMission]:
    """Each drone's take-off, tasks and landing as one mission; drones with no target stay on the ground."""
    out = []
    for drone_id, route in plan.routes.items():
        if not route:
            continue
        drone = mission.drone(drone_id)
        commands = [Command(drone_id, Order.TOFF, mission.wind)]
        commands += [Command(drone_id, ORDER_OF_KIND[mission.target(t).kind], mission.wind, mission.target(t))
                     for t in route]
        commands.append(Command(drone_id, Order.LAND, mission.wind))
        items: list[Item] = []
        for command in commands:
            planned = mission_items(command, mission, drone, None)
            if not items:
                items.append(planned.items[0])  # home
            items += [i for i in planned.items[1:] if i.command not in WAITING]
        out.append(DroneMission(drone_id, [_renumbered(i, seq) for seq, i in enumerate(items)], drone.airspeed))
    return out


def _renumbered(item: Item, seq: int) -> Item:
    return Item(seq, item.frame, item.command, int(seq == 0), item.autocontinue, item.param1, item.param2,
                item.param3, item.param4, item.x, item.y, item.z)


def _params(item: Item) -> list[float]:
    return [float(item.param1), float(item.param2), float(item.param3), float(item.param4)]


def _located(item: Item) -> bool:
    return item.frame != mavlink.MAV_FRAME_MISSION


def qgc_plan(m: DroneMission) -> dict[str, Any]:
    """QGroundControl's ``.plan`` document of one drone's mission (its items after home)."""
    home = m.items[0]
    items = []
    for item in m.items[1:]:
        located = _located(item)
        lat, lon = (item.x / 1e7, item.y / 1e7) if located else (0.0, 0.0)
        entry: dict[str, Any] = {"type": "SimpleItem", "autoContinue": bool(item.autocontinue),
                                 "command": item.command, "doJumpId": item.seq,
                                 "frame": PLAIN_FRAMES.get(item.frame, item.frame),
                                 "params": [*_params(item), lat, lon, float(item.z)]}
        if located:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": item.z, "AltitudeMode": ALTITUDE_RELATIVE})
        items.append(entry)
    return {
        "fileType": "Plan", "version": 1, "groundStation": "patrol",
        "mission": {"version": 2, "firmwareType": ARDUPILOT, "vehicleType": FIXED_WING,
                    "cruiseSpeed": m.airspeed, "hoverSpeed": 0, "globalPlanAltitudeMode": ALTITUDE_RELATIVE,
                    "items": items, "plannedHomePosition": [home.x / 1e7, home.y / 1e7, home.z]},
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def waypoints(m: DroneMission) -> str:
    """The ``QGC WPL 110`` text of one drone's mission, home first (tab-separated, one item a line)."""
    lines = ["QGC WPL 110"]
    for i in m.items:
        fields = [i.seq, i.current, PLAIN_FRAMES.get(i.frame, i.frame), i.command, *_params(i),
                  f"{i.x / 1e7:.7f}", f"{i.y / 1e7:.7f}", float(i.z), i.autocontinue]
        lines.append("\t".join(str(f) for f in fields))
    return "\n".join(lines) + "\n"


def export(plan: Plan, mission: Mission, form: str, folder: Path) -> list[Path]:
    """Write one file per drone with a target (``drone<id>.plan`` or ``.waypoints``) into ``folder``."""
    if form not in FORMATS:
        raise ValueError(f"unknown format {form!r}: expected one of {', '.join(FORMATS)}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot make {folder}: {e.strerror or e}") from None
    written = []
    for m in drone_missions(plan, mission):
        path = folder / f"drone{m.drone}{FORMATS[form]}"
        text = json.dumps(qgc_plan(m), indent=2) + "\n" if form == "plan" else waypoints(m)
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as e:
            raise ValueError(f"cannot write {path}: {e.strerror or e}") from None
        written.append(path)
    return written
