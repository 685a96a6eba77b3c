"""Messages on the bus, one definition each, from which formatting, parsing and subscriptions follow.

Paparazzi's ground messages (as its ``server`` publishes and accepts them, paparazzi-protocol.md
section 2-3) and our own inter-agent messages (docs/messages.md) share one text convention:
``<sender> <NAME> <field> <field> ...``, fields in their defined order, split on runs of blanks,
numbers as the OCaml server prints them. A line that does not fit its definition raises
:class:`BadMessage`: agents log it and go on.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Iterable

TOKEN = re.compile(r"^[^\s]+$")


class BadMessage(ValueError):
    """A line that does not fit its message definition."""


@dataclass(frozen=True)
class Field:
    name: str
    type: type = float
    format: str = "%f"
    """How OCaml agents print it (the message definition's ``format``, else ``%f`` / ``%d``)."""
    unit: str = ""

    def encode(self, value: Any) -> str:
        if self.type is float:
            v = float(value)
            if not math.isfinite(v):
                raise BadMessage(f"{self.name}: {value!r} is not a finite number")
            return self.format % v
        if self.type is int:
            if isinstance(value, bool) or int(value) != value:
                raise BadMessage(f"{self.name}: {value!r} is not an integer")
            return str(int(value))
        text = str(value)
        if not TOKEN.match(text):
            raise BadMessage(f"{self.name}: {text!r} must be one word (no blanks)")
        return text

    def decode(self, text: str) -> Any:
        if self.type is float:
            try:
                v = float(text)
            except ValueError:
                raise BadMessage(f"{self.name}: {text!r} is not a number") from None
            if not math.isfinite(v):
                raise BadMessage(f"{self.name}: {text!r} is not a finite number")
            return v
        if self.type is int:
            try:
                return int(text)
            except ValueError:
                try:
                    v = float(text)  # OCaml prints some integers as floats ("12.")
                except ValueError:
                    raise BadMessage(f"{self.name}: {text!r} is not an integer") from None
                if not v.is_integer():
                    raise BadMessage(f"{self.name}: {text!r} is not an integer") from None
                return int(v)
        return text


def F(name: str, fmt: str = "%f", unit: str = "") -> Field:
    return Field(name, float, fmt, unit)


def I(name: str, unit: str = "") -> Field:
    return Field(name, int, "%d", unit)


def S(name: str) -> Field:
    return Field(name, str, "%s")


class Message(dict):
    """A parsed message: its fields by name (also as attributes), plus ``sender`` and ``name``."""

    def __init__(self, definition: "Definition", sender: str, values: dict):
        super().__init__(values)
        self.definition, self.sender, self.name = definition, sender, definition.name

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError:
            raise AttributeError(key) from None


@dataclass(frozen=True)
class Definition:
    """A message: its name, its fields in bus order, and who sends it (None: anyone)."""

    name: str
    fields: tuple[Field, ...]
    sender: str | None = None
    doc: str = ""

    def format(self, *values: Any, sender: str | None = None, **named: Any) -> str:
        """The bus line, e.g. ``FLIGHT_PARAM.format(1, 0.0, ..., sender="ground")``."""
        sender = sender or self.sender
        if not sender:
            raise ValueError(f"{self.name}: a sender is needed")
        if values and named:
            raise ValueError("give the fields either in order or by name")
        if named:
            missing = [f.name for f in self.fields if f.name not in named]
            extra = set(named) - {f.name for f in self.fields}
            if missing or extra:
                raise ValueError(f"{self.name}: missing {missing}, unknown {sorted(extra)}")
            values = tuple(named[f.name] for f in self.fields)
        if len(values) != len(self.fields):
            raise ValueError(f"{self.name} has {len(self.fields)} fields, got {len(values)} values")
        return " ".join([sender, self.name, *(f.encode(v) for f, v in zip(self.fields, values))])

    def parse(self, line: str) -> Message:
        """The message of a bus line ``<sender> NAME fields...``; :class:`BadMessage` if it does not fit."""
        parts = line.split()
        if len(parts) < 2 or parts[1] != self.name:
            raise BadMessage(f"not a {self.name} message: {line[:80]!r}")
        if self.sender is not None and parts[0] != self.sender:
            raise BadMessage(f"{self.name} from {parts[0]!r}, expected {self.sender!r}")
        return self.parse_fields(parts[0], parts[2:])

    def parse_fields(self, sender: str, texts: list[str]) -> Message:
        if len(texts) != len(self.fields):
            raise BadMessage(f"{self.name} needs {len(self.fields)} fields "
                             f"({' '.join(f.name for f in self.fields)}), got {len(texts)}")
        return Message(self, sender, {f.name: f.decode(t) for f, t in zip(self.fields, texts)})

    def pattern(self, sender: str | None = None) -> str:
        """The anchored Ivy subscription for this message (from ``sender``, else the defined one or any)."""
        who = re.escape(sender or self.sender) if (sender or self.sender) else r"\S+"
        return rf"^{who} +{self.name}( .*|$)"


# ------------------------------------------------------------------------------------------------
# Paparazzi ground messages (server -> agents, sender "ground"), in msgs.xml field order.

GROUND = "ground"
NEW_AIRCRAFT = Definition("NEW_AIRCRAFT", (S("ac_id"),), GROUND)
AIRCRAFT_DIE = Definition("AIRCRAFT_DIE", (S("ac_id"),))
FLIGHT_PARAM = Definition("FLIGHT_PARAM", (
    S("ac_id"), F("roll", unit="deg"), F("pitch", unit="deg"), F("heading", unit="deg"),
    F("lat", "%.7f", "deg"), F("long", "%.7f", "deg"), F("speed", unit="m/s"), F("course", "%.1f", "deg"),
    F("alt", unit="m"), F("climb", unit="m/s"), F("agl", unit="m"), F("unix_time", unit="s"),
    I("itow", "ms"), F("airspeed", unit="m/s")), GROUND)
NAV_STATUS = Definition("NAV_STATUS", (
    S("ac_id"), I("cur_block"), I("cur_stage"), F("block_time", "%.0f", "s"), F("stage_time", "%.0f", "s"),
    F("target_lat", "%.7f", "deg"), F("target_long", "%.7f", "deg"), F("target_climb", unit="m/s"),
    F("target_alt", unit="m"), F("target_course", unit="deg"), F("dist_to_wp", unit="m")), GROUND)
AP_STATUS = Definition("AP_STATUS", (
    S("ac_id"), S("ap_mode"), S("lat_mode"), S("horiz_mode"), S("gaz_mode"), S("gps_mode"), S("kill_mode"),
    I("flight_time", "s"), S("state_filter_mode")), GROUND)
ENGINE_STATUS = Definition("ENGINE_STATUS", (
    S("ac_id"), F("throttle", "%.1f", "%"), F("throttle_accu", "%.1f", "%"), F("rpm", "%.1f"), F("temp"),
    F("bat", "%.2f", "V"), F("amp", "%.1f", "A"), F("charge", "%.2f", "Ah")), GROUND)
WAYPOINT_MOVED = Definition("WAYPOINT_MOVED", (
    S("ac_id"), I("wp_id"), F("lat", "%.7f", "deg"), F("long", "%.7f", "deg"), F("alt", unit="m"),
    F("ground_alt", unit="m")), GROUND)
WIND = Definition("WIND", (
    S("ac_id"), F("dir", unit="deg, wind comes from, clockwise from north"), F("wspeed", unit="m/s"),
    F("mean_aspeed", unit="m/s"), F("stddev", unit="m/s")), GROUND)
TELEMETRY_STATUS = Definition("TELEMETRY_STATUS", (
    S("ac_id"), S("link_id"), F("time_since_last_msg", unit="s"), I("rx_bytes"), I("rx_msgs"),
    F("rx_bytes_rate", "%.1f"), I("tx_msgs"), I("uplink_lost_time"), I("uplink_msgs"), I("downlink_msgs"),
    I("downlink_rate"), F("ping_time", "%.2f")), GROUND)
# Ground -> server commands, accepted from any sender.
JUMP_TO_BLOCK = Definition("JUMP_TO_BLOCK", (S("ac_id"), I("block_id")))
MOVE_WAYPOINT = Definition("MOVE_WAYPOINT", (
    S("ac_id"), I("wp_id"), F("lat", "%.7f", "deg"), F("long", "%.7f", "deg"), F("alt", unit="m")))
DL_SETTING = Definition("DL_SETTING", (S("ac_id"), I("index"), F("value")))
# Request / answer pairs: "<asker> <pid>_<n> NAME_REQ fields" -> "<pid>_<n> <answerer> NAME fields".
AIRCRAFTS_REQ = Definition("AIRCRAFTS_REQ", ())
AIRCRAFTS = Definition("AIRCRAFTS", (S("ac_list"),))
CONFIG_REQ = Definition("CONFIG_REQ", (S("ac_id"),))
CONFIG = Definition("CONFIG", (
    S("ac_id"), S("flight_plan"), S("airframe"), S("radio"), S("settings"), S("default_gui_color"), S("ac_name")))


def format_request(asker: str, request_id: str, definition: Definition, *values: Any) -> str:
    """``<asker> <pid>_<n> NAME_REQ fields``."""
    return f"{asker} {request_id} " + definition.format(*values, sender="x").split(" ", 1)[1]


def parse_request(line: str, definition: Definition) -> tuple[str, str, Message]:
    """(asker, request id, message) of a request line."""
    parts = line.split()
    if len(parts) < 3 or parts[2] != definition.name:
        raise BadMessage(f"not a {definition.name} request: {line[:80]!r}")
    return parts[0], parts[1], definition.parse_fields(parts[0], parts[3:])


def format_answer(request_id: str, answerer: str, definition: Definition, *values: Any) -> str:
    """``<pid>_<n> <answerer> NAME fields``."""
    return f"{request_id} {answerer} " + definition.format(*values, sender="x").split(" ", 1)[1]


def parse_answer(line: str, definition: Definition) -> tuple[str, Message]:
    """(request id, message) of an answer line; the message's sender is the answerer."""
    parts = line.split()
    if len(parts) < 3 or parts[2] != definition.name:
        raise BadMessage(f"not a {definition.name} answer: {line[:80]!r}")
    return parts[0], definition.parse_fields(parts[1], parts[3:])


def request_pattern(definition: Definition) -> str:
    """Subscription of an answerer: ``^<asker> <id> NAME_REQ...`` (Paparazzi's message_answerer)."""
    return rf"^\S+ +\S+ +{definition.name}( .*|$)"


def answer_pattern(request_id: str, definition: Definition) -> str:
    return rf"^{re.escape(request_id)} +\S+ +{definition.name}( .*|$)"


# ------------------------------------------------------------------------------------------------
# Our own messages (documented in docs/messages.md). Sender tokens name the agent that sends them.

ENVIRONMENT = "patrol_env"
REACTIVE = "patrol_reactive"
DELIBERATIVE = "patrol_deliberative"
PAYLOAD = "patrol_payload"
"""The sender of task outcomes: a vision / payload agent in the field, the simulator here."""

EVENTS = ("READY", "FLYING", "SUCCESS", "FAIL", "LOST_AC", "LANDED")
ORDERS = ("TOFF", "EIGHT", "DROP", "SCAN", "LAND")

TASK_RESULT = Definition("PATROL_TASK_RESULT", (
    S("ac_id"), S("target"), S("kind"), S("result"), F("time", "%.3f", "s")), PAYLOAD,
    "end of an identify, drop or scan: result SUCCESS or FAIL; target is the target id")
EVENT = Definition("PATROL_EVENT", (
    I("seq"), I("ac_id"), S("event"), S("target"), F("time", "%.3f", "s")), ENVIRONMENT,
    "what happened to a drone: READY FLYING SUCCESS FAIL LOST_AC LANDED; target or -")
ORDER = Definition("PATROL_ORDER", (
    I("seq"), I("ac_id"), S("order"), S("target"), F("lat1", "%.7f"), F("lon1", "%.7f"), F("lat2", "%.7f"),
    F("lon2", "%.7f"), F("param", "%.1f"), F("time", "%.3f", "s")), REACTIVE,
    "TOFF, EIGHT(lat1/lon1, param = eight radius), DROP(lat1/lon1), SCAN(sw = 1, ne = 2, param = grid), LAND")
STATE = Definition("PATROL_STATE", (
    I("ac_id"), S("status"), F("lat", "%.7f"), F("lon", "%.7f"), F("alt", "%.1f"), F("course", "%.1f"),
    F("speed", "%.2f"), S("task"), S("target"), F("task_end", "%.3f", "s"), I("balls"),
    F("endurance", "%.1f", "s"), F("time", "%.3f", "s")), ENVIRONMENT,
    "a drone as the environment sees it; task_end is the expected end of its current task")
PLAN_REQUEST = Definition("PATROL_PLAN_REQ", (
    I("version"), F("deadline", "%.3f", "s"), F("time", "%.3f", "s"), F("wind_east", "%.3f"),
    F("wind_north", "%.3f"), S("pending"), S("drones")), REACTIVE,
    "plan the pending targets (csv or -) for the drones (id:x:y:ready_in:balls:endurance:airborne;...)")
PLAN = Definition("PATROL_PLAN", (
    I("version"), F("makespan", "%.3f", "s"), F("lower_bound", "%.3f", "s"), I("optimal"), S("routes")),
    DELIBERATIVE, "a plan for the state of that version: routes id:T1,T2;id:;...")
PLAN_STOP = Definition("PATROL_PLAN_STOP", (I("version"),), REACTIVE, "stop deliberating on that version")
WIND_CHANGE = Definition("PATROL_WIND", (F("east", "%.3f", "m/s"), F("north", "%.3f", "m/s"), F("time", "%.3f", "s")),
                         ENVIRONMENT, "the wind (moving to east / north) changed")

OURS = (TASK_RESULT, EVENT, ORDER, STATE, PLAN_REQUEST, PLAN, PLAN_STOP, WIND_CHANGE)


def encode_list(items: Iterable[str]) -> str:
    items = list(items)
    return ",".join(items) if items else "-"


def decode_list(text: str) -> list[str]:
    return [] if text == "-" else [t for t in text.split(",") if t]


def encode_routes(routes: dict[int, Iterable[str]]) -> str:
    return ";".join(f"{d}:{','.join(r)}" for d, r in routes.items()) or "-"


def decode_routes(text: str) -> dict[int, tuple[str, ...]]:
    if text == "-":
        return {}
    out = {}
    for part in text.split(";"):
        if not part:
            continue
        d, sep, targets = part.partition(":")
        if not sep:
            raise BadMessage(f"route {part!r} is not id:targets")
        try:
            out[int(d)] = tuple(t for t in targets.split(",") if t)
        except ValueError:
            raise BadMessage(f"route {part!r}: {d!r} is not a drone id") from None
    return out


def encode_drones(drones) -> str:
    """Planning states (``DroneState``) as ``id:x:y:course:ready_in:balls:endurance:airborne;...``."""
    parts = []
    for d in drones:
        course = "-" if d.course is None else f"{d.course:.5f}"
        parts.append(f"{d.id}:{d.position.x:.2f}:{d.position.y:.2f}:{course}:{d.ready_in:.3f}:{d.balls}:"
                     f"{d.endurance:.2f}:{int(d.airborne)}")
    return ";".join(parts) or "-"


def decode_drones(text: str) -> list[dict]:
    """The fields of :func:`encode_drones`, checked (BadMessage on anything malformed)."""
    if text == "-":
        return []
    out = []
    for part in text.split(";"):
        fields = part.split(":")
        if len(fields) != 8:
            raise BadMessage(f"drone state {part!r} needs 8 fields id:x:y:course:ready_in:balls:endurance:airborne")
        try:
            values = dict(id=int(fields[0]), x=float(fields[1]), y=float(fields[2]),
                          course=None if fields[3] == "-" else float(fields[3]), ready_in=float(fields[4]),
                          balls=int(fields[5]), endurance=float(fields[6]), airborne=fields[7] == "1")
        except ValueError:
            raise BadMessage(f"drone state {part!r}: not numbers where numbers belong") from None
        if not all(math.isfinite(v) for v in (values["x"], values["y"], values["ready_in"], values["endurance"])):
            raise BadMessage(f"drone state {part!r}: not finite")
        out.append(values)
    return out
