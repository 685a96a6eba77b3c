"""The reactive agent's logic: pendings, the rule for every event, and never a drone without an order.

A plain object: bus lines in, bus lines out (no I/O, no clock of its own), so the same code runs
over the real Ivy bus and in the in-process simulation. The rules are the paper's (mission-model.md
section 4), one table in :mod:`.rules`; this object looks them up and performs their actions:

- READY: take off.
- FLYING, SUCCESS: the deliberation's next target for the drone if a plan came in and still fits
  the state, else the decision rule's; the target leaves pendings; the deliberation restarts.
- FAIL: the target goes back to pendings; the decision rule chooses at once; the deliberation restarts.
- LOST_AC: the drone leaves the patrol, its target goes back to pendings.
- LANDED: the drone leaves the patrol.
- Nothing left that a drone can do: it lands.

Online, the deliberation restarts once the events that came together have all been taken in
(``settle``, when the inbox is empty): twenty drones ready at once make one request, not twenty,
and each of them has its order first.

Modes: ``online`` re-plans after every change; ``offline`` plans once before take-off and follows
that plan while it can; ``reactive`` never plans.

Online, a drone the current plan has nothing more for, while pending targets it could do remain,
holds: it keeps flying its last stage (Paparazzi's eight and survey loop until the next block) and
is in every plan request, so that the next plan can use it (after a failure elsewhere); it lands
when nothing it could do is pending. No drone is ever without an order it is flying.

A line is taken in whole or not at all. One the agent cannot use (malformed, from a stranger, for a
drone not in the mission, an event the rules ignore, a time before the mission or more than
``MAX_AHEAD`` beyond the clock, a wind the drones cannot fly in, an implausible state) is
*rejected*: it changes nothing, not even the clock, and is counted by reason in ``rejected``. A
line the agent fails on (a bug) is rejected too: everything it had changed is put back as it was
(:meth:`Reactive.take` snapshots the mutable state first: about 30 us a line with 20 drones). The
first ``core.LOGGED`` rejections of each reason are logged, then one in that many: a flood of junk
fills a counter, not the log.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, replace

from ..core import AgentCore, count_rejection
from ..mission import MAX_ENDURANCE, Kind, Mission, MissionError, Point, Wind, wind_problems
from ..problem import DroneState
from ..protocol import (DELIBERATIVE, EVENT, OPERATOR, ORDER, PLAN, PLAN_REQUEST, PLAN_STOP, STATE, TARGET,
                        TARGET_ACK, TARGET_ADD, TARGET_WITHDRAW, WIND_CHANGE, Answer, BadMessage, Message,
                        decode_routes, decode_target, encode_beliefs, encode_drones, encode_list)
from ..timing import finish_time, flown_duration, flown_exit, landing_path, takeoff_path, task_path
from ..decision import soonest_target
from ..vocabulary import ORDER_OF_KIND, DroneStatus, Event, Order
from .beliefs import fail_beliefs, loss_beliefs
from .rules import RULES, Action

MODES = ("online", "offline", "reactive")
PLAN_WAIT = 10.0
"""Mission seconds a drone awaits the plan asked for after its failure before the rule decides."""
HOLD_MARGIN = 20.0
"""Seconds a holding drone keeps between its landing and the plan's last one."""
MAX_AHEAD = 600.0
"""Mission seconds a line's time may be beyond the clock (the latest time taken in). The environment
states every drone once a second: a line ten minutes ahead of the last one has a wrong time. (The
first line taken in sets the clock: an agent started mid-mission has none before it.)"""
STATE_SLACK = 60.0
"""Seconds a state's endurance may exceed the drone's own (clock skew, a battery reading)."""
log = logging.getLogger("patrol.reactive")


@dataclass
class DroneView:
    """What the reactive agent knows of one drone."""

    id: int
    status: DroneStatus = DroneStatus.WAITING
    target: str | None = None
    """The target of its current task; None while taking off, landing or between tasks."""
    task_end: float = 0.0
    """When its current task should end (mission s)."""
    balls: int = 0
    endurance: float = 0.0
    """Flight time left at ``seen``."""
    seen: float = 0.0
    started: float | None = None
    """When it was ordered to take off."""
    finished: float | None = None
    """When it landed or was lost."""
    awaiting: tuple[int, float] | None = None
    """Holding for the plan of this version at the latest until then (mission s): ``AWAIT_PLAN``."""

    @property
    def in_patrol(self) -> bool:
        return self.status.in_patrol


@dataclass(frozen=True)
class HeldPlan:
    """The latest plan the deliberation sent, as the agent follows it."""

    version: int
    routes: dict[int, tuple[str, ...]]
    ends: float
    """When the plan has the last drone land (mission s)."""


@dataclass(frozen=True)
class Rejected:
    """A line the agent did not take in: ``reason`` is its counter's key, ``detail`` says more."""

    reason: str
    detail: str = ""
    answer: tuple[str, ...] = ()
    """Sent all the same: the operator hears why its line was rejected (a stranger hears nothing)."""


class _Reject(Exception):
    """Raised while checking a line, before anything changed: the line is rejected."""

    def __init__(self, reason: str, detail: str = "", answer: tuple[str, ...] = ()) -> None:
        super().__init__(detail or reason)
        self.rejected = Rejected(reason, detail, answer)


class Reactive(AgentCore):
    """Pendings, drones and the latest plan; ``handle`` applies the rule of each message."""

    subscriptions = (EVENT.pattern(), STATE.pattern(), PLAN.pattern(), WIND_CHANGE.pattern(),
                     TARGET_ADD.pattern(), TARGET_WITHDRAW.pattern())

    def __init__(self, mission: Mission, mode: str = "online"):
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r} (expected one of {', '.join(MODES)})")
        self.mission, self.mode = mission, mode
        self.frame = mission.frame
        self.wind: Wind = mission.wind
        self.pending: set[str] = {t.id for t in mission.targets}
        self.done: list[str] = []
        self.drones = {d.id: DroneView(d.id, balls=d.balls, endurance=d.endurance) for d in mission.drones}
        self.version = 0
        self.asked: int | None = None
        self._stale = False
        """Online: the state changed since the last request; ``settle`` asks for a new plan."""
        self._request: str | None = None
        """The open plan request, said again to a deliberative agent that joins the bus later."""
        self._asked_at: dict[int, float] = {}
        """When each plan request was made: a plan's makespan counts from then."""
        self.plan: HeldPlan | None = None
        self.seq = 0
        self.clock: float = 0.0
        self._timed = False
        """A line with a time has been taken in: the first sets the clock, whatever its time."""
        self.rejected: Counter[str] = Counter()
        """Lines not taken in, by reason."""
        self.decisions = {"plan": 0, "rule": 0}
        self._last_exit: dict[int, tuple[Point, float | None]] = {}
        """Where and on which course each drone's last ordered task ends."""
        self.failed: tuple[str, ...] = ()
        """The target of every attempt seen to fail (replaced, never changed in place: ``_save`` keeps it)."""
        self._answers: dict[str, list[str]] = {}
        """The orders given for each event line taken in. The environment repeats an event until an
        order reaches it: a repeat of one already answered gets the same orders again."""
        self.added: dict[str, str] = {}
        """The operator's targets taken in, each as its ``PATROL_TARGET`` line (said again to a
        deliberative agent that joins late). Replaced, never changed in place, as ``withdrawn`` is:
        :meth:`_save` needs no copy of them."""
        self.withdrawn: frozenset[str] = frozenset()
        """Targets the operator withdrew: out of pendings for good."""

    # -- entry points ---------------------------------------------------------------------------

    def warm(self) -> None:
        """Do once, before the mission, what the first decisions would otherwise pay for (the UTM
        transformer, the task paths in this wind, numpy's first calls)."""
        self.frame.to_latlon(0.0, 0.0)
        first = next(iter(self.drones.values()), None)
        if first is not None:
            soonest_target(self.mission, self.wind, self._planning_state(first, 0.0), self.pending)

    def start(self, now: float) -> list[str]:
        """The first lines: in the planning modes, ask for a plan before take-off."""
        return self._ask(now) if self.mode != "reactive" else []

    def settle(self, now: float) -> list[str]:
        """Called when no line is waiting: the deliberation restarts on the state the events made.
        If asking fails, the state is put back and the request is dropped until the next change."""
        if not self._stale:
            return []
        saved = self._save()
        try:
            self._stale = False
            return self._ask(max(now, self.clock))
        except Exception:
            self._restore(saved)
            self._stale = False
            log.exception("asking for a plan failed; the next change asks again")
            return []

    def joined(self, agent: str, now: float) -> list[str]:
        """A deliberative agent that joins late (or again, after a restart) gets the open request: the
        patrol never waits for it, and it has missed what was asked before it came."""
        if agent != DELIBERATIVE:
            return []
        return [*self.added.values(), *([self._request] if self._request is not None else [])]

    def handle(self, line: str, now: float) -> list[str]:
        """Apply one bus line; returns the lines to send (for a rejected line, which is logged, only the
        operator's answer)."""
        out = self.take(line, now)
        return list(out.answer) if isinstance(out, Rejected) else out

    def take(self, line: str, now: float) -> list[str] | Rejected:
        """Take one line in whole, or not at all: the lines to send, or why it was rejected (then the
        state is exactly as before, the clock too)."""
        saved = self._save()
        try:
            return self._take(line)
        except (_Reject, BadMessage) as e:
            self._restore(saved)
            rejected = e.rejected if isinstance(e, _Reject) else Rejected("malformed", str(e))
            count_rejection(self.rejected, rejected.reason, log, "%s", rejected.detail or line[:80])
            return rejected
        except Exception as e:  # a bug must not leave half a line taken in
            self._restore(saved)
            log.exception("failed on %r: the line is rejected, the state unchanged", line[:120])
            self.rejected["failed"] += 1
            return Rejected("failed", f"{type(e).__name__}: {e}")

    def _take(self, line: str) -> list[str]:
        parts = line.split(maxsplit=2)
        name = parts[1] if len(parts) > 1 else ""
        if name == EVENT.name:
            if line in self._answers:
                return list(self._answers[line])
            event = EVENT.parse(line)
            self._check_time(event.time)
            out = self._event(event)
            self._tick_clock(event.time)
            self._answers[line] = [o for o in out if o.split()[1] == ORDER.name]
            return out
        if name == STATE.name:
            return self._state(STATE.parse(line))
        if name == PLAN.name:
            return self._plan(PLAN.parse(line))
        if name == WIND_CHANGE.name:
            return self._wind(WIND_CHANGE.parse(line))
        if name in (TARGET_ADD.name, TARGET_WITHDRAW.name):
            return self._operator(line)
        raise _Reject("not for the reactive agent", repr(line[:60]))

    def _check_time(self, t: float) -> None:
        """A line's time: not before the mission, not ``MAX_AHEAD`` beyond the clock."""
        if t < 0:
            raise _Reject("time before the mission", f"time {t:g} s is before the mission started")
        if self._timed and t > self.clock + MAX_AHEAD:
            raise _Reject("time too far ahead", f"time {t:g} s is more than {MAX_AHEAD:g} s beyond the clock "
                                                f"({self.clock:g} s)")

    def _tick_clock(self, t: float) -> None:
        self.clock, self._timed = max(self.clock, t), True

    def _save(self) -> tuple:
        """The mutable state, copied just deep enough that :meth:`_restore` undoes any change to it
        (``_answers`` is only written once a line has been taken in: it needs no copy)."""
        return (dict(vars(self)), set(self.pending), list(self.done), dict(self.decisions), dict(self._last_exit),
                dict(self._asked_at), {i: dict(vars(d)) for i, d in self.drones.items()})

    def _restore(self, saved: tuple) -> None:
        attrs, pending, done, decisions, last_exit, asked_at, drones = saved
        vars(self).update(attrs)
        self.pending, self.done, self.decisions, self._last_exit, self._asked_at = (
            pending, done, decisions, last_exit, asked_at)
        for i, d in drones.items():
            vars(self.drones[i]).update(d)

    @property
    def finished(self) -> bool:
        """Every drone has landed or is lost."""
        return all(d.status.final for d in self.drones.values())

    def mission_times(self) -> dict[int, float | None]:
        """Per drone, take-off to landing (s); None for a lost drone or one that never flew."""
        out: dict[int, float | None] = {}
        for d in self.drones.values():
            ok = d.status is DroneStatus.LANDED
            out[d.id] = d.finished - d.started if ok and d.started is not None and d.finished is not None else None
        return out

    # -- messages -------------------------------------------------------------------------------

    def _event(self, e: Message) -> list[str]:
        """The rule of the drone's status and the event (:data:`.rules.RULES`): its new status, its actions."""
        drone = self.drones.get(e.ac_id)
        if drone is None:
            raise _Reject("unknown drone", f"event {e.event} for drone {e.ac_id}, not in the mission")
        rule = RULES.get((drone.status, e.event))
        if rule is None:
            raise _Reject("event the rules ignore", f"{e.event} for drone {drone.id}, which is {drone.status}")
        if rule.of_task and (drone.target is None or e.target != drone.target):
            raise _Reject("not the drone's task", f"{e.event} of {e.target} from drone {drone.id}, which is doing "
                                                  f"{drone.target}")
        # A repeated event carries the time it first happened: decisions take the time it is now.
        now = max(e.time, self.clock)
        self._observe(e)
        self.version += 1
        drone.status = rule.status
        out: list[str] = []
        for action in rule.actions:
            out += self._perform(action, drone, now)
        return out + self._release(now)

    def _perform(self, action: Action, drone: DroneView, now: float) -> list[str]:
        """One action of a rule; the lines it sends."""
        if action is Action.TAKE_OFF:
            drone.started, drone.task_end = now, now + self._takeoff_time(drone)
            return [self._order(drone, Order.TOFF, None, now)]
        if action is Action.COMPLETE:
            target, drone.target = drone.target, None
            assert target is not None  # a COMPLETE rule is of a task: _event checked the drone has one
            self.done.append(target)
            if self.mission.target(target).kind is Kind.DROP:
                drone.balls = max(0, drone.balls - 1)
        elif action is Action.GIVE_BACK:
            if drone.target is not None and drone.target not in self.withdrawn:
                self.pending.add(drone.target)
            drone.target = None
        elif action is Action.NEXT_FROM_PLAN:
            return self._next(drone, now, use_plan=True)
        elif action is Action.NEXT_FROM_RULE:
            return self._next(drone, now, use_plan=False)
        elif action is Action.AWAIT_PLAN:
            if self.mode != "online" or self.plan is None:
                return self._next(drone, now, use_plan=False)
            # The greedy rule at once would undo what the re-plan decides for the others: the failed
            # target left to whoever is nearest, often last (with Paparazzi's navigation a second
            # attempt at an eight is a new way in, so the rule goes elsewhere first).
            drone.status, drone.awaiting = DroneStatus.HOLDING, (self.version, now + PLAN_WAIT)
        elif action is Action.COME_HOME:
            drone.finished = None
            return self._land(drone, now)
        elif action is Action.LEAVE:
            drone.finished = now
        elif action is Action.REPLAN:
            self._stale = self._stale or self.mode == "online"
        return []

    def _state(self, s: Message) -> list[str]:
        drone = self.drones.get(s.ac_id)
        if drone is None:
            raise _Reject("unknown drone", f"state of drone {s.ac_id}, not in the mission")
        self._check_time(s.time)
        d = self.mission.drone(drone.id)
        if not 0 <= s.endurance <= d.endurance + STATE_SLACK:
            raise _Reject("implausible state", f"drone {drone.id}: endurance {s.endurance:g} s, it flies "
                                               f"{d.endurance:g} s at most")
        if not 0 <= s.balls <= d.balls:
            raise _Reject("implausible state", f"drone {drone.id}: {s.balls} balls, it carries {d.balls}")
        if not 0 <= s.task_end <= s.time + d.endurance + STATE_SLACK:  # overdue tasks end in the past
            raise _Reject("implausible state", f"drone {drone.id}: task end {s.task_end:g} s at time {s.time:g} s")
        self._tick_clock(s.time)
        drone.endurance, drone.seen = s.endurance, s.time
        if s.target == drone.target and drone.target is not None and s.task_end > 0:
            drone.task_end = s.task_end
        return self._release(self.clock) if drone.status is DroneStatus.HOLDING else []

    def _plan(self, p: Message) -> list[str]:
        if self.mode == "reactive":
            raise _Reject("no plans in reactive mode")
        if self.plan is not None and p.version < self.plan.version:
            raise _Reject("older plan", f"plan {p.version}, older than the one held ({self.plan.version})")
        if p.version not in self._asked_at:
            raise _Reject("plan never asked for", f"plan {p.version}: no such request (the state is at "
                                                  f"version {self.version})")
        if not 0 <= p.makespan <= MAX_ENDURANCE:
            raise _Reject("implausible plan", f"plan {p.version}: makespan {p.makespan:g} s")
        ends = self._asked_at.get(p.version, self.clock) + p.makespan
        self.plan = HeldPlan(p.version, decode_routes(p.routes), ends)
        return self._release(self.clock)

    def _wind(self, w: Message) -> list[str]:
        self._check_time(w.time)
        wind = Wind(w.east, w.north)
        unfit = wind_problems(self.mission.drones, wind)
        if unfit:
            raise _Reject("wind the drones cannot fly in", f"wind {wind.speed:.3g} m/s: {unfit[0][1]}")
        self.wind = wind
        self.version += 1
        self._stale = self._stale or self.mode == "online"
        return []

    # -- the operator's targets ----------------------------------------------------------------

    def _operator(self, line: str) -> list[str]:
        """A target added or withdrawn by the operator: answered ``PATROL_TARGET_ACK`` either way. A
        repeat of a line taken in (the operator says it again until answered) gets the same answer."""
        if line in self._answers:
            return list(self._answers[line])
        if line.split()[0] != OPERATOR:
            raise _Reject("not from the operator", f"{line.split()[1]} from {line.split()[0]!r}")
        add = line.split()[1] == TARGET_ADD.name
        m = (TARGET_ADD if add else TARGET_WITHDRAW).parse(line)
        try:
            out = self._add(m) if add else self._withdraw(m)
        except _Reject as e:
            r = e.rejected
            raise _Reject(r.reason, r.detail, (TARGET_ACK.format(m.seq, Answer.REJECTED, m.target,
                                                                  f"{r.reason}: {r.detail}"),)) from None
        ack = TARGET_ACK.format(m.seq, Answer.ACCEPTED, m.target, "-")
        self._answers[line] = [ack]
        self.version += 1
        self._stale = self._stale or self.mode == "online"
        return [ack, *out]

    def _add(self, m: Message) -> list[str]:
        """The target becomes part of the mission view, and pending; announced as ``PATROL_TARGET``
        to the deliberative agent and the payload agent, which must know it too."""
        if any(t.id == m.target for t in self.mission.targets):
            raise _Reject("duplicate target", f"the mission has a target {m.target} already")
        try:
            target = decode_target(m, self.frame)
            mission = replace(self.mission, targets=(*self.mission.targets, target))
        except MissionError as e:
            raise _Reject("bad target", "; ".join(f"{f}: {r}" if f else r for f, r in e.problems)) from None
        able = [d for d in self.drones.values() if d.in_patrol and mission.drone(d.id).can_do(target, d.balls)]
        if not able:
            raise _Reject("no drone can do it", f"no drone in the patrol has the payload for it ({target.kind})")
        self.mission = mission
        self.pending.add(target.id)
        self.added = {**self.added, target.id: TARGET.format(*(m[f.name] for f in TARGET.fields))}
        return [self.added[target.id]]

    def _withdraw(self, m: Message) -> list[str]:
        """The target leaves pendings for good. Under way, its drone finishes it (its verdict stands;
        a failure does not give it back): the drone's next order comes when the task ends."""
        if m.target in self.withdrawn:
            raise _Reject("withdrawn already", f"target {m.target} was withdrawn already")
        if not any(t.id == m.target for t in self.mission.targets):
            raise _Reject("unknown target", f"the mission has no target {m.target}")
        if m.target in self.done:
            raise _Reject("target done", f"target {m.target} is done already")
        self.withdrawn = self.withdrawn | {m.target}
        self.pending.discard(m.target)
        return self._release(self.clock)

    # -- beliefs (docs/design.md, "Planning for failures") ----------------------------------------

    def _observe(self, e: Message) -> None:
        """A failed attempt is evidence (a success is in ``done``, a loss in the drones' status)."""
        if e.event is Event.FAIL:
            self.failed = (*self.failed, e.target)

    def beliefs(self, now: float) -> tuple[dict[str, float], dict[int, float]]:
        """(fail by pending target, loss rate by drone in the patrol) as the agent believes them now."""
        lost = sum(d.status is DroneStatus.LOST for d in self.drones.values())
        hours = sum(((d.finished if d.finished is not None else now) - d.started) / 3600.0
                    for d in self.drones.values() if d.started is not None)
        fail = fail_beliefs(self.mission, self.failed, self.done)
        loss = loss_beliefs(self.mission, lost, max(0.0, hours))
        return ({t: fail[t] for t in sorted(self.pending)},
                {d.id: loss[d.id] for d in self.drones.values() if d.in_patrol})

    # -- decisions ------------------------------------------------------------------------------

    def _next(self, drone: DroneView, now: float, use_plan: bool) -> list[str]:
        """The drone's next order: a target (the plan's if it fits, else the rule's) or LAND."""
        target = self._from_plan(drone) if use_plan else None
        if target is None:
            target = self._from_rule(drone, now)
            if target is not None:
                self.decisions["rule"] += 1
        elif target is Order.LAND:
            if self._may_hold(drone, now):
                # Online, a drone the plan has no use for yet stays up (it goes on flying its last
                # stage) while there is work it could do: the next plan may need it, after a failure.
                drone.status = DroneStatus.HOLDING
                return []
            target = None
        else:
            self.decisions["plan"] += 1
        if target is None:
            return self._land(drone, now)
        self.pending.discard(target)
        here, course = self._end_of_task(drone, now)
        t = self.mission.target(target)
        drone.task_end = now + finish_time(self.mission.drone(drone.id), self.wind, here, course,
                                           task_path(t, self.wind))
        drone.target = target
        return [self._order(drone, ORDER_OF_KIND[t.kind], target, now)]

    def _could_do(self, drone: DroneView) -> bool:
        """Whether any pending target is one its payload allows, with the balls it has left."""
        d = self.mission.drone(drone.id)
        return any(d.can_do(self.mission.target(t), drone.balls) for t in self.pending)

    def _may_hold(self, drone: DroneView, now: float) -> bool:
        """Whether the drone can hold a while: there is work it could do, and landing a little later
        would still not make it the last to land (the plan's end, less a margin)."""
        if not self._could_do(drone) or self.plan is None:
            return False
        return now + self._landing_time(drone, now) + HOLD_MARGIN < self.plan.ends

    def _release(self, now: float) -> list[str]:
        """Holding drones: a target when a fitting plan has one for them; LAND when nothing is left or
        holding longer would make them land last."""
        out: list[str] = []
        for drone in self.drones.values():
            if drone.status is not DroneStatus.HOLDING:
                continue
            if drone.awaiting is not None:
                version, until = drone.awaiting
                fresh = self.plan is not None and self.plan.version >= version
                if fresh or now >= until:
                    drone.awaiting, drone.status = None, DroneStatus.FLYING
                    out += self._next(drone, now, use_plan=fresh)
                continue
            if not self._may_hold(drone, now):
                out += self._land(drone, now)
                continue
            target = self._from_plan(drone)
            if target not in (None, Order.LAND):
                drone.status = DroneStatus.FLYING
                out += self._next(drone, now, use_plan=True)
        return out

    def _land(self, drone: DroneView, now: float) -> list[str]:
        drone.status = DroneStatus.LANDING
        drone.task_end = now + self._landing_time(drone, now)
        return [self._order(drone, Order.LAND, None, now)]

    def _from_plan(self, drone: DroneView) -> str | Order | None:
        """The plan's next target for the drone; ``LAND`` if the plan fits and has nothing more for it;
        None when there is no plan to follow (none, or it does not fit, or offline it is used up)."""
        plan = self.plan
        if plan is None or self.mode == "reactive":
            return None
        planned = {t for r in plan.routes.values() for t in r}
        if self.mode == "online" and not self._fits(plan, planned):
            return None
        for t in plan.routes.get(drone.id, ()):
            if t in self.pending:
                return t
        return Order.LAND if self.mode == "online" else None

    def _fits(self, plan: HeldPlan, planned: set[str]) -> bool:
        """A plan still fits if it covers every pending target and gives none to a drone that left."""
        if not self.pending <= planned:
            return False
        for d, route in plan.routes.items():
            drone = self.drones.get(d)
            if any(t in self.pending for t in route) and (drone is None or not drone.in_patrol):
                return False
        return True

    def _from_rule(self, drone: DroneView, now: float) -> str | None:
        candidates = set(self.pending)
        if self.mode == "offline" and self.plan is not None:
            # Offline, the rule only takes what the plan cannot give any more: failed targets and
            # targets of drones that left.
            kept = {t for d, r in self.plan.routes.items() if d in self.drones and self.drones[d].in_patrol
                    and d != drone.id for t in r}
            candidates -= kept
        state = self._planning_state(drone, now)
        return soonest_target(self.mission, self.wind, state, candidates)

    # -- the state, as the planner sees it ------------------------------------------------------

    def _end_of_task(self, drone: DroneView, now: float) -> tuple[Point, float | None]:
        """Where, and on which course, the drone's current task (or take-off) ends."""
        d = self.mission.drone(drone.id)
        if drone.target is not None:
            path = task_path(self.mission.target(drone.target), self.wind)
            return flown_exit(d, self.wind, path, self.mission.home)
        if drone.status in (DroneStatus.WAITING, DroneStatus.TAKING_OFF):
            return flown_exit(d, self.wind, takeoff_path(self.mission, d, self.wind))
        # Between tasks (an order is being chosen right at the end of the last one): where it ended.
        last = self._last_exit.get(drone.id)
        if last is not None:
            return last
        return flown_exit(d, self.wind, takeoff_path(self.mission, d, self.wind))

    def _planning_state(self, drone: DroneView, now: float) -> DroneState:
        left = max(0.0, drone.task_end - now)
        endurance = max(0.0, drone.endurance - (now - drone.seen))
        if drone.status is DroneStatus.WAITING:
            return DroneState(drone.id, self.mission.home, balls=drone.balls, endurance=endurance)
        here, course = self._end_of_task(drone, now)
        balls = drone.balls
        if drone.target is not None and self.mission.target(drone.target).kind is Kind.DROP:
            balls = max(0, balls - 1)
        return DroneState(drone.id, here, balls=balls, endurance=endurance, ready_in=left, airborne=True,
                          course=course)

    def _ask(self, now: float) -> list[str]:
        """Stop the open deliberation and ask for one on the current state."""
        out = []
        if self.asked is not None:
            out.append(PLAN_STOP.format(self.asked))
            self.asked = self._request = None
        drones = [d for d in self.drones.values() if d.in_patrol]
        if not drones or not self.pending:
            return out
        states = [self._planning_state(d, now) for d in drones]
        busy = [d.task_end if d.status is not DroneStatus.HOLDING else now
                for d in drones if d.status is not DroneStatus.WAITING]
        deadline = min(busy) if busy else now + 10.0
        self.asked = self.version
        self._asked_at[self.version] = now
        self._request = PLAN_REQUEST.format(self.version, max(deadline, now), now, self.wind.east, self.wind.north,
                                            encode_list(sorted(self.pending)), encode_drones(states),
                                            encode_beliefs(*self.beliefs(now)))
        out.append(self._request)
        return out

    def _takeoff_time(self, drone: DroneView) -> float:
        d = self.mission.drone(drone.id)
        return flown_duration(d, self.wind, takeoff_path(self.mission, d, self.wind))

    def _landing_time(self, drone: DroneView, now: float) -> float:
        d = self.mission.drone(drone.id)
        here, course = self._end_of_task(drone, now)
        return finish_time(d, self.wind, here, course, landing_path(self.mission, d, self.wind))

    def _order(self, drone: DroneView, order: Order, target: str | None, now: float) -> str:
        self.seq += 1
        lat1 = lon1 = lat2 = lon2 = param = 0.0
        if target is not None:
            t = self.mission.target(target)
            if t.kind is Kind.SCAN:
                assert t.sw is not None and t.ne is not None  # a scan has both corners (Target checks)
                lat1, lon1 = self.frame.to_latlon(t.sw.x, t.sw.y)
                lat2, lon2 = self.frame.to_latlon(t.ne.x, t.ne.y)
                param = t.grid or 0.0
            else:
                lat1, lon1 = self.frame.to_latlon(t.center.x, t.center.y)
                param = t.radius or 0.0
            self._last_exit[drone.id] = flown_exit(self.mission.drone(drone.id), self.wind, task_path(t, self.wind),
                                                   self.mission.home)
        return ORDER.format(self.seq, drone.id, order, target or "-", lat1, lon1, lat2, lon2, param, now)
