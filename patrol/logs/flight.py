"""One aircraft's flight out of a Paparazzi log, as time series in a local frame: what the report
plots, the real-flights bench measures and ``patrol calibrate`` fits.

Times are the log's (s since the server started, i.e. from the log start). Positions are metres east
and north of the navigation reference in force at the end of the log (the last NAVIGATION_REF; the
first GPS fix when there is none), in its UTM zone: the frame of the flight plan's waypoints, which
Paparazzi keeps relative to that reference. CIRCLE and SEGMENT, relative to the reference current
when they were sent, are carried over into it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..agents.flightplan import FlightPlan, FlightPlanError, parse_flight_plan
from ..agents.mission import Wind
from ..agents.protocol import WIND
from .ground import FIXED_WING_MODES, FIX_3D, HORIZ_MODES, ground_messages
from .reader import Log, Record

DUMP = re.compile(r"<dump>.*?</dump>", re.S | re.I)
CARROT = re.compile(r"<define\b[^>]*\bname=\"CARROT\"[^>]*>", re.I)


@dataclass
class Series:
    """Samples of some quantities over time: ``t`` and one array per quantity, of equal lengths."""

    t: np.ndarray
    values: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    @classmethod
    def of_rows(cls, rows: list[tuple], names: tuple[str, ...]) -> Series:
        """From rows ``(t, value of each name...)``, as the readers of .data and .tlog collect them."""
        a = np.array(rows, float).reshape(-1, len(names) + 1)
        return cls(a[:, 0], {n: a[:, i + 1] for i, n in enumerate(names)})

    def __len__(self) -> int:
        return len(self.t)

    def between(self, start: float, end: float) -> Series:
        keep = (self.t >= start) & (self.t <= end)
        return Series(self.t[keep], {k: v[keep] for k, v in self.values.items()})


def extend_spans(spans: list[tuple[float, float, str]], t: float, value: str) -> None:
    """A value seen at ``t``: the last span stretched to ``t`` if it holds the same value, else a new
    one (modes over time, as ``patrol log info`` prints them for .data and .tlog alike)."""
    if spans and spans[-1][2] == value:
        spans[-1] = (spans[-1][0], t, value)
    else:
        spans.append((t, t, value))


@dataclass
class Flight:
    """An aircraft's recorded flight (see the module's docstring for times and frame)."""

    ac_id: str
    name: str
    origin: tuple[float, float, int]
    """UTM east, north (m) and zone of the frame's origin."""
    gps: Series
    """3D fixes: x, y (m), alt (m), speed (m/s), course (rad clockwise from north), climb (m/s)."""
    estimator: Series
    """z (m), z_dot (m/s)."""
    airspeed: Series
    """airspeed (m/s, the pitot's), airspeed_sp (its setpoint), empty when the aircraft logs none."""
    power: Series
    """voltage (V), current (A), energy (mAh, NaN when not logged)."""
    modes: list[tuple[float, str, str]]
    """(time, autopilot mode, horizontal mode) at each change."""
    blocks: list[tuple[float, int, int]]
    """(time, block, stage) at each change (NAVIGATION)."""
    circles: list[tuple[float, float, float, float]]
    """(time, centre x, y, radius) of each CIRCLE."""
    segments: list[tuple[float, float, float, float, float]]
    """(time, x1, y1, x2, y2) of each SEGMENT."""
    winds: list[tuple[float, Wind]] = field(default_factory=list)
    """The wind the ground station published (server.ml's estimate from the GPS ground speeds)."""
    takeoff: float | None = None
    """Time of the TAKEOFF message (the launch), when the aircraft sent one."""
    ground_alt: float | None = None
    plan: FlightPlan | None = None
    """The aircraft's flight plan as the ``.log`` holds it (None without a ``.log`` or if unreadable)."""
    waypoints: dict[str, tuple[float, float]] = field(default_factory=dict)
    """The plan's waypoints by name, where they ended up (moved ones at their last WP_MOVED)."""
    navigation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The time of every NAVIGATION (about 1 Hz): a change in ``blocks`` happened after the one before it."""
    carrot: float | None = None
    """s: the airframe's ``CARROT`` (the default approaching time of a ``go``), None if the ``.log`` has none."""
    start: float = 0.0
    end: float = 0.0

    def mode_at(self, t: float) -> tuple[str, str]:
        """The (autopilot, horizontal) modes in force at time t ("", "" before the first PPRZ_MODE)."""
        out = ("", "")
        for when, ap, horiz in self.modes:
            if when > t:
                break
            out = (ap, horiz)
        return out

    def wind_at(self, t: float) -> Wind:
        """The latest wind the ground station published by time t (the first one before it; calm if none)."""
        best = self.winds[0][1] if self.winds else Wind()
        for when, wind in self.winds:
            if when > t:
                break
            best = wind
        return best

    def block_name(self, block: int) -> str:
        if self.plan is not None and 0 <= block < len(self.plan.blocks):
            return self.plan.blocks[block].name
        return f"block {block}"


def _aircraft_section(log: Log, ac_id: str) -> str | None:
    """The ``<aircraft>`` of ``ac_id`` in the ``.log`` beside the data (None without one)."""
    path = log.data.with_suffix(".log")
    if not path.is_file():
        return None
    text = path.read_text(encoding="utf-8", errors="replace")
    for m in re.finditer(r"<aircraft\b[^>]*\bac_id=\"(\d+)\"", text, re.I):
        if m.group(1) == ac_id:
            end = text.find("</aircraft>", m.end())
            return text[m.end():end if end > 0 else len(text)]
    return None


def carrot_of(section: str) -> float | None:
    """The airframe's ``CARROT`` define (s) in an aircraft's section of a ``.log``."""
    for m in CARROT.finditer(section):
        value = re.search(r"\bvalue=\"([^\"]*)\"", m.group(0), re.I)
        try:
            return float(value.group(1)) if value else None
        except ValueError:
            return None
    return None


def flight_plan_of(log: Log, ac_id: str) -> FlightPlan | None:
    """The flight plan the ``.log`` holds for the aircraft (the generator's dump inside its <aircraft>)."""
    section = _aircraft_section(log, ac_id)
    if section is not None:
        path = log.data.with_suffix(".log")
        dump = DUMP.search(section)
        if dump is None:
            return None
        try:
            return parse_flight_plan(dump.group(0), str(path))
        except FlightPlanError:
            return None  # a plan we cannot read: the report goes without waypoints
    return None


def _pick_aircraft(log: Log, ac_id: str | None) -> str:
    """The aircraft asked for, or the one with the most GPS fixes (a log may hold several)."""
    fixes: dict[str, int] = {}
    for r in log.records(("GPS",)):
        fixes[r.ac_id] = fixes.get(r.ac_id, 0) + 1
    if not fixes:
        raise ValueError(f"{log.data}: no GPS fixes, nothing flown to read")
    if ac_id is None:
        return max(fixes, key=lambda a: fixes[a])
    if ac_id not in fixes:
        raise ValueError(f"{log.data}: no GPS fixes of aircraft {ac_id} (aircraft with fixes: "
                         + ", ".join(sorted(fixes)) + ")")
    return ac_id


def read_flight(log: Log, ac_id: str | None = None) -> Flight:
    """The flight of aircraft ``ac_id`` (default: the one with the most GPS fixes); ValueError if it has none."""
    ac = _pick_aircraft(log, ac_id)
    gps: list[tuple] = []
    est: list[tuple] = []
    air: list[tuple] = []
    power: list[tuple] = []
    modes: list[tuple[float, str, str]] = []
    blocks: list[tuple[float, int, int]] = []
    circles_raw: list[tuple] = []
    segments_raw: list[tuple] = []
    moved: dict[int, tuple[float, float]] = {}
    nav_times: list[float] = []
    refs: list[tuple[float, float, float, int, float | None]] = []
    takeoff = None
    for r in log.records():
        if r.ac_id != ac:
            continue
        try:
            _read(r, gps, est, air, power, modes, blocks, circles_raw, segments_raw, moved, refs)
        except ValueError:
            continue  # a value that does not convert: the reader counts malformed lines, a bad value is skipped
        if r.name == "NAVIGATION":
            nav_times.append(r.time)
        elif r.name == "TAKEOFF" and takeoff is None:
            takeoff = r.time
    counts = log.counts
    if refs:
        origin = (refs[-1][1], refs[-1][2], refs[-1][3])
    else:
        origin = (gps[0][1], gps[0][2], int(gps[0][-1]))
    e0, n0, zone = origin
    gps_local = [(t, e - e0, n - n0, *rest) for t, e, n, *rest, z in gps if z == zone]

    def ref_at(t: float) -> tuple[float, float]:
        here = (e0, n0)
        for when, e, n, _, _ in refs:
            if when > t:
                break
            here = (e, n)
        return here[0] - e0, here[1] - n0

    circles = []
    for t, x, y, radius in circles_raw:
        dx, dy = ref_at(t)
        circles.append((t, x + dx, y + dy, radius))
    segments = []
    for t, x1, y1, x2, y2 in segments_raw:
        dx, dy = ref_at(t)
        segments.append((t, x1 + dx, y1 + dy, x2 + dx, y2 + dy))
    plan = flight_plan_of(log, ac)
    section = _aircraft_section(log, ac)
    waypoints = {w.name: (w.x, w.y) for w in plan.waypoints} if plan else {}
    if plan:
        for wp_id, (e, n) in moved.items():
            if 1 <= wp_id <= len(plan.waypoints):
                waypoints[plan.waypoints[wp_id - 1].name] = (e - e0, n - n0)
    conf = log.aircraft.get(ac)
    ground_alt = refs[-1][4] if refs and refs[-1][4] is not None else (conf.ground_alt if conf else None)
    flight = Flight(
        ac_id=ac, name=conf.name if conf else "", origin=origin,
        gps=Series.of_rows(gps_local, ("x", "y", "alt", "speed", "course", "climb")),
        estimator=Series.of_rows(est, ("z", "z_dot")), airspeed=Series.of_rows(air, ("airspeed", "airspeed_sp")),
        power=Series.of_rows(power, ("voltage", "current", "energy")), modes=modes, blocks=blocks,
        circles=circles, segments=segments, takeoff=takeoff, ground_alt=ground_alt, plan=plan,
        waypoints=waypoints, start=counts.first or 0.0, end=counts.last or 0.0, navigation=np.array(nav_times),
        carrot=carrot_of(section) if section is not None else None)
    flight.winds = _winds(log, ac)
    return flight


def _read(r: Record, gps, est, air, power, modes, blocks, circles, segments, moved, refs) -> None:
    name = r.name
    if name == "GPS":
        if r.get("mode") >= FIX_3D:
            gps.append((r.time, r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("alt", "m"),
                        r.get("speed", "m/s"), math.radians(r.get("course", "deg")), r.get("climb", "m/s"),
                        r.get("utm_zone")))
    elif name == "ESTIMATOR":
        est.append((r.time, r.get("z", "m"), r.get("z_dot", "m/s")))
    elif name in ("AIRSPEED", "AIR_DATA"):
        air.append((r.time, r.get("airspeed", "m/s"), r.get("airspeed_sp", "m/s", math.nan)))
    elif name in ("BAT", "ENERGY"):
        volts = next((r.get(n, "V") for n in ("voltage", "bat") if r.has(n)), math.nan)
        amps = next((r.get(n, "A") for n in ("amps", "current", "amp") if r.has(n)), math.nan)
        mah = math.nan
        for n in ("energy", "charge"):
            if r.has(n):
                try:
                    mah = r.get(n, "mAh")
                except ValueError:
                    continue  # ENERGY.energy in Wh (2020) is no charge
                break
        power.append((r.time, volts, amps, mah))
    elif name == "PPRZ_MODE":
        ap, horiz = r.get("ap_mode"), r.get("ap_horizontal")
        entry = (r.time, FIXED_WING_MODES[ap] if 0 <= ap < len(FIXED_WING_MODES) else f"UNK({ap})",
                 HORIZ_MODES[horiz] if 0 <= horiz < len(HORIZ_MODES) else f"UNK({horiz})")
        if not modes or modes[-1][1:] != entry[1:]:
            modes.append(entry)
    elif name == "NAVIGATION":
        entry = (r.time, r.get("cur_block"), r.get("cur_stage"))
        if not blocks or blocks[-1][1:] != entry[1:]:
            blocks.append(entry)
    elif name == "CIRCLE":
        circles.append((r.time, r.get("center_east", "m"), r.get("center_north", "m"), r.get("radius", "m")))
    elif name == "SEGMENT":
        segments.append((r.time, r.get("segment_east_1", "m"), r.get("segment_north_1", "m"),
                         r.get("segment_east_2", "m"), r.get("segment_north_2", "m")))
    elif name == "WP_MOVED":
        moved[r.get("wp_id")] = (r.get("utm_east", "m"), r.get("utm_north", "m"))
    elif name == "NAVIGATION_REF":
        refs.append((r.time, r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("utm_zone"),
                     r.get("ground_alt", "m", None)))


def _winds(log: Log, ac: str) -> list[tuple[float, Wind]]:
    """The WIND messages the ground station would have published for the aircraft."""
    out = []
    for t, line in ground_messages(log):
        if not line.startswith("ground WIND "):
            continue
        w = WIND.parse(line)
        if str(w.ac_id) == ac:
            out.append((t, Wind.from_paparazzi(w.dir, w.wspeed)))
    return out


def open_flight(path: str | Path, messages: str | Path | None = None, ac_id: str | None = None) -> Flight:
    """:func:`read_flight` of the log at ``path`` (ValueError with a readable reason if it cannot be read)."""
    return read_flight(Log.open(path, messages), ac_id)
