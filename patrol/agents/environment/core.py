"""The environment agent on the bus: the links (Paparazzi, MAVLink or both) and the link-neutral tracker, put together.

Each drone is on one link (the mission's ``link``, else the run's): a patrol may mix the two, and
then both adapters sit side by side, each knowing only its own drones. Ground lines go to the
Paparazzi link (:mod:`.paparazzi`), datagrams (lines of their own, ``MAVLINK ...``) to the MAVLink
link (:mod:`.mavlink`); each answers with the requests it sends and the aircraft states it reads.
Those go to the tracker (:mod:`.tracker`), with the payload's verdicts (``PATROL_TASK_RESULT``) and
the reactive agent's orders (``PATROL_ORDER``). What the tracker says comes out as our messages
(``PATROL_EVENT``, ``PATROL_STATE``, ``PATROL_WIND``) and, through the drone's link, as ground
commands or missions.

A plain object: lines in, lines out; the clock is the telemetry's (``unix_time``), so it runs at any
simulation speed.

A restarted environment agent rebuilds the patrol from the reactive agent's journal (read-only,
:func:`read_journal`): each drone's latest order and what answered it, its balls and the expected
end of its task, the event numbers used, and the mission time. The telemetry then shows where each
aircraft is, and events resume (docs/agents.md, "Restart").
"""

from __future__ import annotations

import logging
import sqlite3
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..core import AgentCore, count_rejection
from ..mission import LINKS, Kind, Mission, MissionError, Point, Target, Wind
from ..protocol import EVENT, GROUND_STATION, ORDER, STATE, TASK_RESULT, WIND_CHANGE, BadMessage, Message
from ..vocabulary import KIND_OF_ORDER, Event, Order, Phase, Verdict
from .orders import PATROL_NAMES, OrderNames
from .mavlink import LINE, MavlinkLink, TaskVerdict
from .paparazzi import News, PaparazziLink, aircraft_id
from .tracker import AircraftState, Command, EventReport, Output, PatrolState, Tracker, WindReport

log = logging.getLogger("patrol.environment")
Link = PaparazziLink | MavlinkLink


ANSWERS = {Order.TOFF: {Event.FLYING}, Order.EIGHT: {Event.SUCCESS, Event.FAIL},
           Order.DROP: {Event.SUCCESS, Event.FAIL}, Order.SCAN: {Event.SUCCESS, Event.FAIL}, Order.LAND: {Event.LANDED}}
"""The events that end each order (LOST_AC ends any)."""
AFTER_EVENT = {Event.READY: Phase.READY, Event.FLYING: Phase.FLYING, Event.SUCCESS: Phase.FLYING,
               Event.FAIL: Phase.FLYING, Event.LANDED: Phase.LANDED, Event.LOST_AC: Phase.LOST,
               Event.FOUND_AC: Phase.FLYING}
PHASE_OF_ORDER = {Order.TOFF: Phase.TAKING_OFF, Order.LAND: Phase.LANDING}
"""The phase an order puts a drone in (a task's: TASK)."""


@dataclass
class Journaled:
    """One drone as the reactive agent's journal tells it: its latest order, events and state."""

    order: str | None = None
    """Its latest PATROL_ORDER line."""
    event: Event | None = None
    """The latest event about it after that order (None: the order is under way)."""
    carried_out: bool = False
    """A PATROL_STATE after the order names it: the old environment carried it out."""
    task_end: float = 0.0
    balls: int | None = None


@dataclass
class JournalView:
    """What a restarted environment recovers from the journal."""

    drones: dict[int, Journaled] = field(default_factory=dict)
    seq: int = 0
    """The highest event number used."""
    time: float = 0.0
    """Mission time of the journal's latest line."""
    wall: float = 0.0
    """Unix time when it was written."""


def read_journal(path: str | Path) -> JournalView:
    """The reactive agent's journal (SQLite, opened read-only), as the environment needs it; ValueError
    if it cannot be read (the tables are :mod:`patrol.agents.reactive.journal`'s)."""
    try:
        db = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True)
        try:
            rows = db.execute("SELECT wall, time, direction, name, line FROM journal ORDER BY id").fetchall()
        finally:
            db.close()
    except sqlite3.Error as e:
        raise ValueError(f"cannot read the journal {path}: {e}") from None
    view = JournalView()
    for wall, when, direction, name, line in rows:
        view.time, view.wall = max(view.time, when), wall
        try:
            if direction == "out" and name == ORDER.name:
                o = ORDER.parse(line)
                view.drones[o.ac_id] = Journaled(order=line, balls=view.drones.get(o.ac_id, Journaled()).balls)
            elif direction == "in" and name == EVENT.name:
                ev = EVENT.parse(line)
                view.seq = max(view.seq, ev.seq)
                d = view.drones.setdefault(ev.ac_id, Journaled())
                if d.order is None or ev.event in ANSWERS[Order(ORDER.parse(d.order).order)] | {Event.LOST_AC}:
                    d.event = ev.event
            elif direction == "in" and name == STATE.name:
                st = STATE.parse(line)
                d = view.drones.setdefault(st.ac_id, Journaled())
                d.balls = st.balls
                if d.order is not None and d.event is None:
                    o = ORDER.parse(d.order)
                    if st.task == o.order and st.target == o.target:
                        d.carried_out, d.task_end = True, st.task_end
        except BadMessage as e:
            log.warning("journal %s: ignored: %s", path, e)
    return view


class Environment(AgentCore):
    """Ground messages and orders in; events, states and ground commands out."""

    ticks = True

    def __init__(self, mission: Mission, names: OrderNames = PATROL_NAMES, lost_after: float = 10.0,
                 state_period: float = 1.0, request_prefix: str | None = None, outcome_grace: float = 120.0,
                 repeat_after: float = 5.0, flight_plans: Sequence[Path] | None = None,
                 journal: JournalView | None = None, clock: float | None = None, link: str = "paparazzi",
                 mavlink_key: bytes | None = None) -> None:
        """``journal``: resume the patrol it tells (a restarted agent), at mission time ``clock``
        (default: the journal's latest). ``link``: the link of the drones the mission does not
        place, ``paparazzi`` (ground messages on the Ivy bus) or ``mavlink`` (docs/mavlink.md), signed
        with ``mavlink_key`` (None: unsigned)."""
        self.mission = mission
        placed = mission.links(link)
        self.tracker = Tracker(mission, lost_after=lost_after, state_period=state_period,
                               outcome_grace=outcome_grace, repeat_after=repeat_after)
        self.links: dict[str, Link] = {}
        """The adapters of the links the patrol uses, by name (:data:`~..mission.LINKS`)."""
        for name in LINKS:
            drones = {ac for ac, on in placed.items() if on == name}
            if drones:
                self.links[name] = (
                    PaparazziLink(mission, names, request_prefix, flight_plans, judge=self.tracker.implausible,
                                  drones=drones)
                    if name == "paparazzi" else MavlinkLink(mission, key=mavlink_key, drones=drones))
        self._on = {ac: self.links[name] for ac, name in placed.items()}
        """Each drone's adapter."""
        self.subscriptions = tuple(p for a in self.links.values() for p in a.subscriptions) + (
            TASK_RESULT.pattern(), ORDER.pattern())
        self.malformed: Counter[str] = Counter()
        """Lines that fit no message of theirs (``"malformed"``): logged and counted, nothing changed."""
        self.unfinished: dict[int, str] = {}
        """Orders the journal holds that the old agent had not carried out: carried out once the
        aircraft's flight plan and a fix are in."""
        if journal is not None:
            self._resume(journal, journal.time if clock is None else clock)

    @property
    def rejected(self) -> Counter[str]:  # type: ignore[override]  # read-only: the links' and the tracker's
        """Rejected lines, per reason (the links', the tracker's, and malformed ones)."""
        return sum((a.rejected for a in self.links.values()), Counter()) + self.tracker.rejected + self.malformed

    @property
    def alarms(self) -> Counter[str]:
        """Strangers' doings seen (blocks, stages, waypoints), and lost aircraft heard again."""
        return sum((a.alarms for a in self.links.values()), Counter()) + self.tracker.alarms

    @property
    def clock(self) -> float:  # type: ignore[override]  # read-only: the tracker's
        """The telemetry's mission time: the shell's clock follows it."""
        return self.tracker.clock

    def warm(self) -> None:
        self.tracker.warm()

    def start(self, now: float) -> list[str]:
        return [line for a in self.links.values() for line in a.start(now)]

    def handle(self, line: str, now: float) -> list[str]:
        self.tracker.now = max(self.tracker.now, now)
        self._share_t0(now)
        try:
            parts = line.split()
            ours = self._ours.get(parts[1]) if len(parts) > 1 else None
            if ours is not None:
                return ours(self, line)
            requests, news = self._link_of_line(parts).handle(line)
            out = list(requests)
            for item in news:
                out += self._lines(self._told(item))
            return out + self._carry_out_unfinished(now)
        except BadMessage as e:
            count_rejection(self.malformed, "malformed", log, "%s", e)
            return []

    def _share_t0(self, now: float) -> None:
        """One mission clock for every link: the telemetry's Unix time less that of the first fix heard
        on any link (both carry Unix time: a mixed patrol's simulators start in step). Until then, the
        first fix is at the patrol's clock (a restarted agent's: the journal's)."""
        unclocked = [a for a in self.links.values() if a.t0 is None]
        if not unclocked:  # every line once the clock is set (it never changes then): nothing to do
            return
        t0 = next((a.t0 for a in self.links.values() if a.t0 is not None), None)
        for a in unclocked:
            if t0 is not None:
                a.t0 = t0
            else:
                a.first_fix_at = max(now, self.tracker.clock)

    def _link_of_line(self, parts: list[str]) -> Link:
        """Datagrams to the MAVLink link, the rest to the Paparazzi link (with one link, all to it:
        it refuses what is not its own)."""
        name = "mavlink" if parts[:1] == [LINE] else "paparazzi"
        return self.links.get(name) or next(iter(self.links.values()))

    def tick(self, now: float) -> list[str]:
        out: list[str] = []
        for a in self.links.values():
            out += a.tick(now)
            if isinstance(a, MavlinkLink):  # silence is news there: a heartbeat lost
                for item in a.losses():
                    out += self._lines(self._told(item))
        return out + self._lines(self.tracker.tick(now))

    def joined(self, agent: str, now: float) -> list[str]:
        """The ground station (re)joined the bus: a server or simulator restarted mid-mission has lost
        the waypoints and blocks we set, so the command of every order under way on the Paparazzi link
        is sent again."""
        if agent != GROUND_STATION or "paparazzi" not in self.links:
            return []
        paparazzi = self.links["paparazzi"]
        again = [ac.command for ac in self.tracker.aircraft.values()
                 if ac.command is not None and ac.order is not None and self._on[ac.id] is paparazzi
                 and paparazzi.carries_out(ac.id)]
        if again:
            log.warning("%s joined the bus: the commands of %d order(s) under way sent again", agent, len(again))
        return self._lines(list(again))

    def carries_out(self, ac_id: int) -> bool:
        """Whether orders can be carried out for the aircraft, by its link."""
        a = self._on.get(ac_id)
        return a is not None and a.carries_out(ac_id)

    # -- a restarted agent ------------------------------------------------------------------------

    def _resume(self, journal: JournalView, clock: float) -> None:
        """The patrol as the journal tells it: phases, orders under way, balls, event numbers, time."""
        t = self.tracker
        t.seq, t.clock, t.now = journal.seq, clock, clock
        for ac_id, d in journal.drones.items():
            ac = t.aircraft.get(ac_id)
            if ac is None:
                continue
            if d.balls is not None:
                ac.balls = d.balls
            if d.order is None:
                ac.phase = AFTER_EVENT.get(d.event, Phase.UNKNOWN) if d.event is not None else Phase.UNKNOWN
                continue
            o = ORDER.parse(d.order)
            order = Order(o.order)
            if d.event is not None:
                ac.phase, ac.last_order = AFTER_EVENT[d.event], o.seq
            elif d.carried_out:
                target = self._target_of(o, order)
                ac.phase = PHASE_OF_ORDER.get(order, Phase.TASK)
                ac.order, ac.target = order, target.id if target else None
                ac.task_end, ac.last_order = d.task_end, o.seq
                ac.command = Command(ac_id, order, t.wind, target=target)
            else:
                ac.phase, ac.last_order = Phase.FLYING if order is not Order.TOFF else Phase.READY, o.seq - 1
                self.unfinished[ac_id] = d.order
            log.info("aircraft %s resumed: %s%s", ac_id, ac.phase, f", {order} {o.target}" if ac.order else "")

    def _carry_out_unfinished(self, now: float) -> list[str]:
        out: list[str] = []
        for ac_id, line in list(self.unfinished.items()):
            if self.carries_out(ac_id) and self.tracker.aircraft[ac_id].seen is not None:
                del self.unfinished[ac_id]
                log.info("aircraft %s: carrying out the order the old agent had not: %s", ac_id, line)
                out += self._order(line)
        return out

    # -- from the link ----------------------------------------------------------------------------

    def _told(self, news: News | TaskVerdict) -> list[Output]:
        if isinstance(news, TaskVerdict):  # the MAVLink link's: the payload's verdict relayed by the vehicle
            return self.tracker.verdict(news.ac_id, news.target, news.verdict)
        if isinstance(news, AircraftState):
            return self.tracker.observe(news)
        if isinstance(news, Wind):
            return self.tracker.wind_seen(news)
        return self.tracker.dropped(news)

    # -- our messages -----------------------------------------------------------------------------

    def _task_result(self, line: str) -> list[str]:
        m = TASK_RESULT.parse(line)
        ac_id = aircraft_id(m.ac_id, set(self._on))
        if ac_id is None:
            return []
        try:
            verdict = Verdict(m.result)
        except ValueError:
            raise BadMessage(f"task result {m.result!r}, expected SUCCESS or FAIL") from None
        return self._lines(self.tracker.verdict(ac_id, m.target, verdict))

    def _order(self, line: str) -> list[str]:
        o = ORDER.parse(line)
        if not self.carries_out(o.ac_id):
            raise BadMessage(f"order {o.order} for aircraft {o.ac_id}, unknown or without a flight plan")
        try:
            order = Order(o.order)
        except ValueError:
            raise BadMessage(f"unknown order {o.order!r}") from None
        return self._lines(self.tracker.order(o.seq, o.ac_id, order, self._target_of(o, order)))

    def _target_of(self, o: Message, order: Order) -> Target | None:
        """The order's target, from its coordinates (orders carry waypoints, as in the paper)."""
        kind = KIND_OF_ORDER.get(order)
        if kind is None:
            return None  # take-off, landing
        frame = self.mission.frame
        tid = o.target if o.target != "-" else f"wp{self.tracker.seq}"
        a = Point(*frame.to_xy(o.lat1, o.lon1))
        try:
            known = self.mission.target(o.target)
        except KeyError:
            known = None
        duration = known.duration if known else None
        try:
            if kind is Kind.SCAN:
                b = Point(*frame.to_xy(o.lat2, o.lon2))
                return Target(tid, kind, sw=a, ne=b, grid=o.param or None, duration=duration)
            return Target(tid, kind, position=a, radius=(o.param or None) if kind is Kind.IDENTIFY else None,
                          duration=duration)
        except MissionError as e:
            raise BadMessage(f"order {o.order} for aircraft {o.ac_id}: {e}") from None

    _ours = {TASK_RESULT.name: _task_result, ORDER.name: _order}

    # -- to the bus -------------------------------------------------------------------------------

    def _lines(self, outputs: list[Output]) -> list[str]:
        lines: list[str] = []
        for o in outputs:
            if isinstance(o, EventReport):
                lines.append(EVENT.format(o.seq, o.ac_id, o.event, o.target or "-", o.time))
            elif isinstance(o, PatrolState):
                lines.append(STATE.format(o.ac_id, o.phase, o.lat, o.lon, o.alt, o.course, o.speed, o.order or "-",
                                          o.target or "-", o.task_end, o.balls, o.endurance, o.time))
            elif isinstance(o, WindReport):
                lines.append(WIND_CHANGE.format(o.wind.east, o.wind.north, o.time))
            else:
                try:
                    lines += self._on[o.ac_id].commands(o)
                except ValueError as e:
                    raise BadMessage(f"order {o.order} for aircraft {o.ac_id}: {e}") from None
        return lines
