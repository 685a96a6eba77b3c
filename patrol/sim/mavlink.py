"""The simulator's aircraft as ArduPlane-like MAVLink vehicles (``patrol sim --link mavlink``, docs/mavlink.md).

The seam is the simulator core's own interface, the one the Ivy shell uses: :class:`Vehicles` hands
the core ground commands (``MOVE_WAYPOINT``, ``DL_SETTING``, ``JUMP_TO_BLOCK`` on the patrol's flight
plan) and reads what it publishes (``FLIGHT_PARAM``, ``NAV_STATUS``, ``AP_STATUS``,
``ENGINE_STATUS``, ``WIND``, ``PATROL_TASK_RESULT``), so the same aircraft models fly the same paths
whichever link the agents use. Around it, each aircraft is a vehicle of its own: system id = its
``ac_id``, component 1 (the payload, which relays the task verdicts, is component 100), MAVLink 2.

- It streams HEARTBEAT (fixed wing, ArduPilot, Plane's custom mode), SYSTEM_TIME,
  GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD (every telemetry tick, 2 Hz), SYS_STATUS, BATTERY_STATUS,
  EXTENDED_SYS_STATE, MISSION_CURRENT (1 Hz), WIND and HOME_POSITION (every 5 s), and
  MISSION_ITEM_REACHED, STATUSTEXT as things happen.
- It serves the mission protocol (:mod:`patrol.agents.mavmission`): uploads (seq 0 stays its own
  home, items checked), downloads, MISSION_CLEAR_ALL, MISSION_SET_CURRENT; COMMAND_LONG and
  COMMAND_INT are answered by COMMAND_ACK (UNSUPPORTED for what is not modelled).
- Flying a mission (MISSION_START, or the mode set to AUTO): the vehicle recognises the five
  mission shapes of the environment's orders (:func:`shape_of`) and flies each with the flight
  plan's block for it; any other mission is refused (DENIED, with a STATUSTEXT saying why).
  LOITER and GUIDED circle where the aircraft is, RTL circles home; MANUAL only changes the
  reported mode (no pilot is simulated).
- A vehicle ignores what is addressed to another system id; bad frames, unknown system ids and
  refused items are counted in :attr:`Vehicles.rejected` and logged.
- With a key, MAVLink 2 signing: every frame a vehicle sends is signed, and frames unsigned,
  wrongly signed, replayed or out of the time window are refused and counted (docs/mavlink.md).
  The vehicles' key is their file's, not a ground station's: SETUP_SIGNING is refused.
- With a state file, the vehicles (mode, mission, progress) are kept in the simulator's own state
  file (:func:`patrol.sim.shell.save_state`), so that a restarted simulator flies on where it was
  (:meth:`Vehicles.resume`, ``patrol sim --link mavlink --resume``).
"""

from __future__ import annotations

import logging
import math
import select
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..agents import protocol as P
from ..agents.mavmission import (Ack, Count, Item, ItemMessage, Message, Peer, Receiver, Result, Sender, connect,
                                 datagram, from_wire, is_transfer, mavlink, parser, to_wire)
from ..agents.mission import Kind, Point
from ..agents.protocol import BadMessage
from .shell import STATE_EVERY, clock_start, load_state, save_state
from .simulator import EPOCH, MATCH, Simulator

log = logging.getLogger("patrol.sim")

PAYLOAD = 100
"""The payload's component (MAV_COMP_ID_CAMERA): it relays the task verdicts."""
MANUAL, AUTO, RTL, LOITER, TAKEOFF, GUIDED = 0, 10, 11, 12, 13, 15
MODES = {MANUAL: "MANUAL", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER", TAKEOFF: "TAKEOFF", GUIDED: "GUIDED"}
"""The ArduPlane modes a vehicle takes (custom mode numbers)."""
MAX_ITEMS = 700
"""Items a vehicle can store (more: NO_SPACE)."""
SLOW_PERIOD = 1.0
HOME_PERIOD = 5.0
HOLDING, TAKEOFF_BLOCK, STANDBY, LANDED = "Holding point", "Takeoff", "Standby", "Landed"
STANDBY_WP = "STDBY"
TICK = 0.02


@dataclass(frozen=True)
class Shape:
    """A mission the vehicle can fly: the plan's lines that carry it out and the item seq of each block."""

    name: str
    lines: list[str]
    seq_of_block: dict[str, int]


@dataclass
class Vehicle:
    """One aircraft as a MAVLink vehicle: its codecs, mode, mission and transfers."""

    id: int
    codec: mavlink.MAVLink
    payload: mavlink.MAVLink
    mission: list[Item]
    mode: int = AUTO
    armed: bool = True
    seq: int = 0
    shape: Shape | None = None
    flying: bool = False
    upload: Receiver | None = None
    download: Sender | None = None
    block: str = HOLDING
    slow_at: float = -math.inf
    home_at: float = -math.inf
    battery: tuple[float, float, float, float] = (12.6, 0.0, 0.0, 0.0)
    """Volts, amps, Ah used, throttle %."""
    killed: bool = False
    reported: list[int] = field(default_factory=list)


TRANSIENT = ("codec", "payload", "upload", "download")
"""What a vehicle does not keep in the state file: its codecs (built again with the key) and the
transfers under way (wall-timed; the ground station's time-outs ask again)."""
LINK = "mavlink"
"""The shell's part of a state file written by these vehicles."""


class Vehicles:
    """The simulator's aircraft as MAVLink vehicles: datagrams in, frames out (no socket)."""

    def __init__(self, sim: Simulator, clock: Callable[[], float] = time.monotonic, key: bytes | None = None,
                 wall: Callable[[], float] = time.time) -> None:
        """``clock`` times the transfers; with ``key``, frames are signed and checked against ``wall``
        (Unix time, which a peer's signing timestamps follow)."""
        self.sim, self.clock = sim, clock
        self.plan = sim.plan
        self.codec = parser(0, 0, key, wall)
        self.rejected: Counter[str] = Counter()
        """Refused frames, messages and items, per reason."""
        lat, lon = self.plan.frame.to_latlon(*self._home_xy())
        self.home = Item(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, x=_e7(lat), y=_e7(lon),
                         z=self.plan.ground_alt)
        self.vehicles = {int(k): Vehicle(int(k), parser(int(k), 1, key, wall), parser(int(k), PAYLOAD, key, wall),
                                         [self.home]) for k in sim.aircraft}
        self.changed = False
        """A vehicle's kept state changed since the last :meth:`save` (a mission, a command)."""

    # -- the state file -------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """The simulator's state and the vehicles' in ``path``, at once (the Ivy simulator's file, its
        shell part the vehicles')."""
        kept = {k: {f.name: getattr(v, f.name) for f in fields(Vehicle) if f.name not in TRANSIENT}
                for k, v in self.vehicles.items()}
        save_state(self.sim, path, {"link": LINK, "vehicles": kept})
        self.changed = False

    def resume(self, path: Path) -> None:
        """Put the simulator and the vehicles where the state in ``path`` left them; ValueError if it
        is not the state of these vehicles (another mission, scenario, or the Ivy simulator's)."""
        shell = load_state(self.sim, path)
        if not isinstance(shell, dict) or shell.get("link") != LINK:
            raise ValueError(f"{path} is the state of the simulator on Ivy, not of MAVLink vehicles "
                             "(resume it without --link mavlink)")
        if set(shell["vehicles"]) != set(self.vehicles):
            raise ValueError(f"{path} holds vehicles {sorted(shell['vehicles'])}, the mission {sorted(self.vehicles)}")
        for k, kept in shell["vehicles"].items():
            vars(self.vehicles[k]).update(kept)

    def _home_xy(self) -> tuple[float, float]:
        home = self.plan.waypoint("HOME")
        return home.x, home.y

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        n = self.rejected[reason]
        if n <= 10 or n % 100 == 0:
            log.warning("MAVLink: rejected (%s) %s [%d so far]", reason, detail, n)

    # -- in -------------------------------------------------------------------------------------

    def receive(self, data: bytes) -> list[bytes]:
        """One datagram at the simulator's time: the frames to send back."""
        messages, bad = datagram(self.codec, data)
        for reason in bad:
            self._reject(reason, f"{len(data)} bytes")
        out: list[bytes] = []
        for msg in messages:
            target = getattr(msg, "target_system", None)
            if target is None:
                continue  # heartbeats and other broadcasts of the ground station
            if target == 0:
                for v in self.vehicles.values():
                    out += self._message(v, msg)
            elif target in self.vehicles:
                out += self._message(self.vehicles[target], msg)
            else:
                self._reject("unknown system", f"{msg.get_type()} for system {target}")
        return out

    def _message(self, v: Vehicle, msg: object) -> list[bytes]:
        ac = self.sim.aircraft[str(v.id)]
        if ac.crashed or not ac.linked:
            return []  # nobody to hear it
        source: Peer = (msg.get_srcSystem(), msg.get_srcComponent())  # type: ignore[attr-defined]
        kind: str = msg.get_type()  # type: ignore[attr-defined]
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(v, msg, kind)
        if kind == "SETUP_SIGNING":  # a key over the air, never: its key is its file's
            self._reject("setup signing", f"from {source} for system {v.id}")
            return []
        if kind == "MISSION_CLEAR_ALL":
            v.mission, v.seq, v.shape, v.flying = [self.home], 0, None, False
            self.changed = True
            return self._frames(v, [to_wire(Ack(Result.ACCEPTED), source)])
        if kind == "MISSION_SET_CURRENT":
            self.changed = True
            result = self._set_current(v, msg.seq)  # type: ignore[attr-defined]
            return self._frames(v, [self._mission_current(v)]) if result == mavlink.MAV_RESULT_ACCEPTED else []
        if kind == "MISSION_REQUEST_LIST":
            if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                return self._frames(v, [to_wire(Ack(Result.UNSUPPORTED), source)])
            v.download = Sender(source, list(v.mission), self.clock())
            return self._frames(v, [to_wire(m, source) for m in v.download.start(self.clock())])
        message = from_wire(msg)  # type: ignore[arg-type]
        if message is None:
            return []
        return self._transfer(v, source, message)

    def _transfer(self, v: Vehicle, source: Peer, message: Message) -> list[bytes]:
        now = self.clock()
        if isinstance(message, Count):
            if message.count > MAX_ITEMS:
                return self._frames(v, [to_wire(Ack(Result.NO_SPACE), source)])
            if v.upload is not None and not v.upload.over and v.upload.peer != source:
                return self._frames(v, [to_wire(Ack(Result.DENIED), source)])  # busy with another ground station
            v.upload = Receiver(source, now, check=self._check)
            return self._answer(v, source, v.upload.begin(message.count, now))
        uploading = v.upload is not None and not v.upload.over
        if isinstance(message, ItemMessage) or (isinstance(message, Ack) and uploading):
            if v.upload is None or not uploading:
                self._reject("stray mission message", f"item for system {v.id}, no upload open")
                return []
            return self._answer(v, source, v.upload.receive(source, message, now))
        if v.download is None or v.download.over:
            self._reject("stray mission message", f"{type(message).__name__} for system {v.id}, no download open")
            return []
        return self._frames(v, [to_wire(m, source) for m in v.download.receive(source, message, now)])

    def _answer(self, v: Vehicle, source: Peer, answers: list[Message]) -> list[bytes]:
        u = v.upload
        assert u is not None  # answering an upload
        if u.over:
            if u.result is Result.ACCEPTED:
                self.changed = True
                v.mission = [self.home, *u.items[1:]]
                v.seq, v.shape = min(v.seq, len(v.mission) - 1), None
                log.info("aircraft %s: mission of %d items", v.id, len(v.mission))
        return self._frames(v, [to_wire(m, source) for m in answers])

    def _check(self, item: Item) -> Result | None:
        if item.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            if not -90e7 <= item.x <= 90e7:
                self._reject("item out of range", f"item {item.seq}: latitude {item.x / 1e7}")
                return Result.INVALID_PARAM5_X
            if not -180e7 <= item.y <= 180e7:
                self._reject("item out of range", f"item {item.seq}: longitude {item.y / 1e7}")
                return Result.INVALID_PARAM6_Y
        return None

    def tick(self) -> list[bytes]:
        """Transfers' time-outs (wall time)."""
        now = self.clock()
        out: list[bytes] = []
        for v in self.vehicles.values():
            for t in (v.upload, v.download):
                if t is not None and not t.over:
                    out += self._frames(v, [to_wire(m, t.peer) for m in t.tick(now)])
        return out

    # -- commands -------------------------------------------------------------------------------

    def _command(self, v: Vehicle, msg: object, kind: str) -> list[bytes]:
        self.changed = True
        cmd = msg.command  # type: ignore[attr-defined]
        p = [msg.param1, msg.param2, msg.param3, msg.param4]  # type: ignore[attr-defined]
        texts: list[str] = []
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(v, int(p[1]), texts) if int(p[0]) & 1 else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_MISSION_START:
            result = self._start(v, max(1, int(p[0])), texts)
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            result = self._set_current(v, int(p[0]), texts)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(v, texts)
        elif cmd in (mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_CMD_DO_SET_SERVO):
            texts.append("Payload released")  # the ball itself is the flight plan's drop: not simulated here
            result = mavlink.MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            v.armed, result = p[0] == 1, mavlink.MAV_RESULT_ACCEPTED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        frames = [mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, t.encode()[:50]) for t in texts]
        source = (msg.get_srcSystem(), msg.get_srcComponent())  # type: ignore[attr-defined]
        ack = mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, *source)
        return self._frames(v, [*frames, ack, *([self._mission_current(v)] if v.flying else [])])

    def _set_mode(self, v: Vehicle, mode: int, texts: list[str]) -> int:
        if mode not in MODES:
            texts.append(f"Mode {mode} not available")
            return mavlink.MAV_RESULT_UNSUPPORTED
        if mode == AUTO:
            return self._start(v, max(1, v.seq), texts)
        v.mode = mode
        if mode in (LOITER, GUIDED, RTL):
            air = self.sim.aircraft[str(v.id)].aircraft.air
            x, y = (air.x, air.y) if mode != RTL else self._mission_xy(self.home)
            lat, lon = self.sim.frame.to_latlon(x, y)
            self._drive(v, [self._move(v, STANDBY_WP, lat, lon, self.plan.ground_alt + self.sim.mission.height),
                            self._jump(v, STANDBY)])
            v.flying = False
        return mavlink.MAV_RESULT_ACCEPTED

    def _start(self, v: Vehicle, seq: int, texts: list[str]) -> int:
        try:
            shape = shape_of(v.mission, self.sim, v.id)
        except ValueError as e:
            texts.append(f"Mission not flown: {e}"[:50])
            return mavlink.MAV_RESULT_DENIED
        v.mode, v.shape, v.flying, v.seq, v.reported = AUTO, shape, True, seq, []
        self._drive(v, shape.lines)
        texts.append(f"Mission: {len(v.mission) - 1} WP, {shape.name}")
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_current(self, v: Vehicle, seq: int, texts: list[str] | None = None) -> int:
        if not 0 < seq < len(v.mission):
            text = f"Mission item {seq} out of range"
            if texts is not None:
                texts.append(text)
            self._reject("item out of range", f"system {v.id}: current {seq} of {len(v.mission)}")
            return mavlink.MAV_RESULT_DENIED
        v.seq = seq
        return mavlink.MAV_RESULT_ACCEPTED if v.mode != AUTO else self._start(v, seq, texts or [])

    def _takeoff(self, v: Vehicle, texts: list[str]) -> int:
        if v.block != HOLDING:
            texts.append("Takeoff: not on the ground")
            return mavlink.MAV_RESULT_DENIED
        v.mode, v.flying = TAKEOFF, False
        self._drive(v, [self._jump(v, TAKEOFF_BLOCK)])
        return mavlink.MAV_RESULT_ACCEPTED

    # -- the simulator's lines ------------------------------------------------------------------

    def _drive(self, v: Vehicle, lines: list[str]) -> None:
        for line in lines:
            self.sim.handle(line)  # answers (WAYPOINT_MOVED) are Ivy's: not MAVLink's

    def _move(self, v: Vehicle, name: str, lat: float, lon: float, alt: float) -> str:
        return P.MOVE_WAYPOINT.format(v.id, self.plan.waypoint_id(name), lat, lon, alt, sender="mavlink")

    def _jump(self, v: Vehicle, block: str) -> str:
        return P.JUMP_TO_BLOCK.format(v.id, self.plan.block_id(block), sender="mavlink")

    def _mission_xy(self, item: Item) -> tuple[float, float]:
        return self.sim.frame.to_xy(item.x / 1e7, item.y / 1e7)

    # -- out ------------------------------------------------------------------------------------

    def _frames(self, v: Vehicle, messages: list[object], payload: bool = False) -> list[bytes]:
        codec = v.payload if payload else v.codec
        return [m.pack(codec) for m in messages]  # type: ignore[attr-defined]

    def advance(self, until: float, between: Callable[[], object] = lambda: None) -> list[tuple[float, bytes]]:
        """Fly to sim time ``until``: every datagram the vehicles send on the way, with its sim time;
        ``between`` is called after each of the core's lines (the shell serves transfers there).

        The frames a vehicle sends for one of the core's lines (a fix: SYSTEM_TIME,
        GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, and each second five more) travel in one datagram,
        as an autopilot's UDP link packs what it has to send: a quarter of the datagrams to read,
        relay and wake up for, at both ends."""
        out: list[tuple[float, bytes]] = []
        for t, line in self.sim.advance(until):
            frames = self._line(t, line)
            if frames:
                out.append((t, b"".join(frames)))
            between()
        return out

    def _line(self, t: float, line: str) -> list[bytes]:
        parts = line.split()
        if len(parts) < 3:
            return []
        v = self.vehicles.get(int(parts[2])) if parts[2].isdigit() else None
        if v is None:
            return []
        try:
            return self._telemetry(v, t, parts[1], line)
        except BadMessage as e:
            log.warning("simulator line not translated: %s", e)
            return []

    def _telemetry(self, v: Vehicle, t: float, name: str, line: str) -> list[bytes]:
        boot = int(round(t * 1000))
        if name == P.FLIGHT_PARAM.name:
            m = P.FLIGHT_PARAM.parse(line)
            course, heading = math.radians(m.course), math.radians(m.heading)
            vn, ve = m.speed * math.cos(course), m.speed * math.sin(course)
            out: list[object] = [
                mavlink.MAVLink_system_time_message(int((EPOCH + t) * 1e6), boot),
                mavlink.MAVLink_global_position_int_message(boot, _e7(m.lat), _e7(m.long), int(m.alt * 1000),
                                                            int(m.agl * 1000), int(vn * 100), int(ve * 100),
                                                            int(-m.climb * 100), int(m.heading * 100) % 36000),
                mavlink.MAVLink_attitude_message(boot, math.radians(m.roll), math.radians(m.pitch),
                                                 math.atan2(math.sin(heading), math.cos(heading)), 0, 0, 0),
                mavlink.MAVLink_vfr_hud_message(m.airspeed, m.speed, int(m.heading) % 360, int(v.battery[3]),
                                                m.alt, m.climb),
            ]
            if t - v.slow_at >= SLOW_PERIOD - 1e-6:
                v.slow_at = t
                out += self._slow(v)
            if t - v.home_at >= HOME_PERIOD - 1e-6:
                v.home_at = t
                out.append(mavlink.MAVLink_home_position_message(self.home.x, self.home.y,
                                                                 int(self.home.z * 1000), 0, 0, 0, [1, 0, 0, 0],
                                                                 0, 0, 0))
            return self._frames(v, out)
        if name == P.NAV_STATUS.name:
            m = P.NAV_STATUS.parse(line)
            return self._frames(v, self._block(v, self.plan.blocks[m.cur_block].name))
        if name == P.AP_STATUS.name:
            v.killed = P.AP_STATUS.parse(line).kill_mode == "ON"
            return []
        if name == P.ENGINE_STATUS.name:
            m = P.ENGINE_STATUS.parse(line)
            v.battery = (m.bat, m.amp, m.charge, m.throttle)
            return []
        if name == P.WIND.name:
            m = P.WIND.parse(line)
            return self._frames(v, [mavlink.MAVLink_wind_message(m.dir, m.wspeed, 0.0)])
        if name == P.TASK_RESULT.name:
            m = P.TASK_RESULT.parse(line)
            text = f"PATROL_TASK_RESULT {m.target} {m.kind} {m.result}".encode()[:50]
            return self._frames(v, [mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, text)],
                                payload=True)
        return []

    def _slow(self, v: Vehicle) -> list[object]:
        volts, amps, used, _ = v.battery
        left = max(0, min(100, int(round(100 * (volts - 10.2) / (12.6 - 10.2)))))
        ground = v.block in (HOLDING, LANDED)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        if v.mode in (AUTO, RTL, LOITER, GUIDED, TAKEOFF):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        status = mavlink.MAV_STATE_EMERGENCY if v.killed else (
            mavlink.MAV_STATE_STANDBY if ground else mavlink.MAV_STATE_ACTIVE)
        sensors = mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        return [
            mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                              v.mode, status, 3),
            mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 0, int(volts * 1000), int(amps * 100), left,
                                               0, 0, 0, 0, 0, 0),
            mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                                   32767, [int(volts * 1000)] + [65535] * 9, int(amps * 100),
                                                   int(used * 1000), -1, left),
            mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                       mavlink.MAV_LANDED_STATE_ON_GROUND if ground
                                                       else mavlink.MAV_LANDED_STATE_IN_AIR),
            self._mission_current(v),
        ]

    def _mission_current(self, v: Vehicle) -> object:
        total = len(v.mission) - 1
        if total == 0:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif not v.flying:
            state = mavlink.MISSION_STATE_NOT_STARTED
        elif v.seq == total and v.block == LANDED:
            state = mavlink.MISSION_STATE_COMPLETE
        else:
            state = mavlink.MISSION_STATE_ACTIVE
        return mavlink.MAVLink_mission_current_message(v.seq, total, state, 0)

    def _block(self, v: Vehicle, block: str) -> list[object]:
        """The aircraft's block, as mission progress: the item reached, the current one."""
        if block == v.block:
            return []
        v.block = block
        if not v.flying or v.shape is None:
            return []
        seq = v.shape.seq_of_block.get(block)
        if seq is None or seq == v.seq:
            return []
        out: list[object] = [mavlink.MAVLink_mission_item_reached_message(v.seq)] if seq > v.seq else []
        v.seq = seq
        return [*out, self._mission_current(v)]


def shape_of(items: list[Item], sim: Simulator, ac_id: int) -> Shape:
    """Which of the environment's five missions ``items`` is, as the flight plan's lines for aircraft
    ``ac_id``; ValueError for any other (the simulated autopilot flies the patrol's plan, not
    arbitrary missions)."""
    c = [i.command for i in items[1:]]
    if not c:
        raise ValueError("no mission")
    plan = sim.plan

    def at(item: Item) -> tuple[float, float, float]:
        return item.x / 1e7, item.y / 1e7, plan.ground_alt + item.z

    def move(name: str, item: Item) -> str:
        lat, lon, alt = at(item)
        return P.MOVE_WAYPOINT.format(ac_id, plan.waypoint_id(name), lat, lon, alt, sender="mavlink")

    def jump(block: str) -> str:
        return P.JUMP_TO_BLOCK.format(ac_id, plan.block_id(block), sender="mavlink")

    def setting(name: str, value: float) -> str:
        return P.DL_SETTING.format(ac_id, plan.setting_index(name), value, sender="mavlink")

    nav = [i for i in items[1:] if i.frame != mavlink.MAV_FRAME_MISSION]
    try:
        if c[0] == mavlink.MAV_CMD_NAV_TAKEOFF and len(nav) >= 2:
            return Shape("take-off", [move("CLIMB", nav[0]), move(STANDBY_WP, nav[1]), jump(TAKEOFF_BLOCK)],
                         {TAKEOFF_BLOCK: 1, STANDBY: 2})
        if c[0] == mavlink.MAV_CMD_DO_LAND_START and mavlink.MAV_CMD_NAV_LAND in c:
            land = items[1 + c.index(mavlink.MAV_CMD_NAV_LAND)]
            touchdown = Item(land.seq, land.frame, land.command, x=land.x, y=land.y, z=0.0)
            return Shape("landing", [move("AF", nav[1]), move("TD", touchdown), jump("Land")],
                         {"Land": 2, LANDED: land.seq})
        if c.count(mavlink.MAV_CMD_NAV_LOITER_TURNS) == 2 and c[0] == mavlink.MAV_CMD_NAV_WAYPOINT:
            loop = items[1 + c.index(mavlink.MAV_CMD_NAV_LOITER_TURNS)]
            return Shape("eight", [move("EIGHT_C", nav[0]), move("EIGHT_T", loop),
                                   setting("eight_radius", abs(loop.param3)), jump("Identify")], {"Identify": 1})
        release = {mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_CMD_DO_SET_SERVO} & set(c)
        if release:
            r = c.index(release.pop())
            before = [i for i in items[1:1 + r] if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]
            after = [i for i in items[2 + r:] if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]
            if len(before) < 2 or not after:
                raise ValueError("a release needs an approach and a climb-out")
            seq = {"Drop": 1}
            if items[-1].command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                seq[STANDBY] = items[-1].seq
            return Shape("drop", [move("DROP_START", before[-2]), move("DROP_TARGET", before[-1]),
                                  move("DROP_END", after[0]), jump("Drop")], seq)
        if set(c) <= {mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_DO_JUMP} and len(nav) >= 2:
            grid = 2 * nav[0].param2
            if grid <= 0:
                raise ValueError("a survey's waypoints need an acceptance radius (half its grid)")
            xy = [sim.frame.to_xy(i.x / 1e7, i.y / 1e7) for i in nav]
            xs, ys = [p[0] for p in xy], [p[1] for p in xy]
            sw = Point(min(xs) - grid / 2, min(ys))
            ne = _east_edge(sim, sw, Point(max(xs) + grid / 2, max(ys)), grid)
            lines = []
            for name, p in (("S1", sw), ("S2", ne)):
                lat, lon = sim.frame.to_latlon(p.x, p.y)
                lines.append(P.MOVE_WAYPOINT.format(ac_id, plan.waypoint_id(name), lat, lon,
                                                    plan.ground_alt + nav[0].z, sender="mavlink"))
            return Shape("survey", [*lines, setting("survey_grid", grid), jump("Scan")], {"Scan": 1})
    except KeyError as e:
        raise ValueError(f"the flight plan has no {e.args[0]}") from None
    raise ValueError("not one of the patrol's missions")


def _east_edge(sim: Simulator, sw: Point, ne: Point, grid: float) -> Point:
    """The north-east corner of the survey target these sweeps cover: the sweeps put the east edge
    on the grid, up to a grid beyond a rectangle whose width is no multiple of it (generated
    missions), and the payload names the target by the rectangle. ``ne`` itself if none fits."""
    for t in (*sim.mission.targets, *sim.added):
        if t.kind is Kind.SCAN and t.sw is not None and t.ne is not None \
                and math.dist((sw.x, sw.y), (t.sw.x, t.sw.y)) <= MATCH and abs(t.ne.y - ne.y) <= MATCH \
                and ne.x - grid - MATCH < t.ne.x <= ne.x + MATCH:
            return t.ne
    return ne


def _e7(degrees: float) -> int:
    return int(round(degrees * 1e7))


class _Inbound:
    """The ground's datagrams as the run loop reads them: a transfer's answered at once (it touches
    no aircraft), unless another kind came before it; that one and all after it wait, in the order
    they came, for :meth:`rest` after the sim's step (commands reach the aircraft at the sim time
    they came). Read at each wake-up and between pieces of the telemetry: a transfer never waits
    for a whole tick of 20 vehicles' frames."""

    def __init__(self, conn: Any, vehicles: Vehicles) -> None:
        self.conn, self.vehicles = conn, vehicles
        self.later: list[bytes] = []

    def read(self) -> None:
        while True:
            try:
                received = self.conn.recv()  # "" when nothing waits (pymavlink's)
            except OSError:
                return
            if not received:
                return
            data = bytes(received)
            if self.later or not is_transfer(data):
                self.later.append(data)
            else:
                _write(self.conn, self.vehicles.receive(data))

    def rest(self) -> list[bytes]:
        """The answers to what waited."""
        waited, self.later = self.later, []
        return [f for data in waited for f in self.vehicles.receive(data)]


def _readable(conn: Any) -> bool:
    return bool(select.select([conn.port], [], [], 0)[0])


def _write(conn: Any, frames: list[bytes]) -> None:
    for frame in frames:
        conn.write(frame)


PIECE = 10
"""Telemetry datagrams sent between two reads of the ground's datagrams."""


def run(vehicles: Vehicles, endpoint: str, speed: float = 1.0, *, duration: float | None = None,
        should_stop: Callable[[], bool] = lambda: False, status: Callable[[float], None] | None = None,
        state: Path | None = None, start: float | None = None) -> Vehicles:
    """Fly the vehicles' simulator on ``endpoint`` until ``duration`` sim s have passed (None: until
    stopped), keeping its state and theirs in ``state`` (if given: after a vehicle's change or
    anything the core journals as soon as no datagram waits -- a burst of 20 uploads is saved once,
    at its end, not 40 times on its way -- and every ``STATE_EVERY`` wall s at least, as the Ivy
    shell does); ``status`` is called about every wall second. Sim time 0 is the Unix time ``start``
    (None: its clock runs from now; :func:`~.shell.clock_start`)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, got {speed!r}")
    sim = vehicles.sim
    conn = connect(endpoint, (0, 0))
    try:
        wall0, sim0 = clock_start(sim.now, start)
        end = math.inf if duration is None else sim0 + duration
        next_status = wall0 + 1.0
        saved, next_save = len(sim.journal), wall0
        inbound = _Inbound(conn, vehicles)
        while sim.now < end and not should_stop():
            due = wall0 + (min(sim.next_output, end) - sim0) / speed
            if not inbound.later:  # else a command read with the telemetry waits for its step
                select.select([conn.port], [], [], max(0.0, min(TICK, due - time.monotonic())))
            inbound.read()
            telemetry = [f for _, f in vehicles.advance(min(end, sim0 + (time.monotonic() - wall0) * speed),
                                                        between=inbound.read)]
            _write(conn, inbound.rest() + vehicles.tick())
            for i in range(0, len(telemetry), PIECE):
                _write(conn, telemetry[i:i + PIECE])
                inbound.read()
            changed = vehicles.changed or len(sim.journal) != saved
            if state is not None and (changed and not _readable(conn) or time.monotonic() >= next_save):
                vehicles.save(state)
                saved, next_save = len(sim.journal), time.monotonic() + STATE_EVERY
            if status is not None and time.monotonic() >= next_status:
                next_status += 1.0
                status(sim.now)
    finally:
        conn.close()
    return vehicles
