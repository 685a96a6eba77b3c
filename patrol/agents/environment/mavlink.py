"""The MAVLink link: ArduPlane-like vehicles' messages in as aircraft states, the tracker's commands
out as missions (docs/mavlink.md).

The sans-IO half, :class:`MavlinkLink`, sits beside :class:`~.paparazzi.PaparazziLink` and has its
interface (``handle``, ``tick``, ``commands``, ``carries_out``): the environment core does not know
which link it talks to. A datagram travels as a line of its own, ``MAVLINK <host:port> <hex>``, in
and out (``*`` for every vehicle heard): such lines never go on the Ivy bus, :class:`MavlinkBus`
(the imperative half) takes them off and puts them on the UDP socket. One system id per drone
(its ``ac_id``), component 1; we are the ground station 255/190.

- States: position and velocity from ``GLOBAL_POSITION_INT`` (timed by the vehicle's ``SYSTEM_TIME``:
  mission time 0 is the first fix, as on Ivy), the mode from ``HEARTBEAT`` (automatic: any mode
  but MANUAL and the stick-flown ones), on the ground or not from ``EXTENDED_SYS_STATE``, the stage
  from ``MISSION_CURRENT`` within the mission we uploaded (each item is tagged with its stage),
  the wind from ``WIND``; flight time counted while in the air.
- A vehicle whose heartbeat is not heard for :data:`LOST_AFTER` s (wall time, as MAVProxy's
  link timeout) is dropped: LOST_AC.
- Orders become missions with ArduPlane's conventions (seq 0 is home, :func:`mission_items`); an
  upload is a :class:`~..mavmission.Sender` transfer, every ACK checked, then the mission is read
  back (:class:`~..mavmission.Receiver`) and compared, and only then started (``MISSION_START``,
  its ``COMMAND_ACK`` checked). A failed step uploads again, up to :data:`UPLOAD_TRIES` times.
  Every transfer is addressed to one system id and answers that system's component 1 only.
- The payload's verdict comes from the vehicle as a ``STATUSTEXT``
  ``PATROL_TASK_RESULT <target> <kind> <result>`` (:class:`TaskVerdict`).

Bad frames (bad CRC, truncated, unknown message), unknown system ids and stray traffic are counted
in :attr:`MavlinkLink.rejected` and logged, never raised. With a key, MAVLink 2 signing: what we
send is signed; frames unsigned, wrongly signed, replayed or out of the time window are refused
and counted the same way (:class:`~..mavmission.Codec`, docs/mavlink.md "Signing").
"""

from __future__ import annotations

import logging
import math
import queue
import select
import socket
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from ..bus import IvyBus
from ..mavmission import (Count, Item, Message, Peer, Receiver, Sender, State,
                          connect, datagram, from_wire, is_transfer, mavlink, parser, to_wire)
from ..mission import Drone, Mission, Point, Wind
from ..protocol import BadMessage
from ..timing import drop_of, eight_of, landing_path, survey_of, takeoff_path
from ..vocabulary import Order, Verdict
from .tracker import AircraftState, Command, Dropped, Stage

log = logging.getLogger("patrol.environment")

LINE = "MAVLINK"
"""First word of a datagram's line (never sent on Ivy)."""
GCS: Peer = (255, 190)
"""Our system and component: the ground station (MAV_COMP_ID_MISSIONPLANNER)."""
AUTOPILOT = 1
LOST_AFTER = 5.0
"""Wall s without a heartbeat: the vehicle is lost (MAVProxy's link timeout)."""
UPLOAD_TRIES = 3
START_TIMEOUT = 1.5
"""Wall s to wait for the COMMAND_ACK of MISSION_START (or the COUNT of a read-back) before asking again."""
LOG_EVERY = 100
"""After its first 10, a rejection reason is logged once in this many (a flood does not flood the log)."""
MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6, "AUTO": 10, "RTL": 11, "LOITER": 12,
         "TAKEOFF": 13, "GUIDED": 15}
"""ArduPlane's custom mode numbers (pymavlink's ``mode_mapping_apm``)."""
AUTOMATIC = frozenset({MODES[m] for m in ("CIRCLE", "AUTO", "RTL", "LOITER", "TAKEOFF", "GUIDED")})
"""Modes in which the autopilot flies (Paparazzi's AUTO2), not a pilot's sticks."""
EMERGENCY = mavlink.MAV_STATE_EMERGENCY
"""A heartbeat ``system_status`` this high or higher: going down (killed)."""
VERDICT = "PATROL_TASK_RESULT"
STANDBY_RADIUS = 60.0
"""m, clockwise: the loiter between tasks (the patrol plan's Standby circle)."""
PITCH = 15.0
"""Degrees: NAV_TAKEOFF's minimum pitch."""
FOREVER = -1
"""DO_JUMP's repeat count for ever: the figure or the survey is flown until the next order."""
GRIPPER_RELEASE = 0
"""DO_GRIPPER's param2 (GRIPPER_ACTION_RELEASE)."""


@dataclass(frozen=True, slots=True)
class TaskVerdict:
    """The payload's verdict on an aircraft's task, as its vehicle relayed it."""

    ac_id: int
    target: str
    verdict: Verdict


News = AircraftState | Dropped | Wind | TaskVerdict


@dataclass
class Planned:
    """A mission we built for an order: its items and the stage each item's seq stands for."""

    order: Order
    items: list[Item]
    stages: dict[int, Stage]


def mission_items(command: Command, mission: Mission, drone: Drone, standby: Point | None) -> Planned:
    """The mission carrying ``command`` out, with ArduPlane's conventions (docs/mavlink.md):

    - seq 0 home; positions in ``GLOBAL_RELATIVE_ALT_INT`` at cruise height;
    - TOFF: NAV_TAKEOFF towards the timing model's climb end, then NAV_LOITER_UNLIM on the standby
      circle tangent to it (clockwise);
    - EIGHT: a waypoint at the crossing, NAV_LOITER_TURNS one turn clockwise round the first loop's
      centre and one anticlockwise round the other's, DO_JUMP back for ever;
    - DROP: the approach into the wind (start, release point), DO_GRIPPER release, the climb-out,
      then the standby loiter again;
    - SCAN: both ends of each sweep of the timing model's survey, in order (acceptance radius half a
      grid, the turn's radius), DO_JUMP back for ever;
    - LAND: DO_LAND_START, the approach's entry, NAV_LAND at home.
    """
    frame = mission.frame
    rel, plain = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_MISSION
    wind, height = command.wind, mission.height
    lat0, lon0 = frame.to_latlon(mission.home.x, mission.home.y)
    items = [Item(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, x=_e7(lat0), y=_e7(lon0),
                  z=mission.ground_alt)]
    stages: dict[int, Stage] = {}

    def add(cmd: int, p: Point | None, stage: Stage, *params: float, z: float = height) -> None:
        p1, p2, p3, p4 = (*params, 0.0, 0.0, 0.0, 0.0)[:4]
        if p is None:
            item = Item(len(items), plain, cmd, param1=p1, param2=p2, param3=p3, param4=p4)
        else:
            lat, lon = frame.to_latlon(p.x, p.y)
            item = Item(len(items), rel, cmd, param1=p1, param2=p2, param3=p3, param4=p4, x=_e7(lat), y=_e7(lon),
                        z=z)
        stages[item.seq] = stage
        items.append(item)

    order, target = command.order, command.target
    if order is Order.TOFF:
        path = takeoff_path(mission, drone, wind)
        course = path.exit_course if path.exit_course is not None else math.pi / 2
        add(mavlink.MAV_CMD_NAV_TAKEOFF, path.exit, Stage.TAKING_OFF, PITCH)
        add(mavlink.MAV_CMD_NAV_LOITER_UNLIM, standby_of(path.exit, course), Stage.STANDBY, 0, 0, STANDBY_RADIUS)
    elif order is Order.LAND:
        entry = landing_path(mission, drone, wind).entry
        add(mavlink.MAV_CMD_DO_LAND_START, entry, Stage.LANDING)
        add(mavlink.MAV_CMD_NAV_WAYPOINT, entry, Stage.LANDING)
        add(mavlink.MAV_CMD_NAV_LAND, mission.home, Stage.LANDING, z=0.0)
    else:
        if target is None:
            raise ValueError(f"{order} needs a target")
        if order is Order.EIGHT:
            eight = eight_of(target, wind)
            add(mavlink.MAV_CMD_NAV_WAYPOINT, eight.center, Stage.TASK)
            add(mavlink.MAV_CMD_NAV_LOITER_TURNS, eight.turn_around, Stage.TASK, 1, 0, eight.radius)
            add(mavlink.MAV_CMD_NAV_LOITER_TURNS, eight.other_loop, Stage.TASK, 1, 0, -eight.radius)
            add(mavlink.MAV_CMD_DO_JUMP, None, Stage.TASK, 1, FOREVER)
        elif order is Order.DROP:
            drop = drop_of(target, wind)
            add(mavlink.MAV_CMD_NAV_WAYPOINT, drop.start, Stage.TASK)
            add(mavlink.MAV_CMD_NAV_WAYPOINT, drop.target, Stage.TASK)
            add(mavlink.MAV_CMD_DO_GRIPPER, None, Stage.TASK, 1, GRIPPER_RELEASE)
            add(mavlink.MAV_CMD_NAV_WAYPOINT, drop.end, Stage.TASK)
            add(mavlink.MAV_CMD_NAV_LOITER_UNLIM, standby or drop.end, Stage.STANDBY, 0, 0, STANDBY_RADIUS)
        else:
            survey = survey_of(target)
            for i, x in enumerate(survey.sweeps):
                ends = (survey.sw.y, survey.ne.y) if i % 2 == 0 else (survey.ne.y, survey.sw.y)
                for y in ends:
                    add(mavlink.MAV_CMD_NAV_WAYPOINT, Point(x, y), Stage.TASK, 0, survey.grid / 2)
            add(mavlink.MAV_CMD_DO_JUMP, None, Stage.TASK, 1, FOREVER)
    return Planned(order, items, stages)


def standby_of(exit: Point, course: float) -> Point:
    """The centre of the clockwise standby circle tangent to the climb's end (no detour before a task)."""
    r = STANDBY_RADIUS
    return Point(exit.x + r * math.sin(course), exit.y - r * math.cos(course))


def _e7(degrees: float) -> int:
    return int(round(degrees * 1e7))


@dataclass
class Upload:
    """An order's mission on its way to a vehicle: uploaded, read back, started."""

    planned: Planned
    step: str = "upload"
    """``upload``, ``read back`` or ``start``."""
    transfer: Sender | Receiver | None = None
    asked_at: float = 0.0
    asks: int = 0
    tries: int = 1


@dataclass
class Vehicle:
    """One drone as its MAVLink messages show it."""

    id: int
    address: str
    heard_at: float
    mode: int = -1
    status: int = 0
    landed: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    flown: bool = False
    """Seen in the air once (on the ground again: landed, not holding)."""
    offset: float | None = None
    """Unix time of its boot (SYSTEM_TIME): fixes are timed by it."""
    time: float | None = None
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    course: float = 0.0
    speed: float = 0.0
    flight_time: float = 0.0
    seq: int = 0
    total: int = 0
    mission_state: int = 0
    flying: Planned | None = None
    """The mission started by our last order."""
    upload: Upload | None = None
    standby: Point | None = None
    lost: bool = False


class MavlinkLink:
    """MAVLink datagrams in as aircraft states and verdicts; the tracker's commands out as missions."""

    def __init__(self, mission: Mission, clock: Callable[[], float] = time.monotonic,
                 lost_after: float = LOST_AFTER, key: bytes | None = None,
                 wall: Callable[[], float] = time.time, drones: Iterable[int] | None = None) -> None:
        """With ``key``, frames are signed and checked against ``wall`` (Unix time, which the
        vehicles' signing timestamps follow); None: unsigned (``--insecure``). ``drones``: the system
        ids of the drones on this link (None: every drone of the mission); any other is refused as an
        unknown system."""
        self.mission = mission
        self.known = {d.id for d in mission.drones} if drones is None else set(drones)
        self.clock, self.lost_after = clock, lost_after
        self.codec = parser(*GCS, key, wall)
        self.vehicles: dict[int, Vehicle] = {}
        self.t0: float | None = None
        self.beat_at = -math.inf
        self.rejected: Counter[str] = Counter()
        self.alarms: Counter[str] = Counter()
        """Strangers' doings seen on this link: none detected over MAVLink yet (signing keeps them out)."""
        self.first_fix_at = 0.0
        """Mission time when the first fix came (the environment sets it, as for the Paparazzi link)."""
        """Refused frames and messages, per reason."""
        self.failed: Counter[str] = Counter()
        """Failed steps of uploads (``upload``, ``read back``, ``start``), each followed by a new try."""
        self.subscriptions: tuple[str, ...] = ()

    # -- the core's interface (as PaparazziLink's) -----------------------------------------------

    def start(self, now: float) -> list[str]:
        """Our first heartbeat: a udpout endpoint must speak first to be answered."""
        return self._heartbeat()

    def tick(self, now: float) -> list[str]:
        """Our heartbeat every second, transfers' time-outs."""
        wall = self.clock()
        out = self._heartbeat() if wall - self.beat_at >= 1.0 else []
        for v in self.vehicles.values():
            if v.upload is not None:
                out += self._upload_tick(v, wall)
        return out

    def losses(self) -> list[News]:
        """The vehicles whose heartbeat has not been heard for ``lost_after`` s (each said once)."""
        wall = self.clock()
        news: list[News] = []
        for v in self.vehicles.values():
            if not v.lost and wall - v.heard_at > self.lost_after:
                v.lost = True
                log.warning("aircraft %s: no heartbeat for %.1f s", v.id, wall - v.heard_at)
                news.append(Dropped(v.id, silent=True))
        return news

    def handle(self, line: str) -> tuple[list[str], list[News]]:
        """One datagram's line: the lines to send and the news; BadMessage for a line that is none."""
        parts = line.split()
        if len(parts) != 3 or parts[0] != LINE:
            raise BadMessage(f"not a MAVLink datagram: {line[:60]!r}")
        try:
            data = bytes.fromhex(parts[2])
        except ValueError:
            raise BadMessage(f"not a MAVLink datagram: {line[:60]!r}") from None
        messages, bad = datagram(self.codec, data)
        for reason in bad:
            self._reject(reason, f"from {parts[1]}")
        out: list[str] = []
        news: list[News] = []
        for msg in messages:
            o, n = self._message(msg, parts[1])
            out += o
            news += n
        return out, news

    def carries_out(self, ac_id: int) -> bool:
        """Whether orders can be carried out: its heartbeat is heard."""
        v = self.vehicles.get(ac_id)
        return v is not None and not v.lost

    def commands(self, command: Command) -> list[str]:
        """Start uploading the order's mission (the rest follows the vehicle's requests)."""
        v = self.vehicles.get(command.ac_id)
        if v is None:
            raise ValueError(f"aircraft {command.ac_id} is not heard on the MAVLink link")
        planned = mission_items(command, self.mission, self.mission.drone(v.id), v.standby)
        if command.order is Order.TOFF:
            v.standby = _position(self.mission, planned.items[2])
        if v.upload is not None:
            log.info("aircraft %s: the upload of %s is replaced by %s", v.id, v.upload.planned.order, command.order)
        v.upload = Upload(planned)
        return self._upload(v, self.clock())

    # -- messages -------------------------------------------------------------------------------

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        n = self.rejected[reason]
        if n <= 10 or n % LOG_EVERY == 0:
            log.warning("MAVLink: rejected (%s) %s [%d so far]", reason, detail, n)

    def _message(self, msg: object, address: str) -> tuple[list[str], list[News]]:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()  # type: ignore[attr-defined]
        kind: str = msg.get_type()  # type: ignore[attr-defined]
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target[0] not in (0, GCS[0]) or target[1] not in (0, GCS[1]):
            return [], []  # another ground station's traffic (a routed link fans out: MAVProxy's, 255/230)
        if sysid == GCS[0]:
            return [], []  # a ground station: not a drone
        if sysid not in self.known:
            self._reject("unknown system", f"{kind} from system {sysid}")
            return [], []
        wall = self.clock()
        v = self.vehicles.get(sysid)
        if v is None:
            if kind != "HEARTBEAT":
                return [], []  # known by its heartbeat first
            v = self.vehicles[sysid] = Vehicle(sysid, address, wall)
            log.info("aircraft %s heard on %s", sysid, address)
        if kind == "HEARTBEAT" and compid == AUTOPILOT:
            v.heard_at, v.address = wall, address
            if v.lost:
                v.lost = False
                log.warning("aircraft %s: heartbeat heard again", v.id)
            v.mode, v.status = msg.custom_mode, msg.system_status  # type: ignore[attr-defined]
            return [], self._state(v)
        if kind == "SYSTEM_TIME":
            v.offset = msg.time_unix_usec / 1e6 - msg.time_boot_ms / 1e3  # type: ignore[attr-defined]
            return [], []
        if kind == "GLOBAL_POSITION_INT":
            return [], self._fix(v, msg)
        if kind == "EXTENDED_SYS_STATE":
            v.landed = msg.landed_state  # type: ignore[attr-defined]
            v.flown = v.flown or v.landed == mavlink.MAV_LANDED_STATE_IN_AIR
            return [], self._state(v)
        if kind == "MISSION_CURRENT":
            v.seq, v.total, v.mission_state = msg.seq, msg.total, msg.mission_state  # type: ignore[attr-defined]
            return [], self._state(v)
        if kind == "MISSION_ITEM_REACHED":
            log.debug("aircraft %s reached item %s", v.id, msg.seq)  # type: ignore[attr-defined]
            return [], []
        if kind == "WIND":
            return [], [Wind.from_paparazzi(msg.direction, msg.speed)]  # type: ignore[attr-defined]
        if kind == "STATUSTEXT":
            return [], self._text(v, msg.text)  # type: ignore[attr-defined]
        if kind == "COMMAND_ACK":
            return self._command_ack(v, msg), []
        mission_message = from_wire(msg)  # type: ignore[arg-type]
        if mission_message is not None:
            return self._mission(v, (sysid, compid), mission_message, wall), []
        return [], []

    def _fix(self, v: Vehicle, msg: object) -> list[News]:
        if v.offset is None:
            return []  # not timed yet: its SYSTEM_TIME comes first
        unix = v.offset + msg.time_boot_ms / 1e3  # type: ignore[attr-defined]
        if self.t0 is None:  # the first fix is at first_fix_at (a restarted environment: the journal's clock)
            self.t0 = unix - self.first_fix_at
        t = unix - self.t0
        if v.time is not None and v.landed == mavlink.MAV_LANDED_STATE_IN_AIR and t > v.time:
            v.flight_time += t - v.time
        v.time = t
        v.lat, v.lon = msg.lat / 1e7, msg.lon / 1e7  # type: ignore[attr-defined]
        v.alt = msg.alt / 1e3  # type: ignore[attr-defined]
        vn, ve = msg.vx / 100.0, msg.vy / 100.0  # type: ignore[attr-defined]
        v.speed = math.hypot(vn, ve)
        v.course = math.degrees(math.atan2(ve, vn)) % 360.0
        return self._state(v)

    def _stage(self, v: Vehicle) -> Stage | None:
        ground = v.landed == mavlink.MAV_LANDED_STATE_ON_GROUND
        p = v.flying
        if p is not None and v.mode == MODES["AUTO"] and v.total == len(p.items) - 1 and v.seq in p.stages:
            stage = p.stages[v.seq]
            if stage is Stage.LANDING and ground and v.seq == v.total:
                return Stage.LANDED
            return stage
        if ground:
            return Stage.LANDED if v.flown else Stage.HOLDING
        return None

    def _state(self, v: Vehicle) -> list[News]:
        if v.time is None:
            return []
        return [AircraftState(v.id, time=v.time, lat=v.lat, lon=v.lon, alt=v.alt, course=v.course, speed=v.speed,
                              stage=self._stage(v), automatic=v.mode in AUTOMATIC, killed=v.status >= EMERGENCY,
                              flight_time=v.flight_time)]

    def _text(self, v: Vehicle, text: str) -> list[News]:
        words = text.split()
        if len(words) == 4 and words[0] == VERDICT:
            try:
                return [TaskVerdict(v.id, words[1], Verdict(words[3]))]
            except ValueError:
                self._reject("verdict", f"{text!r} from aircraft {v.id}")
                return []
        log.info("aircraft %s says: %s", v.id, text)
        return []

    # -- uploads --------------------------------------------------------------------------------

    def _send(self, v: Vehicle, msg: object) -> str:
        return f"{LINE} {v.address} {msg.pack(self.codec).hex()}"  # type: ignore[attr-defined]

    def _heartbeat(self) -> list[str]:
        self.beat_at = self.clock()
        msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mavlink.MAV_STATE_ACTIVE, 3)
        return [f"{LINE} * {msg.pack(self.codec).hex()}"]

    def _wire(self, v: Vehicle, messages: list[Message]) -> list[str]:
        return [self._send(v, to_wire(m, (v.id, AUTOPILOT))) for m in messages]

    def _upload(self, v: Vehicle, wall: float) -> list[str]:
        u = v.upload
        assert u is not None  # called for an upload under way
        u.step, u.asks, u.asked_at = "upload", 0, wall
        sender = Sender((v.id, AUTOPILOT), u.planned.items, wall)
        u.transfer = sender
        return self._wire(v, sender.start(wall))

    def _failed(self, v: Vehicle, why: str, wall: float) -> list[str]:
        u = v.upload
        assert u is not None  # called for an upload under way
        self.failed[u.step] += 1
        if u.tries >= UPLOAD_TRIES:
            log.error("aircraft %s: %s mission not carried: %s (%d tries); given up", v.id, u.planned.order, why,
                      u.tries)
            v.upload = None
            return []
        log.warning("aircraft %s: %s mission: %s; uploaded again", v.id, u.planned.order, why)
        u.tries += 1
        return self._upload(v, wall)

    def _read_back(self, v: Vehicle, wall: float) -> list[str]:
        u = v.upload
        assert u is not None  # called for an upload under way
        u.step, u.asked_at = "read back", wall
        u.asks += 1
        u.transfer = Receiver((v.id, AUTOPILOT), wall)
        return [self._send(v, mavlink.MAVLink_mission_request_list_message(v.id, AUTOPILOT,
                                                                           mavlink.MAV_MISSION_TYPE_MISSION))]

    def _start(self, v: Vehicle, wall: float) -> list[str]:
        u = v.upload
        assert u is not None  # called for an upload under way
        u.step, u.asked_at, u.transfer = "start", wall, None
        u.asks += 1
        last = len(u.planned.items) - 1
        return [self._send(v, mavlink.MAVLink_command_long_message(v.id, AUTOPILOT, mavlink.MAV_CMD_MISSION_START,
                                                                   0, 1, last, 0, 0, 0, 0, 0))]

    def _mission(self, v: Vehicle, source: Peer, message: Message, wall: float) -> list[str]:
        u = v.upload
        if u is None or u.transfer is None:
            self._reject("stray mission message", f"{type(message).__name__} from {source}")
            return []
        transfer = u.transfer
        if isinstance(transfer, Receiver) and transfer.state is State.IDLE:
            if source != transfer.peer or not isinstance(message, Count):
                self._reject("stray mission message", f"{type(message).__name__} from {source}")
                return []
            return self._wire(v, transfer.begin(message.count, wall))
        out = self._wire(v, transfer.receive(source, message, wall))
        if not transfer.over:
            return out
        if transfer.state is State.FAILED:
            name = transfer.result.name if transfer.result is not None else "?"
            return out + self._failed(v, f"{u.step} ended with {name}", wall)
        if isinstance(transfer, Sender):
            return out + self._read_back(v, wall)
        ours, theirs = u.planned.items[1:], transfer.items[1:]  # seq 0: the vehicle keeps its own home
        if len(ours) != len(theirs) or not all(a.same(b) for a, b in zip(ours, theirs)):
            return out + self._failed(v, "read back differs from what was uploaded", wall)
        return out + self._start(v, wall)

    def _command_ack(self, v: Vehicle, msg: object) -> list[str]:
        u = v.upload
        if u is None or u.step != "start" or msg.command != mavlink.MAV_CMD_MISSION_START:  # type: ignore[attr-defined]
            return []
        if msg.result != mavlink.MAV_RESULT_ACCEPTED:  # type: ignore[attr-defined]
            return self._failed(v, f"MISSION_START refused ({msg.result})", self.clock())  # type: ignore[attr-defined]
        v.flying, v.upload = u.planned, None
        log.info("aircraft %s: %s mission started (%d items)", v.id, u.planned.order, len(u.planned.items))
        return []

    def _upload_tick(self, v: Vehicle, wall: float) -> list[str]:
        u = v.upload
        assert u is not None  # called for an upload under way
        if isinstance(u.transfer, Receiver) and u.transfer.state is State.IDLE or u.step == "start":
            if wall - u.asked_at < START_TIMEOUT:
                return []
            if u.asks >= UPLOAD_TRIES:
                return self._failed(v, f"no answer to the {u.step}", wall)
            return self._read_back(v, wall) if u.step == "read back" else self._start(v, wall)
        if u.transfer is None:
            return []
        out = self._wire(v, u.transfer.tick(wall))
        if u.transfer.state is State.FAILED:
            out += self._failed(v, f"{u.step} timed out", wall)
        return out


def _position(mission: Mission, item: Item) -> Point:
    return Point(*mission.frame.to_xy(item.x / 1e7, item.y / 1e7))


# -- the imperative half ----------------------------------------------------------------------------

class Inbox(queue.Queue):
    """The environment's inbox over MAVLink: what calls for an answer first -- our Ivy lines (orders,
    verdicts) and the datagrams of mission transfers -- then the telemetry, each kind in the order
    it came. The vehicles send their telemetry in bursts (every vehicle's frames at each of the
    simulator's ticks: a few hundred datagrams); a transfer's request waiting behind them would
    add the whole burst to every round trip of an upload."""

    def _init(self, maxsize: int) -> None:
        self.queue: deque[tuple[float, str]] = deque()
        self.first: deque[tuple[float, str]] = deque()

    def _qsize(self) -> int:
        return len(self.first) + len(self.queue)

    def _put(self, item: tuple[float, str]) -> None:
        (self.first if _calls_for_an_answer(item[1]) else self.queue).append(item)

    def _get(self) -> tuple[float, str]:
        return (self.first or self.queue).popleft()


def _calls_for_an_answer(line: str) -> bool:
    """An Ivy line, or the line of a datagram of a mission transfer."""
    if not line.startswith(LINE + " "):
        return True
    try:
        return is_transfer(bytes.fromhex(line.rpartition(" ")[2]))
    except ValueError:
        return False  # the core refuses it, in its turn


class MavlinkBus(IvyBus):
    """The Ivy bus for our messages, and one MAVLink UDP endpoint for the vehicles' datagrams.

    The agent's own thread reads the socket (no reader thread: no hand-over between threads on a
    transfer's round trip), every datagram waiting at each wake-up, into the inbox as ``MAVLINK
    <host:port> <hex>`` lines (a transfer's before the telemetry: :class:`Inbox`); the Ivy
    threads' lines wake it through a pipe. Lines of that form that the core sends go to the
    socket (``*``: to every address heard, or the udpout peer)."""

    def __init__(self, name: str, bus: str | None, endpoint: str, key: bytes | None = None) -> None:
        super().__init__(name, bus, key=key)
        self.inbox = Inbox()
        self.endpoint = endpoint
        self.connection = connect(endpoint, GCS)
        self.heard: set[tuple[str, int]] = set()
        self._woken, self._wake = socket.socketpair()
        self._woken.setblocking(False)
        self._wake.setblocking(False)

    def receive(self, line: str, agent=None) -> None:
        super().receive(line, agent)
        try:
            self._wake.send(b"!")
        except OSError:  # BlockingIOError: woken already (bytes are waiting); else stopped
            pass

    def waiting(self) -> int:
        self._drain()
        return super().waiting()

    def get_stamped(self, timeout: float | None = None) -> tuple[float, str] | None:
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        while True:
            self._drain()
            try:
                return self.inbox.get_nowait()
            except queue.Empty:
                pass
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.connection.port, self._woken], [], [], min(left, 1.0))
            if self._woken in ready:
                try:
                    self._woken.recv(4096)
                except BlockingIOError:
                    pass

    def _drain(self) -> None:
        """Every datagram waiting on the socket into the inbox."""
        sock = self.connection.port
        while True:
            try:
                data, address = sock.recvfrom(65535, socket.MSG_DONTWAIT)
            except OSError:  # BlockingIOError: nothing more waits
                return
            self.heard.add(address)
            self.inbox.put((time.monotonic(), f"{LINE} {address[0]}:{address[1]} {data.hex()}"))

    def send(self, line: str) -> int:
        if not line.startswith(LINE + " "):
            return super().send(line)
        _, to, data = line.split()
        payload = bytes.fromhex(data)
        if to == "*":
            targets = set(self.heard)
            remote = getattr(self.connection, "destination_addr", None)
            if remote is not None and not getattr(self.connection, "udp_server", False):
                targets.add(remote)
        else:
            host, _, port = to.rpartition(":")
            targets = {(host, int(port))}
        for address in targets:
            try:
                self.connection.port.sendto(payload, address)
            except OSError as e:
                log.warning("MAVLink: cannot send to %s: %s", address, e)
        return len(targets)

    def stop(self) -> None:
        super().stop()
        self.connection.close()
        self._woken.close()
        self._wake.close()


