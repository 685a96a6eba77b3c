"""``patrol run``: the simulator and the three agents as separate processes on an Ivy bus.

The launcher writes the run folder (the mission, the flight plan the simulator serves, the agents'
logs, the reactive agent's journal), starts the processes, watches the bus to show the patrol's
progress, and stops every process it started when the patrol is down -- also on Ctrl-C.
"""

from __future__ import annotations

import heapq
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO
from collections.abc import Callable, Iterator

from .agents.auth import load_key, new_key
from .agents.bus import IvyBus
from .agents.flightplan import write_flight_plan
from .agents.mission import Mission
from .agents.missionfile import dumps_mission
from .agents.protocol import DELIBERATIVE, ENVIRONMENT, EVENT, ORDER, REACTIVE
from .agents.reactive.journal import Journal, JournaledReactive
from .agents.vocabulary import Event
from .outcome import Outcome
from .sim.shell import AGENT_NAME as SERVER

AGENTS = ("deliberative", "reactive", "environment", "sim")
"""Started in this order: the listeners first, the simulator (which starts the clock) last."""
PLANNER_NICENESS = 10
IVY_NAMES = {"deliberative": DELIBERATIVE, "reactive": REACTIVE, "environment": ENVIRONMENT, "sim": SERVER}


def _background() -> None:
    """Run the planner only on cycles no other agent wants (Linux's SCHED_IDLE), else niced."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(PLANNER_NICENESS)


class LaunchError(RuntimeError):
    """A process of the patrol did not start or stopped on its own."""


class Patrol:
    """The four processes of one run, and a place on the bus to watch events and orders."""

    def __init__(self, mission: Mission, scenario: str, mode: str, speed: float, bus: str, run_dir: Path):
        self.mission, self.scenario, self.mode, self.speed = mission, scenario, mode, speed
        self.bus, self.run_dir = bus, run_dir
        if (run_dir / "journal.sqlite").exists():
            raise LaunchError(f"{run_dir} already holds a run (its journal would be resumed): choose another folder")
        run_dir.mkdir(parents=True, exist_ok=True)
        mission_file = run_dir / "mission.toml"
        mission_file.write_text(dumps_mission(mission))
        plan_file = write_flight_plan(mission, run_dir / "flight_plan.xml")
        self.journal = run_dir / "journal.sqlite"
        key_file = new_key(run_dir / "patrol.key", force=True)  # a key per run: every process gets it
        common = ("--mission", str(mission_file), "-b", bus, "--key", str(key_file))
        self.commands = {
            "deliberative": _command("deliberative", *common, "--speed", str(speed)),
            "reactive": _command("reactive", *common, "--mode", mode, "--journal", str(self.journal),
                                 "--speed", str(speed)),
            "environment": _command("environment", *common, "--speed", str(speed)),
            "sim": _command("sim", *common, "--scenario", scenario, "--speed", str(speed), "--flight-plan",
                            str(plan_file), "--status", "0"),
        }
        self.procs: dict[str, subprocess.Popen] = {}
        self.watching = False
        self.monitor = IvyBus("patrol_run", bus, key=load_key(key_file))
        self.monitor.subscribe(EVENT.pattern())
        self.monitor.subscribe(ORDER.pattern())

    def start(self, agents: tuple[str, ...] | list[str] = AGENTS, timeout: float = 60.0) -> None:
        """Start the agents and wait until each is on the bus."""
        if not self.watching:
            self.monitor.start()
            self.watching = True
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for name in agents:
            # Deliberation is background work that would take every cycle it is given: below the agents
            # that must answer at once, as it would be on a ground station's laptop.
            nice = _background if name == "deliberative" else None
            with open(self.run_dir / f"{name}.log", "a") as log:  # the process keeps its own copy
                self.procs[name] = subprocess.Popen(self.commands[name], stdout=log, stderr=subprocess.STDOUT,
                                                    env=env, start_new_session=True, preexec_fn=nice)
        names = [IVY_NAMES[a] for a in agents]
        if not self.monitor.wait_for(*names, timeout=timeout):
            missing = set(names) - self.monitor.peers
            raise LaunchError(f"agents did not join the bus: {', '.join(sorted(missing))} "
                              f"(see the logs in {self.run_dir})")

    def kill(self, agent: str) -> None:
        """Kill one agent at once (SIGKILL: no chance to tidy up), as a crash would."""
        p = self.procs.pop(agent)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()

    def check(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise LaunchError(f"the {name} process stopped (exit code {p.returncode}); "
                                  f"see {self.run_dir / (name + '.log')}")

    def stop(self) -> None:
        self.monitor.stop()
        stop_all(self.procs)
        self.procs = {}

    def outcome(self, wall: float = 0.0) -> Outcome:
        """What the journal says happened (the reactive agent's state, replayed)."""
        log = Journal(self.journal)
        try:
            core = JournaledReactive(self.mission, self.mode, log)
        finally:
            log.close()
        return Outcome.of(core, self.scenario, wall=wall, run_dir=self.run_dir)


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "patrol", *args]


def launch(mission: Mission, scenario: str, mode: str, speed: float, bus: str, run_dir: Path,
           out: TextIO = sys.stdout, timeout: float | None = None,
           observer: Callable[[str, float], None] | None = None) -> Outcome:
    """Fly the mission with real processes on ``bus``; returns what the journal says happened.

    ``observer(line, received)`` sees every event and order with the ``time.monotonic()`` at which the
    launcher received it (benchmarks).
    """
    patrol = Patrol(mission, scenario, mode, speed, bus, run_dir)
    started = time.monotonic()
    with _interrupted_by_sigterm():
        try:
            patrol.start()
            print(f"patrol on {bus}: {len(mission.drones)} drones, {len(mission.targets)} targets, "
                  f"mode {mode}, scenario {scenario}, x{speed:g}", file=out, flush=True)
            watch(patrol, out, timeout if timeout is not None else 7200.0 / speed + 60.0, observer)
        finally:
            patrol.stop()
    return patrol.outcome(time.monotonic() - started)


@contextmanager
def _interrupted_by_sigterm() -> Iterator[None]:
    """SIGTERM stops the launcher as Ctrl-C does, so that it stops the processes it started: they run in
    sessions of their own, and a launcher killed outright would leave them flying. (Signal handlers
    belong to the main thread: elsewhere, nothing changes.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Progress:
    """The lines ``patrol run`` shows: each event and order once, in mission-time order.

    The environment says final events again on purpose (FINAL_REPEATS) and the reactive agent answers a
    repeated event with its orders again: a line heard twice is shown once. Events and orders come on
    two connections, so an order may be heard just before the event it answers: each line waits
    ``hold`` wall seconds, and the lines due go out by mission time, events before orders of the same
    time. An order is given after its drone's last event: it is shown at that event's time if the
    reactive agent's clock (its own estimate) put it a little earlier.
    """

    def __init__(self, targets: int, hold: float = 0.3):
        self.left, self.hold = targets, hold
        self.heard: set[str] = set()
        self.last_event: dict[int, float] = {}
        """Mission time of each drone's last event heard."""
        self.waiting: list[tuple[float, bool, int, float, str]] = []
        """Heap of (mission time, is an order, arrival rank, received, line)."""

    def take(self, line: str, received: float) -> None:
        """Hold an event or order line heard at ``received`` (``time.monotonic()``)."""
        if line in self.heard:
            return
        self.heard.add(line)
        if line.split()[1] == EVENT.name:
            e = EVENT.parse(line)
            when = self.last_event[e.ac_id] = e.time
            is_order = False
        else:
            o = ORDER.parse(line)
            when, is_order = max(o.time, self.last_event.get(o.ac_id, o.time)), True
        heapq.heappush(self.waiting, (when, is_order, len(self.heard), received, line))

    def due(self, now: float | None = None) -> list[str]:
        """The text of the lines held long enough at ``now`` (all of them if None), in order."""
        shown = []
        while self.waiting and (now is None or self.waiting[0][3] + self.hold <= now):
            when, is_order, _, _, line = heapq.heappop(self.waiting)
            shown.append(self._order(when, line) if is_order else self._event(when, line))
        return shown

    def next_due(self) -> float | None:
        """When the first held line is due (``time.monotonic()``), None if none is held."""
        return self.waiting[0][3] + self.hold if self.waiting else None

    def _event(self, when: float, line: str) -> str:
        e = EVENT.parse(line)
        self.left -= e.event == Event.SUCCESS
        what = f" {e.target}" if e.target != "-" else ""
        return f"  [{when:7.1f} s] drone {e.ac_id:<3} {e.event}{what}"

    def _order(self, when: float, line: str) -> str:
        o = ORDER.parse(line)
        what = f" {o.target}" if o.target != "-" else ""
        return f"  [{when:7.1f} s] drone {o.ac_id:<3} -> {o.order}{what}   (targets left: {self.left})"


def watch(patrol: Patrol, out: TextIO, timeout: float, observer: Callable[[str, float], None] | None = None,
          until: Callable[[str], bool] | None = None) -> bool:
    """Show events and orders until every drone has landed or is lost (True), or ``until(line)`` holds,
    or ``timeout`` wall seconds pass (False)."""
    down = {Event.LANDED, Event.LOST_AC}
    drones = {d.id: False for d in patrol.mission.drones}
    progress = Progress(len(patrol.mission.targets))
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            patrol.check()
            for text in progress.due(time.monotonic()):
                print(text, file=out, flush=True)
            due = progress.next_due()
            wait = 0.5 if due is None else min(0.5, max(0.0, due - time.monotonic()))
            stamped = patrol.monitor.get_stamped(timeout=wait)
            if stamped is None:
                continue
            received, line = stamped
            if observer is not None:
                observer(line, received)
            kind = line.split()[1]
            if kind in (EVENT.name, ORDER.name):
                progress.take(line, received)
            if kind == EVENT.name:
                e = EVENT.parse(line)
                drones[e.ac_id] = e.event in down
                if all(drones.values()):
                    return True
            if until is not None and until(line):
                return False
        return False
    finally:
        for text in progress.due():
            print(text, file=out, flush=True)


def stop_all(procs: dict[str, subprocess.Popen], grace: float = 5.0) -> None:
    """SIGTERM every process (its whole session), then SIGKILL what is left after ``grace`` s."""
    for p in procs.values():
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
