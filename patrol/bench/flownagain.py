"""``patrol bench flown-again``: a real Paparazzi flight flown again in the simulator.

The ``.log`` of a flight holds the aircraft's flight plan (the generator's dump) and its airframe;
the ``.data`` holds what it did. :func:`read_flight` takes both; :func:`fly_again` flies the plan in
the simulator (``nav="paparazzi"``, the airframe's defines) from where the aircraft was when it
entered AUTO2, with the log's wind (the server's estimate the ground uplinked, WIND_INFO), its true
airspeed (the GPS wind triangle's where the track turns, else the pitot's corrected by its ratio to
it), its fastest roll (ATTITUDE), the same blocks at the same times (the aircraft's block changes,
uplinked or its own exceptions, seen in NAVIGATION and in the uplinked BLOCK lines; a datalink loss
the log shows is a link loss of the simulated aircraft) and the uplinked MOVE_WP. :func:`compare`
then sets what the aircraft really did beside what the simulated one did: each circle lap (a turn
round the circle's centre, from one crossing of the bearing it started on to the next), each route
segment (stage start to stage end, timed as :mod:`patrol.logs.stages` does; block entries and
stages begun off the previous leg listed but not in the means), and the ground track (the mean
distance between the two at the GPS fixes' times, per block).

Positions are the flight plan's x/y: metres east and north of the navigation reference in its UTM
zone (NAVIGATION_REF), as the firmware navigates.
"""

from __future__ import annotations

import math
import re
import statistics
import tempfile
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import TextIO

import numpy as np
from pyproj import Transformer

from ..agents.flightplan import FlightPlan, Stage, read_flight_plan
from ..agents.mission import Drone, Point, Wind
from ..agents.missionfile import default_mission
from ..logs.reader import Log
from ..logs.realflights import ENTRY, EXCLUSIONS, OFF_LEG, course_span, wind_triangle
from ..logs.stages import COURSE_CLOSE, course_off, stage_end, window
from ..sim.nav import Circle, read_airframe
from ..sim.scenario import Scenario, WindChange
from ..sim.simulator import Simulator

AUTO2 = 2
"""PPRZ_MODE ap_mode index of AUTO2 (MANUAL AUTO1 AUTO2 HOME NOGPS FAILSAFE)."""
SAMPLE = 0.5
"""s: the simulated track is sampled this often (the GPS gives about 2 fixes a second)."""
TARGET = 5.0
"""%: the mean lap and segment error the simulator should stay within."""
MATCH = 10.0
"""s: a simulated lap or segment starting this close to a real one (same block) is its twin."""
DATALINK_LOST = 10.0
"""s: ``datalink_time > 10``, when the plan's exception sends the aircraft to its comms-hold block."""
AIRSPEED_WINDOW = 60.0
"""s: the true airspeed flown is the pitot's mean over this window round each moment, over its calibration."""
SAME_PLACE = 1.0
"""m: a SEGMENT's ends this close to a stage's waypoints name that stage (the waypoints the log
reports, WP_MOVED, are rounded differently)."""
SHARED_LOG = "data/paparazzi/logs/14_07_20__18_46_01.log"


@cache
def _to_utm(zone: int) -> Transformer:
    return Transformer.from_crs("EPSG:4326", f"EPSG:{32600 + zone}", always_xy=True)


@dataclass(frozen=True)
class Fix:
    """A GPS fix in plan coordinates: time (s of the log), x, y (m), course (rad, counter-clockwise
    from east), ground speed (m/s)."""

    t: float
    x: float
    y: float
    course: float
    speed: float


@dataclass
class Flight:
    """What a log says of one aircraft's flight."""

    ac_id: str
    plan_path: Path
    """The flight plan of the ``.log`` (the generator's dump), written out to be read and flown."""
    plan: FlightPlan
    airframe: dict[str, float]
    ref: tuple[float, float, int]
    """NAVIGATION_REF: UTM east, north (m) and zone of the plan's origin."""
    ground_alt: float
    fixes: list[Fix] = field(default_factory=list)
    navigation: list[tuple[float, int, int]] = field(default_factory=list)
    """(t, block, stage) of each NAVIGATION."""
    uplinked_blocks: list[tuple[float, int]] = field(default_factory=list)
    moves: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    """Uplinked MOVE_WP: (t, waypoint id, x, y, alt)."""
    moved: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    """The aircraft's WP_MOVED reports: (t, waypoint id, x, y, alt)."""
    winds: list[tuple[float, float, float]] = field(default_factory=list)
    """WIND_INFO uplinked: (t, east, north), the vector the air moves to."""
    roll: list[tuple[float, float]] = field(default_factory=list)
    """ATTITUDE: (t, phi in rad)."""
    segments: list[tuple[float, tuple[float, float, float, float]]] = field(default_factory=list)
    """(t, (x1, y1, x2, y2)) of each SEGMENT: the route the aircraft was on."""
    pitot: list[tuple[float, float]] = field(default_factory=list)
    """AIRSPEED: (t, the pitot's airspeed)."""
    auto2: tuple[float, float] = (0.0, 0.0)
    """The first AUTO2 span: (entered, left)."""

    def xy(self, east: float, north: float) -> tuple[float, float]:
        return east - self.ref[0], north - self.ref[1]

    def block_changes(self) -> list[tuple[float, int]]:
        """When the aircraft changed block during AUTO2, and to which: the first uplinked BLOCK to
        it between the last NAVIGATION of the old block and the first of the new one, else the
        middle of that gap (its own exception)."""
        start, end = self.auto2
        out: list[tuple[float, int]] = []
        previous: tuple[float, int] | None = None
        for t, block, _ in self.navigation:
            if previous is not None and block != previous[1] and start <= t <= end:
                up = [u for u, b in self.uplinked_blocks if b == block and previous[0] < u <= t]
                out.append((up[0] if up else (previous[0] + t) / 2, block))
            previous = (t, block)
        return out

    def block_at(self, t: float) -> int:
        """The block the aircraft was in at ``t`` (from NAVIGATION and the changes)."""
        first = next((b for u, b, _ in self.navigation if u >= self.auto2[0]), 0)
        block = first
        for u, b in self.block_changes():
            if u > t:
                break
            block = b
        return block

    def true_airspeed(self) -> tuple[float, float]:
        """(mean true airspeed from the GPS wind triangle, the pitot's mean over it) during AUTO2."""
        start, end = self.auto2
        winds = [t for t, _, _ in self.winds]
        air = []
        for f in self.fixes:
            if start <= f.t <= end and f.speed > 3.0:
                i = bisect_right(winds, f.t) - 1
                e, n = (self.winds[i][1], self.winds[i][2]) if i >= 0 else (0.0, 0.0)
                air.append(math.hypot(f.speed * math.cos(f.course) - e, f.speed * math.sin(f.course) - n))
        pitot = [v for t, v in self.pitot if start <= t <= end]
        if not air or not pitot:
            raise ValueError("no GPS fixes or airspeed readings during AUTO2: no true airspeed")
        return statistics.fmean(air), statistics.fmean(pitot)


def _section(text: str, tag: str, after: int = 0) -> tuple[int, int]:
    m = re.compile(rf"<{tag}\b.*?</{tag}\s*>", re.S | re.I).search(text, after)
    if m is None:
        raise ValueError(f"no <{tag}> in it")
    return m.start(), m.end()


def read_flight(path: str | Path, ac_id: str | None = None, workdir: str | Path | None = None) -> Flight:
    """The flight of ``ac_id`` (default: the aircraft with the most GPS fixes) in the log at ``path``;
    its flight plan is written into ``workdir`` (default: a new temporary folder). ValueError with
    a readable reason when the log lacks what a replay needs."""
    path = Path(path)
    log = Log.open(path)
    text = path.with_suffix(".log").read_text(encoding="utf-8", errors="replace")
    fixes: dict[str, int] = {}
    for r in log.records(("GPS",)):
        fixes[r.ac_id] = fixes.get(r.ac_id, 0) + 1
    if ac_id is None:
        if not fixes:
            raise ValueError(f"{path}: no GPS fix of any aircraft")
        ac_id = max(fixes, key=fixes.__getitem__)
    m = re.search(rf'<aircraft\b[^>]*\bac_id="{re.escape(ac_id)}"', text, re.I)
    if m is None:
        raise ValueError(f"{path}: no aircraft {ac_id} in its configuration")
    try:
        a0, a1 = _section(text, "aircraft", m.start())
        p0, p1 = _section(text[a0:a1], "flight_plan")
    except ValueError as e:
        raise ValueError(f"{path}, aircraft {ac_id}: {e}") from None
    folder = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="flown-again-"))
    plan_path = folder / f"flight_plan_{ac_id}.xml"
    plan_path.write_text(text[a0:a1][p0:p1], encoding="utf-8")
    airframe_path = folder / f"airframe_{ac_id}.xml"
    airframe_path.write_text(text[a0:a1], encoding="utf-8")
    flight = Flight(ac_id, plan_path, read_flight_plan(plan_path), read_airframe(airframe_path),
                    (0.0, 0.0, 0), 0.0)
    _fill(flight, log)
    return flight


def _fill(f: Flight, log: Log) -> None:
    names = ("NAVIGATION_REF", "GPS", "NAVIGATION", "BLOCK", "MOVE_WP", "WP_MOVED", "WIND_INFO", "AIRSPEED",
             "PPRZ_MODE", "SEGMENT", "ATTITUDE")
    auto2: list[float] = []
    for r in log.records(names):
        if r.ac_id != f.ac_id:
            continue
        n = r.name
        if n == "NAVIGATION_REF":
            f.ref = (r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("utm_zone"))
            f.ground_alt = r.get("ground_alt", "m", default=f.plan.ground_alt)
        elif f.ref[2] == 0:
            continue  # nothing has a place before the first reference
        elif n == "GPS" and r.get("mode") == 3:
            x, y = f.xy(r.get("utm_east", "m"), r.get("utm_north", "m"))
            course = math.pi / 2 - math.radians(r.get("course", "deg"))
            f.fixes.append(Fix(r.time, x, y, course, r.get("speed", "m/s")))
        elif n == "NAVIGATION":
            f.navigation.append((r.time, r.get("cur_block"), r.get("cur_stage")))
        elif n == "BLOCK":
            f.uplinked_blocks.append((r.time, r.get("block_id")))
        elif n == "MOVE_WP":
            e, no = _to_utm(f.ref[2]).transform(r.get("lon") * 1e-7, r.get("lat") * 1e-7)  # e-7deg: no units.xml entry
            f.moves.append((r.time, r.get("wp_id"), *f.xy(e, no), r.get("alt", "m")))
        elif n == "WP_MOVED":
            f.moved.append((r.time, r.get("wp_id"), *f.xy(r.get("utm_east", "m"), r.get("utm_north", "m")),
                            r.get("alt", "m")))
        elif n == "WIND_INFO":
            f.winds.append((r.time, r.get("east", "m/s"), r.get("north", "m/s")))
        elif n == "AIRSPEED":
            f.pitot.append((r.time, r.get("airspeed", "m/s")))
        elif n == "ATTITUDE":
            f.roll.append((r.time, r.get("phi", "rad")))
        elif n == "SEGMENT":
            f.segments.append((r.time, tuple(r.get(k, "m") for k in (  # type: ignore[misc]
                "segment_east_1", "segment_north_1", "segment_east_2", "segment_north_2"))))
        elif n == "PPRZ_MODE":
            mode = r.get("ap_mode")
            if mode == AUTO2 and not auto2:
                auto2.append(r.time)
            elif mode != AUTO2 and len(auto2) == 1:
                auto2.append(r.time)
    if f.ref[2] == 0:
        raise ValueError(f"{log.data}: no NAVIGATION_REF of aircraft {f.ac_id}")
    if not auto2:
        raise ValueError(f"{log.data}: aircraft {f.ac_id} never flew in AUTO2")
    f.auto2 = (auto2[0], auto2[1] if len(auto2) > 1 else f.fixes[-1].t)


# ------------------------------------------------------------------------------------------------
# The flight flown again.


@dataclass(frozen=True)
class Sample:
    """The simulated aircraft at ``t`` (s of the log): where, in which block and stage, and the
    circle it was flying round if any (centre x, y, radius, clockwise)."""

    t: float
    x: float
    y: float
    block: int
    stage: int
    circle: tuple[float, float, float, bool] | None


@dataclass
class Replay:
    """A flight flown again: the simulated track, the simulator's journal (on the log's clock) and
    what the replay applied."""

    flight: Flight
    airspeed: float
    """m/s: the true airspeed flown (the GPS wind triangle's mean during AUTO2)."""
    pitot_factor: float
    """The pitot's mean reading over the true airspeed's."""
    roll_rate: float | None = None
    """rad/s: the roll rate flown (:func:`roll_rate`; None: the simulator's own)."""
    samples: list[Sample] = field(default_factory=list)
    stages: list[tuple[float, int, int]] = field(default_factory=list)
    """(t, block, stage no) of each stage the simulated aircraft began (block entries included)."""
    applied: list[tuple[float, str, tuple]] = field(default_factory=list)
    """(t, "block" / "move" / "wind" / "airspeed", detail) as the replay applied them."""


def _mission(flight: Flight, airspeed: float, wind: Wind):
    home = flight.plan.waypoint("HOME")
    bank = min(80.0, max(5.0, math.degrees(flight.airframe.get("ROLL_MAX_SETPOINT", math.radians(45.0)))))
    drone = Drone(int(flight.ac_id), airspeed=airspeed, endurance=4 * 3600.0, camera=False, max_bank=bank)
    return replace(default_mission(), lat0=flight.plan.lat0, lon0=flight.plan.lon0, home=Point(home.x, home.y),
                   ground_alt=flight.ground_alt, drones=(drone,), targets=(), wind=wind, name="flown again")


def _at(fixes: list[Fix], t: float) -> Fix:
    """The fix at ``t``, interpolated between the two around it."""
    i = bisect_right([f.t for f in fixes], t)
    if i == 0 or i == len(fixes):
        return fixes[min(i, len(fixes) - 1)]
    a, b = fixes[i - 1], fixes[i]
    k = (t - a.t) / (b.t - a.t) if b.t > a.t else 0.0
    return Fix(t, a.x + k * (b.x - a.x), a.y + k * (b.y - a.y), a.course + k * math.remainder(b.course - a.course,
               2 * math.pi), a.speed + k * (b.speed - a.speed))


def _airspeeds(flight: Flight, factor: float) -> list[tuple[float, float]]:
    """The true airspeed every AIRSPEED_WINDOW s of AUTO2: the GPS wind triangle's of the fixes within
    half a window when their courses span half a turn or more (a circle, the square route), else the
    pitot's mean round then over ``factor``. The pitot's ratio to the true airspeed is not one number
    (1.11-1.14 in the 2014 flight's circles and route, 1.07 over the whole flight in the uplinked wind)."""
    start, end = flight.auto2
    out = []
    t = start + AIRSPEED_WINDOW
    while t < end:
        ground = [(f.speed * math.cos(f.course), f.speed * math.sin(f.course)) for f in flight.fixes
                  if abs(f.t - t) <= AIRSPEED_WINDOW / 2 and f.speed > 3.0]
        near = [v for u, v in flight.pitot if abs(u - t) <= AIRSPEED_WINDOW / 2]
        if course_span(ground) >= math.pi:
            out.append((t, wind_triangle(ground)[1]))
        elif near:
            out.append((t, statistics.fmean(near) / factor))
        t += AIRSPEED_WINDOW
    return out


def roll_rate(flight: Flight) -> float | None:
    """rad/s: the fastest roll the log's ATTITUDE shows during AUTO2 (between messages less than a
    second apart), the simulated aircraft's roll rate: in its corners the 2014 aircraft was asked to
    roll 40-50 degrees within a second and never rolled faster than about 30 degrees a second, where
    the simulator assumes 90 (:data:`~patrol.sim.nav.ROLL_RATE`). None without ATTITUDE."""
    start, end = flight.auto2
    att = [(t, phi) for t, phi in flight.roll if start <= t <= end]
    rates = [abs(b - a) / (u - t) for (t, a), (u, b) in zip(att, att[1:]) if 0 < u - t < 1.0]
    return max(rates) if rates else None


def fly_again(flight: Flight, airspeed: float | None = None, *, sample: float = SAMPLE) -> Replay:
    """Fly ``flight``'s plan again from where it entered AUTO2 until it left it, with its wind, its
    block changes and its uplinked waypoint moves at the same times; ``airspeed`` (m/s) instead of
    the true airspeed of the GPS wind triangle."""
    start, end = flight.auto2
    true, pitot = flight.true_airspeed()
    speed = airspeed if airspeed is not None else true
    winds = [(t, Wind(e, n)) for t, e, n in flight.winds]
    first = next((w for t, w in reversed(winds) if t <= start), winds[0][1] if winds else Wind())
    changes = tuple(WindChange(t - start, w) for t, w in winds if start < t <= end)
    sim = Simulator(_mission(flight, speed, first), Scenario(winds=changes), flight.plan_path, nav="paparazzi",
                    airframe=flight.airframe)
    # The log's blocks are imposed: the plan's own exceptions (datalink, battery, boundary), which
    # the real aircraft took or not on inputs the log does not fully hold, are the log's block changes.
    sim.compiled.exceptions.clear()
    for exceptions in sim.compiled.block_exceptions:
        exceptions.clear()
    replay = Replay(flight, speed, pitot / true, roll_rate(flight))
    ac_id = flight.ac_id
    a = sim.aircraft[ac_id].aircraft
    if replay.roll_rate is not None:
        a.nav_params = replace(a.nav_params, roll_rate=replay.roll_rate)
    for t, wp, x, y, alt in flight.moved:  # the waypoints where the aircraft had them
        if t <= start and wp in a.waypoints:
            a.waypoints[wp] = [x, y, alt]
    a.ground_alt = flight.ground_alt
    a.variables["kill_throttle"] = 0.0
    fix = _at(flight.fixes, start)
    a.air.x, a.air.y = fix.x, fix.y
    a.air.alt = flight.ground_alt + sim.mission.height
    a.air.airspeed = speed
    a.air.hold_course(fix.course, first)
    a.on_ground = False
    sim.handle(f"replay JUMP_TO_BLOCK {ac_id} {flight.block_at(start)}")
    events: list[tuple[float, str, tuple]] = [(t, "block", (b,)) for t, b in flight.block_changes() if start < t < end]
    events += [(t, "move", (wp, x, y, alt)) for t, wp, x, y, alt in flight.moves if start < t < end]
    if airspeed is None:
        events += [(t, "airspeed", (v,)) for t, v in _airspeeds(flight, replay.pitot_factor)]
    events.sort(key=lambda e: e[0])
    frame = sim.plan.frame
    t = start
    seen = 0
    while t < end - 1e-9:
        nxt = min(t + sample, end, events[0][0] if events else math.inf)
        sim.advance(nxt - start)
        t = nxt
        while events and events[0][0] <= t + 1e-9:
            _, what, detail = events.pop(0)
            if what == "block":
                sim.handle(f"replay JUMP_TO_BLOCK {ac_id} {detail[0]}")
            elif what == "airspeed":
                a.air.airspeed = detail[0]
            else:
                wp, x, y, alt = detail
                lat, lon = frame.to_latlon(x, y)
                sim.handle(f"replay MOVE_WAYPOINT {ac_id} {wp} {lat:.9f} {lon:.9f} {alt}")
            replay.applied.append((t, what, detail))
        f = a.motion.follower if a.motion is not None else None
        circle = (f.center.x, f.center.y, f.radius, f.clockwise) if isinstance(f, Circle) else None
        replay.samples.append(Sample(t, a.air.x, a.air.y, a.block, a.stage, circle))
        for jt, k, kind, info in sim.journal[seen:]:
            if k == a.drone.id and kind in ("block", "stage"):
                replay.stages.append((jt + start, info[0], 0 if kind == "block" else info[1]))
        seen = len(sim.journal)
    replay.applied += [(w.at + start, "wind", (w.wind.east, w.wind.north)) for w in changes]
    return replay


# ------------------------------------------------------------------------------------------------
# Real against simulated.


@dataclass(frozen=True)
class Row:
    """One lap or route segment: real and simulated durations (s) from the real one's start."""

    kind: str
    """``lap`` or ``segment``."""
    block: int
    what: str
    """The circle's waypoint, or the segment's ``from -> wp``."""
    start: float
    real: float
    simulated: float
    excluded: str = ""
    """Why a segment is not in the means ("" when it is): a block entry, flown from wherever each
    aircraft was, or one the real or simulated aircraft began off the previous leg."""

    @property
    def error(self) -> float:
        """%: simulated against real."""
        return 100.0 * (self.simulated - self.real) / self.real


@dataclass
class Comparison:
    rows: list[Row]
    track: dict[int, tuple[int, float]]
    """Per block: (GPS fixes, mean distance in m between the flown and simulated positions)."""
    unmatched: tuple[int, int]
    """(real, simulated) laps and segments that found no twin."""

    def measured(self, kind: str | None = None) -> list[Row]:
        """The rows in the means: whole laps and segments not excluded, of ``kind`` if given."""
        return [r for r in self.rows if not r.excluded and kind in (None, r.kind)]

    def mean_error(self, kind: str | None = None) -> float:
        """%: the mean of the absolute errors of :meth:`measured`."""
        rows = self.measured(kind)
        return statistics.fmean(abs(r.error) for r in rows) if rows else math.nan

    def max_error(self, kind: str | None = None) -> float:
        return max((abs(r.error) for r in self.measured(kind)), default=math.nan)


def _crossings(points: list[tuple[float, float, float]], cx: float, cy: float, clockwise: bool,
               ref: float) -> list[float]:
    """Times (interpolated) at which the angle turned round (cx, cy) the circle's way, counted from
    bearing ``ref`` and never rewound, passes each whole turn."""
    sense = -1.0 if clockwise else 1.0
    out: list[float] = []
    turned = best = 0.0
    previous = ref
    last_t = points[0][0] if points else 0.0
    for t, x, y in points:
        bearing = math.atan2(y - cy, x - cx)
        step = sense * math.remainder(bearing - previous, 2 * math.pi)
        previous = bearing
        now = turned + step
        if now > best:
            k = math.floor(best / (2 * math.pi)) + 1
            while now >= k * 2 * math.pi:
                share = (k * 2 * math.pi - turned) / step if step else 1.0
                out.append(last_t + share * (t - last_t))
                k += 1
            best = now
        turned, last_t = now, t
    return out


def _laps(flight: Flight, replay: Replay) -> tuple[list[Row], int, int]:
    """Whole laps of each circle the simulated aircraft flew (the lap begun when the circle did
    includes the way onto it: left out), the real track's over the same span."""
    names = {w.id: w.name for w in flight.plan.waypoints}
    spans: list[tuple[float, float, tuple, int]] = []
    previous: Sample | None = None
    for s in replay.samples:
        if s.circle is not None and previous is not None and (previous.circle, previous.block) == (s.circle, s.block):
            spans[-1] = (spans[-1][0], s.t, s.circle, s.block)
        elif s.circle is not None:
            spans.append((s.t, s.t, s.circle, s.block))
        previous = s
    rows: list[Row] = []
    lone_real = lone_sim = 0
    for a, b, (cx, cy, radius, clockwise), block in spans:
        real = [(f.t, f.x, f.y) for f in flight.fixes if a <= f.t <= b]
        sim = [(s.t, s.x, s.y) for s in replay.samples if a <= s.t <= b]
        if len(real) < 2 or len(sim) < 2:
            continue
        ref = math.atan2(real[0][2] - cy, real[0][1] - cx)
        rc, sc = _crossings(real, cx, cy, clockwise, ref), _crossings(sim, cx, cy, clockwise, ref)
        real_laps = list(zip(rc, rc[1:]))
        sim_laps = list(zip(sc, sc[1:]))
        wp = _waypoint_at(flight, replay, cx, cy)
        pairs = list(zip(real_laps, sim_laps))
        lr, ls = len(real_laps) - len(pairs), len(sim_laps) - len(pairs)
        lone_real, lone_sim = lone_real + lr, lone_sim + ls
        rows += [Row("lap", block, f"circle {names.get(wp, '?')} r={radius:g}", r0, r1 - r0, s1 - s0)
                 for (r0, r1), (s0, s1) in pairs]
    return rows, lone_real, lone_sim


def _waypoint_at(flight: Flight, replay: Replay, x: float, y: float) -> int:
    """The waypoint at (x, y) (a circle's centre) where the replay last had it."""
    places = _places(flight, replay, math.inf)
    return min(places, key=lambda k: math.dist(places[k], (x, y)))


def _pair(real: list[tuple[float, float, str]], sim: list[tuple[float, float, str]]):
    """Real and simulated spans paired in order, each with the one starting within MATCH s of it."""
    pairs, used = [], set()
    for r in real:
        j = next((j for j, s in enumerate(sim) if j not in used and abs(s[0] - r[0]) <= MATCH), None)
        if j is not None:
            used.add(j)
            pairs.append((r, sim[j]))
    return pairs, len(real) - len(pairs), len(sim) - len(pairs)


def _stage(flight: Flight, block: int, no: int):
    from ..agents.flightplan import flat_stages

    return next((s for s in flat_stages(flight.plan.blocks[block].stages) if s.no == no), None)


def _real_stages(flight: Flight, replay: Replay) -> list[tuple[float, int, int]]:
    """(t, block, stage no) of each stage the real aircraft began during AUTO2: block changes as
    :meth:`Flight.block_changes`, a stage change within a block at the moment its ``go`` was
    approaching its waypoint (Paparazzi's test on the GPS track) within the NAVIGATION gap, else
    the middle of the gap."""
    start, end = flight.auto2
    changes = dict((b_t, b) for b_t, b in flight.block_changes())
    out: list[tuple[float, int, int]] = []
    previous: tuple[float, int, int] | None = None
    for t, block, stage in flight.navigation:
        if not start <= t <= end:
            continue
        if previous is None:
            out.append((start, block, stage))
        elif block != previous[1]:
            when = next((c for c in changes if previous[0] <= c <= t and changes[c] == block), (previous[0] + t) / 2)
            out.append((when, block, stage))
        elif stage != previous[2]:
            out.append((_approached(flight, replay, block, previous[2], previous[0], t), block, stage))
        previous = (t, block, stage)
    return out


def _approached(flight: Flight, replay: Replay, block: int, no: int, t0: float, t1: float) -> float:
    """When the real aircraft ended stage ``no`` of ``block``, last seen in it at ``t0`` and first
    seen past it at ``t1`` (NAVIGATION): :func:`~patrol.logs.stages.stage_end` on the GPS track
    within the window the SEGMENT messages narrow; the window's middle for a stage that is no ``go``."""
    s = _stage(flight, block, no)
    if s is None or s.kind != "go":
        return (t0 + t1) / 2
    places = _places(flight, replay, t0)
    wp, frm = flight.plan.waypoint_id(s.attrs["wp"]), s.attrs.get("from")
    if frm is None or wp not in places:
        return (t0 + t1) / 2
    end, start = places[wp], places[flight.plan.waypoint_id(frm)]
    on = [max(abs(a - b) for a, b in zip(c, (*start, *end))) <= SAME_PLACE for _, c in flight.segments]
    lo, hi = window([u for (u, _), o in zip(flight.segments, on) if o],
                    [u for (u, _), o in zip(flight.segments, on) if not o], t0, t1)
    at = float(s.attrs.get("approaching_time", flight.airframe.get("CARROT", 5.0)))
    t, x, y, speed = _track_arrays(flight)
    return stage_end(t, x, y, speed, end, start, at, lo, hi).t


def _track_arrays(flight: Flight) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The GPS fixes as arrays: times, x, y, ground speeds."""
    a = np.array([(f.t, f.x, f.y, f.speed) for f in flight.fixes], float).reshape(-1, 4)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def _places(flight: Flight, replay: Replay, t: float) -> dict[int, tuple[float, float]]:
    places = {w.id: (w.x, w.y) for w in flight.plan.waypoints}
    places.update({wp: (x, y) for u, wp, x, y, _ in flight.moved if u <= flight.auto2[0]})
    for u, what, detail in replay.applied:
        if what == "move" and u <= t:
            places[detail[0]] = detail[1:3]
    return places


def _segments(flight: Flight, replay: Replay) -> tuple[list[Row], int, int]:
    """Each route segment (``go from wp hmode=route``) flown to its end, real and simulated; one that
    is no leg of the route flown from its start (see :func:`_why_not`) says why, for both aircraft."""

    def spans(stages: list[tuple[float, int, int]],
              course: Callable[[float], float | None]) -> dict[tuple[int, int], list[tuple[float, float, str]]]:
        out: dict[tuple[int, int], list[tuple[float, float, str]]] = {}
        for k, ((t, block, no), (t1, block1, _)) in enumerate(zip(stages, stages[1:])):
            s = _stage(flight, block, no)
            if s is not None and _is_route(s) and block1 == block:
                before = stages[k - 1] if k > 0 else None
                why = _why_not(flight, replay, s, before if before and before[1] == block else None, t, course(t))
                out.setdefault((block, no), []).append((t, t1, why))
        return out

    real = spans(_real_stages(flight, replay), lambda t: _real_course(flight, t))
    sim = spans(replay.stages, lambda t: _sim_course(replay, t))
    rows: list[Row] = []
    lone_real = lone_sim = 0
    for key in sorted(set(real) | set(sim)):
        pairs, lr, ls = _pair(real.get(key, []), sim.get(key, []))
        lone_real, lone_sim = lone_real + lr, lone_sim + ls
        s = _stage(flight, *key)
        rows += [Row("segment", key[0], f"{s.attrs.get('from')} -> {s.attrs['wp']}", r0, r1 - r0, s1 - s0,
                     excluded=why_real or why_sim) for (r0, r1, why_real), (s0, s1, why_sim) in pairs]
    rows.sort(key=lambda r: r.start)
    return rows, lone_real, lone_sim


def _is_route(s: Stage) -> bool:
    return s.kind == "go" and s.get("hmode") == "route"


def _why_not(flight: Flight, replay: Replay, s: Stage, before: tuple[float, int, int] | None, t: float,
             course: float | None) -> str:
    """Why a route stage begun at ``t`` after stage ``before`` (None: a block change) is no leg of the
    route: a block entry (the previous stage, if any, went to another waypoint: flown from wherever the
    aircraft was), or the aircraft arrived off the previous leg (course more than NavCourseCloseTo's
    10 degrees off it: it turned another corner); "" when it is one."""
    previous = _stage(flight, before[1], before[2]) if before else None
    if previous is None or not _is_route(previous) or previous.attrs["wp"] != s.attrs.get("from"):
        return ENTRY
    places = _places(flight, replay, t)
    a, b = (places.get(flight.plan.waypoint_id(previous.attrs[k])) for k in ("from", "wp"))
    if course is not None and a is not None and b is not None and course_off(course, a, b) > COURSE_CLOSE:
        return OFF_LEG
    return ""


def _real_course(flight: Flight, t: float) -> float | None:
    """The real aircraft's course at ``t`` (rad clockwise from north), from the fix nearest within 1 s."""
    near = min(flight.fixes, key=lambda f: abs(f.t - t), default=None)
    return math.pi / 2 - near.course if near is not None and abs(near.t - t) <= 1.0 else None


def _sim_course(replay: Replay, t: float) -> float | None:
    """The simulated aircraft's course at ``t`` (rad clockwise from north), from its track over a sample."""
    i = bisect_right([s.t for s in replay.samples], t)
    if i == 0 or i >= len(replay.samples):
        return None
    a, b = replay.samples[i - 1], replay.samples[i]
    return math.atan2(b.x - a.x, b.y - a.y) if (a.x, a.y) != (b.x, b.y) else None


def _track(flight: Flight, replay: Replay) -> dict[int, tuple[int, float]]:
    times = [s.t for s in replay.samples]
    out: dict[int, list[float]] = {}
    for f in flight.fixes:
        i = bisect_right(times, f.t)
        if not flight.auto2[0] <= f.t <= flight.auto2[1] or i == 0 or i == len(times):
            continue
        a, b = replay.samples[i - 1], replay.samples[i]
        k = (f.t - a.t) / (b.t - a.t) if b.t > a.t else 0.0
        d = math.hypot(f.x - (a.x + k * (b.x - a.x)), f.y - (a.y + k * (b.y - a.y)))
        out.setdefault(flight.block_at(f.t), []).append(d)
    return {b: (len(v), statistics.fmean(v)) for b, v in sorted(out.items())}


def compare(flight: Flight, replay: Replay) -> Comparison:
    """Laps and segments paired between the real flight and its replay, and the track distance."""
    laps, lr, ls = _laps(flight, replay)
    segments, sr, ss = _segments(flight, replay)
    rows = sorted(laps + segments, key=lambda r: r.start)
    return Comparison(rows, _track(flight, replay), (lr + sr, ls + ss))


def bench_flown_again(path: str | Path, out: TextIO) -> dict:
    """The table of ``patrol bench flown-again``: each lap and segment, the means, the track distance."""
    with tempfile.TemporaryDirectory(prefix="flown-again-") as folder:
        flight = read_flight(path, workdir=folder)
        replay = fly_again(flight)
    c = compare(flight, replay)
    names = {b.id: b.name for b in flight.plan.blocks}
    start, end = flight.auto2
    print(f"{Path(path).name}: aircraft {flight.ac_id}, AUTO2 {start:.1f}-{end:.1f} s; true airspeed "
          f"{replay.airspeed:.2f} m/s at first (then each {AIRSPEED_WINDOW:g} s: the GPS wind triangle's, else pitot / "
          f"{replay.pitot_factor:.3f}), roll rate "
          + (f"{math.degrees(replay.roll_rate):.0f} deg/s (the log's fastest)" if replay.roll_rate else
             "the simulator's")
          + f", CARROT {flight.airframe.get('CARROT')} s, "
          f"{len(flight.block_changes())} block changes, {sum(w == 'move' for _, w, _ in replay.applied)} moves",
          file=out)
    print(f"{'kind':8} {'block':24} {'what':24} {'start':>7} {'real s':>7} {'sim s':>7} {'error %':>8}", file=out)
    for r in c.rows:
        note = f"  (excluded: {r.excluded})" if r.excluded else ""
        print(f"{r.kind:8} {names[r.block][:24]:24} {r.what[:24]:24} {r.start:7.1f} {r.real:7.1f} {r.simulated:7.1f} "
              f"{r.error:+8.1f}{note}", file=out)
    figures: dict = {"log": Path(path).name, "aircraft": flight.ac_id, "airspeed": round(replay.airspeed, 3),
                     "pitot_factor": round(replay.pitot_factor, 4), "unmatched": list(c.unmatched),
                     "roll_rate_deg_s": round(math.degrees(replay.roll_rate), 1) if replay.roll_rate else None}
    for kind in (None, "lap", "segment"):
        label = kind or "all"
        n = len(c.measured(kind))
        mean, top = c.mean_error(kind), c.max_error(kind)
        verdict = f"  (target {TARGET:g} %: {'met' if mean < TARGET else 'NOT met'})" if kind else ""
        print(f"{label + 's' if kind else label:9} {n:3d}: mean |error| {mean:5.1f} %, max {top:5.1f} %{verdict}",
              file=out)
        figures[label] = {"count": n, "mean_error": round(mean, 2), "max_error": round(top, 2)}
    for why in (ENTRY, OFF_LEG):
        n = sum(r.excluded == why for r in c.rows)
        if n:
            print(f"excluded, {why} ({n}): " + ("flown from wherever each aircraft was when the block began"
                                                if why == ENTRY else EXCLUSIONS[why]), file=out)
    legs = [abs(r.error) for r in c.rows if r.kind == "segment" and r.excluded != ENTRY]
    if len(legs) > len(c.measured("segment")):
        print(f"all {len(legs)} segments but block entries, exclusions ignored: mean |error| "
              f"{statistics.fmean(legs):.1f} %", file=out)
    figures["excluded"] = [{"start": round(r.start, 2), "what": r.what, "why": r.excluded, "error": round(r.error, 2)}
                           for r in c.rows if r.excluded]
    print(f"unmatched laps/segments: {c.unmatched[0]} real, {c.unmatched[1]} simulated", file=out)
    print("track distance (flown vs simulated, same times):", file=out)
    for b, (n, d) in c.track.items():
        print(f"  {names[b][:24]:24} {n:5d} fixes  mean {d:6.1f} m", file=out)
    figures["track"] = {names[b]: round(d, 1) for b, (n, d) in c.track.items()}
    return figures
