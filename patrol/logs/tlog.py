"""A MAVLink telemetry log (``.tlog``): its frames with their times, what they count, and the flight
they hold, in the shape of a Paparazzi log's :class:`~.flight.Flight` so the same report draws it.

A ``.tlog`` (MAVProxy, Mission Planner, QGroundControl) is, for each frame the ground station
received, the Unix time in microseconds (8 bytes, big-endian) followed by the frame as it came
(MAVLink 1 or 2). We cut the frames ourselves, by their length byte, and decode each with
pymavlink's MAVLink 2 codec (dialect ardupilotmega): so each message keeps its frame's exact bytes
(what ``patrol replay`` sends), and a frame that is bad, cut short or of an unknown id is counted
and skipped, never fatal.
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from ..agents.geo import LocalFrame, utm_zone
from ..agents.mavmission import MAVLinkMessage, datagram, parser
from .flight import Flight, Series, extend_spans

SUFFIX = ".tlog"
MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
RESYNC_WINDOW = 3 * 24 * 3600.0
"""s: a timestamp this far from the last good one is no timestamp (pymavlink resyncs the same way)."""
GCS_AUTOPILOT = 8
"""MAV_AUTOPILOT_INVALID: a heartbeat of a ground station or companion, not of a vehicle's autopilot."""


def is_tlog(path: str | Path) -> bool:
    """Whether ``path`` names a MAVLink telemetry log."""
    return Path(path).suffix == SUFFIX


@dataclass(frozen=True)
class Frame:
    """One frame as recorded: when the ground station got it (Unix s), its bytes, its message."""

    time: float
    raw: bytes
    message: MAVLinkMessage


@dataclass
class Counts:
    """What a pass over a tlog met: good messages by (system id, type), bad frames by reason."""

    messages: Counter = field(default_factory=Counter)
    bad: Counter = field(default_factory=Counter)
    first: float | None = None
    last: float | None = None

    @property
    def good(self) -> int:
        return sum(self.messages.values())


class Tlog:
    """A ``.tlog`` file; :meth:`frames` reads it lazily and fills :attr:`counts` on a whole pass."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"{self.path}: no such MAVLink log")
        self.counts = Counts()

    def frames(self) -> Iterator[Frame]:
        """Every good frame in file order; bad ones are counted in ``counts.bad`` and skipped."""
        data = self.path.read_bytes()
        counts = self.counts = Counts()
        codec = parser(255, 0)
        pos, n = 0, len(data)
        while pos < n:
            if pos + 9 > n:
                counts.bad["cut short (end of file)"] += 1
                return
            (usec,) = struct.unpack_from(">Q", data, pos)
            t, magic = usec * 1e-6, data[pos + 8]
            plausible = counts.last is None or abs(t - counts.last) <= RESYNC_WINDOW
            if magic not in (MAGIC_V1, MAGIC_V2) or not plausible:
                counts.bad["no frame start (resynchronised)"] += 1
                pos = _resync(data, pos + 1, counts.last)
                continue
            size = _frame_size(data, pos + 8)
            if size is None or pos + 8 + size > n:
                counts.bad["cut short (end of file)"] += 1
                return
            raw = data[pos + 8:pos + 8 + size]
            pos += 8 + size
            good, bad = datagram(codec, raw)
            if bad or len(good) != 1:
                counts.bad[bad[0] if bad else "bad frame"] += 1
                continue
            msg = good[0]
            counts.messages[(msg.get_srcSystem(), msg.get_type())] += 1
            counts.first = t if counts.first is None else counts.first
            counts.last = t
            yield Frame(t, raw, msg)


def _frame_size(data: bytes, at: int) -> int | None:
    """Length of the frame starting at ``at`` (None when even its header is cut)."""
    if at + 3 > len(data):
        return None
    length = data[at + 1]
    if data[at] == MAGIC_V1:
        return 8 + length
    return 12 + length + (13 if data[at + 2] & 0x01 else 0)  # incompat flag 1: signed, 13 bytes more


def _resync(data: bytes, pos: int, last: float | None) -> int:
    """The next position holding a plausible timestamp followed by a frame start (the end if none)."""
    while pos + 9 <= len(data):
        if data[pos + 8] in (MAGIC_V1, MAGIC_V2):
            (usec,) = struct.unpack_from(">Q", data, pos)
            if last is None or abs(usec * 1e-6 - last) <= RESYNC_WINDOW:
                return pos
        pos += 1
    return len(data)


def mode_name(msg: MAVLinkMessage) -> str:
    """A HEARTBEAT's mode as the autopilot names it (ArduPlane's QLOITER, AUTO, ...), via pymavlink."""
    os.environ.setdefault("MAVLINK20", "1")  # read when mavutil is imported (as patrol.agents.mavmission)
    from pymavlink import mavutil

    return mavutil.mode_string_v10(msg)


def armed(msg: MAVLinkMessage) -> bool:
    return bool(msg.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class MissionItem:
    """One item of the mission the vehicle sent (MISSION_ITEM_INT or MISSION_ITEM), lat/lon in deg."""

    seq: int
    command: int
    frame: int
    lat: float
    lon: float
    alt: float

    @property
    def command_name(self) -> str:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        entry = mavlink.enums["MAV_CMD"].get(self.command)
        return entry.name.removeprefix("MAV_CMD_") if entry else f"CMD {self.command}"


@dataclass
class TlogFlight(Flight):
    """A vehicle's flight out of a ``.tlog``, as a :class:`Flight`: times from the log's first frame,
    positions metres east/north of home (its last HOME_POSITION, else the first fix), modes
    ``(time, mode, armed/disarmed)``, "blocks" the mission item current ``(time, seq, 0)``."""

    relative_alt: Series = field(default_factory=lambda: Series.of_rows([], ("alt",)))
    """Height above home (GLOBAL_POSITION_INT relative_alt, m)."""
    mission: dict[int, MissionItem] = field(default_factory=dict)
    """The mission the vehicle sent in the log (after its last MISSION_COUNT), by seq."""
    mission_count: int = 0
    reached: list[tuple[float, int]] = field(default_factory=list)
    """(time, seq) of each MISSION_ITEM_REACHED."""
    started: float = 0.0
    """Unix time of the log's first frame (times are from it)."""

    def block_name(self, block: int) -> str:
        item = self.mission.get(block)
        return item.command_name if item else f"item {block}"


def read_flight(tlog: Tlog, system: int | None = None) -> TlogFlight:
    """The flight of vehicle ``system`` (default: the one with the most GLOBAL_POSITION_INT); ValueError
    if it has no position."""
    frames = list(tlog.frames())
    fixes = Counter(f.message.get_srcSystem() for f in frames if f.message.get_type() == "GLOBAL_POSITION_INT")
    if not fixes:
        raise ValueError(f"{tlog.path}: no GLOBAL_POSITION_INT, nothing flown to read")
    if system is None:
        system = max(fixes, key=lambda s: fixes[s])
    elif system not in fixes:
        raise ValueError(f"{tlog.path}: no GLOBAL_POSITION_INT of system {system} (systems with positions: "
                         + ", ".join(str(s) for s in sorted(fixes)) + ")")
    t0 = frames[0].time
    rows: dict[str, list[tuple]] = defaultdict(list)
    modes: list[tuple[float, str, str]] = []
    current: list[tuple[float, int, int]] = []
    mission: dict[int, MissionItem] = {}
    count, home, reached = 0, None, []
    for f in frames:
        m, t, kind = f.message, f.time - t0, f.message.get_type()
        if m.get_srcSystem() != system:
            continue
        if kind == "GLOBAL_POSITION_INT":
            rows["fix"].append((t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, math.hypot(m.vx, m.vy) * 1e-2,
                                math.atan2(m.vy, m.vx), -m.vz * 1e-2))
            rows["relative"].append((t, m.relative_alt * 1e-3))
        elif kind == "VFR_HUD":
            rows["air"].append((t, m.airspeed, math.nan))
        elif kind in ("SYS_STATUS", "BATTERY_STATUS"):
            rows["power"].append((t, *_power(m)))
        elif kind == "HEARTBEAT" and m.autopilot != GCS_AUTOPILOT:
            entry = (t, mode_name(m), "armed" if armed(m) else "disarmed")
            if not modes or modes[-1][1:] != entry[1:]:
                modes.append(entry)
        elif kind == "MISSION_CURRENT":
            if not current or current[-1][1] != m.seq:
                current.append((t, m.seq, 0))
        elif kind == "MISSION_ITEM_REACHED":
            reached.append((t, m.seq))
        elif kind == "MISSION_COUNT" and getattr(m, "mission_type", 0) == 0:
            count, mission = m.count, {}
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and getattr(m, "mission_type", 0) == 0 and count:
            scale = 1e-7 if kind == "MISSION_ITEM_INT" else 1.0
            if m.seq < count:
                mission[m.seq] = MissionItem(m.seq, m.command, m.frame, m.x * scale, m.y * scale, m.z)
        elif kind == "HOME_POSITION":
            home = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
    fix = rows["fix"]
    lat0, lon0, alt0 = home if home else (fix[0][1], fix[0][2], fix[0][3] - rows["relative"][0][1])
    frame = LocalFrame(lat0, lon0)
    gps = [(t, *frame.to_xy(lat, lon), *rest) for t, lat, lon, *rest in fix]
    east, north = frame.origin_utm
    waypoints = {f"{i.seq} {i.command_name}": frame.to_xy(i.lat, i.lon) for i in mission.values()
                 if i.lat or i.lon}
    return TlogFlight(
        ac_id=str(system), name="MAVLink system", origin=(east, north, utm_zone(lon0)),
        gps=Series.of_rows(gps, ("x", "y", "alt", "speed", "course", "climb")),
        estimator=Series.of_rows([(t, alt, climb) for t, _, _, alt, _, _, climb in gps], ("z", "z_dot")),
        airspeed=Series.of_rows(rows["air"], ("airspeed", "airspeed_sp")),
        power=Series.of_rows(rows["power"], ("voltage", "current", "energy")), modes=modes, blocks=current,
        circles=[], segments=[], ground_alt=alt0, waypoints=waypoints,
        start=0.0, end=(tlog.counts.last or t0) - t0,
        relative_alt=Series.of_rows(rows["relative"], ("alt",)),
        mission=mission, mission_count=count, reached=reached, started=t0)


def _power(m: MAVLinkMessage) -> tuple[float, float, float]:
    """(voltage V, current A, charge used mAh) of a SYS_STATUS or BATTERY_STATUS; NaN where the
    vehicle says it does not know (voltage 0 or UINT16_MAX, current -1)."""
    if m.get_type() == "SYS_STATUS":
        mv, ca, mah = m.voltage_battery, m.current_battery, -1
    else:
        cells = [v for v in m.voltages if v != 0xFFFF]
        mv, ca, mah = (sum(cells) if cells else 0), m.current_battery, m.current_consumed
    volts = mv * 1e-3 if 0 < mv < 0xFFFF else math.nan
    amps = ca * 1e-2 if ca >= 0 else math.nan
    return volts, amps, (float(mah) if mah >= 0 else math.nan)


def modes(tlog: Tlog) -> dict[int, list[tuple[float, float, str]]]:
    """Each vehicle's modes over time, (from, to, mode) in s from the log's first frame, from its
    autopilot's HEARTBEATs."""
    out: dict[int, list[tuple[float, float, str]]] = defaultdict(list)
    t0 = None
    for f in tlog.frames():
        t0 = f.time if t0 is None else t0
        m = f.message
        if m.get_type() != "HEARTBEAT" or m.autopilot == GCS_AUTOPILOT:
            continue
        extend_spans(out[m.get_srcSystem()], f.time - t0, mode_name(m))
    return dict(out)


def info(tlog: Tlog) -> str:
    """The summary ``patrol log info`` prints for a tlog."""
    spans = modes(tlog)  # one pass: it fills tlog.counts too
    c = tlog.counts
    lines = [f"{tlog.path}: {c.good + sum(c.bad.values())} frames, {c.good} messages, "
             f"{sum(c.bad.values())} bad frames"]
    if c.first is not None and c.last is not None:
        lines.append(f"time 0.000 .. {c.last - c.first:.3f} s: {c.last - c.first:.1f} s "
                     f"(log started at Unix time {c.first:.2f})")
    by_system: dict[int, dict[str, int]] = defaultdict(dict)
    for (system, name), n in c.messages.items():
        by_system[system][name] = n
    for system in sorted(by_system):
        lines.append(f"system {system}: {sum(by_system[system].values())} messages")
        counts = sorted(by_system[system].items(), key=lambda kv: (-kv[1], kv[0]))
        lines.append("  " + ", ".join(f"{name} {n}" for name, n in counts))
        for start, end, mode in spans.get(system, []):
            lines.append(f"  {start:9.3f} .. {end:9.3f} s  {mode}")
    for what, n in sorted(c.bad.items(), key=lambda kv: (-kv[1], kv[0])):
        lines.append(f"bad frames: {what}: {n}")
    return "\n".join(lines)


def open_flight(path: str | Path, system: str | None = None) -> TlogFlight:
    """:func:`read_flight` of the tlog at ``path``; ValueError with a readable reason if unreadable."""
    if system is not None and not system.isdigit():
        raise ValueError(f"a MAVLink system id is a number, got {system!r}")
    return read_flight(Tlog(path), int(system) if system is not None else None)


def replay_frames(tlog: Tlog) -> Iterator[tuple[float, bytes]]:
    """(Unix time, raw frame) of every good frame, for ``patrol replay``."""
    return ((f.time, f.raw) for f in tlog.frames())

