"""Message definitions of a Paparazzi log: the ``<protocol>`` of its ``.log``, or pprzlink's messages.xml.

A ``.log`` of the server is meant to be XML but often is not: flight plans of the time hold raw
``&&``, ``<`` and ``>`` in attribute values, and some attributes escape quotes as ``\\"``. So the
text is read by a small tokenizer of our own (tags and quoted attributes, comments skipped), not by
an XML parser; attribute names are read case-blind (the 2014 server wrote ``NAME``, 2005 ``name``).
Units come from the definition (``unit``, ``alt_unit``, ``alt_unit_coef``) and pprzlink's units.xml
table, never from the number of fields.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Iterator
from typing import Any
from dataclasses import dataclass, field
from pathlib import Path

COMMENT = re.compile(r"<!--.*?-->", re.S)
TAG = re.compile(r"""<(/?)([A-Za-z_][\w.:-]*)((?:\s+[\w.:-]+\s*=\s*(?:"(?:\\.|[^"\\])*"|'[^']*'))*)\s*(/?)>""")
ATTRIBUTE = re.compile(r"""([\w.:-]+)\s*=\s*(?:"((?:\\.|[^"\\])*)"|'([^']*)')""")
SCALED_UNIT = re.compile(r"^(1e-?\d+)\s*(\S+)$")
"""Units like ``1e-1V`` (a tenth of a volt), as the 2005 and 2014 definitions write them."""

UNITS = {
    ("m", "ft"): 3.28084, ("ft", "m"): 0.3048, ("m", "cm"): 100.0, ("cm", "m"): 0.01,
    ("m/s", "cm/s"): 100.0, ("cm/s", "m/s"): 0.01, ("m", "mm"): 1000.0, ("mm", "m"): 0.001,
    ("m/s", "mm/s"): 1000.0, ("mm/s", "m/s"): 0.001, ("decideg", "deg"): 0.1, ("deg", "decideg"): 10.0,
    ("centideg", "deg"): 0.01, ("deg", "centideg"): 100.0, ("deg", "rad"): math.pi / 180, ("rad", "deg"): 180 / math.pi,
    ("deg/s", "rad/s"): math.pi / 180, ("rad/s", "deg/s"): 180 / math.pi,
    ("mAh", "Ah"): 0.001, ("Ah", "mAh"): 1000.0,
}
"""pprzlink's units.xml (plus mAh/Ah, which ENERGY and BAT need); degrees and radians exactly."""

INTEGER_TYPES = frozenset({"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"})
TELEMETRY_FIRST = ("telemetry", "datalink", "ground")
"""Which class wins when two define the same name: a ``.data`` line is telemetry first."""


class DefinitionError(ValueError):
    """No message definitions where some were expected."""


@dataclass(frozen=True, slots=True)
class FieldDef:
    """One field: its type (``uint8``, ``float``, ``int32[]``, ``char[]``...) and unit as the definition gives."""

    name: str
    type: str
    unit: str = ""
    alt_unit: str = ""
    alt_unit_coef: float | None = None
    values: tuple[str, ...] = ()

    @property
    def is_array(self) -> bool:
        return "[" in self.type

    @property
    def is_text(self) -> bool:
        return self.type.startswith(("char", "string"))

    def coef(self, unit: str) -> float:
        """The factor from this field's unit to ``unit``; a field with no unit is taken as in ``unit``
        (as the server does); ValueError if the definition's unit does not convert."""
        if not self.unit or self.unit == unit:
            return 1.0
        if unit == self.alt_unit and self.alt_unit_coef is not None:
            return self.alt_unit_coef
        scaled = SCALED_UNIT.match(self.unit)
        if scaled and scaled.group(2) == unit:
            return float(scaled.group(1))
        try:
            return UNITS[self.unit, unit]
        except KeyError:
            raise ValueError(f"field {self.name}: no conversion from {self.unit!r} to {unit!r}") from None

    def decode(self, text: str) -> Any:
        """The value of a field's text: int, float, str, or a list for arrays (comma-separated)."""
        if self.is_text:
            return text
        if self.is_array:
            base = FieldDef(self.name, self.type.split("[", 1)[0])
            return [base.decode(t) for t in text.split(",") if t]
        if self.type in INTEGER_TYPES:
            try:
                return int(text)
            except ValueError:
                v = float(text)  # OCaml prints some integers as "12."
                if not v.is_integer():
                    raise ValueError(f"{self.name}: {text!r} is not an integer") from None
                return int(v)
        return float(text)


@dataclass(frozen=True, slots=True)
class MessageDef:
    name: str
    klass: str
    fields: tuple[FieldDef, ...]
    index: dict[str, int] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        self.index.update({f.name: i for i, f in enumerate(self.fields)})

    @property
    def text_tail(self) -> bool:
        """Its last field is free text (which may hold blanks)."""
        return bool(self.fields) and self.fields[-1].is_text


def attributes(text: str) -> dict[str, str]:
    """A tag's attributes, names in lower case, ``\\"`` and entities unescaped (raw ``&&`` kept)."""
    out = {}
    for name, double, single in ATTRIBUTE.findall(text):
        value = double.replace('\\"', '"') if double or not single else single
        out[name.lower()] = html.unescape(value)
    return out


def tags(text: str) -> Iterator[tuple[bool, str, dict[str, str], bool]]:
    """(closing, tag name in lower case, attributes, self-closing) of each tag, comments skipped."""
    for m in TAG.finditer(COMMENT.sub("", text)):
        yield m.group(1) == "/", m.group(2).lower(), attributes(m.group(3)), m.group(4) == "/"


def _class_name(name: str) -> str:
    """``telemetry_ap`` and ``telemetry_fbw`` (2005) are telemetry."""
    return "telemetry" if name.startswith("telemetry") else name


def read_definitions(text: str) -> dict[str, MessageDef]:
    """Every message of the ``<protocol>`` in ``text`` (a ``.log`` or messages.xml), by name."""
    by_class: dict[str, dict[str, MessageDef]] = {}
    klass = None
    message: tuple[str, list[FieldDef]] | None = None
    in_protocol = False

    def close() -> None:
        nonlocal message
        if message is not None and klass is not None:
            name, fields = message
            by_class.setdefault(klass, {}).setdefault(name, MessageDef(name, klass, tuple(fields)))
        message = None

    for closing, tag, attrs, empty in tags(text):
        if tag == "protocol":
            in_protocol = not closing
        elif not in_protocol:
            continue
        elif tag in ("class", "msg_class"):
            close()
            klass = None if closing else _class_name(attrs.get("name", ""))
        elif tag == "message":
            close()
            if not closing and "name" in attrs:
                message = (attrs["name"], [])
                if empty:
                    close()
        elif tag == "field" and not closing and message is not None:
            coef = attrs.get("alt_unit_coef")
            values = tuple(v for v in attrs.get("values", "").split("|") if v)
            message[1].append(FieldDef(attrs.get("name", ""), attrs.get("type", ""), attrs.get("unit", ""),
                                       attrs.get("alt_unit", ""), float(coef) if coef else None, values))
    close()
    if not by_class:
        raise DefinitionError("no <protocol> with message definitions")
    out: dict[str, MessageDef] = {}
    for name in [*TELEMETRY_FIRST, *sorted(set(by_class) - set(TELEMETRY_FIRST))]:
        for msg_name, definition in by_class.get(name, {}).items():
            out.setdefault(msg_name, definition)
    return out


@dataclass(frozen=True)
class AircraftConf:
    """What the ``.log``'s configuration says of an aircraft (its name, the flight plan's ground altitude)."""

    ac_id: str
    name: str
    ground_alt: float | None = None


def read_configuration(text: str) -> tuple[float | None, dict[str, AircraftConf]]:
    """The log's start (``time_of_day``, Unix s) and its aircraft by ``ac_id``."""
    start = None
    aircraft: dict[str, AircraftConf] = {}
    current: dict | None = None
    for closing, tag, attrs, empty in tags(text):
        if tag == "protocol":
            break
        if tag == "configuration" and not closing:
            try:
                start = float(attrs.get("time_of_day", ""))
            except ValueError:
                start = None
        elif tag == "aircraft" and not closing and "ac_id" in attrs:
            current = {"ac_id": attrs["ac_id"], "name": attrs.get("name", "")}
            aircraft[current["ac_id"]] = AircraftConf(current["ac_id"], current["name"])
            if empty:
                current = None
        elif tag == "aircraft" and closing:
            current = None
        elif tag == "flight_plan" and not closing and current is not None and "ground_alt" in attrs:
            try:
                aircraft[current["ac_id"]] = AircraftConf(current["ac_id"], current["name"],
                                                          float(attrs["ground_alt"]))
            except ValueError:
                pass  # a flight plan's ground_alt that is not a number: no ground altitude known
    return start, aircraft


def load_definitions(path: Path) -> dict[str, MessageDef]:
    """The definitions in a ``.log`` or messages.xml file (DefinitionError if it holds none)."""
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    try:
        return read_definitions(text)
    except DefinitionError:
        raise DefinitionError(f"{path}: no <protocol> with message definitions") from None
