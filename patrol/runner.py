"""The in-process run: simulator and the three agents' cores wired together on a discrete-event clock.

No bus and no threads, but the same lines: every line goes to the parts whose subscriptions match
it, with Ivy's own rule (an anchored ``re.match``, never back to its sender), so the agents' code is
exactly what runs on the real bus. Deterministic, and hundreds of times faster than real time.
"""

from __future__ import annotations

import re
import time
from collections import deque
from collections.abc import Iterable, Sequence
from pathlib import Path

from .agents.core import AgentCore
from .agents.deliberative.agent import Deliberative
from .agents.deliberative.robust import BUDGET, Budget
from .agents.environment.core import Environment
from .agents.flightplan import write_flight_plan
from .agents.mission import Mission
from .agents.missionfile import dumps_mission
from .agents.protocol import EVENT
from .agents.reactive.journal import Journal, JournaledReactive
from .outcome import Outcome
from .sim.aircraft import mission_for
from .sim.scenario import Scenario
from .sim.shell import SUBSCRIPTIONS as SIM_SUBSCRIPTIONS
from .sim.simulator import Simulator

STEP = 0.5
"""Seconds of mission time between two turns of the clock (the telemetry period)."""


class Part:
    """A core on the in-process bus, with its compiled subscriptions (patrol.recordings replays into these too)."""

    def __init__(self, name: str, core: AgentCore) -> None:
        self.name, self.core = name, core
        self.pattern = re.compile("|".join(f"(?:{p})" for p in core.subscriptions)) if core.subscriptions else None
        """All its subscriptions as one alternation: one match per line instead of one per subscription."""

    def wants(self, line: str) -> bool:
        return self.pattern is not None and self.pattern.match(line) is not None


class InProcessBus:
    """Delivers lines among parts the way Ivy would, in order, until nothing is left to deliver."""

    def __init__(self, parts: list[Part], seen: list[tuple[float, str]] | None = None) -> None:
        self.parts = parts
        self.seen: list[tuple[float, str]] = [] if seen is None else seen
        """Every line delivered, with its mission time (a caller's list, to keep a recording of the run)."""

    def publish(self, lines: Iterable[str], now: float, source: Part | None) -> None:
        """Deliver ``lines`` and all they lead to; each time nothing is left to deliver, the parts are
        told to settle, as their shells do when their inbox is empty."""
        queue = deque((line, source) for line in lines)
        while queue:
            while queue:
                line, sender = queue.popleft()
                self.seen.append((now, line))
                for part in self.parts:
                    if part is not sender and part.wants(line):
                        queue.extend((out, part) for out in part.core.handle(line, now))
            for part in self.parts:
                queue.extend((out, part) for out in part.core.settle(now))


class _SimPart(AgentCore):
    """The simulator seen as a part of the bus: commands in, immediate answers out (its telemetry
    comes from ``Simulator.advance``, at the times it carries)."""

    subscriptions = SIM_SUBSCRIPTIONS

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def handle(self, line: str, now: float) -> list[str]:
        return self.sim.handle(line)


def run_mission(mission: Mission, scenario: Scenario | None = None, mode: str = "online",
                run_dir: Path | None = None, max_time: float = 7200.0, planning_time: float = 10.0,
                seen: list[tuple[float, str]] | None = None, operator: Sequence[tuple[float, str]] = (),
                planning: str = "optimistic", nav: str = "paparazzi", budget: Budget = BUDGET) -> Outcome:
    """Fly the whole mission in-process; the journal goes to ``run_dir`` (or memory), and every line
    of the run, with its mission time, to ``seen`` if given (``patrol record --run``). ``operator``:
    (mission time, line) of the operator's lines (``PATROL_TARGET_ADD`` ...), each sent at its time.
    ``planning``: ``optimistic`` (the paper's) or ``robust`` (failure-aware, docs/design.md, within
    ``budget``). ``nav``: how the simulator navigates (``paparazzi``, or ``model``: the timing model's
    own paths)."""
    started = time.perf_counter()
    mission = mission_for(mission, nav)
    scenario = scenario or Scenario()
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "mission.toml").write_text(dumps_mission(mission))
        plan_path = write_flight_plan(mission, run_dir / "flight_plan.xml")
        journal = Journal(run_dir / "journal.sqlite")
    else:
        import tempfile

        tmp = tempfile.TemporaryDirectory(prefix="patrol-")  # the environment reads the plan mid-run
        plan_path = write_flight_plan(mission, Path(tmp.name) / "flight_plan.xml")
        journal = Journal(":memory:")
    sim = Simulator(mission, scenario, plan_path, nav=nav)
    env = Environment(mission, request_prefix="env", flight_plans=(plan_path.parent,))
    reactive = JournaledReactive(mission, mode, journal)
    planner = Deliberative(mission, method="auto", max_time=planning_time, planning=planning,
                           budget=budget)
    sim_part = Part("sim", _SimPart(sim))
    operator_part = Part("operator", AgentCore())
    parts = [sim_part, Part("environment", env), Part("reactive", reactive), Part("deliberative", planner),
             operator_part]
    to_say = sorted(operator, key=lambda said: said[0])
    bus = InProcessBus(parts, seen)
    for part in parts:
        bus.publish(part.core.start(0.0), 0.0, part)
    ticking = [part for part in parts if part.core.ticks]
    now = 0.0
    while now < max_time and not reactive.finished:
        now += STEP
        for t, line in sim.advance(now):
            bus.publish([line], t, sim_part)
        for part in ticking:
            bus.publish(part.core.tick(now), now, part)
        while to_say and to_say[0][0] <= now:
            bus.publish([to_say.pop(0)[1]], now, operator_part)
    events = []
    for _, line in bus.seen:
        if line.split()[1:2] == [EVENT.name]:
            e = EVENT.parse(line)
            events.append((e.time, e.ac_id, e.event, e.target))
    journal.close()
    if run_dir is None:
        tmp.cleanup()
    return Outcome.of(reactive, scenario.name, events=events, wall=time.perf_counter() - started,
                      run_dir=run_dir)
