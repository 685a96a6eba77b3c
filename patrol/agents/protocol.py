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
from enum import Enum, StrEnum
from typing import TYPE_CHECKING, Any
from collections.abc import Iterable, Mapping

from .mission import MAX_FAIL, MAX_LOSS_RATE, Kind, Point, Target
from .vocabulary import Event, Order, Phase, Verdict

if TYPE_CHECKING:
    from .geo import LocalFrame
    from .problem import DroneState

TOKEN = re.compile(r"^[^\s]+$")
NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
"""A number as a C or OCaml program prints one: ASCII digits only (Python's own ``int`` and ``float``
also read other scripts' digits, underscores and blanks, which no Paparazzi agent sends)."""
INTEGER = re.compile(r"[+-]?[0-9]+")


class BadMessage(ValueError):
    """A line that does not fit its message definition."""


def number(text: str) -> float:
    """``text`` as a float, ValueError unless it is a number as a C or OCaml program prints one."""
    if NUMBER.fullmatch(text) is None:
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def integer(text: str) -> int:
    """``text`` as an int, ValueError unless it is ASCII digits with an optional sign."""
    if INTEGER.fullmatch(text) is None:
        raise ValueError(f"not an integer: {text!r}")
    return int(text)


class Field:
    """A field of a message: its name, its unit (as pprzlink or docs/messages.md give it), and how its
    value is printed on the bus and read back (:class:`BadMessage` for text that is not such a value)."""

    name: str
    unit: str

    def encode(self, value: Any) -> str:
        raise NotImplementedError

    def decode(self, text: str) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class Real(Field):
    """A finite number, printed with ``format`` (how OCaml agents print it: the message definition's
    ``format``, else ``%f``)."""

    name: str
    format: str = "%f"
    unit: str = ""

    def encode(self, value: Any) -> str:
        v = float(value)
        if not math.isfinite(v):
            raise BadMessage(f"{self.name}: {value!r} is not a finite number")
        return self.format % v

    def decode(self, text: str) -> float:
        try:
            v = number(text)
        except ValueError:
            raise BadMessage(f"{self.name}: {text!r} is not a number") from None
        if not math.isfinite(v):
            raise BadMessage(f"{self.name}: {text!r} is not a finite number")
        return v


@dataclass(frozen=True)
class Integer(Field):
    """An integer, printed ``%d``; read back also from OCaml's integral floats (``12.``)."""

    name: str
    unit: str = ""

    def encode(self, value: Any) -> str:
        if isinstance(value, bool) or int(value) != value:
            raise BadMessage(f"{self.name}: {value!r} is not an integer")
        return str(int(value))

    def decode(self, text: str) -> int:
        try:
            return integer(text)
        except ValueError:
            try:
                v = number(text)  # OCaml prints some integers as floats ("12.")
            except ValueError:
                raise BadMessage(f"{self.name}: {text!r} is not an integer") from None
            if not v.is_integer():
                raise BadMessage(f"{self.name}: {text!r} is not an integer") from None
            return int(v)


@dataclass(frozen=True)
class Word(Field):
    """Any one word (no blanks)."""

    name: str
    unit: str = ""

    def encode(self, value: Any) -> str:
        text = str(value)
        if not TOKEN.match(text):
            raise BadMessage(f"{self.name}: {text!r} must be one word (no blanks)")
        return text

    def decode(self, text: str) -> str:
        return text


@dataclass(frozen=True)
class Choice(Field):
    """One of the words of an enum (the mission's vocabulary); read back as the enum's member."""

    name: str
    choices: type[Enum]
    unit: str = ""

    def encode(self, value: Any) -> str:
        return self.decode(value.value if isinstance(value, self.choices) else str(value)).value

    def decode(self, text: str) -> Enum:
        try:
            return self.choices(text)
        except ValueError:
            words = " ".join(m.value for m in self.choices)
            raise BadMessage(f"{self.name}: {text!r} is not one of {words}") from None


@dataclass(frozen=True)
class Text(Field):
    """Words for a person to read (a reason), blanks and all: only as a message's last field, which
    takes the rest of the line (runs of blanks read back as one)."""

    name: str
    unit: str = ""

    def encode(self, value: Any) -> str:
        text = " ".join(str(value).split())
        if not text:
            raise BadMessage(f"{self.name}: empty text (write '-' for none)")
        return text

    def decode(self, text: str) -> str:
        return text


class Message(dict):
    """A parsed message: its fields by name (also as attributes), plus ``sender`` and ``name``."""

    def __init__(self, definition: Definition, sender: str, values: dict):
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
    """What it means, in the words of docs/messages.md (a test holds the two together)."""
    defaults: tuple[str, ...] = ()
    """The wire text of the last fields when a line leaves them out: a field added to a message
    later, so that older senders and journals still read."""

    def format(self, *values: Any, sender: str | None = None, **named: Any) -> str:
        """The bus line, e.g. ``FLIGHT_PARAM.format(1, 0.0, ..., sender="ground")``."""
        sender = sender or self.sender
        if not sender:
            raise ValueError(f"{self.name}: a sender is needed")
        if values and named:
            raise ValueError("give the fields either in order or by name")
        if named:
            named = {**self._defaulted(), **named}
            missing = [f.name for f in self.fields if f.name not in named]
            extra = set(named) - {f.name for f in self.fields}
            if missing or extra:
                raise ValueError(f"{self.name}: missing {missing}, unknown {sorted(extra)}")
            values = tuple(named[f.name] for f in self.fields)
        short = len(self.fields) - len(values)
        if 0 < short <= len(self.defaults):
            values = (*values, *self.defaults[len(self.defaults) - short:])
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

    def _defaulted(self) -> dict[str, str]:
        return {f.name: d for f, d in zip(self.fields[len(self.fields) - len(self.defaults):], self.defaults)}

    def parse_fields(self, sender: str, texts: list[str]) -> Message:
        if self.fields and isinstance(self.fields[-1], Text) and len(texts) > len(self.fields):
            texts = [*texts[:len(self.fields) - 1], " ".join(texts[len(self.fields) - 1:])]
        short = len(self.fields) - len(texts)
        if 0 < short <= len(self.defaults):
            texts = [*texts, *self.defaults[len(self.defaults) - short:]]
        if len(texts) != len(self.fields):
            raise BadMessage(f"{self.name} needs {len(self.fields)} fields "
                             f"({' '.join(f.name for f in self.fields)}), got {len(texts)}")
        return Message(self, sender, {f.name: f.decode(t) for f, t in zip(self.fields, texts)})

    def pattern(self, sender: str | None = None) -> str:
        """The anchored Ivy subscription for this message (from ``sender``, else the defined one or any)."""
        who = sender or self.sender
        who = re.escape(who) if who else r"\S+"
        return rf"^{who} +{self.name}( .*|$)"


# ------------------------------------------------------------------------------------------------
# Paparazzi ground messages (server -> agents, sender "ground"), in msgs.xml field order.

GROUND = "ground"
GROUND_STATION = "Paparazzi server"
"""The Ivy name of Paparazzi's server (and of the simulator standing in for it)."""
NEW_AIRCRAFT = Definition("NEW_AIRCRAFT", (Word("ac_id"),), GROUND)
AIRCRAFT_DIE = Definition("AIRCRAFT_DIE", (Word("ac_id"),))
FLIGHT_PARAM = Definition("FLIGHT_PARAM", (
    Word("ac_id"), Real("roll", unit="deg"), Real("pitch", unit="deg"), Real("heading", unit="deg"),
    Real("lat", "%.7f", "deg"), Real("long", "%.7f", "deg"), Real("speed", unit="m/s"),
    Real("course", "%.1f", "deg"), Real("alt", unit="m"), Real("climb", unit="m/s"), Real("agl", unit="m"),
    Real("unix_time", unit="s (Unix time)"), Integer("itow", "ms"), Real("airspeed", unit="m/s")), GROUND)
NAV_STATUS = Definition("NAV_STATUS", (
    Word("ac_id"), Integer("cur_block"), Integer("cur_stage"), Real("block_time", "%.0f", "s"),
    Real("stage_time", "%.0f", "s"), Real("target_lat", "%.7f", "deg"), Real("target_long", "%.7f", "deg"),
    Real("target_climb", unit="m/s"), Real("target_alt", unit="m"), Real("target_course", unit="deg"),
    Real("dist_to_wp", unit="m")), GROUND)
AP_STATUS = Definition("AP_STATUS", (
    Word("ac_id"), Word("ap_mode"), Word("lat_mode"), Word("horiz_mode"), Word("gaz_mode"), Word("gps_mode"),
    Word("kill_mode"), Integer("flight_time", "s"), Word("state_filter_mode")), GROUND)
ENGINE_STATUS = Definition("ENGINE_STATUS", (
    Word("ac_id"), Real("throttle", "%.1f", "%"), Real("throttle_accu", "%.1f", "%"), Real("rpm", "%.1f", "rpm"),
    Real("temp", unit="C"), Real("bat", "%.2f", "V"), Real("amp", "%.1f", "A"), Real("charge", "%.2f", "Ah")),
    GROUND)
WAYPOINT_MOVED = Definition("WAYPOINT_MOVED", (
    Word("ac_id"), Integer("wp_id"), Real("lat", "%.7f", "deg"), Real("long", "%.7f", "deg"), Real("alt", unit="m"),
    Real("ground_alt", unit="m")), GROUND)
WIND = Definition("WIND", (
    Word("ac_id"), Real("dir", unit="deg_wind"), Real("wspeed", unit="m/s"), Real("mean_aspeed", unit="m/s"),
    Real("stddev", unit="m/s")), GROUND)
"""``dir`` is where the wind comes from, clockwise from north (pprzlink's ``deg_wind``)."""
DL_VALUES = Definition("DL_VALUES", (Word("ac_id"), Word("values", "csv")), GROUND)
"""The aircraft's settings in index order, each ``%f`` and a comma (``?,`` when unconfirmed): server.ml
``send_dl_values``, every 500 ms for an aircraft that has settings."""
# Ground -> server commands, accepted from any sender.
JUMP_TO_BLOCK = Definition("JUMP_TO_BLOCK", (Word("ac_id"), Integer("block_id")))
MOVE_WAYPOINT = Definition("MOVE_WAYPOINT", (
    Word("ac_id"), Integer("wp_id"), Real("lat", "%.7f", "deg"), Real("long", "%.7f", "deg"), Real("alt", unit="m")))
DL_SETTING = Definition("DL_SETTING", (Word("ac_id"), Integer("index"), Real("value")))
# Request / answer pairs: "<asker> <pid>_<n> NAME_REQ fields" -> "<pid>_<n> <answerer> NAME fields".
AIRCRAFTS_REQ = Definition("AIRCRAFTS_REQ", ())
AIRCRAFTS = Definition("AIRCRAFTS", (Word("ac_list"),))
CONFIG_REQ = Definition("CONFIG_REQ", (Word("ac_id"),))
CONFIG = Definition("CONFIG", (
    Word("ac_id"), Word("flight_plan", "url"), Word("airframe", "url"), Word("radio", "url"), Word("settings", "url"),
    Word("default_gui_color"), Word("ac_name")))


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
OPERATOR = "patrol_operator"
"""The operator's agent (``patrol target add`` / ``withdraw``): targets added and withdrawn in flight."""


class Answer(StrEnum):
    """The reactive agent's answer to an operator's line (``PATROL_TARGET_ACK``)."""

    ACCEPTED = "ACCEPTED"
    REJECTED = "REJECTED"

TASK_RESULT = Definition("PATROL_TASK_RESULT", (
    Word("ac_id"), Word("target"), Choice("kind", Kind), Choice("result", Verdict), Real("time", "%.3f", "s")),
    PAYLOAD, "end of an identify, drop or scan on `target` (a mission target id): `result` is `SUCCESS` or `FAIL`")
EVENT = Definition("PATROL_EVENT", (
    Integer("seq"), Integer("ac_id"), Choice("event", Event), Word("target"), Real("time", "%.3f", "s")),
    ENVIRONMENT, "what happened to a drone: `READY`, `FLYING`, `SUCCESS`, `FAIL`, `LOST_AC`, `LANDED`, "
    "`FOUND_AC` (a lost one heard again); `target` the task's, or `-`")
ORDER = Definition("PATROL_ORDER", (
    Integer("seq"), Integer("ac_id"), Choice("order", Order), Word("target"), Real("lat1", "%.7f", "deg"),
    Real("lon1", "%.7f", "deg"), Real("lat2", "%.7f", "deg"), Real("lon2", "%.7f", "deg"), Real("param", "%.1f", "m"),
    Real("time", "%.3f", "s")), REACTIVE,
    "`TOFF`; `EIGHT` (lat1/lon1 the target, param the eight radius or 0 for the default); `DROP` (lat1/lon1 "
    "the target); `SCAN` (lat1/lon1 the south-west corner, lat2/lon2 the north-east one, param the grid or 0); "
    "`LAND`")
STATE = Definition("PATROL_STATE", (
    Integer("ac_id"), Choice("status", Phase), Real("lat", "%.7f", "deg"), Real("lon", "%.7f", "deg"),
    Real("alt", "%.1f", "m"), Real("course", "%.1f", "deg"), Real("speed", "%.2f", "m/s"), Word("task"),
    Word("target"), Real("task_end", "%.3f", "s"), Integer("balls"), Real("endurance", "%.1f", "s"),
    Real("time", "%.3f", "s")), ENVIRONMENT,
    "a drone as the environment sees it, once a second and at each event")
PLAN_REQUEST = Definition("PATROL_PLAN_REQ", (
    Integer("version"), Real("deadline", "%.3f", "s"), Real("time", "%.3f", "s"), Real("wind_east", "%.3f", "m/s"),
    Real("wind_north", "%.3f", "m/s"), Word("pending"), Word("drones"), Word("beliefs")), REACTIVE,
    "plan `pending` (target ids, comma-separated, `-` for none) for `drones` "
    "(`id:x:y:course:ready_in:balls:endurance:airborne;...`)", defaults=("-",))
"""``beliefs`` (:func:`encode_beliefs`) came later: a line without it reads as ``-``, nothing may go wrong."""
PLAN = Definition("PATROL_PLAN", (
    Integer("version"), Real("makespan", "%.3f", "s"), Real("lower_bound", "%.3f", "s"), Integer("optimal"),
    Word("routes")), DELIBERATIVE, "a plan for the state of request `version`")
PLAN_STOP = Definition("PATROL_PLAN_STOP", (Integer("version"),), REACTIVE, "stop deliberating on that request")
WIND_CHANGE = Definition("PATROL_WIND", (
    Real("east", "%.3f", "m/s"), Real("north", "%.3f", "m/s"), Real("time", "%.3f", "s")), ENVIRONMENT,
    "the wind changed")

TARGET_FIELDS = (Word("target"), Choice("kind", Kind), Real("lat1", "%.7f", "deg"), Real("lon1", "%.7f", "deg"),
                 Real("lat2", "%.7f", "deg"), Real("lon2", "%.7f", "deg"), Real("param", "%.1f", "m"))
"""A target as orders place it: identify and drop at lat1/lon1 (lat2/lon2 0); a scan's south-west
corner at lat1/lon1, its north-east one at lat2/lon2; param the eight radius (identify) or the
survey grid (scan), 0 for the default."""
TARGET_ADD = Definition("PATROL_TARGET_ADD", (Integer("seq"), *TARGET_FIELDS), OPERATOR,
                        "add `target` to the mission: `kind` at lat1/lon1 (a scan: lat1/lon1 the south-west "
                        "corner, lat2/lon2 the north-east one), param the eight radius or the grid, 0 for the "
                        "default; `seq` the operator's number for the answer")
TARGET_WITHDRAW = Definition("PATROL_TARGET_WITHDRAW", (Integer("seq"), Word("target")), OPERATOR,
                             "withdraw `target` from the mission: it leaves pendings")
TARGET_ACK = Definition("PATROL_TARGET_ACK", (
    Integer("seq"), Choice("answer", Answer), Word("target"), Text("reason")), REACTIVE,
    "the answer to the operator's line `seq`: `ACCEPTED` (reason `-`) or `REJECTED` with why")
TARGET = Definition("PATROL_TARGET", TARGET_FIELDS, REACTIVE,
                    "a target added to the mission, as the reactive agent took it in (fields of "
                    "`PATROL_TARGET_ADD` without `seq`)")


def target_fields(target: Target, frame: LocalFrame) -> tuple:
    """The values of :data:`TARGET_FIELDS` for ``target`` (as ``PATROL_ORDER`` places it)."""
    lat2 = lon2 = 0.0
    if target.kind is Kind.SCAN:
        assert target.sw is not None and target.ne is not None  # a scan has both corners (Target checks)
        lat1, lon1 = frame.to_latlon(target.sw.x, target.sw.y)
        lat2, lon2 = frame.to_latlon(target.ne.x, target.ne.y)
        param = target.grid or 0.0
    else:
        lat1, lon1 = frame.to_latlon(target.center.x, target.center.y)
        param = target.radius or 0.0
    return target.id, target.kind, lat1, lon1, lat2, lon2, param


def decode_target(m: Message, frame: LocalFrame) -> Target:
    """The target of a message with :data:`TARGET_FIELDS`, in the mission's frame; MissionError if it
    is not a valid target (its problems listed)."""
    a = Point(*frame.to_xy(m.lat1, m.lon1))
    if m.kind is Kind.SCAN:
        return Target(m.target, m.kind, sw=a, ne=Point(*frame.to_xy(m.lat2, m.lon2)), grid=m.param or None)
    return Target(m.target, m.kind, position=a, radius=(m.param or None) if m.kind is Kind.IDENTIFY else None)


def encode_list(items: Iterable[str]) -> str:
    items = list(items)
    return ",".join(items) if items else "-"


def decode_list(text: str) -> list[str]:
    return [] if text == "-" else [t for t in text.split(",") if t]


def encode_routes(routes: Mapping[int, Iterable[str]]) -> str:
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
            out[integer(d)] = tuple(t for t in targets.split(",") if t)
        except ValueError:
            raise BadMessage(f"route {part!r}: {d!r} is not a drone id") from None
    return out


def encode_drones(drones: Iterable[DroneState]) -> str:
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
        values: dict[str, Any]
        try:
            values = dict(id=integer(fields[0]), x=number(fields[1]), y=number(fields[2]),
                          course=None if fields[3] == "-" else number(fields[3]), ready_in=number(fields[4]),
                          balls=integer(fields[5]), endurance=number(fields[6]), airborne=fields[7] == "1")
        except ValueError:
            raise BadMessage(f"drone state {part!r}: not numbers where numbers belong") from None
        if not all(math.isfinite(v) for v in (values["x"], values["y"], values["ready_in"], values["endurance"])):
            raise BadMessage(f"drone state {part!r}: not finite")
        out.append(values)
    return out


def encode_beliefs(fail: Mapping[str, float], loss: Mapping[int, float]) -> str:
    """``fail=target:p,...;loss=id:rate,...``: the probability that one attempt at each target fails and
    each drone's losses per flight hour, the zeros left out; ``-`` when nothing may go wrong."""
    parts = []
    fails = ",".join(f"{t}:{p:.4f}" for t, p in fail.items() if p > 0)
    losses = ",".join(f"{d}:{r:.4f}" for d, r in loss.items() if r > 0)
    if fails:
        parts.append(f"fail={fails}")
    if losses:
        parts.append(f"loss={losses}")
    return ";".join(parts) or "-"


def decode_beliefs(text: str) -> tuple[dict[str, float], dict[int, float]]:
    """(fail by target, loss rate by drone) of :func:`encode_beliefs` (what is left out is 0); BadMessage
    on anything malformed or out of range."""
    fail: dict[str, float] = {}
    loss: dict[int, float] = {}
    if text == "-":
        return fail, loss
    for part in text.split(";"):
        name, sep, items = part.partition("=")
        if not sep or name not in ("fail", "loss") or not items:
            raise BadMessage(f"beliefs {part!r}: expected fail=target:p,... or loss=id:rate,...")
        for item in items.split(","):
            key, sep, value = item.rpartition(":")
            try:
                v = number(value)
                k: Any = key if name == "fail" else integer(key)
            except ValueError:
                raise BadMessage(f"beliefs {item!r}: not {name}=key:number") from None
            top = MAX_FAIL if name == "fail" else MAX_LOSS_RATE
            if not sep or not key or not (math.isfinite(v) and 0 <= v <= top):
                raise BadMessage(f"beliefs {item!r}: {name} must be key:number in 0..{top:g}")
            (fail if name == "fail" else loss)[k] = v
    return fail, loss
