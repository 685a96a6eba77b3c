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

Its clock is the telemetry's: it runs at any simulation speed. The bus is shared with strangers, so
what it is told is checked first (docs/agents.md, "Plausible telemetry"): a state whose time goes back
or jumps ahead, or whose speed or altitude the drone and the field do not allow, and a wind no drone
could fly in, are rejected with a reason (logged, counted in :attr:`Tracker.rejected`) and change
nothing. An aircraft ordered into a stage that is seen elsewhere for longer than :data:`TAMPER_GRACE`
was moved by someone else: an alarm (counted in :attr:`Tracker.alarms`), and the order is sent again.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from enum import Enum

from ..core import count_rejection
from ..mission import Kind, Mission, Point, Target, Wind
from ..timing import finish_time, flown_duration, landing_path, takeoff_path, task_path
from ..vocabulary import Event, Order, Phase, Verdict

log = logging.getLogger("patrol.environment")
FINAL_REPEATS = 3
"""LANDED and LOST_AC call for no order: they are said again only this many times."""
WIND_CHANGE = 0.3
"""m/s: a wind estimate this close to the believed wind changes nothing."""
TIME_AHEAD = 5.0
"""Mission s: a state further ahead of the clock (the telemetry's, or the shell's estimate) is rejected."""
SPEED_FACTOR = 3.0
"""A ground speed above this many times the drone's airspeed is rejected (a tail wind twice its airspeed)."""
WIND_FACTOR = 1.0
"""A wind above this many times the fastest drone's airspeed is rejected (no drone could fly against it)."""
BELOW_GROUND = 50.0
"""m: an altitude this far below the field's ground altitude is rejected (GPS error allows less)."""
CEILING = 1000.0
"""m above the field's ground altitude: higher is rejected (a mini-drone never climbs that high)."""
TAMPER_GRACE = 3.0
"""Mission s an aircraft may be seen out of the stage (or block, waypoint) it was ordered into before
it counts as moved by someone else (the order's own effect shows within a telemetry period or two)."""
FOUND = "found again"
"""The :attr:`Tracker.alarms` key of a lost aircraft whose telemetry came back."""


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


ORDERED_STAGES: dict[Order, frozenset[Stage]] = {
    Order.TOFF: frozenset({Stage.TAKING_OFF, Stage.STANDBY}),
    Order.EIGHT: frozenset({Stage.TASK}),
    Order.SCAN: frozenset({Stage.TASK}),
    Order.DROP: frozenset({Stage.TASK, Stage.STANDBY}),  # a drop ends in standby on its own
    Order.LAND: frozenset({Stage.LANDING, Stage.LANDED}),
}
"""The stages an aircraft carrying out each order may be seen in."""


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
    silent: bool = False
    """The link itself heard nothing from it for its own time-out (MAVLink's heartbeat loss): lost at
    once. Otherwise (Paparazzi's AIRCRAFT_DIE, which anyone may send) only if its telemetry stops too."""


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
    command: Command | None = None
    """The command of the order under way: sent again when the aircraft is seen elsewhere."""
    astray_since: float | None = None
    """Since when it has been seen out of the stages of the order under way."""
    dropped_at: float | None = None
    """When the link said it dropped the aircraft: lost unless newer telemetry comes."""
    heard_again: bool = False
    """Lost, then heard again (said once)."""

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
        self.now = 0.0
        """The shell's estimate of mission time (wall time x speed since the last fix)."""
        self.seq = 0
        self.airspeed = {d.id: d.airspeed for d in mission.drones}
        self.rejected: Counter[str] = Counter()
        """Rejected states and winds, per reason."""
        self.alarms: Counter[str] = Counter()
        """Aircraft seen out of their ordered stage (``"stage"``), lost ones found again."""

    def warm(self) -> None:
        """Before the mission: the frame's transformer and the timing model's first calls."""
        self.frame.to_xy(self.mission.lat0, self.mission.lon0)
        for drone in self.mission.drones:
            finish_time(drone, self.wind, self.mission.home, 0.0, landing_path(self.mission, drone, self.wind))
        for target in self.mission.targets:
            task_path(target, self.wind)

    # -- what the link tells --------------------------------------------------------------------

    def implausible(self, state: AircraftState) -> tuple[str, str] | None:
        """Why the state cannot be the aircraft's (a reason, then details), or None; changes nothing."""
        ac = self.aircraft[state.ac_id]
        if state.time is not None:
            if ac.seen is not None and state.time < ac.seen:
                return "time back", f"{state.time:.1f} s, its last was {ac.seen:.1f} s"
            if state.time > max(self.clock, self.now) + TIME_AHEAD:
                return "time ahead", f"{state.time:.1f} s, the clock is at {max(self.clock, self.now):.1f} s"
        fastest = SPEED_FACTOR * self.airspeed[ac.id]
        if not 0.0 <= state.speed <= fastest:
            return "speed", f"{state.speed:.1f} m/s, at most {fastest:.1f} for this drone"
        ground = self.mission.ground_alt
        if state.time is not None and not ground - BELOW_GROUND <= state.alt <= ground + CEILING:
            low, high = ground - BELOW_GROUND, ground + CEILING
            return "altitude", f"{state.alt:.0f} m, the field allows {low:.0f}..{high:.0f}"
        return None

    def observe(self, state: AircraftState) -> list[Output]:
        """The aircraft's latest state: the events it shows (none for an implausible state, rejected)."""
        ac = self.aircraft[state.ac_id]
        why = self.implausible(state)
        if why is not None:
            self.reject(ac.id, *why)
            return []
        if state.time is not None:
            self.clock = max(self.clock, state.time)
        newer = state.time is not None and (ac.seen is None or state.time > ac.seen)
        if ac.dropped_at is not None and newer:
            log.warning("aircraft %s: the ground station dropped it, but its telemetry goes on: kept", ac.id)
            ac.dropped_at = None
        before = ac.state
        ac.state = state
        if (state.time, state.lat, state.lon) != (before.time, before.lat, before.lon):
            ac.position = Point(*self.frame.to_xy(state.lat, state.lon))
        if ac.phase is Phase.LOST:
            return self._found(ac) if newer else []
        if state.killed and ac.phase not in (Phase.UNKNOWN, Phase.LANDED):
            return self._lost(ac, "killed")
        return self._progress(ac) + self._astray(ac)

    def reject(self, ac_id: int | None, reason: str, detail: str) -> None:
        """Log and count a rejected state or wind (the link's own checks count here too)."""
        count_rejection(self.rejected, reason, log, "aircraft %s: %s", "-" if ac_id is None else ac_id, detail)

    def dropped(self, news: Dropped) -> list[Output]:
        """The link dropped the aircraft: lost if no newer telemetry comes within :data:`TAMPER_GRACE`
        (a stranger's AIRCRAFT_DIE does not abandon a drone that is still talking)."""
        ac = self.aircraft[news.ac_id]
        if ac.phase.final or ac.phase is Phase.UNKNOWN or ac.dropped_at is not None:
            return []
        if news.silent:
            return self._lost(ac, "the link heard nothing from it for its time-out")
        ac.dropped_at = self.clock
        return []

    def wind_seen(self, wind: Wind) -> list[Output]:
        """The link's wind estimate: believed (and reported) when it differs from the believed one;
        rejected when no drone of the mission could fly in it."""
        strongest = WIND_FACTOR * max(self.airspeed.values(), default=0.0)
        if math.hypot(wind.east, wind.north) > strongest:
            self.reject(None, "wind", f"{math.hypot(wind.east, wind.north):.1f} m/s, at most {strongest:.1f}")
            return []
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
            ac.task_end = self.clock + flown_duration(drone, self.wind, takeoff_path(self.mission, drone, self.wind))
        elif order is Order.LAND:
            ac.phase, ac.order, ac.target = Phase.LANDING, order, None
            ac.task_end = self.clock + finish_time(drone, self.wind, here, course,
                                                   landing_path(self.mission, drone, self.wind))
        else:
            assert target is not None
            ac.phase, ac.order, ac.target = Phase.TASK, order, target.id
            ac.task_end = self.clock + finish_time(drone, self.wind, here, course, task_path(target, self.wind))
        ac.command, ac.astray_since = command, None
        return [command, self._report(ac)]

    # -- time passes ----------------------------------------------------------------------------

    def tick(self, now: float) -> list[Output]:
        """Lost aircraft, overdue tasks, periodic states, events said again.

        The clock is the telemetry's: one aircraft falling silent while others go on is lost after
        ``lost_after``. ``now`` (the shell's estimate of mission time) only moves the clock when the
        whole feed is silent for three times that: a simulator that stalls does not lose its aircraft.
        """
        self.now = max(self.now, now)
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
            if ac.dropped_at is not None and max(self.clock, self.now) - ac.dropped_at > TAMPER_GRACE:
                out += self._lost(ac, "dropped by the ground station, and no telemetry since")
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
            ac.phase, ac.order, ac.command = Phase.FLYING, None, None
            return self._event(ac, Event.FLYING)
        if ac.phase is Phase.LANDING and state.stage is Stage.LANDED:
            ac.phase, ac.order, ac.command = Phase.LANDED, None, None
            return self._event(ac, Event.LANDED)
        return []

    def _astray(self, ac: TrackedAircraft) -> list[Output]:
        """An aircraft seen out of the stages of its order for longer than the grace was moved by
        someone else: an alarm, and the order's command again."""
        stage, now = ac.state.stage, ac.state.time
        if ac.order is None or ac.command is None or stage is None or now is None or stage in ORDERED_STAGES[ac.order]:
            ac.astray_since = None
            return []
        if ac.astray_since is None:
            ac.astray_since = now
            return []
        if now - ac.astray_since <= TAMPER_GRACE:
            return []
        self.alarms["stage"] += 1
        log.error("ALARM aircraft %s: ordered %s but in stage %s for %.1f s: order sent again", ac.id, ac.order,
                  stage.value, now - ac.astray_since)
        ac.astray_since = now
        return [ac.command]

    def _found(self, ac: TrackedAircraft) -> list[Output]:
        """A lost aircraft talks again (plausibly): FOUND_AC, once. Its target went back to pendings when
        it was lost, so it takes no more: the reactive agent's answer is LAND (reactive/rules.py), which
        it carries out as any airborne drone's."""
        if ac.heard_again:
            return []
        ac.heard_again = True
        self.alarms[FOUND] += 1
        log.error("ALARM aircraft %s: lost, but its telemetry came back: found again, to be brought home", ac.id)
        ac.phase = Phase.FLYING
        return self._event(ac, Event.FOUND_AC)

    def _task_over(self, ac: TrackedAircraft, event: Event) -> list[Output]:
        target = ac.target
        # The order's own target: a target the operator added in flight is not in the mission.
        ordered = ac.command.target if ac.command is not None else None
        if event is Event.SUCCESS and ordered is not None and ordered.kind is Kind.DROP:
            ac.balls = max(0, ac.balls - 1)
        ac.phase, ac.order, ac.target, ac.command = Phase.FLYING, None, None, None
        return self._event(ac, event, target)

    def _lost(self, ac: TrackedAircraft, why: str) -> list[Output]:
        if ac.phase.final or ac.phase is Phase.UNKNOWN:
            return []
        log.warning("aircraft %s lost: %s", ac.id, why)
        target = ac.target
        ac.phase, ac.order, ac.target, ac.command, ac.dropped_at = Phase.LOST, None, None, None, None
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
