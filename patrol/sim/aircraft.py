"""One simulated aircraft flying a Paparazzi flight plan, block by block, stage by stage.

Navigation follows Paparazzi's generated code (paparazzi-protocol.md section 4): exceptions of the
plan and of the current block are checked every cycle (never towards the block already flown),
instantaneous stages (``set``, ``call``, ``deroute``, ``return``) run at once, a block that runs
out of stages goes on to the next. The motion stages are flown on the timing model's paths:

- ``go wp`` (direct): the turn-straight-turn leg to the waypoint, arriving on the course of the
  next stage when that one is a route from this waypoint (the aligned approach of drops and
  landings), on any course otherwise; ``go from wp hmode=route``: the line from ``from`` to ``wp``
  (reached by a leg first when the aircraft is not at ``from``); ``vmode=glide`` descends along it;
- ``circle`` (radius > 0 clockwise, as Paparazzi's), ``home``: a leg to the circle, then round it;
- ``eight``: the leg to the crossing point on the figure's entry course, then :class:`Eight` laps;
- ``survey_rectangle`` (NS): the leg to the first sweep, then the :class:`Survey` lawnmower, again
  and again;
- ``attitude``: wings at the given roll, throttle as given (on the ground with no throttle it stays).

Anything else (``while``, ``oval``, ``nav_line_run()`` calls...) is listed when the plan is loaded
and skipped in flight.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from collections.abc import Callable

import numpy as np

from ..agents.flightplan import HOME, FlightPlan, Stage
from ..agents.mission import Drone, Point, Wind
from ..agents.timing import Eight, Line, Segment, Survey, dubins, leg_path
from .expr import ExprError, compile_expr
from .flight import Airframe, Follower, circle_arc, wrap

log = logging.getLogger("patrol.sim")

DEFAULT_CIRCLE_RADIUS = 60.0
"""m: Paparazzi's ``DEFAULT_CIRCLE_RADIUS`` / ``nav_radius`` for plans that use them."""
BATTERY_AH = 2.2
"""Capacity of the simulated battery (a 3S LiPo), spent evenly over the drone's endurance."""
FULL_VOLTS, EMPTY_VOLTS = 12.6, 10.2
ON_ROUTE = 5.0
"""m: closer than this to a route's start (and roughly on its course), the route is flown at once."""

FUNCTIONS = ("GetPosAlt", "GetAltRef", "GetPosX", "GetPosY", "WaypointAlt", "WaypointX", "WaypointY",
             "NavBlockTime", "NavCircleCount", "fabs", "Min", "Max", "LessThan", "DegOfRad", "RadOfDeg",
             "GpsFixValid", "NavDropShoot", "NavDropCloseHatch", "NavSetWaypointHere")
BUILTIN_NAMES = ("ground_alt", "stage_time", "block_time", "datalink_time", "TRUE", "FALSE", "kill_throttle",
                 "nav_radius", "DEFAULT_CIRCLE_RADIUS")
INSTANT = ("set", "call", "call_once", "deroute", "return")
_EXPRESSIONS = ("cond", "until", "radius", "grid", "alt", "height", "climb", "throttle", "roll", "value", "fun")


@dataclass
class CompiledStage:
    stage: Stage
    exprs: dict[str, Callable]
    error: str = ""
    """Why the simulator cannot fly it (empty: it can)."""


class CompiledPlan:
    """A flight plan with its C expressions compiled once for every aircraft; what the simulator
    cannot fly is in ``unsupported`` (each a "line N: <element>: reason" string)."""

    def __init__(self, plan: FlightPlan):
        self.plan = plan
        self.unsupported: list[str] = []
        names = set(BUILTIN_NAMES) | {f"WP_{w.name}" for w in plan.waypoints} | {v.name for v in plan.variables}
        names |= {s.attrs["var"] for b in plan.blocks for s in b.stages if s.kind == "set"}
        self.names = names
        self.block_ids = {b.name: b.id for b in plan.blocks}
        self.exceptions = [self._exception(e) for e in plan.exceptions]
        self.blocks: list[list[CompiledStage]] = []
        self.block_exceptions: list[list] = []
        for b in plan.blocks:
            self.block_exceptions.append([self._exception(e) for e in b.exceptions])
            self.blocks.append([self._stage(s) for s in b.stages])

    def _note(self, line: int, element: str, reason: str) -> str:
        text = f"line {line}: <{element}>: {reason}"
        self.unsupported.append(text)
        return text

    def _compile(self, text: str):
        return compile_expr(text, FUNCTIONS, self.names)

    def _exception(self, exc):
        try:
            cond = self._compile(exc.cond)
        except ExprError as e:
            self._note(exc.line, "exception", f"{e}; never taken")
            cond = None
        return self.block_ids[exc.deroute], cond

    def _stage(self, s: Stage) -> CompiledStage:
        exprs: dict[str, Callable] = {}
        if s.kind not in MOTIONS and s.kind not in INSTANT:
            return CompiledStage(s, exprs, self._note(s.line, s.kind, "stage not simulated; skipped"))
        if s.kind == "survey_rectangle" and s.get("orientation", "NS") != "NS":
            return CompiledStage(s, exprs, self._note(s.line, s.kind, "only NS surveys are simulated; skipped"))
        for key in _EXPRESSIONS:
            if key in s.attrs:
                try:
                    exprs[key] = self._compile(s.attrs[key])
                except ExprError as e:
                    return CompiledStage(s, exprs, self._note(s.line, s.kind, f"{e}; skipped"))
        return CompiledStage(s, exprs)


@dataclass
class Motion:
    """What a motion stage asks of the aircraft: a path (or wings at ``roll``), and a vertical mode."""

    follower: Follower | None
    vmode: str = "alt"
    alt: float = 0.0
    throttle: float = 1.0
    climb: float = 0.0
    roll: float = 0.0
    glide: tuple[Line, float, float] | None = None
    """(route, altitude at its start, at its end) for ``vmode=glide``."""
    task: str = ""
    """``identify`` or ``scan``: the first whole pattern is the task."""
    geometry: tuple = ()
    horizontal: str = "WAYPOINT"
    target: Point | None = None
    inputs: frozenset = frozenset()
    """Waypoint ids and variable names the path was built from: a change rebuilds it."""


@dataclass
class Event:
    time: float
    what: str
    detail: tuple = ()


class Aircraft:
    """A drone flying the plan: state, navigation, and the events it produces (``events``, drained by
    the simulator: ``block``, ``stage``, ``entry``, ``task``, ``takeoff``, ``landed``, ``crash``)."""

    def __init__(self, drone: Drone, plan: CompiledPlan, waypoints: dict[int, list[float]], wind: Wind,
                 ground_alt: float):
        self.drone, self.plan, self.wind, self.ground_alt = drone, plan, wind, ground_alt
        self.waypoints = {k: list(v) for k, v in waypoints.items()}
        self.wp_ids = {w.name: w.id for w in plan.plan.waypoints}
        home = self.waypoints[self.wp_ids[HOME]]
        self.air = Airframe(home[0], home[1], ground_alt)
        self.on_ground = True
        self.flight_time = 0.0
        self.balls = drone.balls
        self.variables: dict[str, float] = {"kill_throttle": 0.0, "nav_radius": DEFAULT_CIRCLE_RADIUS}
        for v in plan.plan.variables:
            try:
                self.variables[v.name] = float(v.init)
            except ValueError:
                self.variables[v.name] = 0.0
        self.link_lost_at: float | None = None
        self.block = self.stage = 0
        self.block_start = self.stage_start = 0.0
        self.previous = (0, 0)
        self.motion: Motion | None = None
        self.drop_target: Point | None = None
        self.events: list[Event] = []
        self.now = 0.0
        self._warned: set = set()
        self._functions = {
            "GetPosAlt": lambda: self.air.alt, "GetAltRef": lambda: self.ground_alt,
            "GetPosX": lambda: self.air.x, "GetPosY": lambda: self.air.y,
            "WaypointAlt": lambda i: self._wp(i)[2], "WaypointX": lambda i: self._wp(i)[0],
            "WaypointY": lambda i: self._wp(i)[1],
            "NavBlockTime": lambda: self.now - self.block_start,
            "NavCircleCount": lambda: self.motion.follower.laps if self.motion and self.motion.follower else 0.0,
            "fabs": abs, "Min": min, "Max": max, "LessThan": lambda a, b: a < b,
            "DegOfRad": math.degrees, "RadOfDeg": math.radians, "GpsFixValid": lambda: True,
            "NavDropShoot": self._shoot, "NavDropCloseHatch": lambda: 0.0,
            "NavSetWaypointHere": self._set_here,
        }
        self._env = (self._functions, self._value)

    # -- what expressions see --------------------------------------------------------------------

    def _value(self, name: str) -> float:
        if name.startswith("WP_") and name[3:] in self.wp_ids:
            return self.wp_ids[name[3:]]
        if name in self.variables:
            return self.variables[name]
        return {
            "ground_alt": self.ground_alt, "stage_time": self.now - self.stage_start,
            "block_time": self.now - self.block_start, "TRUE": 1.0, "FALSE": 0.0,
            "datalink_time": self.now - self.link_lost_at if self.link_lost_at is not None else 0.0,
            "DEFAULT_CIRCLE_RADIUS": DEFAULT_CIRCLE_RADIUS,
        }[name]

    def _wp(self, wp_id) -> list[float]:
        return self.waypoints[int(wp_id)]

    def _point(self, name: str) -> Point:
        x, y, _ = self.waypoints[self.wp_ids[name]]
        return Point(x, y)

    def _shoot(self) -> float:
        self.drop_target = Point(self.air.x, self.air.y)
        if self.motion is None and self.stage > 0:  # the release point is the waypoint just reached
            previous = self.plan.blocks[self.block][self.stage - 1].stage
            if previous.kind == "go":
                self.drop_target = self._point(previous.attrs["wp"])
        self.balls = max(0, self.balls - 1)
        return 0.0

    def _set_here(self, wp_id) -> float:
        self.waypoints[int(wp_id)][:2] = [self.air.x, self.air.y]
        return 0.0

    def _warn(self, key, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning("aircraft %d: %s", self.drone.id, text)

    # -- commands -------------------------------------------------------------------------------

    def jump(self, block: int, t: float) -> None:
        """Go to a block (JUMP_TO_BLOCK, deroutes, exceptions)."""
        self.previous = (self.block, self.stage)
        self.block, self.stage = block, 0
        self.block_start = self.stage_start = t
        self.motion = None
        self.drop_target = None
        self.events.append(Event(t, "block", (block,)))

    def moved(self, changed: int | str, t: float) -> None:
        """A waypoint or variable changed: rebuild the current path if it was built from it."""
        if self.motion is not None and changed in self.motion.inputs:
            self.motion = None
            self.now = t
            self._run_stages(t)

    # -- navigation -----------------------------------------------------------------------------

    def _next_stage(self, t: float) -> None:
        self.stage += 1
        self.stage_start = t
        self.motion = None
        stages = self.plan.blocks[self.block]
        if self.stage < len(stages):
            self.events.append(Event(t, "stage", (self.block, stages[self.stage].stage.no)))

    def navigate(self, t: float) -> None:
        self.now = t
        for target, cond in self.plan.exceptions + self.plan.block_exceptions[self.block]:
            if cond is not None and target != self.block and cond(self._env):
                self.jump(target, t)
                break
        self._run_stages(t)

    def _run_stages(self, t: float) -> None:
        for _ in range(100):  # a plan that derouting in circles without flying must not hang us
            stages = self.plan.blocks[self.block]
            if self.stage >= len(stages):
                if self.block + 1 < len(self.plan.blocks):
                    self.jump(self.block + 1, t)
                    continue
                return
            cs = stages[self.stage]
            if self.motion is None:
                kind = cs.stage.kind
                if cs.error:
                    self._warn(("stage", self.block, self.stage), cs.error)
                    self._next_stage(t)
                    continue
                if kind in INSTANT:
                    self._instant(cs, t)
                    continue
                self.motion = self._build(cs, t)
                if self.motion.follower is not None and self.motion.follower.finished:
                    self._next_stage(t)
                    continue
            until = cs.exprs.get("until")
            if until is not None and until(self._env):
                self._next_stage(t)
                continue
            return
        self._warn(("loop", self.block), f"block {self.block} keeps derouting without flying")

    def _instant(self, cs: CompiledStage, t: float) -> None:
        s = cs.stage
        if s.kind == "set":
            self.variables[s.attrs["var"]] = float(cs.exprs["value"](self._env))
            self._next_stage(t)
        elif s.kind in ("call", "call_once"):
            cs.exprs["fun"](self._env)
            self._next_stage(t)
        elif s.kind == "deroute":
            self.jump(self.plan.block_ids[s.attrs["block"]], t)
        else:  # return: back where the last jump came from
            block, stage = self.previous
            self.jump(block, t)
            self.stage = stage

    def _build(self, cs: CompiledStage, t: float) -> Motion:
        """The motion of a motion stage, built by its kind's builder (``MOTIONS``), begun where the aircraft is."""
        here = Point(self.air.x, self.air.y)
        course = None if self.on_ground else self.air.course_and_speed(self.wind)[0]
        m = MOTIONS[cs.stage.kind](self, cs, here, course)
        if m.follower is not None:
            for what, _ in m.follower.begin(here.x, here.y):
                self._follower_event(what, t)
        return m

    def _number(self, cs: CompiledStage, key: str, default: float) -> float:
        return float(cs.exprs[key](self._env)) if key in cs.exprs else default

    def _vertical(self, cs: CompiledStage, m: Motion, wp_alt: float) -> Motion:
        """The stage's vertical mode on ``m``: its alt, else its height above ground, else ``wp_alt``."""
        m.vmode = cs.stage.attrs.get("vmode", "alt")
        if "alt" in cs.exprs:
            m.alt = self._number(cs, "alt", wp_alt)
        elif "height" in cs.exprs:
            m.alt = self.ground_alt + self._number(cs, "height", 0.0)
        else:
            m.alt = wp_alt
        m.throttle = self._number(cs, "throttle", 1.0)
        m.climb = self._number(cs, "climb", 0.0)
        return m

    def attitude_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """Wings at the stage's roll, no path."""
        return self._vertical(cs, Motion(None, roll=math.radians(self._number(cs, "roll", 0.0)),
                                         horizontal="ATTITUDE"), self.air.alt)

    def go_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """A route from ``from`` to ``wp`` (reached by a leg unless already on it), or a leg to ``wp``
        arriving on the next stage's route."""
        s, drone, wind = cs.stage, self.drone, self.wind
        wp = self.wp_ids[s.attrs["wp"]]
        target = self._point(s.attrs["wp"])
        inputs = {wp}
        if s.get("hmode") == "route" and "from" in s.attrs:
            start = self._point(s.attrs["from"])
            inputs.add(self.wp_ids[s.attrs["from"]])
            route = Line(start, target)
            c = math.atan2(target.y - start.y, target.x - start.x)
            near = math.dist((here.x, here.y), (start.x, start.y)) < ON_ROUTE
            if near and (course is None or abs(wrap(course - c)) < 0.35):
                lead: tuple[Segment, ...] = (route,)
            else:
                lead = leg_path(drone, wind, here, course, start, c) + (route,)
            m = self._vertical(cs, Motion(Follower(lead), horizontal="ROUTE", target=target), self.waypoints[wp][2])
            if m.vmode == "glide":
                m.glide = (route, self.waypoints[self.wp_ids[s.attrs["from"]]][2], self.waypoints[wp][2])
        else:
            arrive = self._aligned_arrival(s.attrs["wp"])
            lead = () if math.dist((here.x, here.y), (target.x, target.y)) < 1.0 and arrive is None \
                else leg_path(drone, wind, here, course, target, arrive)
            m = self._vertical(cs, Motion(Follower(lead), target=target), self.waypoints[wp][2])
            if arrive is not None:
                inputs.add(self.wp_ids[self.plan.blocks[self.block][self.stage + 1].stage.attrs["wp"]])
        m.inputs = frozenset(inputs)
        return m

    def circle_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """``circle`` (and ``home``, round HOME): onto the circle, then round it, never tighter than
        the aircraft can turn."""
        s = cs.stage
        radius_min = self.drone.turn_radius(self.wind)
        name = s.attrs.get("wp", HOME)
        center = self._point(name)
        r = self._number(cs, "radius", DEFAULT_CIRCLE_RADIUS)
        if abs(r) < radius_min:
            self._warn(("radius", self.block), f"circle radius {abs(r):.1f} m is tighter than its turn "
                                               f"radius {radius_min:.1f} m: flown at the turn radius")
        radius = max(abs(r), radius_min)
        lead, arc = self._onto_circle(here, course, center, radius, clockwise=r > 0)
        inputs = {self.wp_ids[name], s.attrs.get("radius")}
        return self._vertical(cs, Motion(Follower(lead, (arc,), repeat=True), horizontal="CIRCLE", target=center,
                                         inputs=frozenset(inputs)), self.waypoints[self.wp_ids[name]][2])

    def eight_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """The leg to the crossing point on the figure's entry course, then eights (the first is the task)."""
        s, drone, wind = cs.stage, self.drone, self.wind
        radius_min = drone.turn_radius(wind)
        center, turn = self._point(s.attrs["center"]), self._point(s.attrs["turn_around"])
        r = self._number(cs, "radius", DEFAULT_CIRCLE_RADIUS)
        if r < radius_min:
            self._warn(("radius", self.block), f"eight radius {r:.1f} m is tighter than its turn radius "
                                               f"{radius_min:.1f} m")
        if r <= 0:
            r = radius_min
        dx, dy = turn.x - center.x, turn.y - center.y
        n = math.hypot(dx, dy)
        eight = Eight(center, abs(r), (dx / n, dy / n) if n > 1e-6 else (1.0, 0.0))
        pattern = eight.path()
        first = pattern[0]
        entry = math.atan2(first.end.y - first.start.y, first.end.x - first.start.x)
        lead = leg_path(drone, wind, here, course, center, entry)
        inputs = {self.wp_ids[s.attrs["center"]], self.wp_ids[s.attrs["turn_around"]], s.attrs["radius"]}
        return self._vertical(cs, Motion(Follower(lead, pattern, repeat=True), horizontal="CIRCLE", task="identify",
                                         geometry=(center,), target=center, inputs=frozenset(inputs)),
                              self.waypoints[self.wp_ids[s.attrs["center"]]][2])

    def survey_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """``survey_rectangle``: the leg to the first sweep, then the lawnmower, again and again (the
        first whole survey is the task)."""
        s, drone, wind = cs.stage, self.drone, self.wind
        radius_min = drone.turn_radius(wind)
        a, b = self._point(s.attrs["wp1"]), self._point(s.attrs["wp2"])
        sw, ne = Point(min(a.x, b.x), min(a.y, b.y)), Point(max(a.x, b.x), max(a.y, b.y))
        grid = self._number(cs, "grid", 100.0)
        if grid / 2 < radius_min:
            self._warn(("grid", self.block), f"survey turns of {grid / 2:.1f} m are tighter than its turn "
                                             f"radius {radius_min:.1f} m")
        if grid <= 0:
            grid = 2 * radius_min
        survey = Survey(sw, ne, grid)
        pattern = survey.path()
        last = math.pi / 2 if len(survey.sweeps) % 2 == 1 else -math.pi / 2
        lead = leg_path(drone, wind, here, course, survey.start, math.pi / 2)
        back = leg_path(drone, wind, survey.end, last, survey.start, math.pi / 2)
        inputs = {self.wp_ids[s.attrs["wp1"]], self.wp_ids[s.attrs["wp2"]], s.attrs["grid"]}
        return self._vertical(cs, Motion(Follower(lead, pattern, repeat=True, back=back), horizontal="ROUTE",
                                         task="scan", geometry=(sw, ne), target=survey.start,
                                         inputs=frozenset(inputs)),
                              self.waypoints[self.wp_ids[s.attrs["wp1"]]][2])

    def _aligned_arrival(self, wp_name: str) -> float | None:
        """The course to arrive on at ``wp_name``: the next stage's, if it is a route from there."""
        stages = self.plan.blocks[self.block]
        if self.stage + 1 < len(stages):
            nxt = stages[self.stage + 1].stage
            if nxt.kind == "go" and nxt.get("hmode") == "route" and nxt.get("from") == wp_name:
                a, b = self._point(wp_name), self._point(nxt.attrs["wp"])
                if (a.x, a.y) != (b.x, b.y):
                    return math.atan2(b.y - a.y, b.x - a.x)
        return None

    def _onto_circle(self, here: Point, course: float | None, center: Point, radius: float, clockwise: bool):
        """The quickest leg onto the circle (tangent, in its direction) and the circle from there."""
        side = -1.0 if clockwise else 1.0
        angles = np.append(np.linspace(0.0, 2 * math.pi, 72, endpoint=False),
                           math.atan2(here.y - center.y, here.x - center.x))
        px, py = center.x + radius * np.cos(angles), center.y + radius * np.sin(angles)
        courses = angles + side * math.pi / 2
        c0 = math.nan if course is None else course
        times, _ = dubins(self.drone.airspeed, self.wind, self.drone.turn_radius(self.wind),
                          here.x, here.y, c0, px, py, courses)
        k = int(np.argmin(times))
        entry = Point(float(px[k]), float(py[k]))
        lead = leg_path(self.drone, self.wind, here, course, entry, float(courses[k]))
        return lead, circle_arc(center, radius, float(angles[k]), clockwise)

    def _follower_event(self, what: str, t: float) -> None:
        m = self.motion
        no = self.plan.blocks[self.block][self.stage].stage.no
        if what == "entry":
            self.events.append(Event(t, "entry", (self.block, no)))
        elif what == "lap" and m is not None and m.task and m.follower is not None and m.follower.laps == 1:
            self.events.append(Event(t, "task", (m.task, *m.geometry)))

    # -- flight -----------------------------------------------------------------------------------

    def step(self, t: float, dt: float) -> None:
        """Navigate at ``t`` then fly to ``t + dt``."""
        self.navigate(t)
        m = self.motion
        if m is None:
            return
        air, drone, wind = self.air, self.drone, self.wind
        thrust = not (m.vmode == "throttle" and m.throttle <= 0)
        if self.on_ground:
            if not thrust or m.follower is None or m.follower.segment is None:
                return
            self.on_ground = False
            air.airspeed = drone.airspeed
            seg = m.follower.segment
            start = seg.start if isinstance(seg, Line) else seg.point(seg.start_angle)
            end = seg.end if isinstance(seg, Line) else seg.point(seg.start_angle + 0.01 * seg.sweep)
            air.hold_course(math.atan2(end.y - start.y, end.x - start.x), wind)
            self.events.append(Event(t, "takeoff"))
        if m.follower is not None:
            air.bank = air.bank_for(m.follower.command(air, wind), wind, math.radians(drone.max_bank))
        else:
            limit = math.radians(drone.max_bank)
            air.bank = max(-limit, min(limit, m.roll))
        if m.vmode == "throttle":
            air.climb = drone.climb_rate if thrust else -drone.descent_rate
        elif m.vmode == "climb":
            air.climb = max(-drone.descent_rate, min(drone.climb_rate, m.climb))
        elif m.vmode == "glide" and m.glide is not None:
            air.climb = 0.0
        else:
            air.climb = max(-drone.descent_rate, min(drone.climb_rate, (m.alt - air.alt) / dt))
        alt0 = air.alt
        air.step(dt, wind)
        self.flight_time += dt
        ended_at = t + dt
        if m.follower is not None:
            for what, frac in m.follower.update(air.x, air.y):
                self._follower_event(what, t + frac * dt)
                if what == "end":
                    ended_at = t + frac * dt
                    if self.drop_target is not None:  # the climb-out after the release: the drop is done
                        self.events.append(Event(ended_at, "task", ("drop", self.drop_target)))
                        self.drop_target = None
        if m.vmode == "glide" and m.glide is not None:
            assert m.follower is not None  # a glide is along a route: go_motion gives it a follower
            route, a0, a1 = m.glide
            tracker = m.follower.tracker  # not None while the follower is on the route
            if m.follower.finished or m.follower.segment is route:
                along = (1.0 if m.follower.finished or tracker is None
                         else max(0.0, min(1.0, tracker.progress / max(route.length, 1e-9))))
                air.alt = a0 + (a1 - a0) * along
            else:
                air.alt = max(air.alt - drone.descent_rate * dt, min(air.alt + drone.climb_rate * dt, a0))
            air.climb = (air.alt - alt0) / dt
        if air.alt <= self.ground_alt + 1e-6 and air.climb <= 0:
            gentle = m.vmode == "glide" or (m.vmode == "throttle" and not thrust)
            air.alt, air.airspeed, air.bank, air.climb = self.ground_alt, 0.0, 0.0, 0.0
            self.on_ground = True
            # A glide or an engine-off descent lands; flying into the ground under power does not.
            self.events.append(Event(ended_at, "landed") if gentle else Event(t + dt, "crash", ("hit the ground",)))
        if self.flight_time >= drone.endurance:
            self.events.append(Event(t + dt, "crash", ("battery empty",)))
        if m.follower is not None and m.follower.finished and self.motion is m:
            self._next_stage(ended_at)

    # -- what the ground station sees --------------------------------------------------------------

    @property
    def charge_used(self) -> float:
        """Ah drawn from the battery so far."""
        return BATTERY_AH * min(1.0, self.flight_time / self.drone.endurance)

    @property
    def volts(self) -> float:
        return FULL_VOLTS - (FULL_VOLTS - EMPTY_VOLTS) * min(1.0, self.flight_time / self.drone.endurance)

    @property
    def amps(self) -> float:
        return 0.0 if self.on_ground else BATTERY_AH * 3600.0 / self.drone.endurance

    @property
    def throttle(self) -> float:
        """% of full throttle: full in a climb, idle in a descent, cruise in level flight."""
        if self.on_ground:
            return 0.0
        climb = self.air.climb
        return 100.0 if climb > 0.1 else (0.0 if climb < -0.1 else 60.0)

    def nav_target(self) -> tuple[Point, float, float]:
        """(target point, target altitude, target course rad) of the current stage."""
        m = self.motion
        course = self.air.course_and_speed(self.wind)[0] if not self.on_ground else self.air.heading
        if m is None:
            return Point(self.air.x, self.air.y), self.air.alt, course
        point = (m.follower.target() if m.follower is not None else None) or m.target or Point(self.air.x, self.air.y)
        seg = m.follower.segment if m.follower is not None else None
        if isinstance(seg, Line) and seg.length > 0:
            course = math.atan2(seg.end.y - seg.start.y, seg.end.x - seg.start.x)
        alt = m.glide[2] if m.glide else (m.alt if m.vmode != "throttle" else self.air.alt)
        return point, alt, course


MOTIONS: dict[str, Callable[[Aircraft, CompiledStage, Point, float | None], Motion]] = {
    "attitude": Aircraft.attitude_motion, "go": Aircraft.go_motion,
    "circle": Aircraft.circle_motion, "home": Aircraft.circle_motion,
    "eight": Aircraft.eight_motion, "survey_rectangle": Aircraft.survey_motion,
}
"""The motion stages simulated, each kind with its builder (the stage, where the aircraft is, its course)."""
