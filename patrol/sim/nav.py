"""Paparazzi's fixed-wing navigation and lateral guidance, written from its algorithms.

Where :class:`~patrol.sim.flight.Follower` flies the timing model's own paths, these navigators
steer as Paparazzi's autopilot does (``firmwares/fixedwing/nav.c``, ``modules/nav/nav_survey_rectangle.c``,
the course loop of ``stabilization_attitude.c``), so that the simulator no longer shares the
planner's geometry:

- a route chases a *carrot* on its segment ``CARROT x nominal airspeed`` metres ahead of the
  aircraft's projection (``nav_route_xy``); a direct ``go`` flies at the waypoint itself;
- a stage ends when the aircraft is *approaching* its waypoint (``nav_approaching_xy``): closer than
  ``approaching_time x ground speed``, or past it (the scalar product with the leg turns negative),
  so every corner is cut about one carrot before its waypoint;
- a circle chases a carrot on the circle ``CARROT x airspeed`` ahead (an angle held in
  [pi/16, pi/4]), set on a slightly larger radius, with the pre-bank of the circle's turn once the
  aircraft is within a carrot of it (``nav_circle_XY``); laps count the angle turned the right way;
- the eight is Paparazzi's six-state machine (circle 1, route over the centre, circle 2, back), each
  circle left 10 degrees before its exit bearing is within 10 degrees (``NavQdrCloseTo``);
- ``survey_rectangle`` starts on the sweep nearest the aircraft, routes along it to the edge, then
  half-circles of radius grid/2 round the edge point until the course is within 10 degrees of the
  next sweep's; past the last sweep it turns back shifted by half a grid (Paparazzi's interleave);
- the course loop turns the course error into a roll setpoint (gain x error, scaled by ground speed
  over nominal airspeed in [0.66, 1.5], plus the circle's pre-bank, clamped to the roll limit); the
  roll follows it at a limited rate; the turn is coordinated at the true airspeed (g tan(roll) / va).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..agents.mission import Drone, Point
from ..agents.timing.paths import (AIRSPEED_BOUNDS, CLIMB_THROTTLE_INCREMENT, CRUISE_THROTTLE, DRAG_SLOPE, covered,
                                   next_sweep, sweep_state)
from ..agents.timing import Arc, Line, Segment

G = 9.81
TWO_PI = 2.0 * math.pi
CARROT = 5.0
"""s: Paparazzi's ``CARROT`` (airframe section MISC), the carrot's distance in seconds of nominal airspeed;
also the default approaching time of a ``go``."""
ROLL_RATE = math.radians(90.0)
"""rad/s: how fast the roll follows its setpoint (the attitude loop's authority, an assumption)."""
COURSE_PGAIN = 1.0
"""rad of roll per rad of course error (the magnitude of ``H_CTL_COURSE_PGAIN``)."""
CLOSE = math.radians(10.0)
"""``NavQdrCloseTo`` / ``NavCourseCloseTo``: angles this close are the same."""
EIGHT_EARLY = math.radians(10.0)
"""The eight leaves each circle 10 degrees before its exit bearing (``qdr_out -/+ 10``)."""
SPEED_FACTOR = (0.66, 1.5)
"""Bounds of ground speed / nominal airspeed on the course gain (``speed_depend_nav``)."""


def wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


@dataclass(frozen=True)
class NavParams:
    """What Paparazzi's navigation and course loop need of an airframe."""

    airspeed: float
    """m/s: ``NOMINAL_AIRSPEED``."""
    roll_max: float
    """rad: ``ROLL_MAX_SETPOINT``."""
    carrot: float = CARROT
    roll_rate: float = ROLL_RATE
    course_pgain: float = COURSE_PGAIN

    @classmethod
    def of(cls, drone: Drone, airframe: dict[str, float] | None = None) -> NavParams:
        """From the mission's drone (airspeed, max_bank, carrot: Paparazzi's ``CARROT`` when it has
        none); an airframe file's defines win (``CARROT``, ``ROLL_MAX_SETPOINT``, ``NOMINAL_AIRSPEED``,
        ``COURSE_PGAIN``)."""
        a = airframe or {}
        return cls(airspeed=a.get("NOMINAL_AIRSPEED", drone.airspeed),
                   roll_max=a.get("ROLL_MAX_SETPOINT", math.radians(drone.max_bank)),
                   carrot=a.get("CARROT", drone.carrot or CARROT),
                   course_pgain=abs(a.get("COURSE_PGAIN", COURSE_PGAIN)))

    @property
    def carrot_distance(self) -> float:
        return self.carrot * self.airspeed


class Navigator:
    """One motion stage flown as Paparazzi flies it. Same calls as the path follower: :meth:`begin`,
    :meth:`bank` (before a step), :meth:`update` (after it, returning ``entry``, ``lap``, ``end``
    events with the fraction of the step), ``finished``, ``laps``, ``segment``, :meth:`target`."""

    def __init__(self, params: NavParams):
        self.p = params
        self.laps = 0
        self.finished = False
        self.carrot: Point | None = None
        self.pre_bank = 0.0
        """rad, > 0 to the left: the circle's turn, fed forward."""
        self._gs = params.airspeed
        self._course = 0.0

    # -- what each navigator decides -------------------------------------------------------------

    def _steer(self, x: float, y: float) -> None:
        """Set ``carrot`` (and ``pre_bank``) for the aircraft at (x, y)."""
        raise NotImplementedError

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        """State changes once the aircraft is at (x, y): events."""
        return []

    def begin(self, x: float, y: float) -> list[tuple[str, float]]:
        return []

    def sense(self, course: float, speed: float) -> None:
        """The aircraft's course and ground speed, as the estimator gives them (before :meth:`begin`:
        a stage's first check uses the speed flown, not the nominal airspeed)."""
        self._gs, self._course = speed, course

    @property
    def segment(self) -> Segment | None:
        return None

    def along(self, route: Line) -> float | None:
        """Progress (0..1) along ``route`` if it is being flown (``NavGlide``), else None."""
        return None

    def target(self) -> Point | None:
        """The carrot (what Paparazzi reports as the navigation target)."""
        return self.carrot

    # -- the course loop ---------------------------------------------------------------------------

    def bank(self, x: float, y: float, course: float, speed: float, bank: float, dt: float) -> float:
        """The roll after ``dt`` s of the course loop chasing the carrot from (x, y) at (course,
        ground speed), starting at roll ``bank`` (rad, > 0 left)."""
        self.sense(course, speed)
        self._steer(x, y)
        c = self.carrot
        p = self.p
        wanted = math.atan2(c.y - y, c.x - x) if c is not None else course
        factor = min(SPEED_FACTOR[1], max(SPEED_FACTOR[0], speed / p.airspeed))
        setpoint = self.pre_bank + p.course_pgain * factor * wrap(wanted - course)
        setpoint = max(-p.roll_max, min(p.roll_max, setpoint))
        step = p.roll_rate * dt
        return bank + max(-step, min(step, setpoint - bank))

    def update(self, x: float, y: float) -> list[tuple[str, float]]:
        if self.finished:
            return []
        return self._advance(x, y)


def approaching(x: float, y: float, wp: Point, start: Point, time: float, speed: float) -> bool:
    """``nav_approaching_xy``: within ``time`` x ground speed of ``wp``, or past it seen from
    ``start``; a negative time flies that long beyond it."""
    px, py = wp.x - x, wp.y - y
    lx, ly = wp.x - start.x, wp.y - start.y
    if time < 0:
        leg = math.sqrt(max(lx * lx + ly * ly, 1.0))
        return (lx * px + ly * py) / leg < time * speed
    if px * px + py * py < (time * speed) ** 2:
        return True
    return lx * px + ly * py < 0.0


class Goto(Navigator):
    """``go wp`` (direct: the carrot is the waypoint) or ``go from wp hmode=route`` (the carrot on the
    segment), ending when approaching ``wp`` from ``start``."""

    def __init__(self, params: NavParams, wp: Point, start: Point, route: bool, approaching_time: float):
        super().__init__(params)
        self.wp, self.start, self.route = wp, start, route
        self.approaching_time = approaching_time
        self._line = Line(start, wp)
        self._progress = 0.0

    @property
    def segment(self) -> Segment:
        return self._line

    def along(self, route: Line) -> float | None:
        if not self.route or (route.start, route.end) != (self.start, self.wp):
            return None
        return max(0.0, min(1.0, self._progress))

    def _steer(self, x: float, y: float) -> None:
        if not self.route:
            self.carrot = self.wp
            return
        a, b = self.start, self.wp
        lx, ly = b.x - a.x, b.y - a.y
        leg2 = max(lx * lx + ly * ly, 1.0)
        self._progress = ((x - a.x) * lx + (y - a.y) * ly) / leg2
        ahead = self._progress + self.p.carrot_distance / math.sqrt(leg2)
        self.carrot = Point(a.x + ahead * lx, a.y + ahead * ly)

    def begin(self, x: float, y: float) -> list[tuple[str, float]]:
        self._steer(x, y)
        return self._advance(x, y)

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        if self.route:
            a, b = self.start, self.wp
            lx, ly = b.x - a.x, b.y - a.y
            self._progress = ((x - a.x) * lx + (y - a.y) * ly) / max(lx * lx + ly * ly, 1.0)
        if approaching(x, y, self.wp, self.start, self.approaching_time, self._gs):
            self.finished = True
            return [("end", 1.0)]
        return []


@dataclass
class _Turning:
    """Angle counted round a circle the right way (``nav_circle_radians_no_rewind``)."""

    center: Point
    clockwise: bool
    angle: float | None = None
    turned: float = 0.0

    def count(self, x: float, y: float) -> float:
        """Angle from the centre to (x, y); adds the part turned the circle's way to ``turned``."""
        a = math.atan2(y - self.center.y, x - self.center.x)
        if self.angle is not None:
            d = wrap(a - self.angle) * (-1.0 if self.clockwise else 1.0)
            if d > 0:
                self.turned += d
        self.angle = a
        return a


def circle_carrot(p: NavParams, x: float, y: float, center: Point, radius: float, clockwise: bool,
                  speed: float) -> tuple[Point, float]:
    """``nav_circle_XY``: the carrot on the circle and the pre-bank (rad, > 0 left)."""
    dx, dy = x - center.x, y - center.y
    d2 = dx * dx + dy * dy
    carrot = p.carrot_distance
    near = (radius - carrot) ** 2 <= d2 <= (radius + carrot) ** 2
    pre_bank = math.atan(speed * speed / (G * radius)) * (-1.0 if clockwise else 1.0) if near else 0.0
    ahead = min(math.pi / 4, max(math.pi / 16, carrot / radius))
    alpha = math.atan2(dy, dx) + (-ahead if clockwise else ahead)
    r = radius / math.cos(ahead)
    return Point(center.x + r * math.cos(alpha), center.y + r * math.sin(alpha)), pre_bank


class Circle(Navigator):
    """``circle`` and ``home``: round ``center`` for ever; ``laps`` the whole turns flown the right way."""

    def __init__(self, params: NavParams, center: Point, radius: float, clockwise: bool):
        super().__init__(params)
        self.center, self.radius, self.clockwise = center, radius, clockwise
        self._turning = _Turning(center, clockwise)

    @property
    def segment(self) -> Segment:
        a = self._turning.angle or 0.0
        return Arc(self.center, self.radius, a, -TWO_PI if self.clockwise else TWO_PI)

    def _steer(self, x: float, y: float) -> None:
        self.carrot, self.pre_bank = circle_carrot(self.p, x, y, self.center, self.radius, self.clockwise, self._gs)

    def begin(self, x: float, y: float) -> list[tuple[str, float]]:
        self._turning.count(x, y)
        return []

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        self._turning.count(x, y)
        laps = int(self._turning.turned / TWO_PI)
        events = [("lap", 1.0)] * (laps - self.laps)
        self.laps = laps
        return events

    @property
    def circles(self) -> float:
        """``NavCircleCount()``: turns flown, in fractions."""
        return self._turning.turned / TWO_PI


class Eight(Navigator):
    """``eight center turn_around radius``: circle round ``turn_around`` (c1), the route over the centre,
    round the mirror circle (c2) the other way, back over the centre. The figure's entry (and each
    lap) is a crossing of the centre from c1, near the centre (within a radius: the aircraft is on
    the figure; one that cut across to it without going round c1 flies a whole figure from there
    too; a closed figure takes as long from any of its points)."""

    C1, R1T, RT2, C2, R2T, RT1 = range(6)

    def __init__(self, params: NavParams, center: Point, turn_around: Point, radius: float):
        super().__init__(params)
        r = abs(radius)
        ux, uy = turn_around.x - center.x, turn_around.y - center.y
        d = max(math.hypot(ux, uy), 1.0)
        ux, uy = ux / d, uy / d
        d = min(d, 2 * r)
        self.center, self.radius = center, r
        self.clockwise = radius > 0
        s = radius
        self.c1 = Point(center.x + d * ux, center.y + d * uy)
        self.c2 = Point(center.x - d * ux, center.y - d * uy)
        self.c1_in = Point(self.c1.x - s * uy, self.c1.y + s * ux)
        self.c1_out = Point(self.c1.x + s * uy, self.c1.y - s * ux)
        self.c2_in = Point(self.c2.x - s * uy, self.c2.y + s * ux)
        self.c2_out = Point(self.c2.x + s * uy, self.c2.y - s * ux)
        out = math.atan2(self.c1_out.y - self.c1.y, self.c1_out.x - self.c1.x)
        early = EIGHT_EARLY if self.clockwise else -EIGHT_EARLY
        self.exit1 = out + early
        self.exit2 = out - early
        self.state = self.C1
        self.entered = False
        self._route = (self.c1_out, self.c2_in)

    @property
    def segment(self) -> Segment:
        if self.state in (self.C1, self.C2):
            c = self.c1 if self.state == self.C1 else self.c2
            cw = self.clockwise == (self.state == self.C1)
            return Arc(c, self.radius, math.atan2(self.center.y - c.y, self.center.x - c.x), -TWO_PI if cw else TWO_PI)
        return Line(*self._route)

    def _steer(self, x: float, y: float) -> None:
        if self.state in (self.C1, self.C2):
            first = self.state == self.C1
            c = self.c1 if first else self.c2
            self.carrot, self.pre_bank = circle_carrot(self.p, x, y, c, self.radius, self.clockwise == first, self._gs)
            return
        self.pre_bank = 0.0
        a, b = self._route
        lx, ly = b.x - a.x, b.y - a.y
        leg2 = max(lx * lx + ly * ly, 1.0)
        ahead = ((x - a.x) * lx + (y - a.y) * ly) / leg2 + self.p.carrot_distance / math.sqrt(leg2)
        self.carrot = Point(a.x + ahead * lx, a.y + ahead * ly)

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        s = self.state
        events: list[tuple[str, float]] = []
        if s == self.C1 and abs(wrap(math.atan2(y - self.c1.y, x - self.c1.x) - self.exit1)) < CLOSE:
            self.state, self._route = self.R1T, (self.c1_out, self.c2_in)
        elif s == self.R1T and approaching(x, y, self.center, self.c1_out, 0.0, self._gs):
            self.state = self.RT2
            on_figure = math.hypot(x - self.center.x, y - self.center.y) < self.radius
            if on_figure and self.entered:
                self.laps += 1
                events.append(("lap", 1.0))
            elif on_figure:
                self.entered = True
                events.append(("entry", 1.0))
        elif s == self.RT2 and approaching(x, y, self.c2_in, self.c1_out, self.p.carrot, self._gs):
            self.state = self.C2
        elif s == self.C2 and abs(wrap(math.atan2(y - self.c2.y, x - self.c2.x) - self.exit2)) < CLOSE:
            self.state, self._route = self.R2T, (self.c2_out, self.c1_in)
        elif s == self.R2T and approaching(x, y, self.center, self.c2_out, 0.0, self._gs):
            self.state = self.RT1
        elif s == self.RT1 and approaching(x, y, self.c1_in, self.c2_out, self.p.carrot, self._gs):
            self.state = self.C1
        return events


class Survey(Navigator):
    """``survey_rectangle wp1 wp2 grid`` (NS) as ``nav_survey_rectangle``; the task's entry is the
    first sweep's start edge, each lap the moment the sweeps flown cover the rectangle."""

    def __init__(self, params: NavParams, sw: Point, ne: Point, grid: float, x: float, y: float, course: float | None):
        super().__init__(params)
        self.west, self.south, self.east, self.north = sw.x, sw.y, ne.x, ne.y
        self.grid = grid
        x0 = min(max(x, self.west + grid / 2), self.east - grid / 2)
        bearing = (math.pi / 2 - course) % TWO_PI if course is not None else 0.0
        south = y > self.north or (y > self.south and math.pi / 2 < bearing < 3 * math.pi / 2)
        self.x0 = x0
        self.from_y, self.to_y = (self.north, self.south) if south else (self.south, self.north)
        self.shift = grid
        self.uturn = False
        self.turn_center = Point(x0, self.from_y)
        self.turn_radius = grid / 2
        self.entered = False
        self._swept: list[float] = []
        """The sweeps flown since the last lap."""
        self._states = {sweep_state(x0, self.shift)}

    @property
    def going_north(self) -> bool:
        return self.to_y > self.from_y

    @property
    def segment(self) -> Segment:
        if self.uturn:
            return Arc(self.turn_center, self.turn_radius, 0.0, -math.pi if self._clockwise() else math.pi)
        return Line(Point(self.x0, self.from_y), Point(self.x0, self.to_y))

    def _clockwise(self) -> bool:
        # Paparazzi's survey_radius: shift / 2, negated when the next sweep goes north; > 0 is clockwise.
        r = self.shift / 2 * (-1.0 if self.going_north else 1.0)
        return r > 0

    def _steer(self, x: float, y: float) -> None:
        if self.uturn:
            self.carrot, self.pre_bank = circle_carrot(self.p, x, y, self.turn_center, self.turn_radius,
                                                       self._clockwise(), self._gs)
            return
        self.pre_bank = 0.0
        dy = self.to_y - self.from_y
        leg = max(abs(dy), 1.0)
        ahead = (y - self.from_y) / dy + self.p.carrot_distance / leg
        self.carrot = Point(self.x0, self.from_y + ahead * dy)

    def begin(self, x: float, y: float) -> list[tuple[str, float]]:
        return self._advance(x, y)

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        events: list[tuple[str, float]] = []
        if self.uturn:
            wanted = math.pi / 2 if self.going_north else -math.pi / 2
            if abs(wrap(self._course - wanted)) < CLOSE:
                self.uturn = False
            return events
        north = self.going_north
        if not self.entered and ((north and y >= self.from_y) or (not north and y <= self.from_y)) \
                and abs(x - self.x0) < self.grid / 2:
            self.entered = True
            events.append(("entry", 1.0))
        if (north and y < self.north) or (not north and y > self.south):
            return events
        if self.entered:
            self._swept.append(self.x0)
        whole = self.entered and covered(self._swept, self.west, self.east, self.grid)
        x0, self.shift = next_sweep(self.x0, self.shift, self.west, self.east)
        self.x0 = x0
        state = sweep_state(x0, self.shift)
        # Covered, or the next sweep is one flown already (so all it ever sweeps is swept): a lap.
        if whole or (self.entered and state in self._states):
            self.laps += 1
            events.append(("lap", 1.0))
            self._swept = []
            self._states = set()
        self._states.add(state)
        self.from_y, self.to_y = self.to_y, self.from_y
        self.turn_center = Point(x0 - self.shift / 2, self.from_y)
        self.turn_radius = abs(self.shift) / 2
        self.uturn = True
        return events


def read_airframe(path: str | Path) -> dict[str, float]:
    """The numeric ``<define name= value=>`` of a Paparazzi airframe file (also found inside a
    ``.log``, whose configuration embeds the airframe: the first one there), by name; the last
    definition wins. Attribute names are read case-blind (``NAME``/``VALUE`` in the 2014 logs) and
    raw ``&&``, ``<``, ``>`` in values are tolerated, as the logs hold them."""
    import re
    import xml.etree.ElementTree as ET

    from ..agents.flightplan import escape_raw

    text = Path(path).read_text(encoding="utf-8", errors="replace")
    found = re.search(r"<airframe\b.*?</airframe\s*>", text, re.S | re.I)
    if found is None:
        raise ValueError(f"{path}: no <airframe> in it")
    try:
        airframe = ET.fromstring(escape_raw(found.group(0)))
    except ET.ParseError as e:
        raise ValueError(f"{path}: not an airframe file: {e}") from None
    out: dict[str, float] = {}
    for d in airframe.iter():
        if d.tag.lower() != "define":
            continue
        attrs = {k.lower(): v for k, v in d.attrib.items()}
        name, value = attrs.get("name"), attrs.get("value")
        if not name or value is None:
            continue
        try:
            number = float(value)
        except ValueError:
            continue
        if attrs.get("unit") in ("deg", "degree") and name.endswith(("SETPOINT", "BANK")):
            number = math.radians(number)
        out[name] = number
    return out


OVAL_EARLY = math.radians(15.0)
"""The oval leaves each half circle 15 degrees before its exit bearing (``qdr_anticipation``)."""


class Oval(Navigator):
    """``oval p1 p2 radius`` as ``nav_oval``: the route p1 -> p2 is one side; the half circles turn
    round centres a radius to the side of p2 and of p1 (clockwise iff radius > 0, on the side the turn
    goes), joined by the opposite side two radii off. Four states, from the half circle next to p1
    (``OC2``, Paparazzi's initial state): each half circle left when the bearing from its centre is
    within 10 degrees of 15 degrees before its exit, each side flown with the carrot until
    approaching its end (``CARROT``). ``laps`` is ``nav_oval_count``, one more at the end of each
    opposite side; the figure's entry is the first start of the p1 -> p2 side."""

    OR12, OC2, OR21, OC1 = range(4)

    def __init__(self, params: NavParams, p1: Point, p2: Point, radius: float):
        super().__init__(params)
        # The generator calls Oval(p1, p2) = nav_oval(p2, p1): Paparazzi's "p1" is the plan's p2.
        ux, uy = p2.x - p1.x, p2.y - p1.y
        d = math.hypot(ux, uy)
        ux, uy = (ux / d, uy / d) if d > 1e-6 else (1.0, 0.0)
        r = -radius  # nav_oval's own sign: the centres are r to the left of p1 -> p2
        self.p1, self.p2 = p1, p2
        self.radius = abs(radius)
        self.clockwise = radius > 0
        self.c2 = Point(p2.x - r * uy, p2.y + r * ux)
        self.out2 = Point(p2.x - 2 * r * uy, p2.y + 2 * r * ux)
        self.in1 = Point(p1.x - 2 * r * uy, p1.y + 2 * r * ux)
        self.c1 = Point(p1.x - r * uy, p1.y + r * ux)
        early = OVAL_EARLY if self.clockwise else -OVAL_EARLY
        self.exit1 = math.atan2(p1.y - self.c1.y, p1.x - self.c1.x) + early
        self.exit2 = math.atan2(self.out2.y - self.c2.y, self.out2.x - self.c2.x) + early
        self.state = self.OC2
        self.entered = False
        self._turning = _Turning(self.c1, self.clockwise)

    @property
    def segment(self) -> Segment:
        if self.state in (self.OC1, self.OC2):
            c = self._turning.center
            return Arc(c, self.radius, self._turning.angle or 0.0, -math.pi if self.clockwise else math.pi)
        return Line(*self._route())

    def _route(self) -> tuple[Point, Point]:
        return (self.p1, self.p2) if self.state == self.OR21 else (self.out2, self.in1)

    @property
    def circles(self) -> float:
        """``NavCircleCount()``: the turns of the current half circle (each state starts a stage)."""
        return self._turning.turned / TWO_PI

    def _steer(self, x: float, y: float) -> None:
        if self.state in (self.OC1, self.OC2):
            self.carrot, self.pre_bank = circle_carrot(self.p, x, y, self._turning.center, self.radius,
                                                       self.clockwise, self._gs)
            return
        self.pre_bank = 0.0
        a, b = self._route()
        lx, ly = b.x - a.x, b.y - a.y
        leg2 = max(lx * lx + ly * ly, 1.0)
        ahead = ((x - a.x) * lx + (y - a.y) * ly) / leg2 + self.p.carrot_distance / math.sqrt(leg2)
        self.carrot = Point(a.x + ahead * lx, a.y + ahead * ly)

    def _to(self, state: int) -> None:
        """Next state (``InitStage``: the half circle's count starts again)."""
        self.state = state
        self._turning = _Turning(self.c1 if state == self.OC2 else self.c2, self.clockwise)

    def _advance(self, x: float, y: float) -> list[tuple[str, float]]:
        s = self.state
        events: list[tuple[str, float]] = []
        if s in (self.OC1, self.OC2):
            angle = self._turning.count(x, y)
            exit_ = self.exit1 if s == self.OC2 else self.exit2
            if abs(wrap(angle - exit_)) < CLOSE:
                self._to(self.OR21 if s == self.OC2 else self.OR12)
                if s == self.OC2 and not self.entered:
                    self.entered = True
                    events.append(("entry", 1.0))
        elif s == self.OR21 and approaching(x, y, self.p2, self.p1, self.p.carrot, self._gs):
            self._to(self.OC1)
        elif s == self.OR12 and approaching(x, y, self.in1, self.out2, self.p.carrot, self._gs):
            self._to(self.OC2)
            self.laps += 1
            events.append(("lap", 1.0))
        return events


PITCH_OF_VZ_PGAIN = 0.05
"""``AUTO_THROTTLE_PITCH_OF_VZ_PGAIN``'s default: rad of pitch per m/s of climb setpoint."""
AIRSPEED_LOOPS = ("AIRSPEED_PGAIN", "AUTO_AIRSPEED_PGAIN", "AUTO_THROTTLE_OF_AIRSPEED_PGAIN",
                  "AUTO_PITCH_OF_AIRSPEED_PGAIN")
"""Gains of an airspeed loop (energy control, guidance_v with ``USE_AIRSPEED``): an airframe with one
of them non-zero holds its airspeed in climbs and descents."""


@dataclass
class AutoThrottle:
    """Paparazzi's auto-throttle (``v_ctl_climb_auto_throttle_loop``, no airspeed sensor) and what it
    does to the airspeed. The throttle is the cruise throttle plus the climb increment times the climb
    setpoint, the pitch the climb setpoint times ``PITCH_OF_VZ_PGAIN``; the climb itself is held (the
    loop's error terms vanish). The airspeed follows the energy balance: full throttle climbs at the
    drone's climb rate at the nominal airspeed, so a climb the increment does not pay for is paid
    from the airspeed (below the nominal in a climb, above it in a descent), and drag brings it back
    to the nominal in level flight."""

    nominal: float
    """m/s: the drone's airspeed, flown level at the cruise throttle."""
    climb_rate: float
    """m/s: the drone's climb at full throttle and nominal airspeed."""
    cruise_throttle: float = CRUISE_THROTTLE
    climb_throttle_increment: float = CLIMB_THROTTLE_INCREMENT
    pitch_of_vz: float = PITCH_OF_VZ_PGAIN
    minimum: float = 0.0
    maximum: float = math.inf
    held: bool = False
    """The airframe has an airspeed loop: the airspeed stays as it is."""
    throttle: float = 0.0
    """The last throttle (0..1)."""
    pitch: float = 0.0
    """The last pitch command (rad)."""

    @classmethod
    def of(cls, drone: Drone, airframe: dict[str, float] | None = None) -> AutoThrottle:
        """From the drone (airspeed, climb rate) and an airframe file's defines, where it gives them."""
        a = airframe or {}
        nominal = drone.airspeed
        cruise = min(0.95, max(0.05, a.get("AUTO_THROTTLE_NOMINAL_CRUISE_THROTTLE", CRUISE_THROTTLE)))
        return cls(nominal, drone.climb_rate, cruise,
                   a.get("AUTO_THROTTLE_CLIMB_THROTTLE_INCREMENT", CLIMB_THROTTLE_INCREMENT),
                   a.get("AUTO_THROTTLE_PITCH_OF_VZ_PGAIN", PITCH_OF_VZ_PGAIN),
                   a.get("MINIMUM_AIRSPEED", AIRSPEED_BOUNDS[0] * nominal),
                   a.get("MAXIMUM_AIRSPEED", AIRSPEED_BOUNDS[1] * nominal),
                   held=any(a.get(k, 0.0) > 0 for k in AIRSPEED_LOOPS))

    def airspeed(self, speed: float, climb: float, throttle: float | None, dt: float) -> float:
        """The airspeed after ``dt`` s at ``climb`` m/s from ``speed``, at the given throttle
        (``vmode=throttle``) or the auto-throttle's (None)."""
        if throttle is None:
            throttle = self.cruise_throttle + self.climb_throttle_increment * climb
            self.pitch = self.pitch_of_vz * climb
        self.throttle = min(1.0, max(0.0, throttle))
        if self.held:
            return speed
        power = self.climb_rate / (1.0 - self.cruise_throttle) * (self.throttle - self.cruise_throttle)
        excess = power - climb - DRAG_SLOPE * (speed - self.nominal)
        speed += G / max(speed, 1.0) * excess * dt
        return min(self.maximum, max(self.minimum, speed))
