"""The deliberative agent: answers each plan request with improving plans, tagged with its version.

The core (:class:`Deliberative`) turns a request into a planning problem and a plan into a line;
solving in-process is one synchronous call. On the bus, :class:`AnytimeWorker` runs the solver in a
thread: every better plan is sent as it is found, and the work stops at the request's deadline, on
``PATROL_PLAN_STOP`` or when a newer request arrives.

Targets the operator adds in flight reach it as the reactive agent's ``PATROL_TARGET`` lines, which
it takes into its mission before the requests that list them (the reactive agent says them again
to a deliberative agent that joins late).

A request it cannot plan (values out of bounds, a wind the drones cannot fly in, a solver that
fails) is rejected with a logged reason, never a dead thread; the reactive agent, which never waits
for a plan, goes on by its rules.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..core import AgentCore
from ..mission import Mission, MissionError, Point, Wind
from ..plan import Plan
from ..problem import DroneState, Problem
from ..protocol import (PLAN, PLAN_REQUEST, PLAN_STOP, TARGET, BadMessage, decode_beliefs, decode_drones, decode_list,
                        decode_target,
                        encode_routes)
from ..timing import TimeTable, time_table
from .result import Result
from .robust import BUDGET, PLANNINGS, SCENARIOS, Budget, Futures, Recourse, beliefs_for, improve, scenario_plans
from .solve import solve

log = logging.getLogger("patrol.deliberative")


def unreachable(table: TimeTable) -> dict[str, str]:
    """The pending targets no drone can do, each with why: no payload for it, or too far to get
    there and back within the endurance of those whose payload allows it."""
    in_time = table.start + table.land <= table.endurance[:, None] + 1e-9
    out = {}
    for j, target in enumerate(table.target_ids):
        if not table.allowed[:, j].any():
            out[target] = "no drone's payload allows it"
        elif not (table.allowed[:, j] & in_time[:, j]).any():
            out[target] = "too far: no drone that can do it gets there and back within its endurance"
    return out


def no_plan_reason(table: TimeTable, result: Result) -> str:
    """Why ``result`` has no plan, naming the targets no drone can reach when there are some."""
    out = result.message or "none found in time"
    if table.n_drones:
        out += "".join(f"; {target}: {why}" for target, why in unreachable(table).items())
    return out


ROBUST_SHARE = 0.3
"""Share of a request's budget left to the failure-aware search, after the optimistic one."""


class Deliberative(AgentCore):
    """Plan requests in, plans out; ``planning="robust"`` judges plans on sampled futures of the
    request's beliefs (:mod:`.robust`), at their mean or at ``quantile``, within ``budget``."""

    subscriptions = (PLAN_REQUEST.pattern(), PLAN_STOP.pattern(), TARGET.pattern())

    def __init__(self, mission: Mission, method: str = "auto", max_time: float = 10.0,
                 planning: str = "optimistic", quantile: float | None = None, budget: Budget = BUDGET) -> None:
        if planning not in PLANNINGS:
            raise ValueError(f"unknown planning {planning!r} (expected one of {', '.join(PLANNINGS)})")
        if quantile is not None and not 0 < quantile <= 1:
            raise ValueError(f"the quantile must be in (0, 1], got {quantile!r}")
        self.mission, self.method, self.max_time = mission, method, max_time
        self.planning, self.quantile, self.budget = planning, quantile, budget
        self.beliefs: dict[int, tuple[dict[str, float], dict[int, float]]] = {}
        """The beliefs of the latest request, by version (only the latest is kept)."""

    def robust(self, version: int, problem: Problem, table: TimeTable, plan: Plan, time_limit: float,
               stop: threading.Event | None = None) -> Plan | None:
        """The failure-aware plan from ``plan``, or None if it is not better on the futures (or the
        planning is optimistic, or nothing may go wrong)."""
        if self.planning != "robust" or version not in self.beliefs or table.n_targets < 1:
            return None
        fail, loss = beliefs_for(table, *self.beliefs[version])
        # The same draws for every request (not seeded by its version): requests in nearly the same
        # situation then get the same answer, where fresh draws made the plan flip between the
        # failure-aware and the optimistic one from one request to the next.
        futures = Futures.sample(fail, loss, self.budget.futures, seed=0)
        if futures.certain:
            return None
        check = Futures.sample(fail, loss, self.budget.futures, seed=1)
        rc = Recourse.of(problem, table)
        known = Futures.sample(fail, loss, SCENARIOS, seed=2)
        routes, value, start = improve(rc, plan.indices(table), futures, check, self.quantile,
                                       time_limit=time_limit, evaluations=self.budget.evaluations,
                                       should_stop=stop.is_set if stop is not None else lambda: False,
                                       candidates=scenario_plans(rc, known))
        return Plan.from_indices(table, routes) if value < start else None

    def learn(self, line: str) -> None:
        """A target added to the mission (``PATROL_TARGET``): planned from the next request on. One it
        knows already (said again) changes nothing; a bad one is a logged rejection."""
        try:
            target = decode_target(TARGET.parse(line), self.mission.frame)
            if any(t.id == target.id for t in self.mission.targets):
                return
            self.mission = replace(self.mission, targets=(*self.mission.targets, target))
        except (BadMessage, MissionError) as e:
            log.warning("rejected target: %s", e)
            return
        log.info("target %s added to the mission", target.id)

    def problem(self, line: str) -> tuple[int, float, float, Problem]:
        """(version, deadline, time, problem) of a request line; BadMessage if it does not fit."""
        req = PLAN_REQUEST.parse(line)
        self.beliefs = {req.version: decode_beliefs(req.beliefs)}
        drones = []
        try:
            for d in decode_drones(req.drones):
                drones.append(DroneState(d["id"], Point(d["x"], d["y"]), balls=d["balls"],
                                         endurance=max(0.0, d["endurance"]), ready_in=max(0.0, d["ready_in"]),
                                         airborne=d["airborne"], course=d["course"]))
            problem = Problem(self.mission, tuple(drones), tuple(decode_list(req.pending)),
                              Wind(req.wind_east, req.wind_north))
        except MissionError as e:
            raise BadMessage(f"plan request {req.version}: {e}") from None
        return req.version, req.deadline, req.time, problem

    @staticmethod
    def plan_line(version: int, plan: Plan, bound: float, optimal: bool) -> str:
        return PLAN.format(version, plan.makespan, min(bound, plan.makespan), int(optimal), encode_routes(plan.routes))

    def handle(self, line: str, now: float) -> list[str]:
        """In-process: solve at once (within ``max_time``) and answer with the best plan."""
        name = line.split()[1:2]
        if name == [TARGET.name]:
            self.learn(line)
            return []
        if name != [PLAN_REQUEST.name]:
            return []  # a stop: nothing runs in the background here
        try:
            version, _, _, problem = self.problem(line)
        except BadMessage as e:
            log.warning("rejected: %s", e)
            return []
        try:
            table = time_table(problem)
            result = solve(table, self.method, time_limit=self.max_time)
            if result.plan is None:
                log.warning("request %s: no plan (%s)", version, no_plan_reason(table, result))
                return []
            robust = self.robust(version, problem, table, result.plan, self.max_time)
            if robust is not None:
                return [self.plan_line(version, robust, result.lower_bound, False)]
            return [self.plan_line(version, result.plan, result.lower_bound, result.optimal)]
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as e:
            log.warning("request %s rejected: it cannot be planned (%s: %s)", version, type(e).__name__, e)
            return []


class AnytimeWorker:
    """Runs one deliberation at a time in a thread, sending each better plan through ``send``."""

    def __init__(self, core: Deliberative, send: Callable[[str], object], speed: float = 1.0):
        self.core, self.send, self.speed = core, send, speed
        self._stop: threading.Event | None = None
        self._thread: threading.Thread | None = None
        self.version: int | None = None

    def handle(self, line: str) -> None:
        name = line.split()[1:2]
        if name == [TARGET.name]:
            self.core.learn(line)
            return
        if name == [PLAN_STOP.name]:
            try:
                version = PLAN_STOP.parse(line).version
            except BadMessage as e:
                log.warning("ignored: %s", e)
                return
            if version == self.version:
                self.interrupt()
            return
        try:
            version, deadline, now, problem = self.core.problem(line)
        except BadMessage as e:
            log.warning("ignored: %s", e)
            return
        self.interrupt()
        budget = min(self.core.max_time, max(0.05, (deadline - now) / self.speed))
        robust_time = ROBUST_SHARE * budget if self.core.planning == "robust" else 0.0
        stop = threading.Event()
        self._stop, self.version = stop, version

        def improved(plan: Plan, bound: float) -> None:
            if not stop.is_set():
                self.send(self.core.plan_line(version, plan, bound, False))

        def work() -> None:
            try:
                table = time_table(problem)
                result = solve(table, self.core.method, time_limit=budget - robust_time, stop=stop,
                               on_improvement=improved)
                if stop.is_set():
                    return
                if result.plan is None:
                    log.warning("request %s: no plan (%s)", version, no_plan_reason(table, result))
                    return
                robust = self.core.robust(version, problem, table, result.plan, robust_time, stop)
                if robust is not None and not stop.is_set():
                    self.send(self.core.plan_line(version, robust, result.lower_bound, False))
                elif result.optimal:
                    self.send(self.core.plan_line(version, result.plan, result.lower_bound, True))
            except Exception:  # the thread ends with a logged rejection, the agent serves the next request
                log.exception("request %s rejected: planning it failed", version)

        self._thread = threading.Thread(target=work, name=f"deliberation-{version}", daemon=True)
        self._thread.start()

    def interrupt(self, wait: bool = False) -> None:
        """Stop the deliberation under way. Not waiting: it sends nothing more, and ends on its own
        at the next point where it looks at its stop signal (a new request must not wait for it)."""
        if self._stop is not None:
            self._stop.set()
        if wait and self._thread is not None:
            self._thread.join(timeout=5.0)
        self._stop = self._thread = None
