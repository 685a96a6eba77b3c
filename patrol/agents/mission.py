"""The mission: HOME, wind, the drones of the patrol and the targets.

Every type validates itself on construction and raises :class:`MissionError`, which carries *all*
the problems found (field, reason), so that a hand-written mission file is fixed in one pass (the
file format, which relies on these checks, is :mod:`patrol.agents.missionfile`).

Every number has bounds, wide enough for any patrol of mini-drones (and the benchmarks' mTSP
missions) and tight enough that nothing downstream overflows: positions within ``MAX_COORD`` of the
reference point, airspeeds up to ``MAX_AIRSPEED``, endurance up to ``MAX_ENDURANCE``, at most
``MAX_BALLS`` balls, take-off and landing within ``MAX_PHASE``, climb and descent rates up to
``MAX_RATE``, eight radii and survey grids up to ``MAX_SIZE``, explicit task durations up to
``MAX_DURATION``, cruise height up to ``MAX_HEIGHT``, ground altitude in ``GROUND_ALT``, and a wind of
at most ``MAX_WIND_RATIO`` of every drone's airspeed (:func:`wind_problems`).

Uncertainty, for the failure-aware planner (docs/design.md): a target's ``fail``, the probability
that one attempt at it fails (below ``MAX_FAIL``), and a drone's ``loss_rate``, how many times an
hour of flight it is expected to be lost (up to ``MAX_LOSS_RATE``). Both default to 0: the optimistic
mission of the paper, where every task succeeds and every drone comes home.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import cached_property
from collections.abc import Iterable

from .geo import LocalFrame

EIGHT_RADIUS = 40.0
"""Default radius of a figure-eight's loops, m."""
SURVEY_GRID = 60.0
"""Default distance between a survey's sweep lines, m (the turns between lines have half of it as radius)."""

MAX_COORD = 200_000.0
"""m east or north of the reference point (a mini-drone's whole range is a few tens of km)."""
MAX_AIRSPEED = 100.0
"""m/s."""
MAX_ENDURANCE = 1e9
"""s: the benchmarks' "no limit" (about 30 years); a real drone flies well under an hour."""
MAX_BALLS = 1000
MAX_PHASE = 3600.0
"""s of an explicit take-off or landing."""
MAX_RATE = 50.0
"""m/s of climb or descent."""
MAX_SIZE = 10_000.0
"""m of an eight radius or a survey grid."""
MAX_DURATION = 86_400.0
"""s of an explicit task duration (a day)."""
MAX_HEIGHT = 10_000.0
"""m of cruise height above the ground."""
GROUND_ALT = (-500.0, 9000.0)
"""m above mean sea level (the Dead Sea to Everest)."""
MAX_WIND_RATIO = 0.8
"""The strongest wind a drone flies in, as a fraction of its airspeed: above, it makes less than a
fifth of its airspeed upwind and its turns (at airspeed + wind) widen more than threefold."""

MAX_FAIL = 0.95
"""Highest probability that one attempt at a target fails (at 1 it could never be done)."""
MAX_LOSS_RATE = 60.0
"""Losses per hour of flight (once a minute: far beyond any patrol worth flying)."""

LINKS = ("paparazzi", "mavlink")
"""How the environment reaches a drone: Paparazzi's ground messages on the Ivy bus, or MAVLink
(docs/mavlink.md)."""

ID_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
"""Target ids travel in bus messages, separated by spaces: letters, digits, ``_ . -`` only."""


class MissionError(ValueError):
    """Bad mission data; ``problems`` lists every (field, reason) found."""

    def __init__(self, problems: Iterable[tuple[str, str]]):
        self.problems = list(problems)
        super().__init__("\n".join(f"{f}: {r}" if f else r for f, r in self.problems))

    def within(self, prefix: str) -> MissionError:
        """The same problems, their fields named inside ``prefix``."""
        return MissionError((f"{prefix}.{f}" if f else prefix, r) for f, r in self.problems)


def _raise_if(problems: list[tuple[str, str]]) -> None:
    if problems:
        raise MissionError(problems)


def _finite(problems, name, value, *, positive=False, nonnegative=False, maximum=None, minimum=None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        problems.append((name, f"must be a number, got {value!r}"))
    elif not math.isfinite(value):
        problems.append((name, f"must be finite, got {value!r}"))
    elif positive and value <= 0:
        problems.append((name, f"must be positive, got {value!r}"))
    elif nonnegative and value < 0:
        problems.append((name, f"must not be negative, got {value!r}"))
    elif minimum is not None and value < minimum:
        problems.append((name, f"must be at least {minimum:g}, got {value!r}"))
    elif maximum is not None and abs(value) > maximum:
        problems.append((name, f"must be at most {maximum:g}{' in size' if value < 0 else ''}, got {value!r}"))


def _balls(problems, name, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_BALLS:
        problems.append((name, f"must be an integer in 0..{MAX_BALLS}, got {value!r}"))


def _string(problems, name, value) -> None:
    if not isinstance(value, str):
        problems.append((name, f"must be a string, got {value!r}"))


@dataclass(frozen=True)
class Point:
    """A position, metres east (x) and north (y) of the mission's reference point."""

    x: float
    y: float

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        _finite(problems, "x", self.x, maximum=MAX_COORD)
        _finite(problems, "y", self.y, maximum=MAX_COORD)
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
    def from_paparazzi(cls, direction_from_deg: float, speed: float) -> Wind:
        """From the ground ``WIND`` message: the direction the wind comes *from*, clockwise from north."""
        to = math.radians(direction_from_deg + 180.0)
        return cls(east=speed * math.sin(to), north=speed * math.cos(to))

    def to_paparazzi(self) -> tuple[float, float]:
        """(direction the wind comes from in degrees clockwise from north, speed)."""
        if self.speed == 0.0:
            return 0.0, 0.0
        return math.degrees(math.atan2(-self.east, -self.north)) % 360.0, self.speed


class Kind(StrEnum):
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
    circle_factor: float = 1.0
    """How much longer than its geometry a circle takes the real aircraft (it circles wider than the
    radius asked): the time of every arc of a task is multiplied by it. 1: as the geometry says."""
    carrot: float = 0.0
    """s: Paparazzi's CARROT, its approaching time: a ``go`` ends this much flight time before its
    waypoint, and the timing model times the drone's stages as Paparazzi's navigation flies them
    (docs/design.md). 0: the planner's own paths, every leg flown to its end."""
    loss_rate: float = 0.0
    """Expected losses per hour of flight (0: it always comes home)."""
    link: str | None = None
    """The link it is on (one of :data:`LINKS`); None: the run's (``--link``, default paparazzi). A
    patrol may mix the two (docs/mavlink.md, "A mixed patrol")."""

    def __post_init__(self) -> None:
        problems: list[tuple[str, str]] = []
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 1 <= self.id <= 255:
            problems.append(("id", f"must be a Paparazzi ac_id, an integer in 1..255, got {self.id!r}"))
        _finite(problems, "airspeed", self.airspeed, positive=True, maximum=MAX_AIRSPEED)
        _finite(problems, "endurance", self.endurance, positive=True, maximum=MAX_ENDURANCE)
        if not isinstance(self.camera, bool):
            problems.append(("camera", f"must be true or false, got {self.camera!r}"))
        _balls(problems, "balls", self.balls)
        for name in ("takeoff", "landing"):
            if getattr(self, name) is not None:
                _finite(problems, name, getattr(self, name), nonnegative=True, maximum=MAX_PHASE)
        _finite(problems, "climb_rate", self.climb_rate, positive=True, maximum=MAX_RATE)
        _finite(problems, "descent_rate", self.descent_rate, positive=True, maximum=MAX_RATE)
        _finite(problems, "max_bank", self.max_bank, positive=True)
        if isinstance(self.max_bank, (int, float)) and not 5 <= self.max_bank <= 80:
            problems.append(("max_bank", f"must be between 5 and 80 degrees, got {self.max_bank!r}"))
        _string(problems, "name", self.name)
        _finite(problems, "circle_factor", self.circle_factor, positive=True)
        if isinstance(self.circle_factor, (int, float)) and not 0.5 <= self.circle_factor <= 2.0:
            problems.append(("circle_factor", f"must be between 0.5 and 2, got {self.circle_factor!r}"))
        _finite(problems, "carrot", self.carrot, nonnegative=True)
        if isinstance(self.carrot, (int, float)) and self.carrot > 60:
            problems.append(("carrot", f"must be at most 60 s, got {self.carrot!r}"))
        _finite(problems, "loss_rate", self.loss_rate, nonnegative=True, maximum=MAX_LOSS_RATE)
        if self.link is not None and self.link not in LINKS:
            problems.append(("link", f"must be {' or '.join(LINKS)}, got {self.link!r}"))
        _raise_if(problems)

    def turn_radius(self, wind: Wind) -> float:
        """The tightest ground-track circle it can hold all the way round in this wind: at the highest
        ground speed (airspeed + wind) and its bank limit."""
        return (self.airspeed + wind.speed) ** 2 / (9.81 * math.tan(math.radians(self.max_bank)))

    def can_do(self, target: Target, balls: int | None = None) -> bool:
        """Whether the payload allows the target: a camera for identify and scan, a ball left for a drop
        (``balls`` left, the drone's own load by default)."""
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
    fail: float = 0.0
    """Probability that one attempt at it fails (0: it never does)."""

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
            _finite(problems, "radius", self.radius, positive=True, maximum=MAX_SIZE)
        if self.grid is not None:
            if self.kind is not Kind.SCAN:
                problems.append(("grid", "only a scan target has a survey grid"))
            _finite(problems, "grid", self.grid, positive=True, maximum=MAX_SIZE)
        if self.duration is not None:
            _finite(problems, "duration", self.duration, nonnegative=True, maximum=MAX_DURATION)
        _finite(problems, "fail", self.fail, nonnegative=True, maximum=MAX_FAIL)
        _raise_if(problems)

    @property
    def center(self) -> Point:
        """The target's position; for a scan, the middle of its rectangle."""
        if self.kind is Kind.SCAN:
            assert self.sw is not None and self.ne is not None
            return Point((self.sw.x + self.ne.x) / 2.0, (self.sw.y + self.ne.y) / 2.0)
        assert self.position is not None
        return self.position


def wind_problems(drones: Iterable[Drone], wind: Wind) -> list[tuple[str, str]]:
    """(field, reason) for each drone that cannot fly in ``wind`` (above ``MAX_WIND_RATIO`` of its airspeed)."""
    return [(f"drones[id={d.id}].airspeed",
             f"{d.airspeed:g} m/s is too slow for the wind speed {wind.speed:.3g} m/s (a drone flies in winds "
             f"up to {MAX_WIND_RATIO:g} of its airspeed)")
            for d in drones if not wind.speed <= MAX_WIND_RATIO * d.airspeed]


def _cross_check(drones: tuple[Drone, ...], targets: tuple[Target, ...], wind: Wind) -> list[tuple[str, str]]:
    problems: list[tuple[str, str]] = []
    if not drones:
        problems.append(("drones", "the patrol needs at least one drone"))
    seen: set = set()
    for d in drones:
        if d.id in seen:
            problems.append((f"drones[id={d.id}].id", f"duplicate drone id {d.id}"))
        seen.add(d.id)
    problems += wind_problems(drones, wind)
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
        _finite(problems, "ground_alt", self.ground_alt, minimum=GROUND_ALT[0], maximum=GROUND_ALT[1])
        _finite(problems, "height", self.height, positive=True, maximum=MAX_HEIGHT)
        _string(problems, "name", self.name)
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

    def links(self, default: str = "paparazzi") -> dict[int, str]:
        """Each drone's link: its own, else ``default`` (the run's ``--link``); ValueError for a
        default that is no link."""
        if default not in LINKS:
            raise ValueError(f"unknown link {default!r} (expected {' or '.join(LINKS)})")
        return {d.id: d.link or default for d in self.drones}

    def placed(self, default: str = "paparazzi") -> Mission:
        """The same mission with every drone's link written out (``default`` for those it leaves to
        the run): what every process of a run reads, so that they agree on each drone's link."""
        links = self.links(default)
        return replace(self, drones=tuple(replace(d, link=links[d.id]) for d in self.drones))

    def target(self, target_id: str) -> Target:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise KeyError(f"no target {target_id!r} in the mission")
