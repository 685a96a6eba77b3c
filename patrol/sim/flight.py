"""A kinematic fixed-wing and the path follower that flies the timing model's ground paths.

The aircraft holds its airspeed; it turns by banking, the heading rate being g tan(bank) / airspeed,
the bank limited to the drone's ``max_bank``; it climbs and descends at its rates; the wind carries
it. The follower steers it along a path of :class:`~patrol.agents.timing.Line` and
:class:`~patrol.agents.timing.Arc` (the very segments the planner timed): the path's curvature as
feed-forward, cross-track and course errors as feedback, turned into a bank command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..agents.mission import Point, Wind
from ..agents.timing import Arc, Line, Segment

G = 9.81
LOOKAHEAD = 12.0
"""m: a cross-track error of this much asks for a 45 deg cut back towards the path."""
COURSE_GAIN = 1.5
"""1/s: course-error feedback, on top of the path's own turn rate."""
TWO_PI = 2.0 * math.pi


def wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


@dataclass
class Airframe:
    """Where the aircraft is and how it moves: position (m), altitude (m MSL), heading (rad, the
    way the nose points, counter-clockwise from east), bank (rad, > 0 turning left), climb (m/s)."""

    x: float
    y: float
    alt: float
    heading: float = math.pi / 2
    bank: float = 0.0
    climb: float = 0.0
    airspeed: float = 0.0

    def ground_velocity(self, wind: Wind) -> tuple[float, float]:
        return (self.airspeed * math.cos(self.heading) + wind.east,
                self.airspeed * math.sin(self.heading) + wind.north)

    def course_and_speed(self, wind: Wind) -> tuple[float, float]:
        vx, vy = self.ground_velocity(wind)
        return math.atan2(vy, vx), math.hypot(vx, vy)

    def hold_course(self, course: float, wind: Wind) -> None:
        """Point the nose so that the ground track is ``course`` (crabbing into a cross wind)."""
        cross = -wind.east * math.sin(course) + wind.north * math.cos(course)
        self.heading = course - math.asin(max(-1.0, min(1.0, cross / self.airspeed))) if self.airspeed else course

    def bank_for(self, course_rate: float, wind: Wind, max_bank: float) -> float:
        """The bank (saturated) that turns the ground track at ``course_rate`` rad/s in this wind."""
        if self.airspeed <= 0:
            return 0.0
        vx, vy = self.ground_velocity(wind)
        gs2 = vx * vx + vy * vy
        along = self.airspeed + wind.east * math.cos(self.heading) + wind.north * math.sin(self.heading)
        heading_rate = course_rate * gs2 / (self.airspeed * max(along, 1e-6))
        bank = math.atan(heading_rate * self.airspeed / G)
        return max(-max_bank, min(max_bank, bank))

    def step(self, dt: float, wind: Wind) -> None:
        """Fly ``dt`` seconds at constant bank and climb (the turn integrated exactly)."""
        if self.airspeed > 0:
            rate = G * math.tan(self.bank) / self.airspeed
            h0 = self.heading
            h1 = h0 + rate * dt
            if abs(rate) > 1e-9:
                k = self.airspeed / rate
                self.x += k * (math.sin(h1) - math.sin(h0)) + wind.east * dt
                self.y += -k * (math.cos(h1) - math.cos(h0)) + wind.north * dt
            else:
                self.x += (self.airspeed * math.cos(h0) + wind.east) * dt
                self.y += (self.airspeed * math.sin(h0) + wind.north) * dt
            self.heading = wrap(h1)
        self.alt += self.climb * dt


@dataclass
class _Tracker:
    """Progress along one segment: done when the along-track distance (or angle) passes its end."""

    segment: Segment
    progress: float = 0.0
    previous: float = 0.0
    angle: float = 0.0

    @property
    def total(self) -> float:
        s = self.segment
        return s.length if isinstance(s, Line) else abs(s.sweep)

    def start(self, x: float, y: float) -> None:
        s = self.segment
        if isinstance(s, Line):
            self.progress = self._along(x, y)
        else:
            self.angle = math.atan2(y - s.center.y, x - s.center.x)
            self.progress = math.copysign(1.0, s.sweep) * wrap(self.angle - s.start_angle)
        self.previous = self.progress

    def _along(self, x: float, y: float) -> float:
        s = self.segment
        length = s.length
        if length <= 0:
            return 0.0
        return ((x - s.start.x) * (s.end.x - s.start.x) + (y - s.start.y) * (s.end.y - s.start.y)) / length

    def update(self, x: float, y: float) -> None:
        self.previous = self.progress
        s = self.segment
        if isinstance(s, Line):
            self.progress = self._along(x, y)
        else:
            angle = math.atan2(y - s.center.y, x - s.center.x)
            self.progress += math.copysign(1.0, s.sweep) * wrap(angle - self.angle)
            self.angle = angle

    @property
    def done(self) -> bool:
        return self.progress >= self.total - 1e-9

    def crossed_at(self) -> float:
        """Fraction of the last step at which the end was passed (1: at its end)."""
        step = self.progress - self.previous
        if step <= 0:
            return 1.0
        return min(1.0, max(0.0, (self.total - self.previous) / step))

    def command(self, x: float, y: float, course: float, speed: float) -> float:
        """Course rate (rad/s) that brings the track onto the segment and holds it there."""
        s = self.segment
        if isinstance(s, Line):
            length = s.length
            if length <= 0:
                return 0.0
            ux, uy = (s.end.x - s.start.x) / length, (s.end.y - s.start.y) / length
            left = ux * (y - s.start.y) - uy * (x - s.start.x)
            wanted = math.atan2(uy, ux) - math.atan(left / LOOKAHEAD)
            curvature = 0.0
        else:
            side = math.copysign(1.0, s.sweep)
            angle = math.atan2(y - s.center.y, x - s.center.x)
            outside = math.hypot(x - s.center.x, y - s.center.y) - s.radius
            wanted = angle + side * (math.pi / 2 + math.atan(outside / LOOKAHEAD))
            curvature = side / s.radius
        return curvature * speed + COURSE_GAIN * wrap(wanted - course)


@dataclass
class Follower:
    """Flies ``lead`` once (the leg to a task), then ``pattern`` (the task), then, if ``repeat``,
    ``back`` + ``pattern`` over and over, as Paparazzi's eight, circle and survey go on until told.

    :meth:`update` reports what was passed during the last step, each with the fraction of the step
    at which it happened: ``entry`` (the pattern begins), ``lap`` (a whole pattern flown), ``end``.
    """

    lead: tuple[Segment, ...]
    pattern: tuple[Segment, ...] = ()
    repeat: bool = False
    back: tuple[Segment, ...] = ()
    laps: int = 0
    phase: str = "lead"
    index: int = 0
    tracker: _Tracker | None = None

    def _current(self) -> tuple[Segment, ...]:
        return {"lead": self.lead, "pattern": self.pattern, "back": self.back}.get(self.phase, ())

    def begin(self, x: float, y: float) -> list[tuple[str, float]]:
        self.tracker = None
        return self._settle(x, y, 0.0)

    def _settle(self, x: float, y: float, frac: float) -> list[tuple[str, float]]:
        """Move past every segment already done at (x, y); ``frac`` is when the last one ended."""
        events: list[tuple[str, float]] = []
        for _ in range(10000):
            if self.phase == "end":
                return events
            segments = self._current()
            if self.tracker is None:
                if self.index >= len(segments):
                    self._next_phase(events, frac)
                    continue
                self.tracker = _Tracker(segments[self.index])
                self.tracker.start(x, y)
            if not self.tracker.done:
                return events
            self.tracker = None
            self.index += 1
        raise RuntimeError("path follower: no progress (degenerate path)")

    def _next_phase(self, events: list, frac: float) -> None:
        self.index = 0
        if self.phase == "lead":
            self.phase = "pattern" if self.pattern else "end"
            events.append(("entry", frac) if self.pattern else ("end", frac))
        elif self.phase == "pattern":
            self.laps += 1
            events.append(("lap", frac))
            if self.repeat:
                self.phase = "back" if self.back else "pattern"
            else:
                self.phase = "end"
                events.append(("end", frac))
        elif self.phase == "back":
            self.phase = "pattern"

    @property
    def finished(self) -> bool:
        return self.phase == "end"

    @property
    def segment(self) -> Segment | None:
        return self.tracker.segment if self.tracker else None

    def command(self, air: Airframe, wind: Wind) -> float:
        if self.tracker is None:
            return 0.0
        course, speed = air.course_and_speed(wind)
        return self.tracker.command(air.x, air.y, course, speed)

    def update(self, x: float, y: float) -> list[tuple[str, float]]:
        if self.tracker is None:
            return []
        self.tracker.update(x, y)
        if not self.tracker.done:
            return []
        frac = self.tracker.crossed_at()
        self.tracker = None
        self.index += 1
        return self._settle(x, y, frac)

    def along(self, route: Line) -> float | None:
        """Progress (0..1) along ``route`` if it is the segment being flown (a glide; 1 once the path
        is flown), else None."""
        if self.finished:
            return 1.0
        if self.tracker is None or self.tracker.segment is not route:
            return None
        return max(0.0, min(1.0, self.tracker.progress / max(route.length, 1e-9)))

    @property
    def circles(self) -> float:
        """``NavCircleCount()``: whole patterns flown."""
        return float(self.laps)

    def target(self) -> Point | None:
        """Where the current segment leads (the carrot Paparazzi reports in NAV_STATUS)."""
        s = self.segment
        return s.end if s is not None else None


def circle_arc(center: Point, radius: float, start_angle: float, clockwise: bool) -> Arc:
    """A whole circle, starting at ``start_angle``."""
    return Arc(center, radius, start_angle, -TWO_PI if clockwise else TWO_PI)
