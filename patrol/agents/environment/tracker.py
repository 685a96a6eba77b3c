"""The environment agent's logic in the mission's words: aircraft states in, events and commands out.

Link-neutral: it knows no ground message. A link adapter (:mod:`.paparazzi` today; a MAVLink one
beside it later) turns what its link tells into :class:`AircraftState` snapshots, and the
:class:`Command` this tracker gives into the link's own commands. The tracker follows each
aircraft through its :class:`~..vocabulary.Phase` and:

- reports READY (on the ground, holding, in automatic mode, not killed), FLYING (take-off done: it
  is in standby), SUCCESS / FAIL (the payload's verdict on the current task, or FAIL when none came
  long after its expected end), LANDED (the landing is over on the ground), LOST_AC (no telemetry
  for ``lost_after`` s, killed, or dropped by the link);
- carries out our orders (:meth:`Tracker.order`): a command for the link, the expected end of the
  task, and the drone's new phase;
- reports each drone's state (position, current task and its expected end, balls, endurance).

Its clock is the telemetry's: it runs at any simulation speed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum

from ..mission import Kind, Mission, Point, Target, Wind
from ..timing import finish_time, landing_path, leg_duration, takeoff_path, task_path
from ..vocabulary import Event, Order, Phase, Verdict

log = logging.getLogger("patrol.environment")
FINAL_REPEATS = 3
"""LANDED and LOST_AC call for no order: they are said again only this many times."""
WIND_CHANGE = 0.3
"""m/s: a wind estimate this close to the believed wind changes nothing."""


class Stage(Enum):
    """Where in its flight an aircraft is, in any link's terms (Paparazzi: the flight plan's block)."""

    HOLDING = "holding"
    """On the ground, waiting for take-off."""
    TAKING_OFF = "taking off"
    STANDBY = "standby"
    """Airborne, between two tasks."""
    TASK = "task"
    LANDING = "landing"
    LANDED = "landed"
    """On the ground after landing."""


@dataclass(frozen=True, slots=True)
class AircraftState:
    """What any link tells of one aircraft, as of its latest message."""

    ac_id: int
    time: float | None = None
    """Mission time of its latest position fix; None before the first one."""
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    """m above sea level."""
    course: float = 0.0
    """Degrees clockwise from north."""
    speed: float = 0.0
    """Ground speed, m/s."""
    stage: Stage | None = None
    """None: not known yet, or a part of its flight the patrol does not use."""
    automatic: bool = False
    """Flying its flight plan (Paparazzi's AUTO2), not a pilot's sticks."""
    killed: bool = False
    flight_time: float = 0.0
    """Seconds flown: the battery is budgeted by flight time."""


@dataclass(frozen=True, slots=True)
class Dropped:
    """The link no longer knows the aircraft (the ground station dropped it)."""

    ac_id: int


@dataclass(frozen=True, slots=True)
class EventReport:
    """An event of one drone, numbered (a repeat keeps its number)."""

    seq: int
    ac_id: int
    event: Event
    target: str | None
    time: float


@dataclass(frozen=True, slots=True)
class PatrolState:
    """One drone's state as the environment sees it."""

    ac_id: int
    phase: Phase
    lat: float
    lon: float
    alt: float
    course: float
    speed: float
    order: Order | None
    target: str | None
    task_end: float
    """When its current task (take-off, landing) should end, mission s."""
    balls: int
    endurance: float
    """Flight time left, s."""
    time: float


@dataclass(frozen=True, slots=True)
class WindReport:
    """The wind believed from now on."""

    wind: Wind
    time: float


@dataclass(frozen=True, slots=True)
class Command:
    """Carry ``order`` out: the link places the task where the timing model does in ``wind``."""

    ac_id: int
    order: Order
    wind: Wind
    target: Target | None = None
    """The task's target; None for a take-off or a landing."""


Output = EventReport | PatrolState | WindReport | Command


@dataclass
class TrackedAircraft:
    """One aircraft as the environment follows it: its latest state and where it is in the patrol."""

    id: int
    state: AircraftState
    position: Point = field(default_factory=lambda: Point(0.0, 0.0))
    """Of the state's fix, in the mission's frame."""
    phase: Phase = Phase.UNKNOWN
    order: Order | None = None
    target: str | None = None
    task_end: float = 0.0
    balls: int = 0
    state_sent: float = -math.inf
    last_order: int = 0
    """Sequence number of the last order carried out (a repeated order is not done twice)."""
    last_event: EventReport | None = None
    """Said again while no order answers it (the bus may have lost it)."""
    event_sent: float = -math.inf
    repeats: int = 0

    @property
    def seen(self) -> float | None:
        return self.state.time


class Tracker:
    """Aircraft states, task verdicts and orders in; events, drone states and commands out."""

    def __init__(self, mission: Mission, *, lost_after: float = 10.0, state_period: float = 1.0,
                 outcome_grace: float = 120.0, repeat_after: float = 5.0) -> None:
        self.mission = mission
        self.frame = mission.frame
        self.lost_after, self.state_period, self.outcome_grace = lost_after, state_period, outcome_grace
        self.repeat_after = repeat_after
        self.wind: Wind = mission.wind
        self.aircraft = {d.id: TrackedAircraft(d.id, AircraftState(d.id), balls=d.balls) for d in mission.drones}
        self.clock = 0.0
        self.seq = 0

    def warm(self) -> None:
        """Before the mission: the frame's transformer and the timing model's first calls."""
        self.frame.to_xy(self.mission.lat0, self.mission.lon0)
        for drone in self.mission.drones:
            lp = landing_path(self.mission, drone, self.wind)
            leg_duration(drone, self.wind, self.mission.home, 0.0, lp.entry, lp.entry_course)
        for target in self.mission.targets:
            task_path(target, self.wind)

    # -- what the link tells --------------------------------------------------------------------

    def observe(self, state: AircraftState) -> list[Output]:
        """The aircraft's latest state: the events it shows."""
        ac = self.aircraft[state.ac_id]
        if state.time is not None:
            self.clock = max(self.clock, state.time)
        if ac.phase is Phase.LOST:
            return []
        before = ac.state
        ac.state = state
        if (state.time, state.lat, state.lon) != (before.time, before.lat, before.lon):
            ac.position = Point(*self.frame.to_xy(state.lat, state.lon))
        if state.killed and ac.phase not in (Phase.UNKNOWN, Phase.LANDED):
            return self._lost(ac, "killed")
        return self._progress(ac)

    def dropped(self, news: Dropped) -> list[Output]:
        return self._lost(self.aircraft[news.ac_id], "dropped by the ground station")

    def wind_seen(self, wind: Wind) -> list[Output]:
        """The link's wind estimate: believed (and reported) when it differs from the believed one."""
        if math.hypot(wind.east - self.wind.east, wind.north - self.wind.north) < WIND_CHANGE:
            return []
        self.wind = wind
        return [WindReport(wind, self.clock)]

    # -- what the payload and the reactive agent say ----------------------------------------------

    def verdict(self, ac_id: int, target: str, verdict: Verdict) -> list[Output]:
        """The payload's verdict on the aircraft's current task."""
        ac = self.aircraft[ac_id]
        if ac.phase is not Phase.TASK:
            return []
        if target != ac.target:
            log.warning("outcome of %s from aircraft %s, which is doing %s: ignored", target, ac.id, ac.target)
            return []
        return self._task_over(ac, Event.SUCCESS if verdict is Verdict.SUCCESS else Event.FAIL)

    def order(self, seq: int, ac_id: int, order: Order, target: Target | None = None) -> list[Output]:
        """Carry out order number ``seq`` (a repeat of one carried out already does nothing)."""
        if order.is_task and target is None:
            raise ValueError(f"{order} needs a target")
        ac = self.aircraft[ac_id]
        if seq <= ac.last_order:
            return []  # the reactive agent answered a repeated event again: done already
        if ac.phase.final:
            log.warning("order %s for aircraft %s, which is %s: ignored", order, ac.id, ac.phase)
            return []
        ac.last_order = seq
        drone = self.mission.drone(ac.id)
        here, course = ac.position, math.radians(90.0 - ac.state.course)
        command = Command(ac.id, order, self.wind, target=target)
        if order is Order.TOFF:
            ac.phase, ac.order, ac.target = Phase.TAKING_OFF, order, None
            ac.task_end = self.clock + takeoff_path(self.mission, drone, self.wind).duration(drone.airspeed, self.wind)
        elif order is Order.LAND:
            ac.phase, ac.order, ac.target = Phase.LANDING, order, None
            ac.task_end = self.clock + finish_time(drone, self.wind, here, course,
                                                   landing_path(self.mission, drone, self.wind))
        else:
            assert target is not None
            ac.phase, ac.order, ac.target = Phase.TASK, order, target.id
            ac.task_end = self.clock + finish_time(drone, self.wind, here, course, task_path(target, self.wind))
        return [command, self._report(ac)]

    # -- time passes ----------------------------------------------------------------------------

    def tick(self, now: float) -> list[Output]:
        """Lost aircraft, overdue tasks, periodic states, events said again.

        The clock is the telemetry's: one aircraft falling silent while others go on is lost after
        ``lost_after``. ``now`` (the shell's estimate of mission time) only moves the clock when the
        whole feed is silent for three times that: a simulator that stalls does not lose its aircraft.
        """
        if now - self.clock > 3 * self.lost_after:
            self.clock = now
        out: list[Output] = []
        for ac in self.aircraft.values():
            if (ac.last_event is not None and ac.order is None and self.clock - ac.event_sent >= self.repeat_after
                    and not (ac.phase.final and ac.repeats >= FINAL_REPEATS)):
                # Nobody answered (a restarted or unreachable reactive agent): say it again, same seq.
                ac.event_sent = self.clock
                ac.repeats += 1
                out.append(ac.last_event)
            if ac.phase.final or ac.phase is Phase.UNKNOWN:
                continue
            if ac.seen is not None and self.clock - ac.seen > self.lost_after:
                out += self._lost(ac, f"no telemetry for {self.clock - ac.seen:.0f} s")
                continue
            if ac.phase is Phase.TASK and self.clock > ac.task_end + self.outcome_grace:
                log.warning("aircraft %s: no outcome for %s from the payload agent; counted as failed",
                            ac.id, ac.target)
                out += self._task_over(ac, Event.FAIL)
            if self.clock - ac.state_sent >= self.state_period:
                out.append(self._report(ac))
        return out

    # -- what the aircraft does -----------------------------------------------------------------

    def _progress(self, ac: TrackedAircraft) -> list[Output]:
        """Events that the latest state shows."""
        state = ac.state
        if state.stage is None or state.time is None:
            return []
        if ac.phase is Phase.UNKNOWN and state.stage is Stage.HOLDING and state.automatic and not state.killed:
            ac.phase = Phase.READY
            return self._event(ac, Event.READY)
        if ac.phase is Phase.TAKING_OFF and state.stage is Stage.STANDBY:
            ac.phase, ac.order = Phase.FLYING, None
            return self._event(ac, Event.FLYING)
        if ac.phase is Phase.LANDING and state.stage is Stage.LANDED:
            ac.phase, ac.order = Phase.LANDED, None
            return self._event(ac, Event.LANDED)
        return []

    def _task_over(self, ac: TrackedAircraft, event: Event) -> list[Output]:
        target = ac.target
        if event is Event.SUCCESS and target is not None:
            try:
                if self.mission.target(target).kind is Kind.DROP:
                    ac.balls = max(0, ac.balls - 1)
            except KeyError:
                pass  # a waypoint task the mission does not list: no ball
        ac.phase, ac.order, ac.target = Phase.FLYING, None, None
        return self._event(ac, event, target)

    def _lost(self, ac: TrackedAircraft, why: str) -> list[Output]:
        if ac.phase.final or ac.phase is Phase.UNKNOWN:
            return []
        log.warning("aircraft %s lost: %s", ac.id, why)
        target = ac.target
        ac.phase, ac.order, ac.target = Phase.LOST, None, None
        return self._event(ac, Event.LOST_AC, target)

    def _event(self, ac: TrackedAircraft, event: Event, target: str | None = None) -> list[Output]:
        self.seq += 1
        ac.last_event, ac.event_sent = EventReport(self.seq, ac.id, event, target=target, time=self.clock), self.clock
        ac.repeats = 0
        return [ac.last_event, self._report(ac)]

    def _report(self, ac: TrackedAircraft) -> PatrolState:
        ac.state_sent = self.clock
        s = ac.state
        endurance = max(0.0, self.mission.drone(ac.id).endurance - s.flight_time)
        return PatrolState(ac_id=ac.id, phase=ac.phase, lat=s.lat, lon=s.lon, alt=s.alt, course=s.course,
                           speed=s.speed, order=ac.order, target=ac.target, task_end=ac.task_end, balls=ac.balls,
                           endurance=endurance, time=self.clock)
