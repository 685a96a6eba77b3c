"""The environment agent's logic: the patrol as the ground station shows it, turned into events.

It reads ground messages only (``ground FLIGHT_PARAM``, ``NAV_STATUS``, ``AP_STATUS``, ...), so it
works the same against the simulator and a real Paparazzi server, discovers the patrol as a
Paparazzi agent does (``AIRCRAFTS_REQ``, then ``CONFIG_REQ`` per aircraft, reading the flight plan
the server names), and:

- emits READY (on the ground in the holding block, in AUTO2, not killed), FLYING (take-off done:
  the plan has moved on to standby), SUCCESS / FAIL (the payload agent's verdict on the current
  task), LANDED (the landing block has ended on the ground), LOST_AC (no telemetry for
  ``lost_after`` s, killed, or dropped by the server);
- turns the reactive agent's orders into ``MOVE_WAYPOINT`` / ``DL_SETTING`` / ``JUMP_TO_BLOCK``
  with the flight plan's ids (:mod:`.orders`);
- publishes each drone's state (position, current task and its expected end, balls, endurance).

A plain object: lines in, lines out; the clock is the telemetry's (``unix_time``), so it runs at any
simulation speed.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

from ..core import AgentCore
from ..flightplan import FlightPlan, FlightPlanError, read_flight_plan
from ..mission import Kind, Mission, Point, Target, Wind
from ..protocol import (AIRCRAFT_DIE, AIRCRAFTS, AIRCRAFTS_REQ, AP_STATUS, CONFIG, CONFIG_REQ, ENGINE_STATUS,
                        ENVIRONMENT, EVENT, FLIGHT_PARAM, NAV_STATUS, NEW_AIRCRAFT, ORDER, STATE, TASK_RESULT,
                        WIND, WIND_CHANGE, BadMessage, format_request, parse_answer)
from ..timing import landing_path, leg_duration, takeoff_path, task_path
from .orders import PATROL_NAMES, OrderNames, commands

log = logging.getLogger("patrol.environment")
KINDS = {"EIGHT": Kind.IDENTIFY, "DROP": Kind.DROP, "SCAN": Kind.SCAN}
FINAL_REPEATS = 3
"""LANDED and LOST_AC call for no order: they are said again only this many times."""


@dataclass
class Aircraft:
    """One aircraft as seen on the bus."""

    id: int
    flight_plan: FlightPlan | None = None
    configured: bool = False
    seen: float | None = None
    """Mission time of its last FLIGHT_PARAM."""
    position: Point = field(default_factory=lambda: Point(0.0, 0.0))
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    course: float = 0.0
    """Degrees clockwise from north, as on the bus."""
    speed: float = 0.0
    block: str | None = None
    ap_mode: str = ""
    killed: bool = False
    flight_time: float = 0.0
    phase: str = "unknown"
    """unknown, ready, taking_off, flying, task, landing, landed, lost."""
    order: str | None = None
    target: str | None = None
    task_end: float = 0.0
    balls: int = 0
    state_sent: float = -math.inf
    last_order: int = 0
    """Sequence number of the last order carried out (a repeated order is not done twice)."""
    last_event: str | None = None
    """The line of its last event, sent again while no order answers it (Ivy may have lost it)."""
    event_sent: float = -math.inf
    repeats: int = 0


class Environment(AgentCore):
    """Ground messages and orders in; events, states and ground commands out."""

    ticks = True

    def __init__(self, mission: Mission, names: OrderNames = PATROL_NAMES, lost_after: float = 10.0,
                 state_period: float = 1.0, request_prefix: str | None = None, outcome_grace: float = 120.0,
                 repeat_after: float = 5.0):
        self.mission = mission
        self.frame = mission.frame
        self.names = names
        self.lost_after, self.state_period, self.outcome_grace = lost_after, state_period, outcome_grace
        self.repeat_after = repeat_after
        self.wind: Wind = mission.wind
        self.aircraft: dict[int, Aircraft] = {}
        self.known = {d.id for d in mission.drones}
        self.t0: float | None = None
        self.clock = 0.0
        self.seq = 0
        self.prefix = request_prefix or str(os.getpid())
        self.requests = 0
        self.listed = False
        """Whether the server answered AIRCRAFTS_REQ (until then, ask again every second)."""
        self.asked_at = -math.inf
        self.subscriptions = (
            FLIGHT_PARAM.pattern(), NAV_STATUS.pattern(), AP_STATUS.pattern(), ENGINE_STATUS.pattern(),
            WIND.pattern(), NEW_AIRCRAFT.pattern(), AIRCRAFT_DIE.pattern(), TASK_RESULT.pattern(), ORDER.pattern(),
            rf"^{self.prefix}_\d+ +\S+ +({AIRCRAFTS.name}|{CONFIG.name})( .*|$)")

    # -- entry points ---------------------------------------------------------------------------

    def warm(self) -> None:
        """Before the mission: the UTM transformer and the timing model's first calls."""
        self.frame.to_xy(self.mission.lat0, self.mission.lon0)
        for drone in self.mission.drones:
            lp = landing_path(self.mission, drone, self.wind)
            leg_duration(drone, self.wind, self.mission.home, 0.0, lp.entry, lp.entry_course)
        for target in self.mission.targets:
            task_path(target, self.wind)

    def start(self, now: float = 0.0) -> list[str]:
        """Ask the server which aircraft there are."""
        self.asked_at = now
        return [self._request(AIRCRAFTS_REQ)]

    def handle(self, line: str, now: float = 0.0) -> list[str]:
        parts = line.split()
        try:
            if len(parts) > 2 and parts[0].startswith(self.prefix + "_"):
                return self._answer(line, parts[2])
            name = parts[1] if len(parts) > 1 else ""
            handler = self._handlers.get(name)
            if handler is None:
                raise BadMessage(f"not for the environment agent: {line[:60]!r}")
            return handler(self, line)
        except BadMessage as e:
            log.warning("ignored: %s", e)
            return []

    def tick(self, now: float) -> list[str]:
        """Time passes: lost aircraft, overdue tasks, periodic states.

        The clock is the telemetry's: one aircraft falling silent while others go on is lost after
        ``lost_after``. ``now`` (the shell's estimate of mission time) only moves the clock when the
        whole feed is silent for three times that: a simulator that stalls does not lose its aircraft.
        """
        if now - self.clock > 3 * self.lost_after:
            self.clock = now
        out: list[str] = []
        if not self.listed and now - self.asked_at >= 1.0:
            out += self.start(now)  # the server was not there yet
        for ac in self.aircraft.values():
            final = ac.phase in ("landed", "lost")
            if (ac.last_event is not None and ac.order is None and self.clock - ac.event_sent >= self.repeat_after
                    and not (final and ac.repeats >= FINAL_REPEATS)):
                # Nobody answered (a restarted or unreachable reactive agent): say it again, same seq.
                ac.event_sent = self.clock
                ac.repeats += 1
                out.append(ac.last_event)
            if ac.phase in ("lost", "landed", "unknown"):
                continue
            if ac.seen is not None and self.clock - ac.seen > self.lost_after:
                out += self._lost(ac, f"no telemetry for {self.clock - ac.seen:.0f} s")
                continue
            if ac.phase == "task" and self.clock > ac.task_end + self.outcome_grace:
                log.warning("aircraft %s: no outcome for %s from the payload agent; counted as failed", ac.id, ac.target)
                out += self._task_over(ac, "FAIL")
            if self.clock - ac.state_sent >= self.state_period:
                out.append(self._state(ac))
        return out

    # -- ground messages ------------------------------------------------------------------------

    def _ac(self, ac_id: str) -> Aircraft | None:
        try:
            n = int(ac_id)
        except ValueError:
            return None  # e.g. replayed aircraft "replay1"
        if n not in self.known:
            return None
        if n not in self.aircraft:
            self.aircraft[n] = Aircraft(n, balls=self.mission.drone(n).balls)
        return self.aircraft[n]

    def _flight_param(self, line: str) -> list[str]:
        m = FLIGHT_PARAM.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None:
            return []
        if self.t0 is None:
            self.t0 = m.unix_time
        t = m.unix_time - self.t0
        self.clock = max(self.clock, t)
        if ac.phase == "lost":
            return []
        ac.seen = t
        ac.lat, ac.lon, ac.alt, ac.course, ac.speed = m.lat, m.long, m.alt, m.course, m.speed
        ac.position = Point(*self.frame.to_xy(m.lat, m.long))
        out = [] if ac.configured else self._configure(ac)
        return out + self._progress(ac)

    def _nav_status(self, line: str) -> list[str]:
        m = NAV_STATUS.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None or ac.flight_plan is None:
            return []
        blocks = ac.flight_plan.blocks
        if not 0 <= m.cur_block < len(blocks):
            log.warning("aircraft %s in block %s, not in its flight plan", ac.id, m.cur_block)
            return []
        ac.block = blocks[m.cur_block].name
        return self._progress(ac)

    def _ap_status(self, line: str) -> list[str]:
        m = AP_STATUS.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None:
            return []
        ac.ap_mode, ac.killed, ac.flight_time = m.ap_mode, m.kill_mode == "ON", float(m.flight_time)
        if ac.killed and ac.phase not in ("unknown", "landed", "lost"):
            return self._lost(ac, "killed")
        return self._progress(ac)

    def _engine_status(self, line: str) -> list[str]:
        ENGINE_STATUS.parse(line)  # checked; the battery is budgeted by flight time
        return []

    def _wind_msg(self, line: str) -> list[str]:
        m = WIND.parse(line)
        if self._ac(m.ac_id) is None:
            return []
        wind = Wind.from_paparazzi(m.dir, m.wspeed)
        if math.hypot(wind.east - self.wind.east, wind.north - self.wind.north) < 0.3:
            return []
        self.wind = wind
        return [WIND_CHANGE.format(wind.east, wind.north, self.clock)]

    def _new_aircraft(self, line: str) -> list[str]:
        m = NEW_AIRCRAFT.parse(line)
        ac = self._ac(m.ac_id)
        return self._configure(ac) if ac is not None and not ac.configured else []

    def _aircraft_die(self, line: str) -> list[str]:
        m = AIRCRAFT_DIE.parse(line)
        ac = self._ac(m.ac_id)
        return self._lost(ac, "dropped by the server") if ac is not None else []

    def _task_result(self, line: str) -> list[str]:
        m = TASK_RESULT.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None or ac.phase != "task":
            return []
        if m.target != ac.target:
            log.warning("outcome of %s from aircraft %s, which is doing %s: ignored", m.target, ac.id, ac.target)
            return []
        if m.result not in ("SUCCESS", "FAIL"):
            raise BadMessage(f"task result {m.result!r}, expected SUCCESS or FAIL")
        return self._task_over(ac, m.result)

    def _order(self, line: str) -> list[str]:
        o = ORDER.parse(line)
        ac = self._ac(str(o.ac_id))
        if ac is None or ac.flight_plan is None:
            raise BadMessage(f"order {o.order} for aircraft {o.ac_id}, unknown or without a flight plan")
        if o.seq <= ac.last_order:
            return []  # the reactive agent answered a repeated event again: done already
        if ac.phase in ("lost", "landed"):
            log.warning("order %s for aircraft %s, which is %s: ignored", o.order, ac.id, ac.phase)
            return []
        ac.last_order = o.seq
        drone = self.mission.drone(ac.id)
        target = self._target_of(o)
        try:
            out = commands(o.order, ac.id, self.mission, self.wind, drone, ac.flight_plan, target,
                           sender=ENVIRONMENT, names=self.names)
        except (KeyError, ValueError) as e:
            raise BadMessage(f"order {o.order} for aircraft {ac.id}: {e}") from None
        here = ac.position
        course = math.radians(90.0 - ac.course)
        if o.order == "TOFF":
            ac.phase, ac.order, ac.target = "taking_off", "TOFF", None
            tp = takeoff_path(self.mission, drone, self.wind)
            ac.task_end = self.clock + tp.duration(drone.airspeed, self.wind)
        elif o.order == "LAND":
            ac.phase, ac.order, ac.target = "landing", "LAND", None
            lp = landing_path(self.mission, drone, self.wind)
            ac.task_end = self.clock + leg_duration(drone, self.wind, here, course, lp.entry, lp.entry_course) \
                + lp.duration(drone.airspeed, self.wind)
        else:
            path = task_path(target, self.wind)
            ac.phase, ac.order, ac.target = "task", o.order, target.id
            ac.task_end = self.clock + leg_duration(drone, self.wind, here, course, path.entry, path.entry_course) \
                + path.duration(drone.airspeed, self.wind)
        return out + [self._state(ac)]

    def _target_of(self, o) -> Target | None:
        """The order's target, from its coordinates (orders carry waypoints, as in the paper)."""
        kind = KINDS.get(o.order)
        if o.order in ("TOFF", "LAND"):
            return None
        if kind is None:
            raise BadMessage(f"unknown order {o.order!r}")
        tid = o.target if o.target != "-" else f"wp{self.seq}"
        a = Point(*self.frame.to_xy(o.lat1, o.lon1))
        try:
            known = self.mission.target(o.target)
        except KeyError:
            known = None
        if kind is Kind.SCAN:
            b = Point(*self.frame.to_xy(o.lat2, o.lon2))
            return Target(tid, kind, sw=a, ne=b, grid=o.param or None,
                          duration=known.duration if known else None)
        return Target(tid, kind, position=a, radius=(o.param or None) if kind is Kind.IDENTIFY else None,
                      duration=known.duration if known else None)

    # -- discovery ------------------------------------------------------------------------------

    def _request(self, definition, *values) -> str:
        self.requests += 1
        return format_request(ENVIRONMENT, f"{self.prefix}_{self.requests}", definition, *values)

    def _configure(self, ac: Aircraft) -> list[str]:
        ac.configured = True  # asked; the answer loads the flight plan
        return [self._request(CONFIG_REQ, str(ac.id))]

    def _answer(self, line: str, name: str) -> list[str]:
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
            return out
        if name == CONFIG.name:
            _, m = parse_answer(line, CONFIG)
            ac = self._ac(m.ac_id)
            if ac is None:
                return []
            url = urlparse(m.flight_plan)
            path = Path(unquote(url.path)) if url.scheme in ("file", "") else None
            if path is None:
                log.error("aircraft %s: cannot read flight plan %s (only file:// URLs)", ac.id, m.flight_plan)
                return []
            try:
                ac.flight_plan = read_flight_plan(path)
                self._check(ac.flight_plan)
            except (FlightPlanError, OSError, KeyError) as e:
                log.error("aircraft %s: flight plan %s unusable: %s", ac.id, path, e)
                ac.flight_plan = None
                return []
            log.info("aircraft %s: flight plan %s", ac.id, path)
            return self._progress(ac)
        return []

    def _check(self, fp: FlightPlan) -> None:
        """KeyError unless the plan has every block and waypoint the orders need."""
        n = self.names
        for block in (n.holding, n.takeoff, n.standby, n.identify, n.drop, n.scan, n.land, n.landed):
            fp.block_id(block)
        for wp in (n.home, n.standby_wp, n.climb, n.eight_center, n.eight_turn, n.drop_start, n.drop_target,
                   n.drop_end, n.survey_sw, n.survey_ne, n.approach, n.touchdown):
            fp.waypoint_id(wp)

    # -- what the aircraft does -----------------------------------------------------------------

    def _progress(self, ac: Aircraft) -> list[str]:
        """Events that the latest telemetry shows."""
        if ac.flight_plan is None or ac.block is None or ac.seen is None:
            return []
        b = self.names
        if ac.phase == "unknown" and ac.block == b.holding and ac.ap_mode == "AUTO2" and not ac.killed:
            ac.phase = "ready"
            return self._event(ac, "READY", None)
        if ac.phase == "taking_off" and ac.block == b.standby:
            ac.phase, ac.order = "flying", None
            return self._event(ac, "FLYING", None)
        if ac.phase == "landing" and ac.block == b.landed:
            ac.phase, ac.order = "landed", None
            return self._event(ac, "LANDED", None)
        return []

    def _task_over(self, ac: Aircraft, result: str) -> list[str]:
        target = ac.target
        if result == "SUCCESS" and target is not None:
            try:
                if self.mission.target(target).kind is Kind.DROP:
                    ac.balls = max(0, ac.balls - 1)
            except KeyError:
                pass
        ac.phase, ac.order, ac.target = "flying", None, None
        return self._event(ac, result, target)

    def _lost(self, ac: Aircraft, why: str) -> list[str]:
        if ac.phase in ("lost", "landed", "unknown"):
            return []
        log.warning("aircraft %s lost: %s", ac.id, why)
        target = ac.target
        ac.phase, ac.order, ac.target = "lost", None, None
        return self._event(ac, "LOST_AC", target)

    def _event(self, ac: Aircraft, kind: str, target: str | None) -> list[str]:
        self.seq += 1
        ac.last_event, ac.event_sent = EVENT.format(self.seq, ac.id, kind, target or "-", self.clock), self.clock
        ac.repeats = 0
        return [ac.last_event, self._state(ac)]

    def _state(self, ac: Aircraft) -> str:
        ac.state_sent = self.clock
        endurance = max(0.0, self.mission.drone(ac.id).endurance - ac.flight_time)
        return STATE.format(ac.id, ac.phase, ac.lat, ac.lon, ac.alt, ac.course, ac.speed, ac.order or "-",
                            ac.target or "-", ac.task_end, ac.balls, endurance, self.clock)

    _handlers = {
        FLIGHT_PARAM.name: _flight_param, NAV_STATUS.name: _nav_status, AP_STATUS.name: _ap_status,
        ENGINE_STATUS.name: _engine_status, WIND.name: _wind_msg, NEW_AIRCRAFT.name: _new_aircraft,
        AIRCRAFT_DIE.name: _aircraft_die, TASK_RESULT.name: _task_result, ORDER.name: _order,
    }

