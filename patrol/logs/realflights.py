"""Real flights against the timing model: the laps and route stages of a recorded flight, how long each
took, how long the timing model says it takes, and the drone parameters that make the two agree.

A *lap* is one whole turn round the centre of a circle the aircraft held in AUTO2 (consecutive CIRCLE
messages with the same centre and radius); a *segment* is a route stage (SEGMENT messages of one
stage, NAVIGATION giving when it started and ended) that began where the previous stage ended and
ended when Paparazzi went on to the next stage (so the aircraft flew it from its start waypoint).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..agents.mission import Drone, Mission, Point, Wind
from ..agents.timing import Arc
from ..agents.timing.legs import route_one
from ..agents.timing.paths import circle_time
from ..sim.nav import CARROT
from .flight import Flight
from .stages import COURSE_CLOSE, StageEnd, course_off, stage_end, window

LAP, SEGMENT = "lap", "segment"
CIRCLE_GAP = 5.0
"""s without a CIRCLE message: the circle was left (Paparazzi sends CIRCLE only while circling)."""
NAV_LAG = 1.5
"""s: NAVIGATION (about 1 Hz) may report a stage change after the first SEGMENT of the new stage."""
ON_CIRCLE = 0.25
"""Laps are counted from the first fix within this fraction of the radius from the circle."""
ENTRY, CUT = "block entry", "ended by a block change"
NOT_AUTO2 = "not all in AUTO2"
MOVED = "a waypoint moved while it was flown"
OFF_LEG = "arrived off the previous leg"
EXCLUSIONS = {
    NOT_AUTO2: "the autopilot mode changed during it, or it was not AUTO2",
    MOVED: "the SEGMENT's waypoints changed during it: not one leg",
    OFF_LEG: "at its start the aircraft's course was more than 10 degrees (NavCourseCloseTo) off the previous "
             "leg's: it reached the corner on another course (still converging after the block's entry), so it "
             "turned another corner",
}
"""Segments measured but left out of the means and the fit, and why (the bench prints them)."""


@dataclass(frozen=True)
class Stretch:
    """A lap or a segment of a real flight, with what was logged over it."""

    kind: str
    start: float
    end: float
    airspeed: float
    """Mean pitot airspeed over it (m/s; NaN when the aircraft logs none)."""
    wind: Wind
    """The wind the ground station published at its start."""
    p: Point
    """A lap's centre; a segment's start waypoint."""
    q: Point | None = None
    """A segment's end waypoint."""
    radius: float = 0.0
    sweep: float = 2 * math.pi
    """A lap's turn (rad, > 0 counter-clockwise)."""
    ground: tuple[tuple[float, float], ...] = ()
    """GPS ground velocities (m/s east, north) over it."""
    true_airspeed: float = math.nan
    true_wind: Wind | None = None
    """The true airspeed and wind of the GPS wind triangle: a lap's own, a segment's nearest lap's."""
    excluded: str = ""
    """Why it is left out of the means and the fit ("" when it is in), a key of :data:`EXCLUSIONS`."""
    bounds: tuple[float, float] | None = None
    """A segment's shortest and longest durations the telemetry allows (its stage changes' windows)."""
    visit: tuple[float, float] | None = None
    """A segment's block visit (s): from entering the block to leaving it, its route flown on every course."""
    before: Point | None = None
    """A segment's previous waypoint: the stage before flew the route from it to ``p`` and ended a carrot
    before ``p``, where this one begins (:func:`predict`)."""

    @property
    def duration(self) -> float:
        return self.end - self.start


def laps(flight: Flight) -> list[Stretch]:
    """Every whole turn round a circle's centre held in AUTO2, in time order."""
    out: list[Stretch] = []
    runs: list[list[tuple[float, float, float, float]]] = []
    for c in flight.circles:
        if runs and runs[-1][-1][1:] == c[1:] and c[0] - runs[-1][-1][0] <= CIRCLE_GAP:
            runs[-1].append(c)
        else:
            runs.append([c])
    for run in runs:
        (t0, cx, cy, radius), t1 = run[0], run[-1][0]
        if radius <= 0 or t1 <= t0:
            continue
        g = flight.gps.between(t0, t1)
        dx, dy = g["x"] - cx, g["y"] - cy
        on = np.nonzero(np.abs(np.hypot(dx, dy) - radius) <= ON_CIRCLE * radius)[0]
        if len(on) == 0:
            continue
        first = on[0]
        angle = np.unwrap(np.arctan2(dy[first:], dx[first:]))
        t = g.t[first:]
        turned = angle - angle[0]
        if len(turned) < 2:
            continue
        side = 1.0 if turned[-1] >= 0 else -1.0
        turned = side * turned
        n = int(turned[-1] // (2 * math.pi))
        ends = [float(t[0])]
        for k in range(1, n + 1):
            i = int(np.argmax(turned >= 2 * math.pi * k))
            a0, a1 = turned[i - 1], turned[i]
            ends.append(float(t[i - 1] + (t[i] - t[i - 1]) * (2 * math.pi * k - a0) / (a1 - a0)))
        for start, end in zip(ends, ends[1:]):
            if flight.mode_at(start)[0] != "AUTO2" or flight.mode_at(end)[0] != "AUTO2":
                continue
            out.append(Stretch(LAP, start, end, _mean_airspeed(flight, start, end), flight.wind_at(start),
                               Point(cx, cy), None, radius, side * 2 * math.pi, ground_velocities(flight, start, end)))
    return out


def segments(flight: Flight) -> list[Stretch]:
    """Every route stage flown from one stage change to the next within its block, in time order, each
    end timed by :func:`~patrol.logs.stages.stage_end`; those not comparable with a leg of the model
    carry the reason in ``excluded`` (see :data:`EXCLUSIONS`). The block's first route stage (flown
    from wherever the aircraft was) and a stage ended by a block change (not flown to its end) are
    left out; :func:`route_counts` counts them."""
    return _route(flight)[0]


def route_counts(flight: Flight) -> dict[str, int]:
    """Route stages of ``flight`` that give no segment: block entries, and those a block change ended."""
    return _route(flight)[1]


def _route(flight: Flight) -> tuple[list[Stretch], dict[str, int]]:
    blocks = flight.blocks
    nav = flight.navigation
    coords = [_stage_segment(flight, i) for i in range(len(blocks))]
    g = flight.gps
    out: list[Stretch] = []
    counts = {ENTRY: 0, CUT: 0}
    ends: list[StageEnd | None] = []
    for i in range(len(blocks)):  # the end of stage i: the change to stage i + 1, timed
        if coords[i] is None or i + 1 == len(blocks) or blocks[i + 1][1] != blocks[i][1]:
            ends.append(None)
            continue
        first_new = blocks[i + 1][0]
        k = int(np.searchsorted(nav, first_new, side="left")) - 1
        last_old = float(nav[k]) if k >= 0 else blocks[i][0]
        old_seen = [t for t, *c in flight.segments if tuple(c) == coords[i]]
        new_seen = [t for t, *c in flight.segments if tuple(c) == coords[i + 1]] if coords[i + 1] else []
        lo, hi = window(old_seen, new_seen, last_old, first_new)
        x1, y1, x2, y2 = coords[i]  # type: ignore[misc]
        at = _approaching_time(flight, blocks[i][1], blocks[i][2])
        if at is None or len(g) < 2:
            ends.append(StageEnd((lo + hi) / 2, lo, hi, False))
        else:
            ends.append(stage_end(g.t, g["x"], g["y"], g["speed"], (x2, y2), (x1, y1), at, lo, hi))
    for i, c in enumerate(coords):
        if c is None:
            continue
        x1, y1, x2, y2 = c
        before = coords[i - 1] if i > 0 and blocks[i - 1][1] == blocks[i][1] else None
        if before is None or before[2:] != (x1, y1) or ends[i - 1] is None:
            counts[ENTRY] += 1
            continue
        if ends[i] is None:
            counts[CUT] += 1
            continue
        begin, finish = ends[i - 1], ends[i]
        assert begin is not None and finish is not None
        t0, t1 = begin.t, finish.t
        excluded = ""
        if any(t0 < t <= t1 for t, _, _ in flight.modes) or flight.mode_at(t0)[0] != "AUTO2":
            excluded = NOT_AUTO2
        elif len({tuple(k) for t, *k in flight.segments if begin.hi < t < finish.lo}) > 1:
            excluded = MOVED
        else:
            course = _course_at(flight, t0)
            if course is not None and course_off(course, before[:2], before[2:]) > COURSE_CLOSE:
                excluded = OFF_LEG
        out.append(Stretch(SEGMENT, t0, t1, _mean_airspeed(flight, t0, t1), flight.wind_at(t0), Point(x1, y1),
                           Point(x2, y2), ground=ground_velocities(flight, t0, t1), excluded=excluded,
                           bounds=(finish.lo - begin.hi, finish.hi - begin.lo), visit=_visit(flight, i),
                           before=Point(*before[:2])))
    return out, counts


def _visit(flight: Flight, i: int) -> tuple[float, float]:
    """From the first NAVIGATION in the block of ``flight.blocks[i]`` to the first in the next block."""
    blocks, block = flight.blocks, flight.blocks[i][1]
    k, m = i, i
    while k > 0 and blocks[k - 1][1] == block:
        k -= 1
    while m < len(blocks) and blocks[m][1] == block:
        m += 1
    return blocks[k][0], blocks[m][0] if m < len(blocks) else flight.end


def _stage_segment(flight: Flight, i: int) -> tuple[float, float, float, float] | None:
    """The SEGMENT (x1, y1, x2, y2) most sent while the i-th stage of ``flight.blocks`` ran (None if
    none came after NAVIGATION first showed it: not a route stage)."""
    t = flight.blocks[i][0]
    end = flight.blocks[i + 1][0] if i + 1 < len(flight.blocks) else math.inf
    if not any(t < s[0] <= end for s in flight.segments):
        return None  # those before t are the previous stage's
    seen = Counter(tuple(s[1:]) for s in flight.segments if t - NAV_LAG < s[0] <= end)
    return seen.most_common(1)[0][0]  # type: ignore[return-value]


def _approaching_time(flight: Flight, block: int, stage: int) -> float | None:
    """s: the stage's ``approaching_time`` if it is a number, else the airframe's CARROT."""
    if flight.plan is not None and 0 <= block < len(flight.plan.blocks):
        from ..agents.flightplan import flat_stages

        for s in flat_stages(flight.plan.blocks[block].stages):
            if s.no == stage and s.kind == "go":
                try:
                    return float(s.attrs["approaching_time"])
                except (KeyError, ValueError):
                    break
    return flight.carrot


def _course_at(flight: Flight, t: float) -> float | None:
    """The GPS course (rad clockwise from north) of the fix nearest ``t`` within a second."""
    g = flight.gps
    if not len(g):
        return None
    i = int(np.argmin(np.abs(g.t - t)))
    return float(g["course"][i]) if abs(g.t[i] - t) <= 1.0 else None


def stretches(flight: Flight, start: float = -math.inf, end: float = math.inf) -> list[Stretch]:
    """The laps and segments of ``flight`` lying within [start, end], in time order, each with its wind
    triangle: a lap's own; a segment's, that of its block visit when the route was flown on courses
    spanning half a turn or more (the wind and airspeed when and where it was flown), else the nearest
    lap's within [start, end]; none when there is neither."""
    inside = [s for s in laps(flight) + segments(flight) if s.start >= start and s.end <= end]
    triangles = {}
    for s in inside:
        if s.kind == LAP and len(s.ground) >= 3:
            wind, tas = wind_triangle(s.ground)
            triangles[s.start] = (s.start + s.end) / 2, wind, tas
    out = []
    for s in inside:
        visit = ground_velocities(flight, *s.visit) if s.visit else ()
        if s.kind == LAP and s.start in triangles:
            _, wind, tas = triangles[s.start]
        elif course_span(visit) >= math.pi:
            wind, tas = wind_triangle(visit)
        elif triangles:
            mid = (s.start + s.end) / 2
            _, wind, tas = min(triangles.values(), key=lambda tr: abs(tr[0] - mid))
        else:
            out.append(s)
            continue
        out.append(replace(s, true_airspeed=tas, true_wind=wind))
    return sorted(out, key=lambda s: s.start)


def course_span(ground: Sequence[tuple[float, float]]) -> float:
    """rad: how much of the compass the ground velocities' courses cover (2 pi less the widest gap
    between them); 0 for fewer than 3. A wind triangle wants courses spread over half a turn."""
    if len(ground) < 3:
        return 0.0
    courses = np.sort(np.arctan2([g[0] for g in ground], [g[1] for g in ground]))
    gaps = np.diff(np.append(courses, courses[0] + 2 * math.pi))
    return float(2 * math.pi - gaps.max())


def _mean_airspeed(flight: Flight, start: float, end: float) -> float:
    a = flight.airspeed.between(start, end)
    return float(np.mean(a["airspeed"])) if len(a) else math.nan


def ground_velocities(flight: Flight, start: float, end: float) -> tuple[tuple[float, float], ...]:
    """GPS ground velocities (m/s east, north) over [start, end]: what a wind triangle is fitted to."""
    g = flight.gps.between(start, end)
    return tuple(zip((g["speed"] * np.sin(g["course"])).tolist(), (g["speed"] * np.cos(g["course"])).tolist()))


# ------------------------------------------------------------------------------------------------
# The timing model's figure for each stretch.


def predict(stretch: Stretch, drone: Drone, wind: Wind) -> float:
    """The timing model's duration of ``stretch`` for ``drone`` (at its airspeed) in ``wind``: a lap, the
    whole circle of its radius (:func:`~patrol.agents.timing.paths.circle_time`); a segment, the route
    stage as Paparazzi flies it (:func:`~patrol.agents.timing.legs.route_one`): begun where the stage
    before, the route from ``before``, ended (a carrot before ``p``, on that leg's course), it turns
    the corner onto the route to ``q`` and ends a carrot before ``q``; the carrot is ``drone.carrot``
    s of ground speed on each leg, so the corner cut depends on the wind into and out of it."""
    if stretch.kind == LAP:
        return circle_time(drone, wind, Arc(stretch.p, stretch.radius, 0.0, stretch.sweep))
    b, p, q = stretch.before, stretch.p, stretch.q
    assert b is not None and q is not None
    _, x, y, course = route_one(drone, wind, b.x, b.y, None, b.x, b.y, p.x, p.y)
    return route_one(drone, wind, x, y, course, p.x, p.y, q.x, q.y)[0]


def as_logged(stretch: Stretch, drone: Drone | None = None) -> tuple[Drone, Wind]:
    """The drone and wind a stretch is predicted with. Uncalibrated (``drone`` None): the model's
    defaults at the pitot airspeed logged over it, in the wind the ground station published.
    Calibrated: ``drone``'s circle factor and carrot at the stretch's true airspeed in its true wind
    (the GPS wind triangle's, see :func:`stretches`; the pitot's and the ground's without a lap)."""
    if drone is None or stretch.true_wind is None:
        base = Drone(1, stretch.airspeed, 3600.0) if drone is None else replace(drone, airspeed=stretch.airspeed)
        return base, stretch.wind
    return replace(drone, airspeed=stretch.true_airspeed), stretch.true_wind


@dataclass(frozen=True)
class Row:
    stretch: Stretch
    predicted: float

    @property
    def error(self) -> float:
        """(predicted - real) / real, in %: negative when the model says it is quicker than it was."""
        return 100.0 * (self.predicted - self.stretch.duration) / self.stretch.duration


def compare(found: Sequence[Stretch], drone: Drone | None = None) -> list[Row]:
    """Each stretch against the model: for ``drone`` (its airspeed, circle factor and carrot) if given,
    else at each stretch's logged airspeed with the model's defaults."""
    return [Row(s, predict(s, *as_logged(s, drone))) for s in found]


def summary(rows: Sequence[Row]) -> dict[str, float]:
    """Mean and max absolute error (%) over the rows not excluded, and the mean absolute and signed
    errors of laps and of segments."""
    rows = [r for r in rows if not r.stretch.excluded]
    errors = [abs(r.error) for r in rows]
    out = {"n": len(rows), "mean_abs_error": float(np.mean(errors)) if errors else math.nan,
           "max_abs_error": max(errors) if errors else math.nan}
    for kind in (LAP, SEGMENT):
        e = [r.error for r in rows if r.stretch.kind == kind]
        out[f"{kind}s"] = len(e)
        out[f"{kind}_mean_error"] = float(np.mean(e)) if e else math.nan
        out[f"{kind}_mean_abs_error"] = float(np.mean(np.abs(e))) if e else math.nan
    return out


def table(rows: Sequence[Row]) -> str:
    """The bench's table: each lap and segment, its start, real and predicted durations and the error."""
    lines = [f"{'kind':8} {'start s':>8} {'real s':>6} {'bounds s':>11} {'model s':>7} {'error %':>8}  what"]
    for r in rows:
        s = r.stretch
        what = (f"radius {s.radius:.0f} m round ({s.p.x:.0f}, {s.p.y:.0f})" if s.kind == LAP else
                f"({s.p.x:.0f}, {s.p.y:.0f}) -> ({s.q.x:.0f}, {s.q.y:.0f})" if s.q else "")
        bounds = f"{s.bounds[0]:5.1f}-{s.bounds[1]:<5.1f}" if s.bounds else ""
        out = f"  (excluded: {s.excluded})" if s.excluded else ""
        lines.append(f"{s.kind:8} {s.start:8.1f} {s.duration:6.2f} {bounds:>11} {r.predicted:7.1f} {r.error:+8.1f}  "
                     f"{what}, pitot {s.airspeed:.1f} m/s, wind {s.wind.speed:.1f} m/s{out}")
    m = summary(rows)
    lines.append(f"{m['n']} stretches ({m['laps']} laps, {m['segments']} segments): mean |error| "
                 f"{m['mean_abs_error']:.1f} %, max {m['max_abs_error']:.1f} %; "
                 + "; ".join(f"{kind}s {m[kind + '_mean_abs_error']:.1f} % ({m[kind + '_mean_error']:+.1f} % signed)"
                             if m[kind + "s"] else f"no {kind}" for kind in (LAP, SEGMENT)))
    return "\n".join(lines)


def exclusion_notes(flight: Flight, rows: Sequence[Row]) -> list[str]:
    """What the bench prints under its table: the route stages that gave no segment, each exclusion
    rule with how many segments it left out, and the segments' mean error were none left out."""
    counts = route_counts(flight)
    out = [f"route stages not measured: {counts[ENTRY]} block entries (flown from wherever the aircraft was), "
           f"{counts[CUT]} ended by a block change (not flown to their end)"]
    for key, why in EXCLUSIONS.items():
        n = sum(r.stretch.excluded == key for r in rows)
        if n:
            out.append(f"excluded, {key} ({n}): {why}")
    segs = [abs(r.error) for r in rows if r.stretch.kind == SEGMENT]
    if len(segs) > sum(not r.stretch.excluded for r in rows if r.stretch.kind == SEGMENT):
        out.append(f"all {len(segs)} measured segments, exclusions ignored: mean |error| {np.mean(segs):.1f} %")
    return out


def cross_check(flight: Flight) -> tuple[float, list[tuple[str, Calibration, list[Row]]]]:
    """Calibrated on one half of the flight (by time, the middle of its stretches) and checked on the
    other, both ways: the honest stand-in for another flight of the airframe when the log holds one.
    Each half's stretches take that half's own wind triangles. The middle (s of the log) and, each
    way, what was done, the calibration and the rows checked. ValueError when a half has no lap."""
    found = stretches(flight)
    if not found:
        raise ValueError("no lap or segment in the flight: nothing to split")
    middle = (found[0].start + found[-1].end) / 2
    halves = [("first half", -math.inf, middle), ("second half", middle, math.inf)]
    out = []
    for (name, a, b), (other, c, d) in zip(halves, halves[::-1]):
        try:
            calibration = calibrate(flight, stretches(flight, a, b))
        except ValueError as e:
            raise ValueError(f"calibrated on the {name}: {e}") from None
        out.append((f"calibrated on the {name}, checked on the {other}", calibration,
                    compare(stretches(flight, c, d), calibration.drone)))
    return middle, out


# ------------------------------------------------------------------------------------------------
# Calibration.


def wind_triangle(ground: Sequence[tuple[float, float]]) -> tuple[Wind, float]:
    """The wind and true airspeed that fit ground velocities g_i over all courses by least squares:
    |g_i - w| = va, i.e. |g_i|^2 = 2 g_i.w + (va^2 - |w|^2), linear in (w, va^2 - |w|^2)."""
    g = np.asarray(ground, float)
    if len(g) < 3:
        raise ValueError("the wind triangle needs at least 3 ground velocities")
    a = np.column_stack([2 * g[:, 0], 2 * g[:, 1], np.ones(len(g))])
    (we, wn, c), *_ = np.linalg.lstsq(a, (g ** 2).sum(axis=1), rcond=None)
    return Wind(float(we), float(wn)), float(math.sqrt(max(c + we * we + wn * wn, 0.0)))


@dataclass(frozen=True)
class Calibration:
    """What ``patrol calibrate`` found, and the drone it makes."""

    drone: Drone
    true_airspeed: tuple[float, ...]
    """Each lap's, from its wind triangle."""
    pitot_ratio: float
    """Mean pitot airspeed over the laps / true airspeed."""
    laps: int
    segments: int
    cruise_height: float | None
    notes: tuple[str, ...] = ()


def calibrate(flight: Flight, found: Sequence[Stretch], ac_id: int | None = None) -> Calibration:
    """Fit a drone to ``flight``'s stretches ``found``: its true airspeed (the laps' wind triangles),
    circle factor (real laps / the model's at that airspeed), carrot (:func:`_carrot_of`), climb and
    descent rates, take-off and landing durations when the log shows them; excluded stretches are
    left out. ValueError when there is no lap (nothing gives the true airspeed)."""
    found = [s for s in found if not s.excluded]
    lap_list = [s for s in found if s.kind == LAP and s.true_wind is not None]
    if not lap_list:
        raise ValueError("no whole circle lap in AUTO2 in the log: nothing to calibrate the airspeed on")
    tas = tuple(s.true_airspeed for s in lap_list)
    airspeed = float(np.mean(tas))
    pitot = [s.airspeed for s in lap_list if math.isfinite(s.airspeed)]
    ident = ac_id if ac_id is not None else (int(flight.ac_id) if flight.ac_id.isdigit() else 1)
    base = Drone(ident, airspeed, 3600.0, name=flight.name)
    factor = float(np.mean([s.duration / predict(s, *as_logged(s, base)) for s in lap_list]))
    segs = [s for s in found if s.kind == SEGMENT and s.true_wind is not None]
    carrot, how = _carrot_of(flight, segs, base)
    notes = [f"carrot {carrot:.2f} s ({how})"]
    climb, descent, takeoff, landing, height, endurance, more = _vertical(flight)
    notes += more
    drone = replace(base, circle_factor=min(max(factor, 0.5), 2.0), carrot=carrot,
                    climb_rate=climb, descent_rate=descent, takeoff=takeoff, landing=landing,
                    endurance=endurance)
    return Calibration(drone, tas, float(np.mean(pitot)) / airspeed if pitot else math.nan, len(lap_list), len(segs),
                       height, tuple(notes))


CARROT_STEP = 0.25
"""s: the fitted carrot is searched on this grid over (0, 60 s], then to 0.01 s round the grid's best."""


def _carrot_of(flight: Flight, segs: Sequence[Stretch], base: Drone) -> tuple[float, str]:
    """s, and where it comes from: Paparazzi's CARROT, which the model's carrot is. The airframe's when
    the log's ``.log`` gives one a drone may have, in (0, 60] s (what the aircraft flew, not a fit);
    else fitted to the route segments (:func:`_fit_carrot`); else Paparazzi's default (``nav.h``): the
    aircraft flew Paparazzi's navigation whatever its carrot, and 0 would time it as the planner's paths."""
    if flight.carrot is not None and 0 < flight.carrot <= 60:
        return flight.carrot, "the airframe's CARROT"
    if segs:
        return _fit_carrot(segs, base), f"fitted to {len(segs)} route segments: the log gives no airframe CARROT"
    return CARROT, "Paparazzi's default CARROT: the log gives no airframe CARROT and no route segment"


def _fit_carrot(segs: Sequence[Stretch], base: Drone) -> float:
    """s: the carrot that minimises the segments' squared relative errors (the bench's % errors, where
    a second counts more on a short stage), searched on a grid (the model is not linear in it)."""

    def cost(carrot: float) -> float:
        drone = replace(base, carrot=carrot)
        return sum(((predict(s, *as_logged(s, drone)) - s.duration) / s.duration) ** 2 for s in segs)

    coarse = min(np.arange(CARROT_STEP, 60.0 + 1e-9, CARROT_STEP), key=cost)
    fine = np.arange(max(coarse - CARROT_STEP, 0.01), min(coarse + CARROT_STEP, 60.0) + 1e-9, 0.01)
    return round(float(min(fine, key=cost)), 2)


def _vertical(flight: Flight) -> tuple[float, float, float | None, float | None, float | None, float, list[str]]:
    """Climb and descent rates (m/s), take-off and landing durations (s), cruise height (m), and the
    airborne time as endurance (s, a lower bound), from the estimator's altitude."""
    e, notes = flight.estimator, []
    default = Drone(1, 1.0, 1.0)
    auto = [t for t, ap, _ in flight.modes if ap == "AUTO2"]
    if len(e) < 10 or not auto:
        notes.append("no altitude or no AUTO2 in the log: climb, descent, take-off and landing left at defaults")
        return default.climb_rate, default.descent_rate, None, None, None, max(flight.end - flight.start, 1.0), notes
    z, zdot, t = e["z"], e["z_dot"], e.t
    in_auto = np.zeros(len(t), bool)
    for (t0, ap, _), nxt in zip(flight.modes, [*flight.modes[1:], (math.inf, "", "")]):
        if ap == "AUTO2":
            in_auto |= (t >= t0) & (t < nxt[0])
    cruise = float(np.median(z[in_auto]))
    launch = flight.takeoff if flight.takeoff is not None else float(t[np.argmax(zdot > 1.0)])
    ground = float(np.median(z[t < launch])) if np.any(t < launch) else float(np.min(z))
    height = cruise - ground
    up = np.nonzero((t >= launch) & (z >= cruise - 0.1 * height))[0]
    top = float(t[up[0]]) if len(up) else None
    climbing = (t >= launch) & (t <= (top or launch)) & (zdot > 0.5)
    climb = float(np.mean(zdot[climbing])) if np.any(climbing) else default.climb_rate
    takeoff = top - launch if top is not None else None
    last_high = np.nonzero(z >= cruise - 0.1 * height)[0]
    landing = None
    descent = default.descent_rate
    if len(last_high):
        leave = float(t[last_high[-1]])
        down = np.nonzero((t > leave) & (z <= ground + 0.1 * height))[0]
        if len(down):
            land = float(t[down[0]])
            landing = land - leave
            sinking = (t > leave) & (t <= land) & (zdot < -0.5)
            if np.any(sinking):
                descent = float(-np.mean(zdot[sinking]))
        else:
            notes.append("the log ends before the aircraft came down: landing and descent rate left at defaults")
    end = flight.end if landing is None else leave + landing
    return climb, descent, takeoff, landing, height, max(end - launch, 1.0), notes


def drone_mission(flight: Flight, calibration: Calibration) -> Mission:
    """A mission file's worth holding the calibrated drone: the flight's field (its navigation
    reference as lat0/lon0, HOME of the plan), its mean logged wind and cruise height, no target."""
    from .ground import latlon_of_utm

    lat0, lon0 = latlon_of_utm(*flight.origin)
    home = flight.waypoints.get("HOME", (0.0, 0.0))
    winds = [w for _, w in flight.winds]
    wind = Wind(float(np.mean([w.east for w in winds])), float(np.mean([w.north for w in winds]))) if winds else Wind()
    height = calibration.cruise_height if calibration.cruise_height and calibration.cruise_height > 0 else 50.0
    return Mission(lat0, lon0, Point(*home), (calibration.drone,), (), wind, flight.ground_alt or 0.0, height,
                   name=f"calibrated on {flight.name or 'aircraft ' + flight.ac_id}")
