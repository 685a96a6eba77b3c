"""``patrol run``'s launcher: signals at any moment, a bus shared with strangers, processes that crash and come
back, exit codes that say how the mission went."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from patrol.agents.bus import IvyBus, free_bus
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT, BadMessage
from patrol.agents.reactive.journal import Journal
from patrol.agents.vocabulary import Event
from patrol.cli import build_parser
from patrol.launch import (ABORTED, BUS_TAKEN, DONE, DRONES_LOST, MAX_RESTARTS, TARGETS_LEFT, LaunchError, Patrol,
                           exit_code)
from patrol.outcome import Outcome
from patrol.sim.scenario import load_scenario
from patrol.sim.shell import load_state, save_state
from patrol.sim.simulator import Simulator

MISSION = default_mission()
ALL = sorted(t.id for t in MISSION.targets)
AGENT_PROCESSES = ("deliberative", "reactive", "environment", "sim")


# -- without a bus ---------------------------------------------------------------------------------------

def _outcome(left: list[str], times: dict[int, float | None], finished: bool = True) -> Outcome:
    return Outcome("online", "s", times, [t for t in ALL if t not in left], left, finished)


def test_the_exit_code_says_how_the_mission_went():
    assert exit_code(_outcome([], {1: 300.0, 2: 310.0})) == DONE
    assert exit_code(_outcome([], {1: 300.0, 2: None})) == DONE  # every target done, a drone lost on the way
    assert exit_code(_outcome(["T1"], {1: 300.0, 2: None})) == TARGETS_LEFT
    assert exit_code(_outcome(["T1"], {1: None, 2: None})) == DRONES_LOST
    assert exit_code(_outcome([], {1: 300.0, 2: None}, finished=False)) == ABORTED
    assert len({DONE, TARGETS_LEFT, DRONES_LOST, ABORTED, BUS_TAKEN, 2, 130, 143, 129}) == 9


def test_run_help_documents_the_exit_codes():
    run = build_parser()._subparsers._group_actions[0].choices["run"]  # noqa: SLF001  # argparse keeps it there
    epilog = run.epilog
    for code in (f"{DONE} every target", f"{TARGETS_LEFT} targets left", f"{DRONES_LOST} targets", f"{ABORTED} aborted",
                 f"{BUS_TAKEN} the bus", "130 SIGINT", "143 SIGTERM", "129 SIGHUP"):
        assert code in epilog


def test_a_process_that_keeps_dying_is_started_again_then_the_run_is_aborted(tmp_path):
    patrol = Patrol(MISSION, "scenario0", "online", 20.0, free_bus(), tmp_path)
    tmp_path.mkdir(exist_ok=True)
    patrol.opened = True  # its run folder, without joining a bus
    patrol.commands["reactive"] = [sys.executable, "-c", "raise SystemExit(7)"]
    try:
        patrol._spawn("reactive")  # noqa: SLF001  # the way start() starts one, without waiting for the bus
        for n in range(1, MAX_RESTARTS + 1):
            patrol.procs["reactive"].wait(timeout=30)
            said = patrol.revive()
            assert said == [f"the reactive process stopped (exit code 7): started again ({n}/{MAX_RESTARTS})"]
        patrol.procs["reactive"].wait(timeout=30)
        with pytest.raises(LaunchError, match="after 3 restarts"):
            patrol.revive()
    finally:
        patrol.stop()
    log = (tmp_path / "launcher.log").read_text()
    assert log.count("started again") == MAX_RESTARTS and "aborted" in log


def test_a_simulator_resumed_from_its_state_file_flies_on_as_the_first_would(tmp_path):
    scenario = load_scenario("scenario3", MISSION)
    first = Simulator(MISSION, scenario)
    first.advance(30.0)
    for k in first.aircraft:
        first.handle(f"gcs JUMP_TO_BLOCK {k} 2")
    first.advance(120.0)
    save_state(first, tmp_path / "state")
    second = Simulator(MISSION, scenario)
    load_state(second, tmp_path / "state")
    for sim in (first, second):
        sim.handle("gcs JUMP_TO_BLOCK 1 3")
    assert second.now == first.now == 120.0
    assert first.advance(400.0) == second.advance(400.0)
    assert first.journal == second.journal
    with pytest.raises(ValueError, match="not the state of this simulator"):
        load_state(Simulator(MISSION), tmp_path / "state")  # nominal, not scenario3


# -- patrol run over a real bus ----------------------------------------------------------------------------

def _processes_of(run_dir: Path) -> dict[int, str]:
    """pid -> command line of the live processes that name ``run_dir`` (the launcher's agents do)."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            state = next(line for line in (proc / "status").read_text().splitlines() if line.startswith("State:"))
        except (OSError, StopIteration):
            continue  # gone meanwhile
        words = [w.decode() for w in cmdline]
        if str(run_dir) in " ".join(words) and "zombie" not in state and "run" not in words[3:4]:
            found[int(proc.name)] = " ".join(words)
    return found


def _agent_pid(run_dir: Path, agent: str) -> int:
    pids = [pid for pid, cmd in _processes_of(run_dir).items() if cmd.split()[3:4] == [agent]]
    assert len(pids) == 1, _processes_of(run_dir)
    return pids[0]


class Launcher:
    """``patrol run`` as a process, its output read as it comes (a thread), stopped whatever happens."""

    def __init__(self, run_dir: Path, *args: str, bus: str | None = None):
        self.run_dir, self.bus = run_dir, bus or free_bus()
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.proc = subprocess.Popen([sys.executable, "-m", "patrol", "run", "--out", str(run_dir), "-b", self.bus,
                                      *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._queue.put(line)
        self._queue.put(None)

    def wait_for(self, text: str, count: int = 1, timeout: float = 60.0) -> None:
        """Until ``count`` lines holding ``text`` were shown."""
        deadline = time.monotonic() + timeout
        while sum(text in line for line in self.lines) < count:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"no {count} x {text!r} within {timeout} s:\n" + "".join(self.lines))
            if line is None:
                pytest.fail(f"patrol run ended before {count} x {text!r}:\n" + "".join(self.lines))
            self.lines.append(line)

    def finish(self, timeout: float = 90.0) -> int:
        self.proc.wait(timeout=timeout)
        while (line := self._queue.get(timeout=10)) is not None:
            self.lines.append(line)
        return self.proc.returncode

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pid in _processes_of(self.run_dir):
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture
def launcher(tmp_path):
    """Start ``patrol run`` processes; each, and every process of its run, is stopped at the end."""
    made: list[Launcher] = []

    def start(name: str, *args: str, bus: str | None = None) -> Launcher:
        made.append(Launcher(tmp_path / name, *args, bus=bus))
        return made[-1]

    yield start
    for launched in made:
        launched.kill()


def _successes(run_dir: Path) -> dict[str, int]:
    """How many times the journal says each target was done (each event once: repeats share their seq)."""
    journal = Journal(run_dir / "journal.sqlite")
    try:
        lines = [row["line"] for row in journal.rows(direction="in", name=EVENT.name)]
    finally:
        journal.close()
    events = {}
    for line in lines:
        try:
            e = EVENT.parse(line)
        except BadMessage:
            continue  # the malformed line the test sent, if the reactive agent journaled it
        events[e.seq] = e
    done: dict[str, int] = {}
    for e in events.values():
        if e.event == Event.SUCCESS:
            done[e.target] = done.get(e.target, 0) + 1
    return done


def _report(run_dir: Path) -> str:
    """What ``patrol report`` says of the run folder (in-process: the same command, without a second start-up)."""
    from patrol.report import make_report

    return make_report(run_dir).outcome.table()


@pytest.mark.bus
def test_crashed_processes_come_back_and_the_mission_is_done_once_a_stranger_refused_a_bad_line_skipped(launcher):
    # Speed 15: the environment counts every aircraft lost after 30 mission s without any telemetry, and a
    # simulator takes a second or two of wall time to start again on a loaded machine.
    run = launcher("crashes", "--speed", "15")
    run.wait_for("FLYING")
    second = launcher("second", "--speed", "25", bus=run.bus)  # the same bus: refused before starting anything
    assert second.finish(timeout=30) == BUS_TAKEN, second.output
    assert "already carries a patrol" in second.output and not second.run_dir.exists()
    with IvyBus("a_stranger", run.bus) as stranger:
        assert stranger.wait_for("patrol_run")
        assert stranger.send("patrol_env PATROL_EVENT 1 2") >= 1  # malformed, and not signed with the run's key
    for n, agent in enumerate(("deliberative", "reactive", "environment", "sim"), 1):
        run.wait_for(" SUCCESS ", count=2 * n)
        os.kill(_agent_pid(run.run_dir, agent), signal.SIGKILL)
        run.wait_for(f"the {agent} process stopped (exit code -9): started again (1/{MAX_RESTARTS})")
    assert run.finish() == DONE, run.output
    assert _successes(run.run_dir) == dict.fromkeys(ALL, 1)  # every target done, and once
    log = (run.run_dir / "launcher.log").read_text()
    assert "lines of ours rejected: 1 unsigned;" in log  # the stranger's line never reached the watcher
    assert all(f"the {agent} process stopped" in log for agent in ("deliberative", "reactive", "environment", "sim"))
    assert "resumed from" in (run.run_dir / "sim.log").read_text()
    assert _processes_of(run.run_dir) == {}


@pytest.mark.bus
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
@pytest.mark.parametrize("moment", ["start-up", "mid-mission"])
def test_a_signal_at_any_moment_stops_every_process_and_leaves_a_readable_journal(launcher, signum, moment):
    run = launcher("signalled", "--speed", "30")
    if moment == "start-up":  # the launcher waits for its agents to join the bus
        deadline = time.monotonic() + 30
        while not _processes_of(run.run_dir) and time.monotonic() < deadline and run.proc.poll() is None:
            time.sleep(0.01)  # polling /proc for the first agent process: no event to wait on
        assert _processes_of(run.run_dir), run.output
    else:
        run.wait_for("FLYING")
    started = set(_processes_of(run.run_dir))
    run.proc.send_signal(signum)
    assert run.finish(timeout=30) == 128 + signum, run.output
    assert "interrupted" in run.output
    assert _processes_of(run.run_dir) == {}
    assert not any(Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()
                   for pid in started)
    assert "targets done" in _report(run.run_dir)


@pytest.mark.bus
def test_every_target_done_with_a_drone_lost_is_a_success(launcher):
    run = launcher("scenario3", "--speed", "40", "--scenario", "scenario3", "--mode", "offline")
    assert run.finish() == DONE, run.output
    assert "lost at" in run.output and "left 0" in run.output


@pytest.mark.bus
def test_every_drone_lost_with_targets_left(launcher, tmp_path):
    scenario = tmp_path / "all-crash.toml"
    crashes = "".join(f"[[crash]]\ndrone = {d.id}\nat = 60.0\n" for d in MISSION.drones)
    scenario.write_text(f'name = "all-crash"\n{crashes}')
    run = launcher("all-crash", "--speed", "40", "--scenario", str(scenario))
    assert run.finish() == DRONES_LOST, run.output
    assert "no drone landed" in run.output
