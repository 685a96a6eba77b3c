"""The mission: HOME, wind, the drones of the patrol and the targets, and loading mission files.

Every type validates itself on construction and raises :class:`MissionError`, which carries *all*
the problems found (field, reason), so that a hand-written mission file is fixed in one pass.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

from .geo import LocalFrame

EIGHT_RADIUS = 40.0
"""Default radius of a figure-eight's loops, m."""
SURVEY_GRID = 60.0
"""Default distance between a survey's sweep lines, m (the turns between lines have half of it as radius)."""

ID_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
"""Target ids travel in bus messages, separated by spaces: letters, digits, ``_ . -`` only."""


class MissionError(ValueError):
    """Bad mission data; ``problems`` lists every (field, reason) found."""

    def __init__(self, problems: Iterable[tuple[str, str]]):
        self.problems = list(problems)
        super().__init__("\n".join(f"{f}: {r}" if f else r for f, r in self.problems))

    def within(self, prefix: str) -> "MissionError":
        """The same problems, their fields named inside ``prefix``."""
        return MissionError((f"{prefix}.{f}" if f else prefix, r) for f, r in self.problems)


def _raise_if(problems: list[tuple[str, str]]) -> None:
    if problems:
        raise MissionError(problems)


def _finite(problems, name, value, *, positive=False, nonnegative=False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        problems.append((name, f"must be a number, got {value!r}"))
    elif not math.isfinite(value):
        problems.append((name, f"must be finite, got {value!r}"))
    elif positive and value <= 0:
        problems.append((name, f"must be positive, got {value!r}"))
    elif nonnegative and value < 0:
        problems.append((name, f"must not be negative, got {value!r}"))


@dataclass(frozen=True)
class Point:
    """A position, metres east (x) and north (y) of the mission's reference point."""

    x: float
    y: float

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        _finite(problems, "x", self.x)
        _finite(problems, "y", self.y)
        _raise_if(problems)


@dataclass(frozen=True)
class Wind:
    """Wind as the vector the air moves *to*, m/s east and north."""

    east: float = 0.0
    north: float = 0.0

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        _finite(problems, "east", self.east)
        _finite(problems, "north", self.north)
        _raise_if(problems)

    @property
    def speed(self) -> float:
        return math.hypot(self.east, self.north)

    @classmethod
    def from_paparazzi(cls, direction_from_deg: float, speed: float) -> "Wind":
        """From the ground ``WIND`` message: the direction the wind comes *from*, clockwise from north."""
        to = math.radians(direction_from_deg + 180.0)
        return cls(east=speed * math.sin(to), north=speed * math.cos(to))

    def to_paparazzi(self) -> tuple[float, float]:
        """(direction the wind comes from in degrees clockwise from north, speed)."""
        if self.speed == 0.0:
            return 0.0, 0.0
        return math.degrees(math.atan2(-self.east, -self.north)) % 360.0, self.speed


class Kind(str, Enum):
    """What a target asks for."""

    IDENTIFY = "identify"
    DROP = "drop"
    SCAN = "scan"

    @property
    def needs_camera(self) -> bool:
        return self is not Kind.DROP


@dataclass(frozen=True)
class Drone:
    """A drone of the patrol; ``id`` is its Paparazzi ``ac_id``."""

    id: int
    airspeed: float
    endurance: float
    camera: bool = True
    balls: int = 0
    takeoff: float | None = None
    """Explicit take-off duration (s); otherwise from the climb to cruise height."""
    landing: float | None = None
    """Explicit landing duration (s); otherwise from the glide from cruise height."""
    climb_rate: float = 2.0
    descent_rate: float = 1.5
    max_bank: float = 60.0
    """Bank limit (deg): with airspeed and wind, it sets the drone's turn radius."""
    name: str = ""

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 1 <= self.id <= 255:
            problems.append(("id", f"must be a Paparazzi ac_id, an integer in 1..255, got {self.id!r}"))
        _finite(problems, "airspeed", self.airspeed, positive=True)
        _finite(problems, "endurance", self.endurance, positive=True)
        if not isinstance(self.camera, bool):
            problems.append(("camera", f"must be true or false, got {self.camera!r}"))
        if isinstance(self.balls, bool) or not isinstance(self.balls, int) or self.balls < 0:
            problems.append(("balls", f"must be a non-negative integer, got {self.balls!r}"))
        for name in ("takeoff", "landing"):
            if getattr(self, name) is not None:
                _finite(problems, name, getattr(self, name), nonnegative=True)
        _finite(problems, "climb_rate", self.climb_rate, positive=True)
        _finite(problems, "descent_rate", self.descent_rate, positive=True)
        _finite(problems, "max_bank", self.max_bank, positive=True)
        if isinstance(self.max_bank, (int, float)) and not 5 <= self.max_bank <= 80:
            problems.append(("max_bank", f"must be between 5 and 80 degrees, got {self.max_bank!r}"))
        _raise_if(problems)

    def turn_radius(self, wind: "Wind") -> float:
        """The tightest ground-track circle it can hold all the way round in this wind: at the highest
        ground speed (airspeed + wind) and its bank limit."""
        return (self.airspeed + wind.speed) ** 2 / (9.81 * math.tan(math.radians(self.max_bank)))

    def can_do(self, target: "Target", balls: int | None = None) -> bool:
        """Whether the payload allows the target at all (a drop still needs a ball left: of ``balls``, by
        default the drone's own)."""
        if target.kind.needs_camera:
            return self.camera
        return (self.balls if balls is None else balls) > 0


@dataclass(frozen=True)
class Target:
    """A target of the mission.

    ``identify`` and ``drop`` have a ``position``; ``scan`` has ``sw`` and ``ne`` corners. An explicit
    ``duration`` (s) wins over the geometry and makes the target a point task at its position (the
    centre of a scan's rectangle).
    """

    id: str
    kind: Kind
    position: Point | None = None
    sw: Point | None = None
    ne: Point | None = None
    radius: float | None = None
    """Radius of the figure-eight's loops (identify)."""
    grid: float | None = None
    """Distance between the survey's sweep lines (scan)."""
    duration: float | None = None

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        if not isinstance(self.id, str) or not ID_PATTERN.match(self.id):
            problems.append(("id", f"must be a word of letters, digits, '_', '.', '-', got {self.id!r}"))
        if not isinstance(self.kind, Kind):
            problems.append(("kind", f"unknown kind {self.kind!r} (expected identify, drop or scan)"))
            _raise_if(problems)
        if self.kind is Kind.SCAN:
            if self.sw is None or self.ne is None:
                problems.append(("sw/ne", "a scan needs both its sw and ne corners"))
            elif not (self.sw.x < self.ne.x and self.sw.y < self.ne.y):
                problems.append(("ne", "the ne corner must lie north and east of the sw corner"))
            if self.position is not None:
                problems.append(("position", "a scan is placed by its sw and ne corners, not a position"))
        else:
            if self.position is None:
                problems.append(("position", f"a {self.kind.value} target needs a position (x/y or lat/lon)"))
            if self.sw is not None or self.ne is not None:
                problems.append(("sw/ne", f"only a scan has corners, not a {self.kind.value}"))
        if self.radius is not None:
            if self.kind is not Kind.IDENTIFY:
                problems.append(("radius", "only an identify target has an eight radius"))
            _finite(problems, "radius", self.radius, positive=True)
        if self.grid is not None:
            if self.kind is not Kind.SCAN:
                problems.append(("grid", "only a scan target has a survey grid"))
            _finite(problems, "grid", self.grid, positive=True)
        if self.duration is not None:
            _finite(problems, "duration", self.duration, nonnegative=True)
        _raise_if(problems)

    @property
    def center(self) -> Point:
        """The target's position; for a scan, the middle of its rectangle."""
        if self.kind is Kind.SCAN:
            assert self.sw is not None and self.ne is not None
            return Point((self.sw.x + self.ne.x) / 2.0, (self.sw.y + self.ne.y) / 2.0)
        assert self.position is not None
        return self.position


def _cross_check(drones: tuple[Drone, ...], targets: tuple[Target, ...], wind: Wind) -> list[tuple[str, str]]:
    problems: list[tuple[str, str]] = []
    if not drones:
        problems.append(("drones", "the patrol needs at least one drone"))
    seen: set = set()
    for d in drones:
        if d.id in seen:
            problems.append((f"drones[id={d.id}].id", f"duplicate drone id {d.id}"))
        seen.add(d.id)
        if wind.speed >= d.airspeed:
            problems.append((f"drones[id={d.id}].airspeed",
                             f"{d.airspeed:g} m/s is not above the wind speed {wind.speed:.3g} m/s"))
    seen = set()
    for t in targets:
        if t.id in seen:
            problems.append((f"targets[id={t.id}].id", f"duplicate target id {t.id!r}"))
        seen.add(t.id)
    for t in targets:
        tightest = (t.radius or EIGHT_RADIUS) if t.kind is Kind.IDENTIFY else (t.grid or SURVEY_GRID) / 2
        what = "eight radius" if t.kind is Kind.IDENTIFY else "survey turns (grid / 2)"
        if t.duration is None and t.kind.needs_camera:
            for d in drones:
                if d.camera and d.turn_radius(wind) > tightest + 1e-9:
                    key = "radius" if t.kind is Kind.IDENTIFY else "grid"
                    problems.append((f"targets[id={t.id}].{key}",
                                     f"{what} {tightest:g} m is tighter than drone {d.id} can turn in this wind "
                                     f"({d.turn_radius(wind):.1f} m at {d.max_bank:g} deg of bank)"))
    drops = sum(t.kind is Kind.DROP for t in targets)
    balls = sum(d.balls for d in drones)
    if drops and not balls:
        problems.append(("targets", f"{drops} drop target(s) but no drone carries a ball"))
    elif drops > balls:
        problems.append(("targets", f"{drops} drop targets but only {balls} balls in the patrol"))
    camera_tasks = [t.id for t in targets if t.kind.needs_camera]
    if camera_tasks and drones and not any(d.camera for d in drones):
        problems.append(("targets", f"identify/scan targets ({', '.join(camera_tasks)}) but no drone has a camera"))
    return problems


@dataclass(frozen=True)
class Mission:
    """Everything the planner and the simulator need to know before take-off."""

    lat0: float
    lon0: float
    home: Point
    drones: tuple[Drone, ...]
    targets: tuple[Target, ...]
    wind: Wind = field(default_factory=Wind)
    ground_alt: float = 0.0
    """Ground altitude at HOME, m above mean sea level."""
    height: float = 50.0
    """Cruise height above the ground, m."""
    name: str = ""

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        try:
            LocalFrame(self.lat0, self.lon0)
        except ValueError as e:
            problems.append(("lat0/lon0", str(e)))
        _finite(problems, "ground_alt", self.ground_alt)
        _finite(problems, "height", self.height, positive=True)
        problems += _cross_check(self.drones, self.targets, self.wind)
        _raise_if(problems)

    @cached_property
    def frame(self) -> LocalFrame:
        return LocalFrame(self.lat0, self.lon0)

    def drone(self, drone_id: int) -> Drone:
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(f"no drone {drone_id} in the mission")

    def target(self, target_id: str) -> Target:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise KeyError(f"no target {target_id!r} in the mission")


# --------------------------------------------------------------------------------------------
# Mission files (TOML). The format is documented in docs/mission-format.md and in the annotated
# default mission, patrol/missions/default.toml.

_TOP_KEYS = {"name", "lat0", "lon0", "ground_alt", "height", "home", "wind", "drones", "targets"}
_DRONE_KEYS = {"id", "name", "airspeed", "endurance", "camera", "balls", "takeoff", "landing",
               "climb_rate", "descent_rate", "max_bank"}
_TARGET_KEYS = {"id", "kind", "x", "y", "lat", "lon", "sw", "ne", "radius", "grid", "duration"}


class _Reader:
    """Reads one TOML table, collecting problems instead of stopping at the first."""

    def __init__(self, table: Any, where: str, allowed: set[str], problems: list):
        self.where, self.problems = where, problems
        if not isinstance(table, dict):
            self.problem("", f"must be a table, got {table!r}")
            table = {}
        self.table = table
        for key in sorted(set(table) - allowed):
            self.problem(key, f"unknown field (expected one of {', '.join(sorted(allowed))})")

    def problem(self, key: str, reason: str) -> None:
        name = ".".join(p for p in (self.where, key) if p)
        self.problems.append((name, reason))

    def number(self, key: str, default: Any = ..., *, integer: bool = False) -> Any:
        if key not in self.table:
            if default is ...:
                self.problem(key, "missing")
            return None if default is ... else default
        value = self.table[key]
        ok = isinstance(value, int) if integer else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok:
            self.problem(key, f"must be {'an integer' if integer else 'a number'}, got {value!r}")
            return None
        return value if integer else float(value)

    def boolean(self, key: str, default: bool) -> bool | None:
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            self.problem(key, f"must be true or false, got {value!r}")
            return None
        return value

    def string(self, key: str, default: Any = ...) -> Any:
        if key not in self.table:
            if default is ...:
                self.problem(key, "missing")
                return None
            return default
        value = self.table[key]
        if isinstance(value, int) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            self.problem(key, f"must be a string, got {value!r}")
            return None
        return value


def _point(table: dict, where: str, frame: LocalFrame | None, problems: list) -> Point | None:
    """A position given either as x/y metres or as lat/lon degrees."""
    has_xy = "x" in table or "y" in table
    has_ll = "lat" in table or "lon" in table
    r = _Reader({k: table[k] for k in ("x", "y", "lat", "lon") if k in table}, where, {"x", "y", "lat", "lon"}, problems)
    if has_xy and has_ll:
        r.problem("", "give the position either as x/y or as lat/lon, not both")
        return None
    if not has_xy and not has_ll:
        r.problem("", "needs a position: x and y (m), or lat and lon (deg)")
        return None
    if has_xy:
        x, y = r.number("x"), r.number("y")
        if x is None or y is None:
            return None
        try:
            return Point(x, y)
        except MissionError as e:
            problems.extend(e.within(where).problems if where else e.problems)
            return None
    lat, lon = r.number("lat"), r.number("lon")
    if lat is None or lon is None or frame is None:
        return None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        r.problem("lat/lon", f"not a valid latitude/longitude: {lat!r}, {lon!r}")
        return None
    return Point(*frame.to_xy(lat, lon))


def _build(problems: list, where: str, make):
    try:
        return make()
    except MissionError as e:
        problems.extend(e.within(where).problems)
        return None


def mission_from_dict(data: dict, source: str = "") -> Mission:
    """Build a :class:`Mission` from parsed TOML, reporting every problem at once."""
    problems: list[tuple[str, str]] = []
    top = _Reader(data, "", _TOP_KEYS, problems)
    lat0, lon0 = top.number("lat0"), top.number("lon0")
    frame = None
    if lat0 is not None and lon0 is not None:
        try:
            frame = LocalFrame(lat0, lon0)
        except ValueError as e:
            problems.append(("lat0/lon0", str(e)))

    home = None
    if "home" not in data:
        problems.append(("home", "missing (the position all drones take off from and land at)"))
    elif not isinstance(data["home"], dict):
        problems.append(("home", f"must be a table with x/y or lat/lon, got {data['home']!r}"))
    else:
        home = _point(data["home"], "home", frame, problems)

    wind = Wind()
    if "wind" in data:
        w = _Reader(data["wind"], "wind", {"east", "north"}, problems)
        east, north = w.number("east", 0.0), w.number("north", 0.0)
        if east is not None and north is not None:
            wind = _build(problems, "wind", lambda: Wind(east, north)) or Wind()

    drones: list[Drone] = []
    raw_drones = data.get("drones", [])
    if not isinstance(raw_drones, list):
        problems.append(("drones", "must be an array of tables ([[drones]])"))
        raw_drones = []
    for i, raw in enumerate(raw_drones, 1):
        where = f"drones[{i}]"
        r = _Reader(raw, where, _DRONE_KEYS, problems)
        values = dict(
            id=r.number("id", integer=True), airspeed=r.number("airspeed"), endurance=r.number("endurance"),
            camera=r.boolean("camera", False), balls=r.number("balls", 0, integer=True),
            takeoff=r.number("takeoff", None), landing=r.number("landing", None),
            climb_rate=r.number("climb_rate", 2.0), descent_rate=r.number("descent_rate", 1.5),
            max_bank=r.number("max_bank", 60.0), name=r.string("name", ""),
        )
        optional = {"takeoff", "landing"}
        if any(v is None for k, v in values.items() if k not in optional) or any(
            k in r.table and values[k] is None for k in optional
        ):
            continue
        d = _build(problems, where, lambda: Drone(**values))
        if d is not None:
            drones.append(d)

    targets: list[Target] = []
    raw_targets = data.get("targets", [])
    if not isinstance(raw_targets, list):
        problems.append(("targets", "must be an array of tables ([[targets]])"))
        raw_targets = []
    kinds = {k.value: k for k in Kind}
    for i, raw in enumerate(raw_targets, 1):
        r = _Reader(raw, f"targets[{i}]", _TARGET_KEYS, problems)
        tid = r.string("id")
        where = f"targets[{i}]" + (f" ({tid})" if tid else "")
        r.where = where
        kind_name = r.string("kind")
        if kind_name is None:
            continue
        kind = kinds.get(kind_name)
        if kind is None:
            r.problem("kind", f"unknown kind {kind_name!r} (expected identify, drop or scan)")
            continue
        position = sw = ne = None
        if kind is Kind.SCAN:
            for corner in ("sw", "ne"):
                if corner not in r.table:
                    r.problem(corner, "missing (a scan needs its sw and ne corners)")
                elif not isinstance(r.table[corner], dict):
                    r.problem(corner, f"must be a table like {{ x = 0, y = 0 }}, got {r.table[corner]!r}")
                else:
                    p = _point(r.table[corner], f"{where}.{corner}", frame, problems)
                    sw, ne = (p, ne) if corner == "sw" else (sw, p)
            if any(k in r.table for k in ("x", "y", "lat", "lon")):
                r.problem("x/y", "a scan is placed by its sw and ne corners, not a position")
            if sw is None or ne is None:
                continue
        else:
            for corner in ("sw", "ne"):
                if corner in r.table:
                    r.problem(corner, f"only a scan has corners, not a {kind.value}")
            position = _point(r.table, where, frame, problems)
            if position is None:
                continue
        values = dict(radius=r.number("radius", None), grid=r.number("grid", None),
                      duration=r.number("duration", None))
        if tid is None or any(k in r.table and v is None for k, v in values.items()):
            continue
        t = _build(problems, where, lambda: Target(id=tid, kind=kind, position=position, sw=sw, ne=ne, **values))
        if t is not None:
            targets.append(t)

    ground_alt, height = top.number("ground_alt", 0.0), top.number("height", 50.0)
    name = top.string("name", "")
    if problems:
        # Still report what can be seen across drones and targets (duplicates, payload, wind).
        problems += _cross_check(tuple(drones), tuple(targets), wind) if raw_drones else []
        raise MissionError(_dedup(problems))
    mission = _build(problems, "", lambda: Mission(
        lat0=lat0, lon0=lon0, home=home, drones=tuple(drones), targets=tuple(targets), wind=wind,
        ground_alt=ground_alt, height=height, name=name or source))
    if problems:
        raise MissionError(_dedup(problems))
    return mission


def _dedup(problems: list[tuple[str, str]]) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for p in problems:
        if p not in out:
            out.append(p)
    return [(f.lstrip("."), r) for f, r in out]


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


DEFAULT_MISSION = "default.toml"


def default_mission() -> Mission:
    """The paper's Table 2 mission on the MAV07 field (shipped with the package)."""
    text = resources.files("patrol.missions").joinpath(DEFAULT_MISSION).read_text(encoding="utf-8")
    return loads_mission(text, source="default")


def default_mission_path() -> Path:
    return Path(str(resources.files("patrol.missions").joinpath(DEFAULT_MISSION)))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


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
                    "climb_rate", "descent_rate", "max_bank"):
            v = getattr(d, key)
            if v is not None and v != "":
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
    return "\n".join(lines) + "\n"
