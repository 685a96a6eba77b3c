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

- ``oval``: two half circles round ``p1`` and ``p2`` joined by two straight lines, again and again
  (a minimal builder over the same follower, see :meth:`Aircraft.oval_motion`).

The blocks run as gen_flight_plan.ml's code runs them (:func:`~patrol.agents.flightplan.flat_stages`):
``while`` and ``for`` are tests and jumps, ``call`` calls its function again each cycle while it
returns true, ``call_once`` once. A name or function the simulator does not know (a payload routine)
is listed when the plan is loaded and stands for FALSE (0). Any other stage (``stay``, ``heading``,
``xyz``...) is listed when the plan is loaded and skipped in flight.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from collections.abc import Callable

import numpy as np

from ..agents.flightplan import HOME, FlightPlan, Stage, flat_stages
from ..agents.mission import Drone, Mission, Point, Wind
from ..agents.timing import Arc, Eight, Line, Segment, Survey, dubins, leg_path
from .expr import ExprError, compile_expr, for_variable
from .flight import Airframe, Follower, circle_arc, wrap
from .nav import CARROT, AutoThrottle, Circle, Goto, NavParams, Navigator
from .nav import Eight as EightNav
from .nav import Oval as OvalNav
from .nav import Survey as SurveyNav

log = logging.getLogger("patrol.sim")

DEFAULT_CIRCLE_RADIUS = 60.0
"""m: Paparazzi's ``DEFAULT_CIRCLE_RADIUS`` / ``nav_radius`` for plans that use them, unless the
airframe defines its own."""
BATTERY_AH = 2.2
"""Capacity of the simulated battery (a 3S LiPo), spent evenly over the drone's endurance."""
FULL_VOLTS, EMPTY_VOLTS = 12.6, 10.2
NAVS = ("model", "paparazzi")
"""How motion stages are flown: the timing model's paths (``model``: planned and flown times agree)
or Paparazzi's own navigation (``paparazzi``, the default: carrots, approaching times, its eight and survey)."""
def mission_for(mission: Mission, nav: str) -> Mission:
    """The mission as the patrol must plan it for the simulator's ``nav``: with ``model`` the aircraft
    fly the planner's own paths, which are those of drones without a carrot; with ``paparazzi`` they
    fly Paparazzi's navigation, which the timing model times for a drone with a carrot: one without
    flies Paparazzi's default ``CARROT`` (a mission file's drones have none unless it says so; the
    planner timed the planner's surveys and eights against Paparazzi's, and a scan flown longer than
    its outcome's grace was counted as failed)."""
    if nav == "model":
        return replace(mission, drones=tuple(replace(d, carrot=0.0) for d in mission.drones))
    return replace(mission, drones=tuple(d if d.carrot else replace(d, carrot=CARROT) for d in mission.drones))


NAV_HELP = ("how the simulated aircraft navigate: paparazzi, Paparazzi's fixed-wing navigation (default); model, "
            "the timing model's own paths (planned and flown times agree)")
ON_ROUTE = 5.0
"""m: closer than this to a route's start (and roughly on its course), the route is flown at once."""

FUNCTIONS = ("GetPosAlt", "GetAltRef", "GetPosX", "GetPosY", "WaypointAlt", "WaypointX", "WaypointY",
             "NavBlockTime", "NavCircleCount", "fabs", "Min", "Max", "LessThan", "DegOfRad", "RadOfDeg",
             "GpsFixValid", "NavDropShoot", "NavDropCloseHatch", "NavSetWaypointHere", "And", "Or",
             "NavSetGroundReferenceHere", "NavSetAltitudeReferenceHere", "NavKillThrottle", "PowerVoltage",
             "NavQdrCloseTo", "NavCourseCloseTo", "NavCircleQdr", "nav_compute_baseleg", "nav_compute_final_from_glide",
             "compute_TOD")
BUILTIN_NAMES = ("ground_alt", "stage_time", "block_time", "datalink_time", "TRUE", "FALSE", "kill_throttle",
                 "nav_radius", "DEFAULT_CIRCLE_RADIUS", "CARROT", "autopilot.kill_throttle",
                 "autopilot.flight_time", "autopilot_flight_time", "estimator_z", "estimator_x", "estimator_y",
                 "estimator_flight_time", "estimator_hspeed_mod", "estimator_hspeed_dir", "nav_block", "nav_stage",
                 "baseleg_out_qdr", "NOMINAL_AIRSPEED", "GLIDE_AIRSPEED", "GLIDE_VSPEED", "GLIDE_PITCH")
"""Names plans read, the older ones (``estimator_z``...) as the 2000s firmware called them."""
LOOPS = ("for_init", "while", "for", "goto")
INSTANT = ("set", "call", "call_once", "deroute", "return", "exit_block") + LOOPS
UNKNOWN_VALUE = 0.0
"""What a name or function the simulator does not know stands for: FALSE (a call of it goes on to
the next stage, a condition on it never holds)."""
_EXPRESSIONS = ("cond", "until", "radius", "grid", "alt", "height", "climb", "throttle", "roll", "value", "fun",
                "approaching_time")


def _unit(a: list[float], b: list[float]) -> tuple[float, float] | None:
    """The unit vector from waypoint a to waypoint b (None when they coincide)."""
    d = math.hypot(b[0] - a[0], b[1] - a[1])
    return ((b[0] - a[0]) / d, (b[1] - a[1]) / d) if d > 0 else None


def _close_degrees(a: float, b: float) -> bool:
    """``CloseDegAngles``: two bearings (degrees) within 10 degrees of each other."""
    diff = (a - b) % 360.0
    return diff > 350.0 or diff < 10.0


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
        self.unknown: dict[tuple[str, str], int] = {}
        """(kind, name) of each name or function the plan uses and the simulator does not know, with
        the line it first appears on (each listed once in ``unsupported``)."""
        flat = [flat_stages(b.stages) for b in plan.blocks]
        names = set(BUILTIN_NAMES) | {f"WP_{w.name}" for w in plan.waypoints} | {v.name for v in plan.variables}
        names |= {s.attrs["var"] for stages in flat for s in stages if s.kind == "set"}
        names |= {for_variable(s.attrs["var"]) for stages in flat for s in stages if s.kind == "for"}
        self.names = names
        self.functions = set(FUNCTIONS) | {sector_function(s.name) for s in plan.sectors}
        self.block_ids = {b.name: b.id for b in plan.blocks}
        self._line = 0
        self.exceptions = [self._exception(e) for e in plan.exceptions]
        self.blocks: list[list[CompiledStage]] = []
        self.block_exceptions: list[list] = []
        for b, stages in zip(plan.blocks, flat):
            self.block_exceptions.append([self._exception(e) for e in b.exceptions])
            self.blocks.append([self._stage(s) for s in stages])

    def _note(self, line: int, element: str, reason: str) -> str:
        text = f"line {line}: <{element}>: {reason}"
        self.unsupported.append(text)
        return text

    def _unknown(self, kind: str, name: str) -> float:
        if (kind, name) not in self.unknown:
            self.unknown[kind, name] = self._line
            what = f"{name}()" if kind == "function" else name
            self._note(self._line, kind, f"{what} is not simulated: taken as FALSE ({UNKNOWN_VALUE:g})")
        return UNKNOWN_VALUE

    def _compile(self, text: str, line: int = 0):
        self._line = line
        return compile_expr(text, self.functions, self.names, self._unknown)

    def _exception(self, exc):
        try:
            cond = self._compile(exc.cond, exc.line)
        except ExprError as e:
            self._note(exc.line, "exception", f"{e}; never taken")
            cond = None
        return self.block_ids[exc.deroute], cond

    def _stage(self, s: Stage) -> CompiledStage:
        exprs: dict[str, Callable] = {}
        if s.kind == "for_init":  # the loop's bounds are the for stage's expressions
            for key in ("from", "to"):
                try:
                    exprs[key] = self._compile(s.attrs[key], s.line)
                except ExprError as e:
                    return CompiledStage(s, exprs, self._note(s.line, "for", f"{e}; skipped"))
            return CompiledStage(s, exprs)
        if s.kind not in MOTIONS and s.kind not in INSTANT:
            return CompiledStage(s, exprs, self._note(s.line, s.kind, "stage not simulated; skipped"))
        if s.kind == "survey_rectangle" and s.get("orientation", "NS") != "NS":
            return CompiledStage(s, exprs, self._note(s.line, s.kind, "only NS surveys are simulated; skipped"))
        for key in _EXPRESSIONS:
            if key in s.attrs:
                try:
                    exprs[key] = self._compile(s.attrs[key], s.line)
                except ExprError as e:
                    return CompiledStage(s, exprs, self._note(s.line, s.kind, f"{e}; skipped"))
        return CompiledStage(s, exprs)


@dataclass
class Motion:
    """What a motion stage asks of the aircraft: a path (or wings at ``roll``), and a vertical mode."""

    follower: Follower | Navigator | None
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
class FlightEvent:
    time: float
    what: str
    detail: tuple = ()


class Aircraft:
    """A drone flying the plan: state, navigation, and the events it produces (``events``, drained by
    the simulator: ``block``, ``stage``, ``entry``, ``task``, ``takeoff``, ``landed``, ``crash``)."""

    def __init__(self, drone: Drone, plan: CompiledPlan, waypoints: dict[int, list[float]], wind: Wind,
                 ground_alt: float, nav: str = "paparazzi", airframe: dict[str, float] | None = None):
        if nav not in NAVS:
            raise ValueError(f"nav must be one of {', '.join(NAVS)}, got {nav!r}")
        self.drone, self.plan, self.wind, self.ground_alt = drone, plan, wind, ground_alt
        self.nav = nav
        self.nav_params = NavParams.of(drone, airframe)
        self.auto_throttle = AutoThrottle.of(drone, airframe)
        self.circle_radius = (airframe or {}).get("DEFAULT_CIRCLE_RADIUS", DEFAULT_CIRCLE_RADIUS)
        """m: ``nav_radius``'s start value and the default radius (the airframe's, as the firmware's)."""
        a = airframe or {}
        self.constants = {"NOMINAL_AIRSPEED": self.nav_params.airspeed,
                          "GLIDE_AIRSPEED": a.get("GLIDE_AIRSPEED", drone.airspeed),
                          "GLIDE_VSPEED": a.get("GLIDE_VSPEED", drone.descent_rate),
                          "GLIDE_PITCH": a.get("GLIDE_PITCH", 0.0)}
        """The airframe's constants plans read (the drone's airspeed and descent rate where it has none)."""
        self.last_wp: Point | None = None
        """The waypoint the last ``go`` reached (Paparazzi's ``last_wp``, a route's default start)."""
        self.waypoints = {k: list(v) for k, v in waypoints.items()}
        self.wp_ids = {w.name: w.id for w in plan.plan.waypoints}
        home = self.waypoints[self.wp_ids[HOME]]
        self.air = Airframe(home[0], home[1], ground_alt)
        self.on_ground = True
        self.flight_time = 0.0
        self.balls = drone.balls
        self.variables: dict[str, float] = {"kill_throttle": 0.0, "nav_radius": self.circle_radius,
                                            "baseleg_out_qdr": 0.0}
        for v in plan.plan.variables:
            try:
                self.variables[v.name] = float(v.init)
            except ValueError:
                self.variables[v.name] = 0.0
        for stages in plan.blocks:  # a C variable only a `set` names (declared in the header) starts at 0
            for cs in stages:
                var = cs.stage.attrs.get("var", "") if cs.stage.kind == "set" else ""
                if var and var not in BUILTIN_NAMES and var not in _OLD_NAMES:
                    self.variables.setdefault(var, 0.0)
        self.link_lost_at: float | None = None
        self.block = self.stage = 0
        self.block_start = self.stage_start = 0.0
        self.previous = (0, 0)
        self.motion: Motion | None = None
        self.drop_target: Point | None = None
        self.events: list[FlightEvent] = []
        self.now = 0.0
        self._warned: set = set()
        self._last_centre: Point | None = None
        self._functions = {
            "GetPosAlt": lambda: self.air.alt, "GetAltRef": lambda: self.ground_alt,
            "GetPosX": lambda: self.air.x, "GetPosY": lambda: self.air.y,
            "WaypointAlt": lambda i: self._wp(i)[2], "WaypointX": lambda i: self._wp(i)[0],
            "WaypointY": lambda i: self._wp(i)[1],
            "NavBlockTime": lambda: self.now - self.block_start,
            "NavCircleCount": lambda: self.motion.follower.circles if self.motion and self.motion.follower else 0.0,
            "fabs": abs, "Min": min, "Max": max, "LessThan": lambda a, b: a < b,
            "DegOfRad": math.degrees, "RadOfDeg": math.radians, "GpsFixValid": lambda: True,
            "NavDropShoot": self._shoot, "NavDropCloseHatch": lambda: 0.0,
            "NavSetWaypointHere": self._set_here, "And": lambda a, b: bool(a and b),
            "Or": lambda a, b: bool(a or b), "NavSetGroundReferenceHere": self._ground_here,
            "NavSetAltitudeReferenceHere": self._ground_here, "NavKillThrottle": self._kill,
            "PowerVoltage": lambda: self.volts,
            "NavCircleQdr": self._circle_qdr, "NavQdrCloseTo": lambda deg: _close_degrees(deg, self._circle_qdr()),
            "NavCourseCloseTo": lambda deg: _close_degrees(deg, 90.0 - math.degrees(self._course())),
            "nav_compute_baseleg": self._baseleg, "nav_compute_final_from_glide": self._final_from_glide,
            "compute_TOD": self._top_of_descent,
            **{sector_function(s.name): self._inside(s.corners) for s in plan.plan.sectors},
        }
        self._env = (self._functions, self._value)

    # -- what expressions see --------------------------------------------------------------------

    def _value(self, name: str) -> float:
        if name.startswith("WP_") and name[3:] in self.wp_ids:
            return self.wp_ids[name[3:]]
        if name in self.variables:
            return self.variables[name]
        if name in _OLD_NAMES:
            return _OLD_NAMES[name](self)
        return {
            "ground_alt": self.ground_alt, "stage_time": self.now - self.stage_start,
            "block_time": self.now - self.block_start, "TRUE": 1.0, "FALSE": 0.0,
            "datalink_time": self.now - self.link_lost_at if self.link_lost_at is not None else 0.0,
            "DEFAULT_CIRCLE_RADIUS": self.circle_radius, "CARROT": self.nav_params.carrot, **self.constants,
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

    def _circle_qdr(self) -> float:
        """``NavCircleQdr()``: the bearing (degrees clockwise from north) of the aircraft from the centre
        of the circle it flies (from the last one it flew when it flies none, as the firmware keeps it)."""
        follower = self.motion.follower if self.motion else None
        arc = follower.segment if follower is not None else None
        if isinstance(arc, Arc):  # a circle (or an eight's, as nav_eight circles) in either navigation
            self._last_centre = arc.center
        c = self._last_centre
        if c is None:
            return 0.0
        return (90.0 - math.degrees(math.atan2(self.air.y - c.y, self.air.x - c.x))) % 360.0

    def _course(self) -> float:
        return self.air.course_and_speed(self.wind)[0]

    def _baseleg(self, wp_af, wp_td, wp_baseleg, radius=None) -> float:
        """``nav_compute_baseleg(AF, TD, _BASELEG[, radius])`` (nav.c): the centre of the circle that ends
        on the final AF -> TD, a radius to its side (left of the final for a negative radius), at AF's
        altitude, and ``baseleg_out_qdr``, the bearing from it at which the circle leaves for AF. The
        older firmware's three-argument form takes ``DEFAULT_CIRCLE_RADIUS``."""
        r = self.circle_radius if radius is None else float(radius)
        self.variables["nav_radius"] = r
        af, td = self._wp(wp_af), self._wp(wp_td)
        if (u := _unit(af, td)) is None:
            return 0.0
        ux, uy = u
        base = self._wp(wp_baseleg)
        base[:] = [af[0] + uy * r, af[1] - ux * r, af[2]]
        qdr = math.pi - math.atan2(-uy, -ux)
        self.variables["baseleg_out_qdr"] = qdr + math.pi if r < 0 else qdr
        return 0.0

    def _final_from_glide(self, wp_af, wp_td, glide) -> float:
        """``nav_compute_final_from_glide(AF, TD, glide)`` (nav.c): AF moved on the line TD -> AF to
        where a glide of slope 1 : ``glide`` from its altitude ends at TD."""
        af, td = self._wp(wp_af), self._wp(wp_td)
        if (u := _unit(af, td)) is None:
            return 0.0
        ux, uy = u
        h = td[2] - af[2]
        af[:2] = [td[0] + ux * h * float(glide), td[1] + uy * h * float(glide)]
        return 0.0

    def _top_of_descent(self, wp_af, wp_td, wp_tod, glide_airspeed, glide_vspeed) -> float:
        """``compute_TOD(AF, TD, TOD, airspeed, vspeed)`` (nav.c, an upwind landing): TOD on the line TD ->
        AF, at AF's altitude, where a descent at ``vspeed`` and ``airspeed`` into the wind ends at TD.
        Nothing moves without a descent speed (an airframe constant the simulator was not given)."""
        af, td, tod = self._wp(wp_af), self._wp(wp_td), self._wp(wp_tod)
        if (u := _unit(td, af)) is None or float(glide_vspeed) <= 0:
            return 0.0
        run = (af[2] - td[2]) / float(glide_vspeed) * (float(glide_airspeed) - self.wind.speed)
        tod[:] = [td[0] + u[0] * run, td[1] + u[1] * run, af[2]]
        return 0.0

    def _ground_here(self) -> float:
        """NavSetGroundReferenceHere(): the aircraft is on the field's ground: nothing moves."""
        return 0.0

    def _kill(self) -> float:
        self.variables["kill_throttle"] = 1.0
        return 0.0

    def _inside(self, corners: tuple[str, ...]) -> Callable[[float, float], bool]:
        """The generator's Inside<Sector>(x, y): even-odd test on the corners where they are now."""
        def inside(x: float, y: float) -> bool:
            pts = [self._point(c) for c in corners]
            c = False
            for a, b in zip(pts, pts[-1:] + pts[:-1]):
                if (a.y > y) != (b.y > y) and x < (b.x - a.x) * (y - a.y) / (b.y - a.y) + a.x:
                    c = not c
            return c
        return inside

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
        self.events.append(FlightEvent(t, "block", (block,)))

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
            self.events.append(FlightEvent(t, "stage", (self.block, stages[self.stage].stage.no)))

    def navigate(self, t: float) -> None:
        self.now = t
        for target, cond in self.plan.exceptions + self.plan.block_exceptions[self.block]:
            if cond is not None and target != self.block and cond(self._env):
                self.jump(target, t)
                break
        self._run_stages(t)

    def _run_stages(self, t: float) -> None:
        tested: set[tuple[int, int]] = set()
        """Loop tests passed this cycle: a loop that comes round without flying waits for the next."""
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
                    if self._instant(cs, t, tested):
                        return
                    continue
                self.motion = self._build(cs, t)
                if self.motion.follower is not None and self.motion.follower.finished:
                    self._ended(self.motion, t)
                    self._next_stage(t)
                    continue
            until = cs.exprs.get("until")
            if until is not None and until(self._env):
                self._next_stage(t)
                continue
            return
        self._warn(("loop", self.block), f"block {self.block} keeps derouting without flying")

    def _instant(self, cs: CompiledStage, t: float, tested: set[tuple[int, int]]) -> bool:
        """Run an instantaneous stage; True when the cycle ends here (the generated code's ``break``)."""
        s = cs.stage
        if s.kind in LOOPS:
            return self._loop(cs, t, tested)
        if s.kind == "set":
            var = s.attrs["var"]
            self.variables["kill_throttle" if var == "autopilot.kill_throttle" else var] = \
                float(cs.exprs["value"](self._env))
            self._next_stage(t)
        elif s.kind == "call_once" or (s.kind == "call" and (s.get("loop") or "TRUE").upper() == "FALSE"):
            cs.exprs["fun"](self._env)
            self._next_stage(t)
            return (s.get("break") or "FALSE").upper() == "TRUE"
        elif s.kind == "call":  # called again every cycle while it returns true
            if not cs.exprs["fun"](self._env):
                self._next_stage(t)
                return (s.get("break") or "FALSE").upper() == "TRUE"
            until = cs.exprs.get("until")
            if until is not None and until(self._env):
                self._next_stage(t)
            return True
        elif s.kind == "exit_block":
            self.stage = len(self.plan.blocks[self.block])
        elif s.kind == "deroute":
            self.jump(self.plan.block_ids[s.attrs["block"]], t)
        else:  # return: back where the last jump came from
            block, stage = self.previous
            self.jump(block, t)
            self.stage = stage
        return False

    def _loop(self, cs: CompiledStage, t: float, tested: set[tuple[int, int]]) -> bool:
        """``for_init``, the ``while``/``for`` test, the ``goto`` back to it, as gen_flight_plan.ml
        writes them; a test passed twice in one cycle waits for the next (the body flew nothing)."""
        s = cs.stage
        if s.kind == "goto":
            self._goto(s.target, t)
            return False
        if s.kind == "for_init":
            v = for_variable(s.attrs["var"])
            self.variables[v] = float(cs.exprs["from"](self._env)) - 1
            self.variables[v + "_to"] = float(cs.exprs["to"](self._env))
            self._next_stage(t)
            return False
        if (self.block, self.stage) in tested:
            return True
        tested.add((self.block, self.stage))
        if s.kind == "for":
            v = for_variable(s.attrs["var"])
            self.variables[v] += 1
            ends = self.variables[v] > self.variables[v + "_to"]
        else:
            cond = cs.exprs.get("cond")
            ends = not (cond(self._env) if cond is not None else True)
        if ends:
            self._goto(s.target, t)
        else:
            self._next_stage(t)
        return False

    def _goto(self, index: int, t: float) -> None:
        self.stage = index - 1
        self._next_stage(t)

    def _build(self, cs: CompiledStage, t: float) -> Motion:
        """The motion of a motion stage, built by its kind's builder (``MOTIONS``), begun where the aircraft is."""
        here = Point(self.air.x, self.air.y)
        course = None if self.on_ground else self.air.course_and_speed(self.wind)[0]
        m = MOTIONS[cs.stage.kind](self, cs, here, course)
        if isinstance(m.follower, Navigator):
            m.follower.sense(*((0.0, 0.0) if self.on_ground else self.air.course_and_speed(self.wind)))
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
        if self.nav == "paparazzi":
            return self._go_paparazzi(cs, here, target, wp)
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

    def _go_paparazzi(self, cs: CompiledStage, here: Point, target: Point, wp: int) -> Motion:
        """``go`` as Paparazzi flies it: at the waypoint (direct) or the carrot on the route from
        ``from`` (else the last waypoint reached), until approaching the waypoint."""
        s = cs.stage
        inputs = {wp}
        route = s.get("hmode") == "route"
        start = here
        if route and "from" in s.attrs:
            start = self._point(s.attrs["from"])
            inputs.add(self.wp_ids[s.attrs["from"]])
        elif route and self.last_wp is not None:
            start = self.last_wp
        at = self._number(cs, "approaching_time", self.nav_params.carrot)
        m = self._vertical(cs, Motion(Goto(self.nav_params, target, start, route, at), target=target,
                                      horizontal="ROUTE" if route else "WAYPOINT"), self.waypoints[wp][2])
        if m.vmode == "glide" and route:
            m.glide = (Line(start, target), self._alt_of(s.attrs.get("from")), self.waypoints[wp][2])
        m.inputs = frozenset(inputs)
        return m

    def _alt_of(self, name: str | None) -> float:
        return self.waypoints[self.wp_ids[name]][2] if name else self.air.alt

    def circle_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """``circle`` (and ``home``, round HOME): onto the circle, then round it, never tighter than
        the aircraft can turn."""
        s = cs.stage
        radius_min = self.drone.turn_radius(self.wind)
        name = s.attrs.get("wp", HOME)
        center = self._point(name)
        r = self._number(cs, "radius", self.circle_radius)
        if abs(r) < radius_min:
            self._warn(("radius", self.block), f"circle radius {abs(r):.1f} m is tighter than its turn "
                                               f"radius {radius_min:.1f} m: flown at the turn radius")
        radius = max(abs(r), radius_min)
        inputs = {self.wp_ids[name], s.attrs.get("radius")}
        if self.nav == "paparazzi":
            follower: Follower | Navigator = Circle(self.nav_params, center, radius, clockwise=r > 0)
        else:
            lead, arc = self._onto_circle(here, course, center, radius, clockwise=r > 0)
            follower = Follower(lead, (arc,), repeat=True)
        return self._vertical(cs, Motion(follower, horizontal="CIRCLE", target=center,
                                         inputs=frozenset(inputs)), self.waypoints[self.wp_ids[name]][2])

    def eight_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """The leg to the crossing point on the figure's entry course, then eights (the first is the task)."""
        s, drone, wind = cs.stage, self.drone, self.wind
        radius_min = drone.turn_radius(wind)
        center, turn = self._point(s.attrs["center"]), self._point(s.attrs["turn_around"])
        r = self._number(cs, "radius", self.circle_radius)
        if r < radius_min:
            self._warn(("radius", self.block), f"eight radius {r:.1f} m is tighter than its turn radius "
                                               f"{radius_min:.1f} m")
        if r <= 0:
            r = radius_min
        inputs = {self.wp_ids[s.attrs["center"]], self.wp_ids[s.attrs["turn_around"]], s.attrs["radius"]}
        if self.nav == "paparazzi":
            return self._vertical(cs, Motion(EightNav(self.nav_params, center, turn, r), horizontal="CIRCLE",
                                             task="identify", geometry=(center,), target=center,
                                             inputs=frozenset(inputs)),
                                  self.waypoints[self.wp_ids[s.attrs["center"]]][2])
        dx, dy = turn.x - center.x, turn.y - center.y
        n = math.hypot(dx, dy)
        eight = Eight(center, abs(r), (dx / n, dy / n) if n > 1e-6 else (1.0, 0.0))
        pattern = eight.path()
        first = pattern[0]
        entry = math.atan2(first.end.y - first.start.y, first.end.x - first.start.x)
        lead = leg_path(drone, wind, here, course, center, entry)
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
        inputs = {self.wp_ids[s.attrs["wp1"]], self.wp_ids[s.attrs["wp2"]], s.attrs["grid"]}
        if self.nav == "paparazzi":
            nav = SurveyNav(self.nav_params, sw, ne, grid, here.x, here.y, course)
            return self._vertical(cs, Motion(nav, horizontal="ROUTE", task="scan", geometry=(sw, ne),
                                             target=Point(nav.x0, nav.from_y), inputs=frozenset(inputs)),
                                  self.waypoints[self.wp_ids[s.attrs["wp1"]]][2])
        survey = Survey(sw, ne, grid)
        pattern = survey.path()
        last = math.pi / 2 if len(survey.sweeps) % 2 == 1 else -math.pi / 2
        lead = leg_path(drone, wind, here, course, survey.start, math.pi / 2)
        back = leg_path(drone, wind, survey.end, last, survey.start, math.pi / 2)
        return self._vertical(cs, Motion(Follower(lead, pattern, repeat=True, back=back), horizontal="ROUTE",
                                         task="scan", geometry=(sw, ne), target=survey.start,
                                         inputs=frozenset(inputs)),
                              self.waypoints[self.wp_ids[s.attrs["wp1"]]][2])

    def oval_motion(self, cs: CompiledStage, here: Point, course: float | None) -> Motion:
        """``oval p1 p2 radius``: round ``p1`` and ``p2`` (radius > 0 clockwise) joined by two lines,
        again and again. A minimal builder over the existing follower: the leg onto the first line,
        then line, half circle round ``p2``, line, half circle round ``p1``."""
        s = cs.stage
        p1, p2 = self._point(s.attrs["p1"]), self._point(s.attrs["p2"])
        r = self._number(cs, "radius", self.circle_radius)
        radius = max(abs(r), self.drone.turn_radius(self.wind))
        inputs = {self.wp_ids[s.attrs["p1"]], self.wp_ids[s.attrs["p2"]], s.attrs["radius"]}
        if self.nav == "paparazzi":
            return self._vertical(cs, Motion(OvalNav(self.nav_params, p1, p2, radius if r > 0 else -radius),
                                             horizontal="ROUTE", target=p2, inputs=frozenset(inputs)),
                                  self.waypoints[self.wp_ids[s.attrs["p1"]]][2])
        d = math.atan2(p2.y - p1.y, p2.x - p1.x) if (p1.x, p1.y) != (p2.x, p2.y) else 0.0
        side = -1.0 if r > 0 else 1.0  # clockwise: the lines are on the left of p1 -> p2
        nx, ny = -math.sin(d) * -side, math.cos(d) * -side
        a0, a1 = Point(p1.x + radius * nx, p1.y + radius * ny), Point(p2.x + radius * nx, p2.y + radius * ny)
        b1, b0 = Point(p2.x - radius * nx, p2.y - radius * ny), Point(p1.x - radius * nx, p1.y - radius * ny)
        sweep = side * math.pi
        start = math.atan2(ny, nx)
        pattern = (Line(a0, a1), Arc(p2, radius, start, sweep), Line(b1, b0), Arc(p1, radius, start + math.pi, sweep))
        lead = leg_path(self.drone, self.wind, here, course, a0, d)
        return self._vertical(cs, Motion(Follower(lead, pattern, repeat=True), horizontal="ROUTE", target=p2,
                                         inputs=frozenset(inputs)), self.waypoints[self.wp_ids[s.attrs["p1"]]][2])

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

    def _ended(self, m: Motion, t: float) -> None:
        """A motion stage is over (in flight, or at once when it began approaching its waypoint)."""
        if isinstance(m.follower, Goto):
            self.last_wp = m.follower.wp
        if self.drop_target is not None:  # the climb-out after the release: the drop is done
            self.events.append(FlightEvent(t, "task", ("drop", self.drop_target)))
            self.drop_target = None

    def _follower_event(self, what: str, t: float) -> None:
        m = self.motion
        no = self.plan.blocks[self.block][self.stage].stage.no
        if what == "entry":
            self.events.append(FlightEvent(t, "entry", (self.block, no)))
        elif what == "lap" and m is not None and m.task and m.follower is not None and m.follower.laps == 1:
            self.events.append(FlightEvent(t, "task", (m.task, *m.geometry)))

    # -- flight -----------------------------------------------------------------------------------

    def step(self, t: float, dt: float) -> None:
        """Navigate at ``t`` then fly to ``t + dt``."""
        self.navigate(t)
        m = self.motion
        if m is None:
            return
        air, drone, wind = self.air, self.drone, self.wind
        thrust = not (m.vmode == "throttle" and m.throttle <= 0)
        if self.on_ground:  # a killed throttle (kill_throttle = 1) keeps it there too
            if not thrust or self.variables["kill_throttle"] or m.follower is None or m.follower.segment is None:
                return
            self.on_ground = False
            air.airspeed = drone.airspeed
            seg = m.follower.segment
            start = seg.start if isinstance(seg, Line) else seg.point(seg.start_angle)
            end = seg.end if isinstance(seg, Line) else seg.point(seg.start_angle + 0.01 * seg.sweep)
            air.hold_course(math.atan2(end.y - start.y, end.x - start.x), wind)
            self.events.append(FlightEvent(t, "takeoff"))
        if isinstance(m.follower, Navigator):
            course, speed = air.course_and_speed(wind)
            air.bank = m.follower.bank(air.x, air.y, course, speed, air.bank, dt)
        elif m.follower is not None:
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
                    self._ended(m, ended_at)
        if m.vmode == "glide" and m.glide is not None:
            assert m.follower is not None  # a glide is along a route: go_motion gives it a follower
            route, a0, a1 = m.glide
            along = m.follower.along(route)
            if along is not None:
                # NavGlide: the altitude of the aircraft's progress along the route (today's nav.c; the
                # firmware of the 2000s took the carrot's), reached at the climb rate or twice the glide's
                # sink at most when the aircraft begins it off that altitude. A go ended a carrot early
                # leaves the aircraft that high above the route's end: the next stage brings it down.
                sink = max(drone.descent_rate, 2.0 * abs(a1 - a0) / max(route.length, 1e-9)
                           * air.course_and_speed(wind)[1])
                air.alt = max(alt0 - sink * dt, min(alt0 + drone.climb_rate * dt, a0 + (a1 - a0) * along))
            else:
                air.alt = max(air.alt - drone.descent_rate * dt, min(air.alt + drone.climb_rate * dt, a0))
            air.climb = (air.alt - alt0) / dt
        if self.nav == "paparazzi":  # the airspeed varies with climb as Paparazzi's auto-throttle flies it
            air.airspeed = self.auto_throttle.airspeed(air.airspeed, air.climb,
                                                       m.throttle if m.vmode == "throttle" else None, dt)
        if air.alt <= self.ground_alt + 1e-6 and air.climb <= 0:
            gentle = m.vmode == "glide" or (m.vmode == "throttle" and not thrust)
            air.alt, air.airspeed, air.bank, air.climb = self.ground_alt, 0.0, 0.0, 0.0
            self.on_ground = True
            # A glide or an engine-off descent lands; flying into the ground under power does not.
            self.events.append(FlightEvent(ended_at, "landed") if gentle
                               else FlightEvent(t + dt, "crash", ("hit the ground",)))
        if self.flight_time >= drone.endurance:
            self.events.append(FlightEvent(t + dt, "crash", ("battery empty",)))
        if m.follower is not None and m.follower.finished and self.motion is m:
            # The next stage begins where this one ended, in this step: one that ends as it begins
            # (approaching already) ends then too, not at the next step's start.
            self._next_stage(ended_at)
            self.now = ended_at
            self._run_stages(ended_at)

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


def sector_function(name: str) -> str:
    """The generator's name for a sector's test: ``Inside`` + the name, first letter capitalised."""
    return "Inside" + name[:1].upper() + name[1:]


_OLD_NAMES: dict[str, Callable[[Aircraft], float]] = {
    "estimator_z": lambda a: a.air.alt, "estimator_x": lambda a: a.air.x, "estimator_y": lambda a: a.air.y,
    "estimator_flight_time": lambda a: a.flight_time, "autopilot_flight_time": lambda a: a.flight_time,
    "autopilot.flight_time": lambda a: a.flight_time,
    "autopilot.kill_throttle": lambda a: a.variables["kill_throttle"],
    "estimator_hspeed_mod": lambda a: 0.0 if a.on_ground else a.air.course_and_speed(a.wind)[1],
    "estimator_hspeed_dir": lambda a: a.air.course_and_speed(a.wind)[0], "nav_block": lambda a: a.block,
    "nav_stage": lambda a: a.stage,
}
"""State the firmware exposes under these names (2000s ``estimator_*`` and today's ``autopilot.*``)."""


MOTIONS: dict[str, Callable[[Aircraft, CompiledStage, Point, float | None], Motion]] = {
    "attitude": Aircraft.attitude_motion, "go": Aircraft.go_motion,
    "circle": Aircraft.circle_motion, "home": Aircraft.circle_motion,
    "eight": Aircraft.eight_motion, "survey_rectangle": Aircraft.survey_motion, "oval": Aircraft.oval_motion,
}
"""The motion stages simulated, each kind with its builder (the stage, where the aircraft is, its course)."""
