"""What the Paparazzi server would have published on the ground bus, derived from a log's telemetry.

The server (``sw/ground_segment/tmtc/server.ml``; telemetry parsed by ``fw_server.ml`` and
``parse_messages_v1.ml``) keeps one record per aircraft, updates it from each telemetry message and
publishes it every 500 ms (FLIGHT_PARAM, NAV_STATUS once a NAVIGATION_REF is known, ENGINE_STATUS,
AP_STATUS, CIRCLE_STATUS or SEGMENT_STATUS, WAYPOINT_MOVED) and its wind estimate every 5 s. Here
the clock is the log's, so a recorded flight reads like a live one (docs/logs.md has the field by
field derivation). Not derived: SRTM ground heights (agl is above the flight plan's ground_alt),
camera, survey, telemetry-link and alert messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cache

from pyproj import Transformer

from ..agents.protocol import (AP_STATUS, ENGINE_STATUS, FLIGHT_PARAM, GROUND, NAV_STATUS, NEW_AIRCRAFT,
                               WAYPOINT_MOVED, WIND, Definition, Integer, Real, Word)
from .reader import Log, Record

PERIOD = 0.5
"""s between two publications of an aircraft's messages (server.ml ``aircraft_msg_period``)."""
WIND_PERIOD = 5.0
GPS_MODES = ("NOFIX", "DRO", "2D", "3D", "GPSDRO")
FIXED_WING_MODES = ("MANUAL", "AUTO1", "AUTO2", "HOME", "NOGPS", "FAIL")
GAZ_MODES = ("MANUAL", "THROTTLE", "CLIMB", "ALT")
LAT_MODES = ("MANUAL", "ROLL_RATE", "ROLL", "COURSE")
HORIZ_MODES = ("WAYPOINT", "ROUTE", "CIRCLE", "ATTITUDE")
STATE_FILTER_MODES = ("UNKNOWN", "INIT", "ALIGN", "OK", "GPS_LOST", "IMU_LOST", "COV_ERR", "IR_CONTRAST", "ERROR")
"""The server's tables (server_globals.ml), which its AP_STATUS words come from."""
AUTO2, FIX_3D, ROUTE, CIRCLE = 2, 3, 1, 2
GPS_EPOCH, WEEK = 315964800.0, 604800.0
"""Unix time of the GPS epoch (1980-01-06) and seconds per GPS week (leap seconds ignored, as the server does)."""
WIND_BINS = 36

CIRCLE_STATUS = Definition("CIRCLE_STATUS", (
    Word("ac_id"), Real("circle_lat", "%.7f", "deg"), Real("circle_long", "%.7f", "deg"), Integer("radius", "m")),
    GROUND)
SEGMENT_STATUS = Definition("SEGMENT_STATUS", (
    Word("ac_id"), Real("segment1_lat", "%.7f", "deg"), Real("segment1_long", "%.7f", "deg"),
    Real("segment2_lat", "%.7f", "deg"), Real("segment2_long", "%.7f", "deg")), GROUND)
"""The two ground messages of the server's set that patrol.agents.protocol does not define (no agent reads them)."""


@cache
def _utm(zone: int) -> Transformer:
    return Transformer.from_crs(f"EPSG:{32600 + zone}", "EPSG:4326", always_xy=True)


def latlon_of_utm(east: float, north: float, zone: int) -> tuple[float, float]:
    """Latitude and longitude (deg) of a Paparazzi UTM position (m). South of the equator Paparazzi's
    northing is negative (no false northing): the northern zone's projection carries it through."""
    if not 1 <= zone <= 60:
        raise ValueError(f"UTM zone {zone} is not 1..60")
    lon, lat = _utm(zone).transform(east, north)
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise ValueError(f"UTM {east} {north} zone {zone} is no position")
    return lat, lon


def _mode(table: tuple[str, ...], i: int) -> str:
    return table[i] if 0 <= i < len(table) else "UNK"


def wind_fit(speeds: list[tuple[float, float]], start: tuple[float, float]) -> tuple[tuple[float, float], float, float]:
    """The server's wind estimate (wind.ml): the wind W minimising the spread of |GS - W| over the ground
    speed vectors GS (east, north; m/s), by its Nelder-Mead from ``start`` (step 2 m/s, 100 iterations,
    precision 1e-3). Returns W, the mean airspeed and what the server sends as ``stddev``: the simplex's
    best value, which wind.ml maximises as minus the mean squared deviation (so it is <= 0)."""
    def mean(w):
        return sum(math.hypot(x - w[0], y - w[1]) for x, y in speeds) / len(speeds)

    def cost(w):
        m = mean(w)
        return sum((math.hypot(x - w[0], y - w[1]) - m) ** 2 for x, y in speeds) / len(speeds)

    def toward(p, g, k):
        return g[0] + k * (p[0] - g[0]), g[1] + k * (p[1] - g[1])

    s = sorted((cost(p), p) for p in (start, (start[0] + 2.0, start[1]), (start[0], start[1] + 2.0)))
    for _ in range(100):
        (fa, a), (fb, b), (fc, c) = s
        if (a[0] - c[0]) ** 2 + (a[1] - c[1]) ** 2 <= 1e-3:
            break
        g = ((a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3)  # wind.ml's barycenter of all three
        r = toward(c, g, -1.0)
        fr = cost(r)
        if fr < fa:
            e = toward(c, g, -2.0)
            fe = cost(e)
            s = [(fe, e) if fe < fr else (fr, r), (fa, a), (fb, b)]
            continue
        k = toward(c, g, 0.5)
        fk = cost(k)
        if fk < fb or fr < fb:
            v = (fr, r) if fr < fk else (fk, k)
            s = [v, (fa, a), (fb, b)] if v[0] < fa else [(fa, a), v, (fb, b)]
        else:
            mb, mc = toward(b, a, 0.5), toward(c, a, 0.5)
            s = sorted([(fa, a), (cost(mb), mb), (cost(mc), mc)])
    f, w = s[0]
    return w, mean(w), -f


@dataclass
class Aircraft:
    """The server's record of one aircraft (Aircraft_server.aircraft), SI units, angles in degrees."""

    id: str
    ground_alt: float = 0.0
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    climb: float = 0.0
    speed: float = 0.0
    course: float = 0.0
    heading: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    airspeed: float = -1.0
    unix_time: float = 0.0
    itow: int = 0
    gps_mode: int = -1
    ap_mode: int = -1
    gaz_mode: int = -1
    lat_mode: int = -1
    horiz_mode: int = -1
    state_filter_mode: int = -1
    kill: bool = False
    flight_time: int = 0
    block: int = 0
    stage: int = 0
    block_time: int = 0
    stage_time: int = 0
    dist_to_wp: float = 0.0
    nav_ref: tuple[float, float, int] | None = None
    target: tuple[float, float] = (0.0, 0.0)
    target_alt: float = 0.0
    target_climb: float = 0.0
    target_course: float = 0.0
    throttle: float = 0.0
    throttle_accu: float = 0.0
    bat: float = 0.0
    amp: float = 0.0
    charge: float = 0.0
    circle: tuple[float, float, int] | None = None
    segment: tuple[float, float, float, float] | None = None
    waypoints: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    estimator: bool = False
    """An ESTIMATOR came: alt and climb are its (before, as in 2005, they were the GPS's)."""
    heading_from_course: bool = False
    wind_bins: dict[int, tuple[float, float]] = field(default_factory=dict)
    wind: tuple[float, float] = (0.0, 0.0)
    week: int = 0
    """GPS week of the log's start, for GPS messages without one (the server takes today's)."""

    def at(self, x: float, y: float) -> tuple[float, float]:
        """Lat/lon of a point x m east and y m north of the navigation reference (ValueError without one)."""
        if self.nav_ref is None:
            raise ValueError("no NAVIGATION_REF yet")
        e, n, zone = self.nav_ref
        return latlon_of_utm(e + x, n + y, zone)


class Server:
    """The server's per-aircraft records fed with a log's records, published on the log's clock."""

    def __init__(self, log: Log) -> None:
        self.log = log
        self.aircraft: dict[str, Aircraft] = {}
        self.next: dict[str, float] = {}
        self.next_wind: dict[str, float] = {}

    def until(self, now: float) -> Iterator[tuple[float, str]]:
        """The publications due up to ``now``, in time order."""
        while self.next:
            ac_id = min(self.next, key=self.next.__getitem__)
            t = self.next[ac_id]
            if t > now:
                return
            self.next[ac_id] = round(t + PERIOD, 3)  # the log's millisecond clock, not float drift
            ac = self.aircraft[ac_id]
            for line in self.publish(ac):
                yield t, line
            if self.next_wind[ac_id] <= t:
                self.next_wind[ac_id] = round(t + WIND_PERIOD, 3)
                wind = self.publish_wind(ac)
                if wind:
                    yield t, wind

    def handle(self, r: Record) -> list[str]:
        """Update from one record; the lines it publishes at once (NEW_AIRCRAFT)."""
        if r.definition.klass != "telemetry":
            return []  # uplink lines of the log (BLOCK, MOVE_WP, SETTING): the ground's, not the aircraft's
        out = []
        ac = self.aircraft.get(r.ac_id)
        if ac is None:
            if r.name not in ("ALIVE", "PPRZ_MODE"):  # the server's ident_msg (PPRZ_MODE: -replay_old_log)
                return []
            conf = self.log.aircraft.get(r.ac_id)
            week = int((self.log.start - GPS_EPOCH) // WEEK) if self.log.start else 0
            ac = self.aircraft[r.ac_id] = Aircraft(r.ac_id, ground_alt=(conf.ground_alt or 0.0) if conf else 0.0,
                                                   week=week)
            self.next[r.ac_id], self.next_wind[r.ac_id] = round(r.time + PERIOD, 3), round(r.time + WIND_PERIOD, 3)
            out.append(NEW_AIRCRAFT.format(r.ac_id))
        handler = HANDLERS.get(r.name)
        if handler is not None:
            try:
                handler(ac, r)
            except (ValueError, KeyError) as e:
                self.log.counts.malformed[f"{r.name}: {e}"] += 1
        return out

    def publish(self, a: Aircraft) -> list[str]:
        out = [FLIGHT_PARAM.format(a.id, a.roll, a.pitch, a.heading, a.lat, a.lon, a.speed, a.course, a.alt, a.climb,
                                   a.alt - a.ground_alt, a.unix_time, a.itow, a.airspeed)]
        if a.nav_ref is not None:
            out.append(NAV_STATUS.format(a.id, a.block, a.stage, a.block_time, a.stage_time, a.target[0], a.target[1],
                                         a.target_climb, a.target_alt, a.target_course, a.dist_to_wp))
        out.append(ENGINE_STATUS.format(a.id, a.throttle, a.throttle_accu, 0.0, 0.0, a.bat, a.amp, a.charge))
        ap_mode = _mode(FIXED_WING_MODES, a.ap_mode)
        out.append(AP_STATUS.format(a.id, ap_mode, _mode(LAT_MODES, a.lat_mode), _mode(HORIZ_MODES, a.horiz_mode),
                                    _mode(GAZ_MODES, a.gaz_mode), _mode(GPS_MODES, a.gps_mode),
                                    "ON" if a.kill else "OFF", a.flight_time,
                                    _mode(STATE_FILTER_MODES, a.state_filter_mode)))
        if a.horiz_mode == CIRCLE and a.circle is not None:
            out.append(CIRCLE_STATUS.format(a.id, *a.circle))
        elif a.horiz_mode == ROUTE and a.segment is not None:
            out.append(SEGMENT_STATUS.format(a.id, *a.segment))
        for wp_id, (lat, lon, alt) in sorted(a.waypoints.items()):
            out.append(WAYPOINT_MOVED.format(a.id, wp_id, lat, lon, alt, a.ground_alt))
        return out

    def publish_wind(self, a: Aircraft) -> str | None:
        if len(a.wind_bins) < 3:
            return None
        w, mean, stddev = wind_fit(list(a.wind_bins.values()), a.wind)
        a.wind = w
        towards = math.degrees(math.atan2(w[0], w[1]))  # where the wind blows to, clockwise from north
        return WIND.format(a.id, (towards + 180.0) % 360.0, math.hypot(*w), mean, stddev)


def _norm(deg: float) -> float:
    return deg % 360.0


def _gps(a: Aircraft, r: Record) -> None:
    mode = r.get("mode")
    a.gps_mode = mode if 0 <= mode < len(GPS_MODES) else -1
    if a.gps_mode < FIX_3D:
        return
    a.lat, a.lon = latlon_of_utm(r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("utm_zone"))
    tow = r.get("itow", "ms")
    a.itow = int(tow)
    week = r.get("week", default=0) or a.week
    a.unix_time = GPS_EPOCH + week * WEEK + int(tow / 1000.0) if week else 0.0
    a.speed = r.get("speed", "m/s")
    a.course = _norm(r.get("course", "deg"))
    if a.heading_from_course:
        a.heading = a.course
    if not a.estimator:
        a.alt, a.climb = r.get("alt", "m"), r.get("climb", "m/s")
    if a.speed > 3.0 and a.ap_mode == AUTO2:
        c = math.radians(a.course)
        a.wind_bins[min(int(WIND_BINS * c / (2 * math.pi)), WIND_BINS - 1)] = (a.speed * math.sin(c),
                                                                               a.speed * math.cos(c))


def _estimator(a: Aircraft, r: Record) -> None:
    a.estimator = True
    a.alt, a.climb = r.get("z", "m"), r.get("z_dot", "m/s")


def _attitude(a: Aircraft, r: Record) -> None:
    a.roll, a.pitch = r.get("phi", "deg"), r.get("theta", "deg")
    if r.definition.fields[r.definition.index["phi"]].type.startswith(("int", "uint")):
        a.heading_from_course = True  # degrees in integers: the old message, whose psi the server ignored
    else:
        a.heading = _norm(r.get("psi", "deg"))


def _navigation_ref(a: Aircraft, r: Record) -> None:
    a.nav_ref = (r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("utm_zone"))
    latlon_of_utm(*a.nav_ref)  # a reference that is no position is refused here, not at each use
    ground_alt = r.get("ground_alt", "m", default=None)
    if ground_alt is not None:
        a.ground_alt = ground_alt


def _navigation(a: Aircraft, r: Record) -> None:
    a.block, a.stage = r.get("cur_block"), r.get("cur_stage")
    a.dist_to_wp = math.sqrt(max(r.get("dist2_wp"), 0.0)) if r.has("dist2_wp") else r.get("dist_wp", "m", 0.0)
    _times(a, r)


def _times(a: Aircraft, r: Record) -> None:
    """Flight, block and stage times and the kill switch: in BAT until about 2016, in NAVIGATION after."""
    for name in ("flight_time", "block_time", "stage_time"):
        if r.has(name):
            setattr(a, name, int(r.get(name, "s")))
    if r.has("kill_auto_throttle"):
        a.kill = r.get("kill_auto_throttle") != 0


def _power(a: Aircraft, r: Record) -> None:
    """BAT (throttle in pprz units of 9600) or ENERGY (throttle in %): the fields the definition has."""
    for name in ("throttle", "desired_gaz"):
        if r.has(name):
            f = r.definition.fields[r.definition.index[name]]
            a.throttle = r.get(name) / (1.0 if f.unit == "%" else 9600.0) * 100.0
            break
    for names, unit, attr in ((("voltage", "bat"), "V", "bat"), (("current", "amp", "amps"), "A", "amp"),
                              (("charge", "energy"), "Ah", "charge")):
        for name in names:
            if r.has(name):
                try:
                    setattr(a, attr, r.get(name, unit))
                except ValueError:
                    continue  # e.g. ENERGY.energy in Wh (2020) is no charge
                break
    _times(a, r)


def _pprz_mode(a: Aircraft, r: Record) -> None:
    a.ap_mode = r.get("ap_mode")
    a.gaz_mode, a.lat_mode, a.horiz_mode = r.get("ap_gaz"), r.get("ap_lateral"), r.get("ap_horizontal")


def _desired(a: Aircraft, r: Record) -> None:
    x = r.get("x", "m") if r.has("x") else r.get("desired_x", "m")
    y = r.get("y", "m") if r.has("y") else r.get("desired_y", "m")
    if a.nav_ref is not None:
        a.target = a.at(x, y)
    a.target_alt = r.get("altitude", "m") if r.has("altitude") else r.get("desired_altitude", "m")
    a.target_climb = r.get("climb", "m/s") if r.has("climb") else r.get("desired_climb", "m/s")
    if r.has("course"):
        a.target_course = _norm(r.get("course", "deg"))


def _circle(a: Aircraft, r: Record) -> None:
    if a.nav_ref is not None and a.horiz_mode == CIRCLE:
        a.circle = (*a.at(r.get("center_east", "m"), r.get("center_north", "m")), int(r.get("radius", "m")))


def _segment(a: Aircraft, r: Record) -> None:
    if a.nav_ref is not None and a.horiz_mode == ROUTE:
        a.segment = (*a.at(r.get("segment_east_1", "m"), r.get("segment_north_1", "m")),
                     *a.at(r.get("segment_east_2", "m"), r.get("segment_north_2", "m")))


def _wp_moved(a: Aircraft, r: Record) -> None:
    if a.nav_ref is not None:
        zone = r.get("utm_zone", default=a.nav_ref[2])
        lat, lon = latlon_of_utm(r.get("utm_east", "m"), r.get("utm_north", "m"), zone)
        a.waypoints[r.get("wp_id")] = (lat, lon, r.get("alt", "m"))


def _airspeed(a: Aircraft, r: Record) -> None:
    a.airspeed = r.get("airspeed", "m/s")


def _calibration(a: Aircraft, r: Record) -> None:
    a.throttle_accu = r.get("climb_sum_err")


def _state_filter(a: Aircraft, r: Record) -> None:
    mode = r.get("state_filter_mode")
    a.state_filter_mode = mode if 0 <= mode < len(STATE_FILTER_MODES) else -1


HANDLERS = {
    "GPS": _gps, "ESTIMATOR": _estimator, "ATTITUDE": _attitude, "NAVIGATION_REF": _navigation_ref,
    "NAVIGATION": _navigation,
    "BAT": _power, "ENERGY": _power, "PPRZ_MODE": _pprz_mode, "DESIRED": _desired, "CIRCLE": _circle,
    "SEGMENT": _segment, "WP_MOVED": _wp_moved, "AIRSPEED": _airspeed, "AIR_DATA": _airspeed,
    "CALIBRATION": _calibration, "STATE_FILTER_STATUS": _state_filter,
}


def ground_messages(log: Log) -> Iterator[tuple[float, str]]:
    """(log time, ground line) of everything the server would have published while the log was recorded,
    in time order, up to one period past the last record (sender ``ground``, formatted by
    patrol.agents.protocol's definitions)."""
    server = Server(log)
    for record in log.records():
        yield from server.until(record.time)
        for line in server.handle(record):
            yield record.time, line
    if log.counts.last is not None:
        yield from server.until(log.counts.last + PERIOD)  # the publication that shows the last record
