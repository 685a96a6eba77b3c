"""The Paparazzi link: ground messages in as aircraft states, the tracker's commands out as ground commands.

It reads ground messages only (``ground FLIGHT_PARAM``, ``NAV_STATUS``, ``AP_STATUS``, ...), so it
works the same against the simulator and a real Paparazzi server; it discovers the patrol as a
Paparazzi agent does (``AIRCRAFTS_REQ``, then ``CONFIG_REQ`` per aircraft, reading the flight plan
the server names), and tells where in its flight an aircraft is by the flight plan's block
(:class:`~.orders.OrderNames`). Commands become ``MOVE_WAYPOINT`` / ``DL_SETTING`` /
``JUMP_TO_BLOCK`` with the flight plan's ids (:mod:`.orders`).

The bus is shared with strangers (docs/agents.md, environment section): a fix farther than
:data:`FIELD_RANGE` from the flight plan's reference, or one the tracker's ``judge`` finds
implausible, is rejected before it changes anything; the flight plan is read only from the allowed
folders, a regular file within the size and time limits, and only from the answer to our own
outstanding CONFIG_REQ (a refused plan leaves the aircraft unconfigured, asked again after
:data:`CONFIG_RETRY` s). What only Paparazzi shows is watched here: an aircraft in another task block
than the one we jumped it to, or a waypoint we moved reported elsewhere (WAYPOINT_MOVED), for longer
than :data:`~.tracker.TAMPER_GRACE`, is an alarm, answered with our lines again.
"""

from __future__ import annotations

import logging
import math
import os
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from urllib.parse import unquote, urlparse

from ..core import count_rejection
from ..flightplan import FlightPlan, FlightPlanError, patrol_plan_path, read_flight_plan
from ..geo import LocalFrame
from ..mission import Mission, Wind
from ..protocol import (AIRCRAFT_DIE, AIRCRAFTS, AIRCRAFTS_REQ, AP_STATUS, CONFIG, CONFIG_REQ, ENGINE_STATUS,
                        ENVIRONMENT, FLIGHT_PARAM, JUMP_TO_BLOCK, MOVE_WAYPOINT, NAV_STATUS, NEW_AIRCRAFT,
                        WAYPOINT_MOVED, WIND, BadMessage, Definition, format_request, integer, parse_answer)
from .orders import PATROL_NAMES, OrderNames, commands
from .tracker import TAMPER_GRACE, AircraftState, Command, Dropped, Stage

log = logging.getLogger("patrol.environment")
AUTOMATIC = "AUTO2"
"""Paparazzi's autopilot mode that flies the flight plan."""

FIELD_RANGE = 10_000.0
"""m: a fix farther than this from the flight plan's reference (lat0, lon0) is rejected."""
CONFIG_RETRY = 10.0
"""s: an aircraft whose flight plan was refused is asked for again after this long."""
ASK_AGAIN_TICKS = 5
"""Ticks (a fifth of a second each on the bus) between two AIRCRAFTS_REQ while the server does not answer."""
WAYPOINT_TOLERANCE = 1.0
"""m: a waypoint reported this close to where we moved it is where we moved it (the uplink rounds)."""

News = AircraftState | Dropped | Wind
"""What the link tells the tracker: an aircraft's latest state, its loss, a wind estimate."""
Judge = Callable[[AircraftState], "tuple[str, str] | None"]
"""Why a state is implausible (reason, details), or None: the tracker's :meth:`~.tracker.Tracker.implausible`."""


def aircraft_id(text: str, known: set[int]) -> int | None:
    """The mission's aircraft named by a Paparazzi ``ac_id``; None for any other (e.g. "replay1")."""
    try:
        n = integer(text)
    except ValueError:
        return None
    return n if n in known else None


def stages(names: OrderNames) -> dict[str, Stage]:
    """Which stage of its flight each of the plan's blocks is; ValueError when one block would be two
    of the stages that make events (holding, standby, landed)."""
    decisive = {names.holding: Stage.HOLDING, names.standby: Stage.STANDBY, names.landed: Stage.LANDED}
    if len(decisive) < 3:
        raise ValueError(f"the holding, standby and landed blocks must differ: {names.holding!r}, "
                         f"{names.standby!r}, {names.landed!r}")
    return {names.takeoff: Stage.TAKING_OFF, names.identify: Stage.TASK, names.drop: Stage.TASK,
            names.scan: Stage.TASK, names.land: Stage.LANDING, **decisive}


@dataclass
class LinkedAircraft:
    """One aircraft as the ground messages show it."""

    id: int
    flight_plan: FlightPlan | None = None
    configured: bool = False
    """CONFIG_REQ sent (its answer loads the flight plan)."""
    request: str | None = None
    """The id of our outstanding CONFIG_REQ: only its answer is read."""
    refused_at: float | None = None
    """When its flight plan was last refused (asked again :data:`CONFIG_RETRY` s later)."""
    time: float | None = None
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    course: float = 0.0
    speed: float = 0.0
    block: str | None = None
    ap_mode: str = ""
    killed: bool = False
    flight_time: float = 0.0
    sent: list[str] = field(default_factory=list)
    """The ground lines of the order under way (sent again when a stranger undoes them)."""
    jumped_to: str | None = None
    """The block of the order under way."""
    astray_since: float | None = None
    """Since when it has been in another block of the same stage than ``jumped_to``."""
    moves: dict[int, tuple[str, float, float, float]] = field(default_factory=dict)
    """Per waypoint we moved: our MOVE_WAYPOINT line, and where (lat, lon, alt)."""
    moved_astray: dict[int, float] = field(default_factory=dict)
    """Per waypoint reported elsewhere than we moved it: since when."""


class PaparazziLink:
    """Ground lines in: requests to send and news for the tracker; commands in: ground lines."""

    def __init__(self, mission: Mission, names: OrderNames = PATROL_NAMES, request_prefix: str | None = None,
                 flight_plans: Sequence[Path] | None = None, judge: Judge | None = None,
                 drones: Iterable[int] | None = None) -> None:
        """``drones``: the ids of the drones on this link (None: every drone of the mission); any other
        aircraft the server lists is left alone, its messages ignored."""
        self.mission, self.names = mission, names
        self.flight_plans = tuple(flight_plans) if flight_plans is not None else (patrol_plan_path().parent,)
        """The folders flight plans may be read from."""
        self.judge = judge
        self.rejected: Counter[str] = Counter()
        """Lines rejected here (position, flight plan), per reason."""
        self.alarms: Counter[str] = Counter()
        """Blocks and waypoints a stranger changed (``"block"``, ``"waypoint"``)."""
        self.first_fix_at = 0.0
        """Mission time of the first fix (a restarted agent continues the patrol's clock)."""
        self.stages = stages(names)
        self.known = {d.id for d in mission.drones} if drones is None else set(drones)
        self.aircraft: dict[int, LinkedAircraft] = {}
        self.echoes: set[str] = set()
        """WAYPOINT_MOVED lines that confirmed our moves since the last one: the server repeats each every
        500 ms, and the same line again needs no reading."""
        self.t0: float | None = None
        """The ``unix_time`` of the first fix: mission time 0."""
        self.prefix = request_prefix or str(os.getpid())
        self.requests = 0
        self.listed = False
        """Whether the server answered AIRCRAFTS_REQ (until then, ask again every second)."""
        self.asked_at = -math.inf
        self.ticks_unanswered = 0
        self.subscriptions = (
            FLIGHT_PARAM.pattern(), NAV_STATUS.pattern(), AP_STATUS.pattern(), ENGINE_STATUS.pattern(),
            WIND.pattern(), NEW_AIRCRAFT.pattern(), AIRCRAFT_DIE.pattern(), WAYPOINT_MOVED.pattern(),
            rf"^{self.prefix}_\d+ +\S+ +({AIRCRAFTS.name}|{CONFIG.name})( .*|$)")

    def start(self, now: float) -> list[str]:
        """Ask the server which aircraft there are."""
        self.asked_at, self.ticks_unanswered = now, 0
        return [self._request(AIRCRAFTS_REQ)]

    def tick(self, now: float) -> list[str]:
        """Ask again while the server has not answered (it was not there yet, or the request went out
        before its handshake), and for the flight plans refused a while ago. Before any telemetry the
        mission clock stands still, so the ticks count too (:data:`ASK_AGAIN_TICKS`)."""
        self.ticks_unanswered += 1
        again = now - self.asked_at >= 1.0 or self.ticks_unanswered >= ASK_AGAIN_TICKS
        out = self.start(now) if not self.listed and again else []
        for ac in self.aircraft.values():
            if not ac.configured and ac.refused_at is not None and now - ac.refused_at >= CONFIG_RETRY:
                out += self._configure(ac)
        return out

    def handle(self, line: str) -> tuple[list[str], list[News]]:
        """The requests to send (first) and the news of one ground line; BadMessage if it is none."""
        parts = line.split()
        if len(parts) > 2 and parts[0].startswith(self.prefix + "_"):
            return self._answer(line, parts[2])
        handler = self._handlers.get(parts[1] if len(parts) > 1 else "")
        if handler is None:
            raise BadMessage(f"not for the environment agent: {line[:60]!r}")
        return handler(self, line)

    def carries_out(self, ac_id: int) -> bool:
        """Whether orders can be carried out for the aircraft (its flight plan is loaded)."""
        ac = self.aircraft.get(ac_id)
        return ac is not None and ac.flight_plan is not None

    def commands(self, command: Command) -> list[str]:
        """The ground lines of a command (ValueError if the aircraft's plan cannot carry it out)."""
        ac = self.aircraft.get(command.ac_id)
        if ac is None or ac.flight_plan is None:
            raise ValueError(f"aircraft {command.ac_id} has no flight plan")
        lines = commands(command.order, ac.id, self.mission, command.wind, self.mission.drone(ac.id), ac.flight_plan,
                         command.target, sender=ENVIRONMENT, names=self.names)
        ac.sent, ac.astray_since = lines, None
        for line in lines:
            if line.split()[1] == MOVE_WAYPOINT.name:
                self.echoes.clear()
                m = MOVE_WAYPOINT.parse(line)
                ac.moves[m.wp_id] = (line, m.lat, m.long, m.alt)
                ac.moved_astray.pop(m.wp_id, None)
            elif line.split()[1] == JUMP_TO_BLOCK.name:
                ac.jumped_to = ac.flight_plan.blocks[JUMP_TO_BLOCK.parse(line).block_id].name
        return lines

    # -- ground messages ------------------------------------------------------------------------

    def _ac(self, ac_id: str) -> LinkedAircraft | None:
        n = aircraft_id(ac_id, self.known)
        if n is None:
            return None
        if n not in self.aircraft:
            self.aircraft[n] = LinkedAircraft(n)
        return self.aircraft[n]

    def _state(self, ac: LinkedAircraft) -> AircraftState:
        stage = self.stages.get(ac.block) if ac.flight_plan is not None and ac.block is not None else None
        return AircraftState(ac.id, time=ac.time, lat=ac.lat, lon=ac.lon, alt=ac.alt, course=ac.course, speed=ac.speed,
                             stage=stage, automatic=ac.ap_mode == AUTOMATIC, killed=ac.killed,
                             flight_time=ac.flight_time)

    def _reject(self, ac: LinkedAircraft, reason: str, detail: str) -> tuple[list[str], list[News]]:
        count_rejection(self.rejected, reason, log, "aircraft %s: %s", ac.id, detail)
        return [], []

    def _flight_param(self, line: str) -> tuple[list[str], list[News]]:
        m = FLIGHT_PARAM.parse(line)
        n = aircraft_id(m.ac_id, self.known)
        if n is None:
            return [], []
        ac = self.aircraft.get(n) or LinkedAircraft(n)  # kept only once a fix of it is accepted
        t0 = self.t0 if self.t0 is not None else m.unix_time - self.first_fix_at
        fix = replace(ac, time=m.unix_time - t0, lat=m.lat, lon=m.long, alt=m.alt, course=m.course, speed=m.speed)
        ref = ac.flight_plan.frame if ac.flight_plan is not None else self.mission.frame
        away = _distance(ref, m.lat, m.long)
        if away > FIELD_RANGE:
            return self._reject(ac, "position", f"{m.lat:.5f}, {m.long:.5f} is {away / 1000:.1f} km from its field")
        state = self._state(fix)
        why = self.judge(state) if self.judge is not None else None
        if why is not None:
            return self._reject(ac, *why)
        self.t0 = t0
        ac = self.aircraft[ac.id] = fix  # the fix is accepted: it is the aircraft now
        return ([] if ac.configured or ac.refused_at is not None else self._configure(ac)), [state]

    def _nav_status(self, line: str) -> tuple[list[str], list[News]]:
        m = NAV_STATUS.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None or ac.flight_plan is None:
            return [], []
        blocks = ac.flight_plan.blocks
        if not 0 <= m.cur_block < len(blocks):
            log.warning("aircraft %s in block %s, not in its flight plan", ac.id, m.cur_block)
            return [], []
        ac.block = blocks[m.cur_block].name
        return self._block_astray(ac), [self._state(ac)]

    def _block_astray(self, ac: LinkedAircraft) -> list[str]:
        """In another block than the one we jumped to, of the same stage (the tracker sees other
        stages): after the grace, an alarm and our lines again."""
        ordered = self.stages.get(ac.jumped_to) if ac.jumped_to is not None else None
        if (ordered is None or ac.block is None or ac.block == ac.jumped_to or self.stages.get(ac.block) is not ordered
                or ac.time is None):
            ac.astray_since = None
            return []
        if ac.astray_since is None:
            ac.astray_since = ac.time
            return []
        if ac.time - ac.astray_since <= TAMPER_GRACE:
            return []
        self.alarms["block"] += 1
        log.error("ALARM aircraft %s: jumped to %s but in %s for %.1f s: order sent again", ac.id, ac.jumped_to,
                  ac.block, ac.time - ac.astray_since)
        ac.astray_since = ac.time
        return list(ac.sent)

    def _waypoint_moved(self, line: str) -> tuple[list[str], list[News]]:
        """A waypoint reported elsewhere than we moved it, after the grace: an alarm, our move again."""
        if line in self.echoes:
            return [], []
        m = WAYPOINT_MOVED.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None or m.wp_id not in ac.moves or ac.flight_plan is None or ac.time is None:
            return [], []
        ours, lat, lon, alt = ac.moves[m.wp_id]
        x, y = ac.flight_plan.frame.to_xy(lat, lon)
        mx, my = ac.flight_plan.frame.to_xy(m.lat, m.long)
        off = math.hypot(mx - x, my - y, m.alt - alt)
        if off <= WAYPOINT_TOLERANCE:
            ac.moved_astray.pop(m.wp_id, None)
            self.echoes.add(line)
            return [], []
        since = ac.moved_astray.setdefault(m.wp_id, ac.time)
        if ac.time - since <= TAMPER_GRACE:
            return [], []
        self.alarms["waypoint"] += 1
        log.error("ALARM aircraft %s: waypoint %s is %.0f m from where we moved it: moved again", ac.id, m.wp_id, off)
        ac.moved_astray[m.wp_id] = ac.time
        return [ours], []

    def _ap_status(self, line: str) -> tuple[list[str], list[News]]:
        m = AP_STATUS.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None:
            return [], []
        ac.ap_mode, ac.killed, ac.flight_time = m.ap_mode, m.kill_mode == "ON", float(m.flight_time)
        return [], [self._state(ac)]

    def _engine_status(self, line: str) -> tuple[list[str], list[News]]:
        ENGINE_STATUS.parse(line)  # checked; the battery is budgeted by flight time
        return [], []

    def _wind(self, line: str) -> tuple[list[str], list[News]]:
        m = WIND.parse(line)
        if self._ac(m.ac_id) is None:
            return [], []
        return [], [Wind.from_paparazzi(m.dir, m.wspeed)]

    def _new_aircraft(self, line: str) -> tuple[list[str], list[News]]:
        ac = self._ac(NEW_AIRCRAFT.parse(line).ac_id)
        return (self._configure(ac) if ac is not None and not ac.configured else []), []

    def _aircraft_die(self, line: str) -> tuple[list[str], list[News]]:
        ac = self._ac(AIRCRAFT_DIE.parse(line).ac_id)
        return [], ([Dropped(ac.id)] if ac is not None else [])

    _handlers = {
        FLIGHT_PARAM.name: _flight_param, NAV_STATUS.name: _nav_status, AP_STATUS.name: _ap_status,
        ENGINE_STATUS.name: _engine_status, WIND.name: _wind, NEW_AIRCRAFT.name: _new_aircraft,
        AIRCRAFT_DIE.name: _aircraft_die, WAYPOINT_MOVED.name: _waypoint_moved,
    }

    # -- discovery ------------------------------------------------------------------------------

    def _request(self, definition: Definition, *values: str) -> str:
        self.requests += 1
        return format_request(ENVIRONMENT, f"{self.prefix}_{self.requests}", definition, *values)

    def _configure(self, ac: LinkedAircraft) -> list[str]:
        ac.configured = True  # asked; the answer loads the flight plan
        line = self._request(CONFIG_REQ, str(ac.id))
        ac.request = line.split()[1]
        return [line]

    def _refuse(self, ac: LinkedAircraft, reason: str, detail: str) -> tuple[list[str], list[News]]:
        """The flight plan cannot be used: the aircraft stays unconfigured, asked again later."""
        self.rejected[reason] += 1
        log.error("aircraft %s: flight plan refused: %s (asked again in %g s)", ac.id, detail, CONFIG_RETRY)
        ac.configured, ac.refused_at, ac.flight_plan = False, ac.time if ac.time is not None else 0.0, None
        return [], []

    def _answer(self, line: str, name: str) -> tuple[list[str], list[News]]:
        if name == AIRCRAFTS.name:
            _, m = parse_answer(line, AIRCRAFTS)
            self.listed = True
            out = []
            for ac_id in (a for a in m.ac_list.split(",") if a):
                ac = self._ac(ac_id)
                if ac is None:
                    log.info("aircraft %s is not in the mission: left alone", ac_id)
                elif not ac.configured:
                    out += self._configure(ac)
            return out, []
        if name == CONFIG.name:
            request, m = parse_answer(line, CONFIG)
            ac = self._ac(m.ac_id)
            if ac is None:
                return [], []
            if request != ac.request or ac.flight_plan is not None:
                log.warning("aircraft %s: CONFIG %s answers no request of ours: ignored", ac.id, request)
                return [], []
            ac.request = None
            url = urlparse(m.flight_plan)
            if url.scheme != "file" or url.netloc not in ("", "localhost"):
                return self._refuse(ac, "flight plan", f"{m.flight_plan} is not a local file:// URL")
            path = Path(unquote(url.path))
            try:
                plan = read_flight_plan(path, self.flight_plans)
                self._check(plan)
            except FlightPlanError as e:
                return self._refuse(ac, "flight plan", str(e))
            except KeyError as e:
                return self._refuse(ac, "flight plan", f"{path}: {e.args[0]}")
            ac.flight_plan, ac.refused_at = plan, None
            log.info("aircraft %s: flight plan %s", ac.id, path)
            return [], [self._state(ac)]
        return [], []

    def _check(self, fp: FlightPlan) -> None:
        """KeyError unless the plan has every block and waypoint the orders need."""
        n = self.names
        for block in (n.holding, n.takeoff, n.standby, n.identify, n.drop, n.scan, n.land, n.landed):
            fp.block_id(block)
        for wp in (n.home, n.standby_wp, n.climb, n.eight_center, n.eight_turn, n.drop_start, n.drop_target,
                   n.drop_end, n.survey_sw, n.survey_ne, n.approach, n.touchdown):
            fp.waypoint_id(wp)


def _distance(frame: LocalFrame, lat: float, lon: float) -> float:
    """m from the frame's reference to (lat, lon); infinite for a point the frame cannot place."""
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return math.inf
    try:
        x, y = frame.to_xy(lat, lon)
    except (ValueError, ArithmeticError):
        return math.inf
    d = math.hypot(x, y)
    return d if math.isfinite(d) else math.inf
