"""The Paparazzi link: ground messages in as aircraft states, the tracker's commands out as ground commands.

It reads ground messages only (``ground FLIGHT_PARAM``, ``NAV_STATUS``, ``AP_STATUS``, ...), so it
works the same against the simulator and a real Paparazzi server; it discovers the patrol as a
Paparazzi agent does (``AIRCRAFTS_REQ``, then ``CONFIG_REQ`` per aircraft, reading the flight plan
the server names), and tells where in its flight an aircraft is by the flight plan's block
(:class:`~.orders.OrderNames`). Commands become ``MOVE_WAYPOINT`` / ``DL_SETTING`` /
``JUMP_TO_BLOCK`` with the flight plan's ids (:mod:`.orders`).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

from ..flightplan import FlightPlan, FlightPlanError, read_flight_plan
from ..mission import Mission, Wind
from ..protocol import (AIRCRAFT_DIE, AIRCRAFTS, AIRCRAFTS_REQ, AP_STATUS, CONFIG, CONFIG_REQ, ENGINE_STATUS,
                        ENVIRONMENT, FLIGHT_PARAM, NAV_STATUS, NEW_AIRCRAFT, WIND, BadMessage, Definition,
                        format_request, parse_answer)
from .orders import PATROL_NAMES, OrderNames, commands
from .tracker import AircraftState, Command, Dropped, Stage

log = logging.getLogger("patrol.environment")
AUTOMATIC = "AUTO2"
"""Paparazzi's autopilot mode that flies the flight plan."""

News = AircraftState | Dropped | Wind
"""What the link tells the tracker: an aircraft's latest state, its loss, a wind estimate."""


def aircraft_id(text: str, known: set[int]) -> int | None:
    """The mission's aircraft named by a Paparazzi ``ac_id``; None for any other (e.g. "replay1")."""
    try:
        n = int(text)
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


class PaparazziLink:
    """Ground lines in: requests to send and news for the tracker; commands in: ground lines."""

    def __init__(self, mission: Mission, names: OrderNames = PATROL_NAMES, request_prefix: str | None = None) -> None:
        self.mission, self.names = mission, names
        self.stages = stages(names)
        self.known = {d.id for d in mission.drones}
        self.aircraft: dict[int, LinkedAircraft] = {}
        self.t0: float | None = None
        """The ``unix_time`` of the first fix: mission time 0."""
        self.prefix = request_prefix or str(os.getpid())
        self.requests = 0
        self.listed = False
        """Whether the server answered AIRCRAFTS_REQ (until then, ask again every second)."""
        self.asked_at = -math.inf
        self.subscriptions = (
            FLIGHT_PARAM.pattern(), NAV_STATUS.pattern(), AP_STATUS.pattern(), ENGINE_STATUS.pattern(),
            WIND.pattern(), NEW_AIRCRAFT.pattern(), AIRCRAFT_DIE.pattern(),
            rf"^{self.prefix}_\d+ +\S+ +({AIRCRAFTS.name}|{CONFIG.name})( .*|$)")

    def start(self, now: float) -> list[str]:
        """Ask the server which aircraft there are."""
        self.asked_at = now
        return [self._request(AIRCRAFTS_REQ)]

    def tick(self, now: float) -> list[str]:
        """Ask again while the server has not answered (it was not there yet)."""
        return self.start(now) if not self.listed and now - self.asked_at >= 1.0 else []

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
        return commands(command.order, ac.id, self.mission, command.wind, self.mission.drone(ac.id), ac.flight_plan,
                        command.target, sender=ENVIRONMENT, names=self.names)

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

    def _flight_param(self, line: str) -> tuple[list[str], list[News]]:
        m = FLIGHT_PARAM.parse(line)
        ac = self._ac(m.ac_id)
        if ac is None:
            return [], []
        if self.t0 is None:
            self.t0 = m.unix_time
        ac.time = m.unix_time - self.t0
        ac.lat, ac.lon, ac.alt, ac.course, ac.speed = m.lat, m.long, m.alt, m.course, m.speed
        return ([] if ac.configured else self._configure(ac)), [self._state(ac)]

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
        return [], [self._state(ac)]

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
        AIRCRAFT_DIE.name: _aircraft_die,
    }

    # -- discovery ------------------------------------------------------------------------------

    def _request(self, definition: Definition, *values: str) -> str:
        self.requests += 1
        return format_request(ENVIRONMENT, f"{self.prefix}_{self.requests}", definition, *values)

    def _configure(self, ac: LinkedAircraft) -> list[str]:
        ac.configured = True  # asked; the answer loads the flight plan
        return [self._request(CONFIG_REQ, str(ac.id))]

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
            _, m = parse_answer(line, CONFIG)
            ac = self._ac(m.ac_id)
            if ac is None:
                return [], []
            url = urlparse(m.flight_plan)
            path = Path(unquote(url.path)) if url.scheme in ("file", "") else None
            if path is None:
                log.error("aircraft %s: cannot read flight plan %s (only file:// URLs)", ac.id, m.flight_plan)
                return [], []
            try:
                ac.flight_plan = read_flight_plan(path)
                self._check(ac.flight_plan)
            except (FlightPlanError, OSError, KeyError) as e:
                log.error("aircraft %s: flight plan %s unusable: %s", ac.id, path, e)
                ac.flight_plan = None
                return [], []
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
