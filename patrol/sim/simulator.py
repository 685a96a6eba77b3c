"""The simulator core: Paparazzi's ``server`` (+ link + aircraft) for a mission, with no I/O.

It speaks the ground messages of paparazzi-protocol.md section 2 with sender ``ground`` and obeys
the ground commands of section 3 from any sender, as the real server does; it also plays the
payload agent that judges tasks (``patrol_payload PATROL_TASK_RESULT``, docs/messages.md), with the
outcomes the scenario dictates.

Two calls drive it, and nothing else (the Ivy shell and the in-process runner both use only these):

- ``handle(line) -> list[str]``: one bus line in (``JUMP_TO_BLOCK``, ``MOVE_WAYPOINT``,
  ``DL_SETTING``, ``AIRCRAFTS_REQ``, ``CONFIG_REQ``; anything else is not for it), the immediate
  answers and echoes out. It acts at sim time ``now``. Bad input is logged and ignored.
- ``advance(until) -> list[(time, line)]``: fly every aircraft to sim time ``until`` on a
  discrete-event clock (physics steps of at most ``dt``, cut at telemetry ticks and scenario
  events) and return every line published on the way, with its sim time. Telemetry goes out every
  0.5 s per aircraft (with DL_VALUES when the plan has settings), WIND every 5 s; NEW_AIRCRAFT at
  time 0 and again every 5 s until a first line has come in (a peer whose handshake is done: what is
  sent before it is lost, paparazzi-protocol.md section 1.6); task results at the moment the task
  ends.

The same sequence of calls gives the same lines: runs are deterministic. ``journal`` records what
happened (blocks, stages, task entries and results, take-offs, landings, crashes, link losses) with
exact times, for benchmarks, tests and reports.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ..agents import protocol as P
from ..agents.core import count_rejection
from ..agents.flightplan import FlightPlan, patrol_plan_path, read_flight_plan
from ..agents.mission import Kind, Mission, MissionError, Point, Target, Wind
from ..agents.protocol import BadMessage
from ..agents.timing import Arc
from ..agents.vocabulary import Verdict
from .aircraft import Aircraft, CompiledPlan, FlightEvent
from .scenario import Scenario, Trigger, WindChange

log = logging.getLogger("patrol.sim")

EPOCH = 1215345600.0
"""Unix time of sim time 0 (2008-07-06 12:00 UTC, a competition afternoon): telemetry carries sim time."""
GPS_EPOCH, LEAP_SECONDS = 315964800.0, 14
TELEMETRY_PERIOD = 0.5
WIND_PERIOD = 5.0
DT = 0.1
MATCH = 5.0
"""m: a task's waypoints this close to a target's geometry are that target."""
COLORS = ("#ff0000", "#00c000", "#2060ff", "#ff8000", "#c000c0", "#00c0c0", "#808000", "#804000")
FIELD = 10.0
"""A MOVE_WAYPOINT farther than this many ``max_dist_from_home`` from the plan's HOME is not on the
plan's field: refused."""
NO_FILE = "file:///dev/null"
"""CONFIG's airframe, radio and settings: a simulated aircraft has none of these files."""


@dataclass
class ServedAircraft:
    """The server's view of one aircraft: the simulated aircraft and what befell it."""

    aircraft: Aircraft
    tasks: int = 0
    crashed: bool = False
    link_back_at: float | None = None
    moved: tuple[int, ...] = ()

    @property
    def linked(self) -> bool:
        return self.aircraft.link_lost_at is None


class Simulator:
    """Paparazzi's server + link + aircraft for ``mission``, with the troubles of ``scenario``."""

    def __init__(self, mission: Mission, scenario: Scenario | None = None,
                 flight_plan_path: str | Path | None = None, *, dt: float = DT, epoch: float = EPOCH,
                 nav: str = "paparazzi", airframe: dict[str, float] | None = None,
                 flies: Iterable[int] | None = None):
        """``flies``: the ids of the drones it flies (None: every drone of the mission); in a patrol that
        mixes the links, the others are another simulator's, and so are the scenario's troubles of
        theirs."""
        if not (isinstance(dt, (int, float)) and 0 < dt <= 1.0):
            raise ValueError(f"dt must be in (0, 1] s, got {dt!r}")
        self.mission, self.scenario = mission, scenario or Scenario()
        problems = self.scenario.check(mission)
        if problems:
            raise ValueError("; ".join(f"{f}: {r}" for f, r in problems))
        self.flight_plan_path = Path(flight_plan_path or patrol_plan_path()).resolve()
        self.plan: FlightPlan = read_flight_plan(self.flight_plan_path)
        self.compiled = CompiledPlan(self.plan)
        for text in self.compiled.unsupported:
            log.info("flight plan %s: %s", self.flight_plan_path.name, text)
        self.dt, self.epoch = float(dt), epoch
        self.frame = mission.frame
        self.wind = mission.wind
        self.now = 0.0
        self.journal: list[tuple[float, int, str, tuple]] = []
        self.ignored: Counter[str] = Counter()
        """Commands not carried out, per reason."""
        waypoints = {w.id: [*self._plan_xy(w.x, w.y), w.alt] for w in self.plan.waypoints}
        self.aircraft: dict[str, ServedAircraft] = {
            str(d.id): ServedAircraft(Aircraft(d, self.compiled, waypoints, self.wind, self.plan.ground_alt, nav,
                                               airframe))
            for d in mission.drones if flies is None or d.id in flies}
        self._failures = {f.target: f.times for f in self.scenario.failures}
        timed: list[tuple[float, str, Trigger | WindChange]] = [
            (c.at, "crash", c) for c in self.scenario.crashes if c.at is not None and str(c.drone) in self.aircraft]
        timed += [(c.at, "link_loss", c) for c in self.scenario.link_losses
                  if c.at is not None and str(c.drone) in self.aircraft]
        timed += [(w.at, "wind", w) for w in self.scenario.winds]
        self._timed = sorted(timed, key=lambda e: e[0])
        self._next_tick = 0.0
        self._next_wind = 0.0
        self._next_announce = 0.0
        self._heard = False
        home = self.plan.waypoint("HOME")
        self._home = (home.x, home.y)
        self.added: tuple[Target, ...] = ()
        """Targets the operator added in flight (``PATROL_TARGET``): the payload judges them too."""

    # -- frames -------------------------------------------------------------------------------------

    def _plan_xy(self, x: float, y: float) -> tuple[float, float]:
        """A plan position in the mission's frame (the same numbers when the plan sits on the mission)."""
        if (self.plan.lat0, self.plan.lon0) == (self.mission.lat0, self.mission.lon0):
            return x, y
        return self.frame.to_xy(*self.plan.frame.to_latlon(x, y))

    # -- bus input --------------------------------------------------------------------------------

    def handle(self, line: str) -> list[str]:
        """React to one bus line at sim time ``now``; returns the answers and echoes to publish."""
        parts = line.split()
        self._heard = True
        if parts[1:2] == [P.TARGET.name]:
            return self._learn(line)
        request = next((p for p in parts[1:3] if p in ("AIRCRAFTS_REQ", "CONFIG_REQ")), None)
        if request:
            return self._request(line, request)
        if len(parts) < 2 or parts[1] not in ("JUMP_TO_BLOCK", "MOVE_WAYPOINT", "DL_SETTING"):
            return []
        definition = {"JUMP_TO_BLOCK": P.JUMP_TO_BLOCK, "MOVE_WAYPOINT": P.MOVE_WAYPOINT,
                      "DL_SETTING": P.DL_SETTING}[parts[1]]
        try:
            msg = definition.parse(line)
        except BadMessage as e:
            return self._reject(line, str(e))
        ac = self.aircraft.get(msg.ac_id)
        if ac is None:
            return self._reject(line, f"unknown aircraft {msg.ac_id!r}")
        if ac.crashed:
            return self._reject(line, f"aircraft {msg.ac_id} has crashed", "crashed")
        if not ac.linked:
            return self._reject(line, f"aircraft {msg.ac_id} has lost its link", "link lost")
        a = ac.aircraft
        if msg.name == "JUMP_TO_BLOCK":
            if not 0 <= msg.block_id < len(self.plan.blocks):
                return self._reject(line, f"no block {msg.block_id} (the plan has 0..{len(self.plan.blocks) - 1})")
            a.jump(msg.block_id, self.now)
            self._drain(ac, [])
            return []
        if msg.name == "MOVE_WAYPOINT":
            if not 1 <= msg.wp_id <= len(self.plan.waypoints):
                return self._reject(line, f"no waypoint {msg.wp_id} (the plan has 1..{len(self.plan.waypoints)})")
            if not (-90 <= msg.lat <= 90 and -180 <= msg.long <= 180):
                return self._reject(line, f"not a position: {msg.lat}, {msg.long}")
            px, py = self.plan.frame.to_xy(msg.lat, msg.long)
            far = math.hypot(px - self._home[0], py - self._home[1])
            if far > FIELD * self.plan.max_dist_from_home:
                return self._reject(line, f"{msg.lat}, {msg.long} is {far / 1000:.1f} km from the plan's HOME (its "
                                          f"field: {FIELD:g} x max_dist_from_home = "
                                          f"{FIELD * self.plan.max_dist_from_home / 1000:.1f} km)")
            x, y = self.frame.to_xy(msg.lat, msg.long)
            a.waypoints[msg.wp_id] = [x, y, msg.alt]
            if msg.wp_id not in ac.moved:
                ac.moved = tuple(sorted(ac.moved + (msg.wp_id,)))
            a.moved(msg.wp_id, self.now)
            self._drain(ac, [])
            return [self._waypoint_moved(ac, msg.wp_id)]
        settings = self.plan.settings
        if not 0 <= msg.index < len(settings):
            return self._reject(line, f"no setting {msg.index} (the plan has {len(settings)})")
        variable = next(v for v in self.plan.variables if v.name == settings[msg.index])
        if not variable.min <= msg.value <= variable.max:
            return self._reject(line, f"{variable.name} = {msg.value:g} is outside {variable.min:g}..{variable.max:g}")
        a.variables[settings[msg.index]] = msg.value
        a.moved(settings[msg.index], self.now)
        self._drain(ac, [])
        return []

    def _reject(self, line: str, why: str, reason: str = "bad command") -> list[str]:
        """Count and log a command it does not carry out: the first of each reason, then one in
        :data:`~..agents.core.LOGGED` (an agent that keeps commanding a crashed aircraft would fill
        the log)."""
        count_rejection(self.ignored, reason, log, "ignored %r: %s", line[:120], why)
        return []

    def _request(self, line: str, name: str) -> list[str]:
        definition = P.AIRCRAFTS_REQ if name == "AIRCRAFTS_REQ" else P.CONFIG_REQ
        try:
            _, request_id, msg = P.parse_request(line, definition)
        except BadMessage as e:
            return self._reject(line, str(e))
        if name == "AIRCRAFTS_REQ":
            ids = "".join(f"{k}," for k, ac in self.aircraft.items() if not ac.crashed)
            return [P.format_answer(request_id, P.GROUND, P.AIRCRAFTS, ids or ",")]
        ac = self.aircraft.get(msg.ac_id)
        if ac is None:
            return self._reject(line, f"unknown aircraft {msg.ac_id!r}")
        d = ac.aircraft.drone
        name_ = (d.name or f"drone{d.id}").replace(" ", "_")
        return [P.format_answer(request_id, P.GROUND, P.CONFIG, msg.ac_id, self.flight_plan_path.as_uri(),
                                NO_FILE, NO_FILE, NO_FILE, COLORS[(d.id - 1) % len(COLORS)], name_)]

    # -- the clock ------------------------------------------------------------------------------

    @property
    def next_output(self) -> float:
        """Sim time at which periodic output (telemetry, wind, a scripted event) next falls due:
        a real-time shell can sleep until then."""
        announce = math.inf if self._heard else self._next_announce
        return min(self._next_tick, self._next_wind, announce, self._timed[0][0] if self._timed else math.inf)

    def advance(self, until: float) -> list[tuple[float, str]]:
        """Fly to sim time ``until``; every line published on the way, with its sim time."""
        if not math.isfinite(until):
            raise ValueError(f"cannot advance to {until!r}")
        out: list[tuple[float, str]] = []
        self._due(out)
        while self.now < until - 1e-9:
            t = self.now
            marks = (until, self._next_tick, self._timed[0][0] if self._timed else math.inf)
            end = max(min(t + self.dt, *marks), t + 1e-6)
            end = next((m for m in marks if abs(m - end) < 1e-6), end)  # land on ticks exactly
            for ac in self.aircraft.values():
                if not ac.crashed:
                    ac.aircraft.step(t, end - t)
                    self._drain(ac, out)
            self.now = end
            self._due(out)
        return out

    def _due(self, out: list) -> None:
        """Whatever falls at ``now``: scenario events, telemetry, wind."""
        t = self.now
        while self._timed and self._timed[0][0] <= t + 1e-9:
            _, kind, what = self._timed.pop(0)
            if isinstance(what, WindChange):
                self._set_wind(what.wind, t)
            else:
                self._befall(self.aircraft[str(what.drone)], kind, what, t, out)
        for ac in self.aircraft.values():
            if ac.link_back_at is not None and ac.link_back_at <= t + 1e-9:
                ac.aircraft.link_lost_at = ac.link_back_at = None
                self._note(t, ac, "link_back")
        if not self._heard and t >= self._next_announce - 1e-9:
            self._next_announce += WIND_PERIOD
            out.extend((t, P.NEW_AIRCRAFT.format(k)) for k, ac in self.aircraft.items() if not ac.crashed)
        if t >= self._next_tick - 1e-9:
            self._next_tick += TELEMETRY_PERIOD
            for ac in self.aircraft.values():
                if not ac.crashed and ac.linked:
                    out.extend((t, line) for line in self._telemetry(ac, t))
        if t >= self._next_wind - 1e-9:
            self._next_wind += WIND_PERIOD
            direction, speed = self.wind.to_paparazzi()
            for k, ac in self.aircraft.items():
                if not ac.crashed and ac.linked:
                    out.append((t, P.WIND.format(k, direction, speed, ac.aircraft.drone.airspeed, 0.0)))

    def _set_wind(self, wind: Wind, t: float) -> None:
        self.wind = wind
        for ac in self.aircraft.values():
            ac.aircraft.wind = wind
        self.journal.append((t, 0, "wind", (wind.east, wind.north)))

    def _befall(self, ac: ServedAircraft, kind: str, what, t: float, out: list) -> None:
        if ac.crashed:
            return
        if kind == "crash":
            ac.crashed = True
            self._note(t, ac, "crash", ("scenario",))
        elif ac.linked:
            ac.aircraft.link_lost_at = t
            ac.link_back_at = None if what.duration is None else t + what.duration
            self._note(t, ac, "link_lost")

    def _note(self, t: float, ac: ServedAircraft, what: str, detail: tuple = ()) -> None:
        self.journal.append((t, ac.aircraft.drone.id, what, detail))

    # -- what the aircraft did --------------------------------------------------------------------

    def _drain(self, ac: ServedAircraft, out: list) -> None:
        events, ac.aircraft.events = ac.aircraft.events, []
        for e in events:
            if e.what == "task":
                self._task(ac, e, out)
            elif e.what == "crash":
                if not ac.crashed:
                    ac.crashed = True
                    self._note(e.time, ac, "crash", e.detail)
            else:
                self._note(e.time, ac, e.what, e.detail)

    def _task(self, ac: ServedAircraft, e: FlightEvent, out: list) -> None:
        kind = e.detail[0]
        target = self._match(kind, e.detail[1:])
        left = self._failures.get(target, 0)
        result = Verdict.FAIL if left > 0 else Verdict.SUCCESS
        if left > 0:
            self._failures[target] = left - 1
        ac.tasks += 1
        self._note(e.time, ac, "result", (kind, target, result))
        if ac.linked:
            out.append((e.time, P.TASK_RESULT.format(ac.aircraft.drone.id, target, kind, result, e.time)))
        d = ac.aircraft.drone.id
        for c in self.scenario.crashes:
            if c.drone == d and c.after_tasks == ac.tasks:
                self._befall(ac, "crash", c, e.time, out)
        for loss in self.scenario.link_losses:
            if loss.drone == d and loss.after_tasks == ac.tasks:
                self._befall(ac, "link_loss", loss, e.time, out)

    def _learn(self, line: str) -> list[str]:
        """A target added in flight, as the reactive agent announces it."""
        try:
            target = P.decode_target(P.TARGET.parse(line), self.frame)
        except (BadMessage, MissionError) as e:
            return self._reject(line, str(e))
        if all(t.id != target.id for t in (*self.mission.targets, *self.added)):
            self.added += (target,)
        return []

    def _match(self, kind: str, geometry: tuple) -> str:
        """The mission target whose geometry the task's waypoints match ('-' if none)."""
        want = Kind(kind)
        best, best_d = "-", MATCH
        for t in (*self.mission.targets, *self.added):
            if t.kind is not want:
                continue
            if want is Kind.SCAN:
                assert t.sw is not None and t.ne is not None  # a scan has both corners (Target checks)
                sw, ne = geometry
                d = max(math.dist((sw.x, sw.y), (t.sw.x, t.sw.y)), math.dist((ne.x, ne.y), (t.ne.x, t.ne.y)))
            else:
                p: Point = geometry[0]
                d = math.dist((p.x, p.y), (t.center.x, t.center.y))
            if d <= best_d:
                best, best_d = t.id, d
        if best == "-":
            log.warning("a %s ended on waypoints that match no %s target of the mission", kind, kind)
        return best

    # -- telemetry ------------------------------------------------------------------------------

    def _latlon(self, x: float, y: float) -> tuple[float, float]:
        return self.frame.to_latlon(x, y)

    def _waypoint_moved(self, ac: ServedAircraft, wp_id: int) -> str:
        x, y, alt = ac.aircraft.waypoints[wp_id]
        lat, lon = self._latlon(x, y)
        return P.WAYPOINT_MOVED.format(ac.aircraft.drone.id, wp_id, lat, lon, alt, self.plan.ground_alt)

    def _telemetry(self, ac: ServedAircraft, t: float) -> list[str]:
        a = ac.aircraft
        air, k = a.air, a.drone.id
        course, speed = air.course_and_speed(a.wind) if not a.on_ground else (air.heading, 0.0)
        lat, lon = self._latlon(air.x, air.y)
        unix = self.epoch + t
        itow = int(round(((unix - GPS_EPOCH + LEAP_SECONDS) % 604800.0) * 1000.0))
        target, target_alt, target_course = a.nav_target()
        tlat, tlon = self._latlon(target.x, target.y)
        m = a.motion
        stages = self.compiled.blocks[a.block]
        stage_no = stages[min(a.stage, len(stages) - 1)].stage.no if stages else 0
        horizontal = m.horizontal if m else "ATTITUDE"
        if m is not None and m.follower is not None and m.follower.segment is not None:
            horizontal = "CIRCLE" if isinstance(m.follower.segment, Arc) else "ROUTE"
        gaz = {"alt": "ALT", "climb": "CLIMB", "glide": "CLIMB",
               "throttle": "THROTTLE"}.get(m.vmode if m else "", "ALT")
        return [
            P.FLIGHT_PARAM.format(k, -math.degrees(air.bank),
                                  math.degrees(math.atan2(air.climb, max(air.airspeed, 1.0))),
                                  _deg_north(air.heading), lat, lon, speed, _deg_north(course), air.alt, air.climb,
                                  air.alt - self.plan.ground_alt, unix, itow, air.airspeed),
            P.NAV_STATUS.format(k, a.block, stage_no, t - a.block_start, t - a.stage_start, tlat, tlon, air.climb,
                                target_alt, _deg_north(target_course), math.dist((air.x, air.y), (target.x, target.y))),
            P.AP_STATUS.format(k, "AUTO2", "COURSE", horizontal, gaz, "3D",
                               "ON" if a.variables.get("kill_throttle") else "OFF", int(a.flight_time), "OK"),
            P.ENGINE_STATUS.format(k, a.throttle, 0.0, 0.0, 0.0, a.volts, a.amps, a.charge_used),
            *([P.DL_VALUES.format(k, "".join(f"{a.variables[v]:f}," for v in self.plan.settings))]
              if self.plan.settings else []),
            *(self._waypoint_moved(ac, w) for w in ac.moved),
        ]


def _deg_north(angle: float) -> float:
    """Radians counter-clockwise from east -> degrees clockwise from north in [0, 360)."""
    return (90.0 - math.degrees(angle)) % 360.0
