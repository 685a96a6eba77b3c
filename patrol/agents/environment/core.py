"""The environment agent on the bus: a link (Paparazzi or MAVLink) and the link-neutral tracker, put together.

Ground lines go to the link (:mod:`.paparazzi`, or :mod:`.mavlink` whose datagrams travel as lines
of their own), which answers with the requests it sends and the
aircraft states it reads; those go to the tracker (:mod:`.tracker`), with the payload's verdicts
(``PATROL_TASK_RESULT``) and the reactive agent's orders (``PATROL_ORDER``). What the tracker says
comes out as our messages (``PATROL_EVENT``, ``PATROL_STATE``, ``PATROL_WIND``) and, through the
link, as ground commands.

A plain object: lines in, lines out; the clock is the telemetry's (``unix_time``), so it runs at any
simulation speed.
"""

from __future__ import annotations

import logging

from ..core import AgentCore
from ..mission import Kind, Mission, MissionError, Point, Target, Wind
from ..protocol import EVENT, ORDER, STATE, TASK_RESULT, WIND_CHANGE, BadMessage, Message
from ..vocabulary import KIND_OF_ORDER, Order, Verdict
from .orders import PATROL_NAMES, OrderNames
from .mavlink import MavlinkLink, TaskVerdict
from .paparazzi import News, PaparazziLink, aircraft_id
from .tracker import AircraftState, EventReport, Output, PatrolState, Tracker, WindReport

log = logging.getLogger("patrol.environment")
LINKS = ("paparazzi", "mavlink")


class Environment(AgentCore):
    """Ground messages and orders in; events, states and ground commands out."""

    ticks = True

    def __init__(self, mission: Mission, names: OrderNames = PATROL_NAMES, lost_after: float = 10.0,
                 state_period: float = 1.0, request_prefix: str | None = None, outcome_grace: float = 120.0,
                 repeat_after: float = 5.0, link: str = "paparazzi") -> None:
        """``link``: ``paparazzi`` (ground messages on the Ivy bus) or ``mavlink`` (docs/mavlink.md)."""
        self.mission = mission
        if link not in LINKS:
            raise ValueError(f"unknown link {link!r} (expected {' or '.join(LINKS)})")
        self.link: PaparazziLink | MavlinkLink = (PaparazziLink(mission, names, request_prefix) if link == "paparazzi"
                                                  else MavlinkLink(mission))
        self.tracker = Tracker(mission, lost_after=lost_after, state_period=state_period,
                               outcome_grace=outcome_grace, repeat_after=repeat_after)
        self.subscriptions = self.link.subscriptions + (TASK_RESULT.pattern(), ORDER.pattern())

    @property
    def clock(self) -> float:  # type: ignore[override]  # read-only: the tracker's
        """The telemetry's mission time: the shell's clock follows it."""
        return self.tracker.clock

    def warm(self) -> None:
        self.tracker.warm()

    def start(self, now: float) -> list[str]:
        return self.link.start(now)

    def handle(self, line: str, now: float) -> list[str]:
        try:
            parts = line.split()
            ours = self._ours.get(parts[1]) if len(parts) > 1 else None
            if ours is not None:
                return ours(self, line)
            requests, news = self.link.handle(line)
            out = list(requests)
            for item in news:
                out += self._lines(self._told(item))
            return out
        except BadMessage as e:
            log.warning("ignored: %s", e)
            return []

    def tick(self, now: float) -> list[str]:
        out = self.link.tick(now)
        if isinstance(self.link, MavlinkLink):  # silence is news there: a heartbeat lost
            for item in self.link.losses():
                out += self._lines(self._told(item))
        return out + self._lines(self.tracker.tick(now))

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
        ac_id = aircraft_id(m.ac_id, self.link.known)
        if ac_id is None:
            return []
        try:
            verdict = Verdict(m.result)
        except ValueError:
            raise BadMessage(f"task result {m.result!r}, expected SUCCESS or FAIL") from None
        return self._lines(self.tracker.verdict(ac_id, m.target, verdict))

    def _order(self, line: str) -> list[str]:
        o = ORDER.parse(line)
        if not self.link.carries_out(o.ac_id):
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
                    lines += self.link.commands(o)
                except ValueError as e:
                    raise BadMessage(f"order {o.order} for aircraft {o.ac_id}: {e}") from None
        return lines
