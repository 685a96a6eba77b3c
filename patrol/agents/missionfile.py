"""Mission files (TOML): reading one with every problem listed at once, and writing one.

The format is documented in docs/mission-format.md and in the annotated default mission,
patrol/missions/default.toml. The mission's types check their own values (:mod:`.mission`); reading
a file adds only what belongs to the file: tables, unknown and missing fields, positions as x/y or
lat/lon, and the path in the file of each problem (``drones[2].airspeed``). The same
:class:`Reader` reads the simulator's scenario files.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar
from collections.abc import Callable

from .geo import LocalFrame
from .mission import MAX_FAIL, Drone, Kind, Mission, MissionError, Point, Target, Wind

T = TypeVar("T")
REQUIRED: Any = object()
"""The default of a field the table must have."""


class Reader:
    """One TOML table read field by field, each problem collected with its path in the file instead
    of stopping the reading; ``complete`` turns false once a field the table needs cannot be read."""

    def __init__(self, table: Any, where: str, allowed: set[str], problems: list[tuple[str, str]]):
        self.where, self.problems, self.complete = where, problems, True
        if not isinstance(table, dict):
            self.problem("", f"must be a table, got {table!r}")
            table = {}
        self.table: dict[str, Any] = table
        for key in sorted(set(table) - allowed):
            self.problem(key, f"unknown field (expected one of {', '.join(sorted(allowed))})")

    def path(self, key: str) -> str:
        """The path in the file of one of this table's fields."""
        return ".".join(p for p in (self.where, key) if p)

    def problem(self, key: str, reason: str) -> None:
        self.problems.append((self.path(key), reason))

    def value(self, key: str, default: Any = REQUIRED) -> Any:
        """The field as the file has it (the type it goes to judges it), or ``default``."""
        if key in self.table:
            return self.table[key]
        if default is REQUIRED:
            self.problem(key, "missing")
            self.complete = False
            return None
        return default

    def real(self, key: str, default: Any = REQUIRED) -> Any:
        """A field meant as a real number: TOML's integers become floats, anything else stays as it is."""
        value = self.value(key, default)
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value

    def string(self, key: str, default: Any = REQUIRED) -> Any:
        """A field meant as a word: a bare integer (``id = 7``) is taken as its digits."""
        value = self.value(key, default)
        return str(value) if isinstance(value, int) and not isinstance(value, bool) else value

    def number(self, key: str, default: Any = REQUIRED, *, integer: bool = False,
               minimum: float | None = None) -> Any:
        """A checked number, for records that do not check themselves: None (and a problem) if bad."""
        if key not in self.table:
            return self.value(key, default)
        value = self.table[key]
        ok = isinstance(value, int) if integer else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok:
            self.problem(key, f"must be {'an integer' if integer else 'a number'}, got {value!r}")
        elif not math.isfinite(value):
            self.problem(key, f"must be finite, got {value!r}")
        elif minimum is not None and value < minimum:
            self.problem(key, f"must be at least {minimum}, got {value!r}")
        else:
            return value
        return None

    def tables(self, key: str) -> list[tuple[str, Any]]:
        """The array of tables ``[[key]]``, each with its path (``key[1]``...); a non-table is a problem."""
        raw = self.table.get(key, [])
        if not isinstance(raw, list):
            self.problem(key, f"must be an array of tables ([[{key}]])")
            return []
        out = []
        for i, table in enumerate(raw, 1):
            where = f"{self.path(key)}[{i}]"
            if isinstance(table, dict):
                out.append((where, table))
            else:
                self.problems.append((where, f"must be a table, got {table!r}"))
        return out

    def build(self, make: Callable[[], T], rename: dict[str, str] | None = None) -> T | None:
        """``make()``, the type's own problems collected under this table's path (``rename``: the
        type's field names that the file spells otherwise); None if it fails or the table is incomplete."""
        if not self.complete:
            return None
        try:
            return make()
        except MissionError as e:
            self.problems.extend((self.path((rename or {}).get(f, f)), r) for f, r in e.problems)
            self.complete = False
            return None


_TOP_KEYS = {"name", "lat0", "lon0", "ground_alt", "height", "home", "wind", "failures", "drones", "targets"}
_DRONE_KEYS = {"id", "name", "airspeed", "endurance", "camera", "balls", "takeoff", "landing",
               "climb_rate", "descent_rate", "max_bank", "circle_factor", "carrot", "loss_rate", "link"}
_TARGET_KEYS = {"id", "kind", "x", "y", "lat", "lon", "sw", "ne", "radius", "grid", "duration", "fail"}
_POSITION_KEYS = {"x", "y", "lat", "lon"}


def _point(table: dict, where: str, frame: LocalFrame | None, problems: list) -> Point | None:
    """A position given either as x/y metres or as lat/lon degrees (None, and a problem, if neither)."""
    r = Reader({k: table[k] for k in _POSITION_KEYS if k in table}, where, _POSITION_KEYS, problems)
    has_xy, has_ll = "x" in table or "y" in table, "lat" in table or "lon" in table
    if has_xy and has_ll:
        r.problem("", "give the position either as x/y or as lat/lon, not both")
        return None
    if not has_xy and not has_ll:
        r.problem("", "needs a position: x and y (m), or lat and lon (deg)")
        return None
    if has_xy:
        x, y = r.real("x"), r.real("y")
        return r.build(lambda: Point(x, y))
    lat, lon = r.real("lat"), r.real("lon")
    if not r.complete:
        return None
    if not all(isinstance(v, float) and math.isfinite(v) for v in (lat, lon)) or not (
            -90 <= lat <= 90 and -180 <= lon <= 180):
        r.problem("lat/lon", f"not a valid latitude/longitude: {lat!r}, {lon!r}")
        return None
    return None if frame is None else Point(*frame.to_xy(lat, lon))


def _drone(r: Reader) -> Drone | None:
    values = dict(
        id=r.value("id"), airspeed=r.real("airspeed"), endurance=r.real("endurance"),
        camera=r.value("camera", False), balls=r.value("balls", 0),
        takeoff=r.real("takeoff", None), landing=r.real("landing", None),
        climb_rate=r.real("climb_rate", 2.0), descent_rate=r.real("descent_rate", 1.5),
        max_bank=r.real("max_bank", 60.0), name=r.string("name", ""),
        circle_factor=r.real("circle_factor", 1.0), carrot=r.real("carrot", 0.0), loss_rate=r.real("loss_rate", 0.0),
        link=r.value("link", None),
    )
    return r.build(lambda: Drone(**values))


def _failures(top: Reader) -> dict[str, float]:
    """The ``[failures]`` table: a probability that one attempt fails, by kind (a bad one named there)."""
    if "failures" not in top.table:
        return {}
    kinds = {k.value for k in Kind}
    r = Reader(top.table["failures"], "failures", kinds, top.problems)
    out = {}
    for kind in sorted(kinds & set(r.table)):
        p = r.number(kind)
        if p is not None and not 0 <= p <= MAX_FAIL:
            r.problem(kind, f"must be a probability in 0..{MAX_FAIL:g}, got {p!r}")
        elif p is not None:
            out[kind] = float(p)
    return out


def _target(r: Reader, frame: LocalFrame | None, failures: dict[str, float]) -> Target | None:
    tid = r.string("id")
    if isinstance(tid, str) and tid:
        r.where += f" ({tid})"
    kind = r.value("kind")
    try:
        kind = Kind(kind)
    except (ValueError, TypeError):
        pass  # the target says what is wrong with it
    corners: dict[str, Point | None] = {}
    for corner in ("sw", "ne"):
        if corner not in r.table:
            corners[corner] = None
        elif not isinstance(r.table[corner], dict):
            r.problem(corner, f"must be a table like {{ x = 0, y = 0 }}, got {r.table[corner]!r}")
            r.complete = False
        else:
            corners[corner] = _point(r.table[corner], f"{r.where}.{corner}", frame, r.problems)
            r.complete &= corners[corner] is not None
    position = None
    if any(k in r.table for k in _POSITION_KEYS):
        position = _point(r.table, r.where, frame, r.problems)
        r.complete &= position is not None
    # A target's own ``fail`` wins over its kind's in ``[failures]``.
    fail = r.real("fail", failures.get(kind.value if isinstance(kind, Kind) else "", 0.0))
    values = dict(radius=r.real("radius", None), grid=r.real("grid", None), duration=r.real("duration", None),
                  fail=fail)
    # The file has no "position" field: a target's position is its own x/y or lat/lon.
    return r.build(lambda: Target(id=tid, kind=kind, position=position, sw=corners.get("sw"),
                                  ne=corners.get("ne"), **values),
                   rename={"position": ""})


def mission_from_dict(data: dict, source: str = "") -> Mission:
    """Build a :class:`Mission` from parsed TOML, reporting every problem at once."""
    problems: list[tuple[str, str]] = []
    top = Reader(data, "", _TOP_KEYS, problems)
    lat0, lon0 = top.real("lat0"), top.real("lon0")
    try:
        frame = LocalFrame(lat0, lon0)
    except ValueError:
        frame = None  # the mission names the problem

    home = None
    if "home" not in top.table:
        problems.append(("home", "missing (the position all drones take off from and land at)"))
    elif not isinstance(top.table["home"], dict):
        problems.append(("home", f"must be a table with x/y or lat/lon, got {top.table['home']!r}"))
    else:
        home = _point(top.table["home"], "home", frame, problems)

    wind = Wind()
    if "wind" in top.table:
        w = Reader(top.table["wind"], "wind", {"east", "north"}, problems)
        east, north = w.real("east", 0.0), w.real("north", 0.0)
        wind = w.build(lambda: Wind(east, north)) or Wind()

    drones = [_drone(Reader(t, where, _DRONE_KEYS, problems)) for where, t in top.tables("drones")]
    failures = _failures(top)
    targets = [_target(Reader(t, where, _TARGET_KEYS, problems), frame, failures)
               for where, t in top.tables("targets")]
    ground_alt, height = top.real("ground_alt", 0.0), top.real("height", 50.0)
    name = top.string("name", "")
    if problems and not top.table.get("drones"):
        raise MissionError(_dedup(problems))
    # Built even when a part was bad, to report what can be seen across drones and targets
    # (duplicates, payload, wind) with the rest.
    mission = top.build(lambda: Mission(
        # home None means a problem is already listed: this mission is built only to report the others
        lat0=lat0, lon0=lon0, home=home, drones=tuple(d for d in drones if d is not None),  # type: ignore[arg-type]
        targets=tuple(t for t in targets if t is not None), wind=wind,
        ground_alt=ground_alt, height=height, name=name or source))
    if problems or mission is None:
        raise MissionError(_dedup(problems))
    return mission


def _dedup(problems: list[tuple[str, str]]) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for p in problems:
        if p not in out:
            out.append(p)
    return out


def load_mission(path: str | Path) -> Mission:
    """Read a mission file (TOML); a :class:`MissionError` names every problem found."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise MissionError([(str(path), f"cannot read the mission file: {e.strerror or e}")]) from None
    except UnicodeDecodeError:
        raise MissionError([(str(path), "not a text file (expected UTF-8 TOML)")]) from None
    return loads_mission(text, source=path.stem)


def loads_mission(text: str, source: str = "") -> Mission:
    """Parse a mission from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MissionError([(source, f"not valid TOML: {e}")]) from None
    return mission_from_dict(data, source=source)


def default_mission() -> Mission:
    """The paper's Table 2 mission on the MAV07 field (shipped with the package)."""
    text = resources.files("patrol.missions").joinpath("default.toml").read_text(encoding="utf-8")
    return loads_mission(text, source="default")


def _toml_char(c: str) -> str:
    """One character of a TOML basic string: quote and backslash escaped, control characters but tab
    as ``\\uXXXX`` (a name with a newline must still read back)."""
    if c in '"\\':
        return "\\" + c
    return f"\\u{ord(c):04x}" if (c < " " and c != "\t") or c == "\x7f" else c


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + "".join(map(_toml_char, v)) + '"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


_QUIET_DEFAULTS = {("circle_factor", 1.0), ("carrot", 0.0), ("loss_rate", 0.0)}
"""Calibration fields left out at their defaults (a file of an uncalibrated drone stays as it was)."""


def dumps_mission(mission: Mission) -> str:
    """The mission as a TOML mission file (positions as x/y); :func:`loads_mission` reads it back."""
    lines = []
    if mission.name:
        lines.append(f"name = {_toml_value(mission.name)}")
    lines += [f"lat0 = {mission.lat0!r}", f"lon0 = {mission.lon0!r}",
              f"ground_alt = {mission.ground_alt!r}", f"height = {mission.height!r}", "",
              "[home]", f"x = {mission.home.x!r}", f"y = {mission.home.y!r}", "",
              "[wind]", f"east = {mission.wind.east!r}", f"north = {mission.wind.north!r}"]
    for d in mission.drones:
        lines += ["", "[[drones]]"]
        for key in ("id", "name", "airspeed", "endurance", "camera", "balls", "takeoff", "landing",
                    "climb_rate", "descent_rate", "max_bank", "circle_factor", "carrot", "loss_rate", "link"):
            v = getattr(d, key)
            if v is not None and v != "" and (key, v) not in _QUIET_DEFAULTS:
                lines.append(f"{key} = {_toml_value(v)}")
    for t in mission.targets:
        lines += ["", "[[targets]]", f"id = {_toml_value(t.id)}", f"kind = {_toml_value(t.kind.value)}"]
        if t.kind is Kind.SCAN:
            assert t.sw is not None and t.ne is not None
            lines.append(f"sw = {{ x = {t.sw.x!r}, y = {t.sw.y!r} }}")
            lines.append(f"ne = {{ x = {t.ne.x!r}, y = {t.ne.y!r} }}")
        else:
            assert t.position is not None
            lines += [f"x = {t.position.x!r}", f"y = {t.position.y!r}"]
        for key in ("radius", "grid", "duration"):
            if getattr(t, key) is not None:
                lines.append(f"{key} = {getattr(t, key)!r}")
        if t.fail:
            lines.append(f"fail = {t.fail!r}")
    return "\n".join(lines) + "\n"
