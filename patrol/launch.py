"""``patrol run``: the simulator and the three agents as separate processes on an Ivy bus.

The launcher first listens on the bus (``BUS_CHECK`` s) and refuses one where a patrol already flies;
then it writes the run folder (the mission, the flight plan the simulator serves, the agents' logs,
the reactive agent's journal, the simulator's state, its own log ``launcher.log``), starts the
processes, watches the bus to show the patrol's progress, starts again any process that dies (at
most ``MAX_RESTARTS`` times each: the reactive agent from its journal, the simulator from its state
file), and stops every process it started when the patrol is down -- also on SIGINT (Ctrl-C),
SIGTERM or SIGHUP, at any moment.

With ``link="mavlink"`` (``patrol run --link mavlink``) the simulator's aircraft are MAVLink vehicles
sending to the environment on a free loopback UDP port (:func:`mavlink_pair`): the simulator is then
not on the bus, and starts once the agents are there (docs/mavlink.md, "End to end"). ``link`` is the
link of the drones the mission does not place: a mission that mixes the two gets both simulators,
each flying the drones of its link, started together once the agents are there (the same
``--start-at``: their clocks in step), and an environment that reaches both (docs/mavlink.md, "A
mixed patrol").

Exit codes of ``patrol run`` (:func:`exit_code`): 0 every target done (lost drones or not), 3 targets
left, 4 targets left and every drone lost, 5 aborted (an agent kept failing or the patrol never came
down), 6 the bus already carries a patrol, 128 + the signal's number when interrupted (130 SIGINT,
143 SIGTERM, 129 SIGHUP); 2 is a user mistake, as for every command.
"""

from __future__ import annotations

import heapq
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

from .agents.auth import KEY_BYTES, new_key
from .agents.bus import IvyBus
from .agents.flightplan import write_flight_plan
from .agents.mission import Mission
from .agents.missionfile import dumps_mission
from .agents.protocol import DELIBERATIVE, ENVIRONMENT, EVENT, ORDER, REACTIVE, BadMessage
from .agents.reactive.journal import Journal, JournaledReactive
from .agents.vocabulary import Event
from .outcome import Outcome
from .sim.shell import AGENT_NAME as SERVER

AGENTS = ("deliberative", "reactive", "environment", "sim")
"""Started in this order: the listeners first, the simulator (which starts the clock) last."""
MIXED_SIM = "sim-mavlink"
"""The second simulator of a mixed patrol (the MAVLink vehicles; ``sim`` is then Paparazzi's server)."""
SIM_START = 2.0
"""Wall seconds from starting a mixed patrol's two simulators to their common clock start (both are
up by then; one that is late catches up)."""
PLANNER_NICENESS = 10
IVY_NAMES = {"deliberative": DELIBERATIVE, "reactive": REACTIVE, "environment": ENVIRONMENT, "sim": SERVER}
MONITOR = "patrol_run"
"""The launcher's own name on the bus: a second launcher sees the first one by it."""
BUS_CHECK = 1.0
"""Wall seconds the launcher listens on the bus before starting anything: peers join within it."""
MAX_RESTARTS = 3
"""Times each process is started again after it died; one more death aborts the run."""
REVIVE_EVERY = 0.1
"""Wall seconds at most before a dead process is noticed: the patrol flies on without it meanwhile."""

DONE, TARGETS_LEFT, DRONES_LOST, ABORTED, BUS_TAKEN = 0, 3, 4, 5, 6
"""Exit codes of ``patrol run`` (the module's docstring says when each is given)."""
INTERRUPTING = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _background() -> None:
    """Run the planner only on cycles no other agent wants (Linux's SCHED_IDLE), else niced."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(PLANNER_NICENESS)


class LaunchError(RuntimeError):
    """A process of the patrol did not start, or kept dying: the run is aborted."""


class BusInUse(LaunchError):
    """The bus already carries a patrol (or another launcher): nothing was started."""


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP: the launcher stops what it started, then exits 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _Signals:
    """Turns the interrupting signals into :class:`Interrupted`, except inside :meth:`held` (starting a
    process and recording it, stopping them all): there the signal waits until the block is over, so
    no process is ever started without being known, nor left half-stopped. Once one is raised, the
    next ones are ignored: the launcher is stopping already, and must not be cut short on the way."""

    def __init__(self) -> None:
        self.holding = 0
        self.caught: int | None = None
        self.raised = False

    def handler(self, signum: int, frame: object) -> None:
        if self.raised:
            return
        if self.holding:
            self.caught = self.caught or signum
            return
        self.raised = True
        raise Interrupted(signum)

    @contextmanager
    def held(self) -> Iterator[None]:
        self.holding += 1
        try:
            yield
        finally:
            self.holding -= 1
        if not self.holding and self.caught is not None:
            signum, self.caught, self.raised = self.caught, None, True
            raise Interrupted(signum)


_SIGNALS = _Signals()


@contextmanager
def stopped_by_signals() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`, so that the launcher stops the processes
    it started: they run in sessions of their own, and a launcher killed outright would leave them
    flying. (Signal handlers belong to the main thread: elsewhere, nothing changes.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _SIGNALS.handler) for sig in INTERRUPTING}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if previous[signal.SIGINT] != _SIGNALS.handler:  # the outermost: forget what was caught
            _SIGNALS.caught, _SIGNALS.raised = None, False


class Patrol:
    """The four processes of one run, and a place on the bus to watch events and orders."""

    def __init__(self, mission: Mission, scenario: str, mode: str, speed: float, bus: str, run_dir: Path,
                 planning: str = "optimistic", link: str = "paparazzi", endpoints: tuple[str, str] | None = None,
                 nav: str = "paparazzi"):
        """``link``: how the environment reaches the aircraft the mission does not place, ``paparazzi``
        (the simulator is Paparazzi's server on the bus) or ``mavlink`` (the simulator's vehicles on UDP,
        ``endpoints`` the simulator's and the environment's: default a free loopback port, the vehicles
        sending to the environment). A mission that mixes them gets a simulator for each link
        (:data:`MIXED_SIM` the MAVLink one)."""
        links = mission.links(link)
        used = sorted(set(links.values()), reverse=True)  # paparazzi first: "sim"
        self.mission, self.scenario, self.mode, self.speed = mission.placed(link), scenario, mode, speed
        """The mission as the run's processes read it: every drone's link written out."""
        self.bus, self.run_dir = bus, run_dir
        self.sims = dict(zip(("sim", MIXED_SIM), used))
        """Each simulator process and the link of the drones it flies."""
        self.mixed = len(self.sims) > 1
        self.journal = run_dir / "journal.sqlite"
        if self.journal.exists():
            raise ValueError(f"{run_dir} already holds a run (its journal would be resumed): choose another folder")
        self.states = {name: run_dir / f"{name}-state.pickle" for name in self.sims}
        mission_file, plan_file = run_dir / "mission.toml", run_dir / "flight_plan.xml"
        self.key, self.key_file = secrets.token_bytes(KEY_BYTES), run_dir / "patrol.key"
        """A key per run, written with the run folder: every process gets it."""
        common = ("--mission", str(mission_file), "-b", bus, "--key", str(self.key_file))
        self.commands = {
            "deliberative": _command("deliberative", *common, "--speed", str(speed), "--planning", planning),
            "reactive": _command("reactive", *common, "--mode", mode, "--journal", str(self.journal),
                                 "--speed", str(speed)),
            "environment": _command("environment", *common, "--speed", str(speed)),
        }
        self.endpoints = (endpoints or mavlink_pair()) if "mavlink" in used else None
        self.mavlink_key_file = run_dir / "mavlink.key"
        """The run's MAVLink signing key (a random one, written with the run folder): the vehicles and
        the environment sign every frame with it."""
        signing = ["--mavlink-key", str(self.mavlink_key_file)]
        for name, on in self.sims.items():
            self.commands[name] = _command("sim", *common, "--scenario", scenario, "--speed", str(speed), "--status",
                                           "0", "--nav", nav, "--link", on)
            if on == "paparazzi":  # the MAVLink vehicles fly the patrol's own plan
                self.commands[name] += ["--flight-plan", str(plan_file)]
            elif self.endpoints is not None:
                self.commands[name] += ["--endpoint", self.endpoints[0], *signing]
            self.commands[name] += ["--state", str(self.states[name])]
        if self.endpoints is not None:
            self.commands["environment"] += ["--endpoint", self.endpoints[1], *signing]
        self.resume = {**{name: ("--resume", str(state)) for name, state in self.states.items()},
                       "environment": ("--journal", str(self.journal))}
        """What a restarted process adds to its first command line (a simulator, on either link: when
        its state file exists). The environment rebuilds the patrol from telemetry and the reactive agent's journal;
        the reactive agent resumes from its journal with the same command line."""
        self.start_at: tuple[str, ...] = ()
        """A mixed patrol's simulators' ``--start-at`` (sim time 0), also given to one restarted."""
        self.procs: dict[str, subprocess.Popen] = {}
        self.restarts = dict.fromkeys((*AGENTS, *self.sims), 0)
        self.malformed = 0
        """Lines heard on the bus that do not fit their message: logged, counted, skipped."""
        self.watching = self.opened = False
        self.monitor = IvyBus(MONITOR, bus, key=self.key)
        self.monitor.subscribe(EVENT.pattern())
        self.monitor.subscribe(ORDER.pattern())

    @property
    def on_mavlink(self) -> str:
        """Which aircraft fly over MAVLink, in words: all, or a mixed patrol's drones on it."""
        if not self.mixed:
            return "aircraft"
        return "drone(s) " + ", ".join(str(d.id) for d in self.mission.drones if d.link == "mavlink")

    def _open(self) -> None:
        """Join the bus, refuse it if a patrol flies there, then write the run folder."""
        self.monitor.start()
        self.watching = True
        time.sleep(BUS_CHECK)  # not synchronisation: the documented time peers have to show up
        others = sorted(self.monitor.peers & {MONITOR, *IVY_NAMES.values()})
        heard = self.monitor.waiting() + sum(self.monitor.rejected.values())  # another patrol's lines: not our key
        if others or heard:
            what = ", ".join(others) if others else f"{heard} patrol line(s)"
            raise BusInUse(f"the bus {self.bus} already carries a patrol ({what}): choose another with -b, "
                           "or leave it out for a bus of its own")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        new_key(self.key_file, force=True, key=self.key)
        if self.endpoints is not None:
            new_key(self.mavlink_key_file, force=True)
        (self.run_dir / "mission.toml").write_text(dumps_mission(self.mission))
        write_flight_plan(self.mission, self.run_dir / "flight_plan.xml")
        journal = Journal(self.journal)  # there from the start: ``patrol report`` reads any run folder
        try:
            journal.set_meta(mode=self.mode, mission=self.mission.name)
        finally:
            journal.close()
        self.opened = True
        over = f", {self.on_mavlink} over MAVLink {' -> '.join(self.endpoints)}" if self.endpoints else ""
        self.note(f"patrol on {self.bus}: scenario {self.scenario}, mode {self.mode}, x{self.speed:g}{over}")

    def note(self, text: str) -> None:
        """A line of the launcher's own log in the run folder (restarts, malformed lines, the end)."""
        with open(self.run_dir / "launcher.log", "a") as f:
            f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {text}\n")

    def start(self, agents: tuple[str, ...] | list[str] = AGENTS, timeout: float = 60.0) -> None:
        """Start the agents and wait until each is on the bus. Over MAVLink the simulator is not on the
        bus: it starts once the agents are there (its clock starts at once, its vehicles' first
        datagrams need the environment's socket). A mixed patrol's two simulators both start then,
        their clocks at the same moment (``--start-at``)."""
        if not self.watching:
            self._open()
        agents = [a for a in agents if a != "sim"] + ([*self.sims] if "sim" in agents else [])
        later = [a for a in agents if a in self.sims and (self.mixed or self.sims[a] == "mavlink")]
        agents = [a for a in agents if a not in later]
        for name in agents:
            self._spawn(name)
        self._joined(agents, timeout)
        if self.mixed and later:
            self.start_at = ("--start-at", f"{time.time() + SIM_START:.3f}")
        for name in later:
            self._spawn(name, self.start_at)

    def _joined(self, agents: list[str], timeout: float) -> None:
        names = [IVY_NAMES[a] for a in agents if a != MIXED_SIM]
        if not self.monitor.wait_for(*names, timeout=timeout):
            missing = set(names) - self.monitor.peers
            raise LaunchError(f"agents did not join the bus: {', '.join(sorted(missing))} "
                              f"(see the logs in {self.run_dir})")

    def _spawn(self, name: str, resume: tuple[str, ...] = ()) -> None:
        # Deliberation is background work that would take every cycle it is given: below the agents
        # that must answer at once, as it would be on a ground station's laptop.
        nice = _background if name == "deliberative" else None
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with _SIGNALS.held(), open(self.run_dir / f"{name}.log", "a") as log_file:  # the process keeps its copy
            self.procs[name] = subprocess.Popen([*self.commands[name], *resume], stdout=log_file,
                                                stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                                preexec_fn=nice)

    def kill(self, agent: str) -> None:
        """Kill one agent at once (SIGKILL: no chance to tidy up), as a crash would; not started again."""
        p = self.procs.pop(agent)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()

    def revive(self) -> list[str]:
        """Start again each process that died; what was done, in words. LaunchError once a process
        has died more than ``MAX_RESTARTS`` times."""
        said = []
        for name, p in list(self.procs.items()):
            if p.poll() is None:
                continue
            if self.restarts[name] >= MAX_RESTARTS:
                text = (f"the {name} process stopped (exit code {p.returncode}) after {MAX_RESTARTS} restarts: "
                        f"aborted; see {self.run_dir / (name + '.log')}")
                self.note(text)
                raise LaunchError(text)
            self.restarts[name] += 1
            resume: tuple[str, ...] = (
                self.resume.get(name, ()) if name not in self.states or self.states[name].exists() else ())
            resume += self.start_at if name in self.sims else ()  # a mixed patrol's: catches up with the other
            self._spawn(name, resume)
            said.append(f"the {name} process stopped (exit code {p.returncode}): started again "
                        f"({self.restarts[name]}/{MAX_RESTARTS})")
            self.note(said[-1])
        return said

    def stop(self) -> None:
        """Stop every process started (a signal meanwhile waits until they are all gone)."""
        with _SIGNALS.held():
            self.monitor.stop()
            stop_all(self.procs)
            self.procs = {}
            if self.opened:
                rejected = ", ".join(f"{n} {reason}" for reason, n in sorted(self.monitor.rejected.items()))
                self.note(f"stopped; {self.malformed} malformed line(s) heard, lines of ours rejected: "
                          f"{rejected or 'none'}; restarts " + ", ".join(f"{k} {v}" for k, v in self.restarts.items()))
            self.watching = self.opened = False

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


def mavlink_pair(host: str = "127.0.0.1") -> tuple[str, str]:
    """The simulator's and the environment's endpoints on a free UDP port: the vehicles send there
    (``udpout``), the environment listens (``udpin``) and answers each vehicle where it heard it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    return f"udpout:{host}:{port}", f"udpin:{host}:{port}"


def exit_code(outcome: Outcome) -> int:
    """``patrol run``'s exit code for a patrol that came down: DONE when every target is done (even if
    drones were lost on the way), DRONES_LOST when targets are left and no drone landed, TARGETS_LEFT
    when some are left otherwise; ABORTED when the patrol did not come down."""
    if not outcome.finished:
        return ABORTED
    if not outcome.left:
        return DONE
    return DRONES_LOST if all(t is None for t in outcome.drone_times.values()) else TARGETS_LEFT


def launch(mission: Mission, scenario: str, mode: str, speed: float, bus: str, run_dir: Path,
           out: TextIO = sys.stdout, timeout: float | None = None,
           observer: Callable[[str, float], None] | None = None, planning: str = "optimistic",
           link: str = "paparazzi", endpoints: tuple[str, str] | None = None, nav: str = "paparazzi") -> Outcome:
    """Fly the mission with real processes on ``bus``; returns what the journal says happened.

    ``observer(line, received)`` sees every event and order with the ``time.monotonic()`` at which the
    launcher received it (benchmarks). Raises :class:`BusInUse` before starting anything on a bus
    with a patrol, :class:`LaunchError` when the run is aborted, :class:`Interrupted` on a signal;
    every process started is stopped in each case.
    """
    from .sim.aircraft import mission_for

    patrol = Patrol(mission_for(mission, nav), scenario, mode, speed, bus, run_dir, planning, link, endpoints, nav)
    started = time.monotonic()
    with stopped_by_signals():
        try:
            patrol.start()
            over = f", {patrol.on_mavlink} over MAVLink ({patrol.endpoints[1]})" if patrol.endpoints else ""
            print(f"patrol on {bus}: {len(mission.drones)} drones, {len(mission.targets)} targets, "
                  f"mode {mode}, scenario {scenario}, x{speed:g}{over}", file=out, flush=True)
            watch(patrol, out, timeout if timeout is not None else 7200.0 / speed + 60.0, observer)
        finally:
            patrol.stop()
    return patrol.outcome(time.monotonic() - started)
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
    or ``timeout`` wall seconds pass (False). A process that died is started again (said and logged);
    a malformed line is logged, counted and skipped."""
    down = {Event.LANDED, Event.LOST_AC}
    drones = {d.id: False for d in patrol.mission.drones}
    progress = Progress(len(patrol.mission.targets))
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            for text in patrol.revive():
                print(f"  {text}", file=out, flush=True)
            for text in progress.due(time.monotonic()):
                print(text, file=out, flush=True)
            due = progress.next_due()
            wait = REVIVE_EVERY if due is None else min(REVIVE_EVERY, max(0.0, due - time.monotonic()))
            stamped = patrol.monitor.get_stamped(timeout=wait)
            if stamped is None:
                continue
            received, line = stamped
            kind = line.split()[1]
            try:
                message = (EVENT if kind == EVENT.name else ORDER).parse(line)
            except BadMessage as e:
                patrol.malformed += 1
                patrol.note(f"malformed line skipped ({patrol.malformed} so far): {line[:120]!r}: {e}")
                continue
            if observer is not None:
                observer(line, received)
            progress.take(line, received)
            if kind == EVENT.name:
                drones[message.ac_id] = message.event in down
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
