"""Fault injection over the real bus: a stranger (an Ivy peer without the patrol's key) and crashes.

Each fault is one test, but the faults that do not interfere share a mission: an intruder thread
injects them one after the other at chosen moments of one run (module-scoped fixtures), and each test
asserts what its fault should have left -- the mission done (every target exactly once, by the
journal, which replays), and the rejection or alarm counted in the agents' logs of the run folder.
docs/faults.md lists every fault with what happens and its node id.
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from patrol.agents.bus import IvyBus, free_bus
from patrol.agents.flightplan import read_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (CONFIG, EVENT, FLIGHT_PARAM, NAV_STATUS, PLAN, BadMessage, encode_routes,
                                    format_answer)
from patrol.agents.reactive.journal import Journal
from patrol.agents.vocabulary import Event
from patrol.launch import BUS_TAKEN, MONITOR, Patrol, watch

pytestmark = pytest.mark.bus

MISSION = default_mission()
ALL = sorted(t.id for t in MISSION.targets)
SPEED = 20.0
"""The intruder's run: fast, yet the intruder keeps up with a drone's figure-eight (a few wall s)."""
KILL_SPEED = 15.0
"""A killed simulator takes a second or two to come back: the environment loses aircraft after 30
mission s of silence, so the crash run flies a little slower (as tests/test_launcher.py does)."""
JUNK = 1000
"""Junk lines of each kind (ours, Paparazzi's): 2000 in all."""
SUMMARY = re.compile(r"(\S+): lines of ours rejected: (.+)$", re.M)


# -- what the run folder says ----------------------------------------------------------------------------

def successes(run_dir: Path) -> Counter[str]:
    """How many times the journal says each target was done (a repeated event shares its seq)."""
    journal = Journal(run_dir / "journal.sqlite")
    try:
        lines = [row["line"] for row in journal.rows(direction="in", name=EVENT.name)]
    finally:
        journal.close()
    events = {}
    for line in lines:
        e = EVENT.parse(line)  # the journal holds only lines taken in: all well-formed
        events[e.seq] = e
    return Counter(e.target for e in events.values() if e.event == Event.SUCCESS)


def rejected_by_bus(log: str) -> dict[str, int]:
    """The verifier's summary an agent logs when it leaves the bus: rejected lines of ours per reason."""
    found = SUMMARY.findall(log)
    assert len(found) == 1, f"no single rejection summary in the log:\n{log[-2000:]}"
    return {reason: int(n) for reason, n in (part.split() for part in found[0][1].split(", "))}


@dataclass
class Run:
    """A finished run: its folder, what the launcher and the intruder saw."""

    patrol: Patrol
    finished: bool
    wall: float
    seen: list[str] = field(default_factory=list)
    monitor_rejected: dict[str, int] = field(default_factory=dict)
    notes: dict[str, object] = field(default_factory=dict)

    def log(self, agent: str) -> str:
        return (self.patrol.run_dir / f"{agent}.log").read_text()

    def assert_mission_done(self) -> None:
        """Every target done exactly once, every drone down, the journal replayed to the same end."""
        assert self.finished, self.log("launcher")
        assert successes(self.patrol.run_dir) == Counter(dict.fromkeys(ALL, 1))
        outcome = self.patrol.outcome()  # a fresh reactive core replays the journal
        assert outcome.finished and sorted(outcome.done) == ALL and outcome.left == []
        assert all(t is not None for t in outcome.drone_times.values()), outcome.drone_times


# -- the intruder ----------------------------------------------------------------------------------------

class Intruder:
    """A stranger on the bus, without the key: it hears what it subscribed to and sends what it likes."""

    PATTERNS = (r"^patrol_reactive +PATROL_ORDER( .*|$)", r"^patrol_env +\S+ +(AIRCRAFTS_REQ|CONFIG_REQ)( .*|$)",
                r"^ground +(NAV_STATUS|FLIGHT_PARAM)( .*|$)", r"^patrol_env +(JUMP_TO_BLOCK|MOVE_WAYPOINT)( .*|$)")

    def __init__(self, bus: str):
        self.bus = IvyBus("intruder", bus)
        for pattern in self.PATTERNS:
            self.bus.subscribe(pattern)
        self.block: dict[int, int] = {}
        """Each aircraft's current block, as NAV_STATUS says."""
        self.fix: dict[int, str] = {}
        """Each aircraft's latest FLIGHT_PARAM."""
        self.orders: dict[int, list[str]] = {}
        """Each drone's orders heard, signed lines as they were."""
        self.ours: list[str] = []
        """Ground commands the environment sent (JUMP_TO_BLOCK, MOVE_WAYPOINT)."""

    def send(self, line: str) -> None:
        assert self.bus.send(line) >= 1, f"nobody subscribed to {line[:60]!r}"

    def until(self, wanted: Callable[[str], bool], timeout: float, what: str) -> str:
        """Read the bus (keeping track of blocks, fixes, orders) until a line ``wanted`` is heard."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.bus.get(timeout=max(0.0, deadline - time.monotonic()))
            if line is None:
                break
            parts = line.split()
            if parts[1] == NAV_STATUS.name:
                self.block[int(parts[2])] = int(parts[3])
            elif parts[1] == FLIGHT_PARAM.name:
                self.fix[int(parts[2])] = line
            elif parts[1] == "PATROL_ORDER":
                self.orders.setdefault(int(parts[3]), []).append(line)
            elif parts[0] == "patrol_env" and parts[1] in ("JUMP_TO_BLOCK", "MOVE_WAYPOINT"):
                self.ours.append(line)
            if wanted(line):
                return line
        raise AssertionError(f"the intruder never heard {what} within {timeout} s")


def _mission_time(intruder: Intruder) -> float:
    """A mission time the agents would take (the latest order's): spoofed lines look current."""
    last = max((o[-1] for o in intruder.orders.values()), key=lambda line: float(line.split()[11]))
    return float(last.split()[11])


def _inject(intruder: Intruder, plan, run_dir: Path, notes: dict[str, object]) -> None:
    """The intruder's script, once the patrol flies (runs in a thread beside the launcher's watch)."""
    second = threading.Thread(target=_second_launcher, args=(intruder.bus.bus, run_dir.parent / "second", notes))
    second.start()
    order = intruder.until(lambda l: l.split()[1] == "PATROL_ORDER", 120, "a first order")
    second.join(timeout=60)  # refused, and gone, before the intruder speaks
    t = _mission_time(intruder)
    # An order heard, sent again as it was (replay), then with its seq changed (the MAC no longer fits).
    intruder.send(order)
    parts = order.split()
    intruder.send(" ".join([*parts[:2], "1000000", *parts[3:]]))
    intruder.send(f"patrol_reactive PATROL_ORDER 1000000 1 LAND - 0 0 0 0 0 {t:.3f}")  # unsigned
    routes = encode_routes({1: ALL, 2: [], 3: []})
    intruder.send(PLAN.format(1000000000, 100.0, 100.0, 1, routes))
    intruder.send(f"patrol_payload PATROL_TASK_RESULT 1 {ALL[0]} identify SUCCESS {t:.3f}")
    victim = int(parts[3])  # the drone just ordered: flying, or about to
    notes["victim"] = victim
    intruder.send(f"patrol_env PATROL_EVENT 999 {victim} LOST_AC - {t:.3f}")
    intruder.send(f"ground AIRCRAFT_DIE {victim}")
    for ac in (1, 2, 3):
        intruder.send(f"patrol_env PATROL_EVENT {1000 + ac} {ac} LANDED - {t:.3f}")
    intruder.until(lambda l: l.split()[1] == FLIGHT_PARAM.name and l.split()[2] == "1", 10, "a fix of aircraft 1")
    fix = intruder.fix[1].split()
    fix[13] = f"{float(fix[13]) + 3600.0:.3f}"  # unix_time: an hour ahead
    intruder.send(" ".join(fix))
    intruder.send("ground WIND 1 90 1e308 14 0")
    for i in range(JUNK):
        # ASCII: ivy-python decodes each 1024-byte read alone, and a character split across two reads
        # makes the reader drop the sender (docs/faults.md): strangers' non-ASCII is fuzzed in-process.
        intruder.send(f"patrol_env PATROL_EVENT junk {i} nan inf 1e999 ~no.trailer")
        intruder.send(f"ground NAV_STATUS 1 junk{i} 0 0 0 0 0 0 0 0 0")
    intruder.send("patrol_env PATROL_EVENT 1 2")  # malformed (and unsigned)
    notes["injected"] = True
    _tamper(intruder, plan, notes)


def _tamper(intruder: Intruder, plan, notes: dict[str, object]) -> None:
    """A stranger moves the centre of a drone's figure-eight, then jumps it into the Scan block."""
    identify, scan = plan.block_id("Identify"), plan.block_id("Scan")

    def eight_under_way(line: str) -> bool:
        return any(intruder.block.get(ac) == identify and o[-1].split()[4] == "EIGHT"
                   for ac, o in intruder.orders.items())

    intruder.until(eight_under_way, 60, "a drone flying its eight")
    ac = next(ac for ac, o in intruder.orders.items() if intruder.block.get(ac) == identify
              and o[-1].split()[4] == "EIGHT")
    centre = plan.waypoint_id("EIGHT_C")
    ours = [l for l in intruder.ours if l.split()[1:4] == ["MOVE_WAYPOINT", str(ac), str(centre)]][-1]
    lat, lon, alt = (float(x) for x in ours.split()[4:7])
    heard = len(intruder.ours)
    intruder.send(f"gcs MOVE_WAYPOINT {ac} {centre} {lat + 0.003:.7f} {lon:.7f} {alt:.1f}")
    again = intruder.until(lambda l: l == ours and len(intruder.ours) > heard, 15, "our waypoint moved back")
    notes["waypoint"] = (ac, again)
    heard = len(intruder.ours)
    intruder.send(f"gcs JUMP_TO_BLOCK {ac} {scan}")
    jump = f"patrol_env JUMP_TO_BLOCK {ac} {identify}"
    intruder.until(lambda l: l == jump and len(intruder.ours) > heard, 15, "our jump to Identify again")
    notes["jump"] = (ac, jump)


def _second_launcher(bus: str, run_dir: Path, notes: dict[str, object]) -> None:
    """``patrol run`` on the bus our patrol flies on: refused before it starts anything."""
    done = subprocess.run([sys.executable, "-m", "patrol", "run", "--out", str(run_dir), "-b", bus, "--speed", "25"],
                          capture_output=True, text=True, timeout=60)
    notes["second"] = (done.returncode, done.stdout + done.stderr, run_dir.exists())


@pytest.fixture(scope="module")
def stranger_run(tmp_path_factory) -> Run:
    """One mission with an intruder on its bus, who forges the flight-plan answers at start-up, then
    sends spoofed, replayed and junk lines, then tampers with a drone in its eight."""
    run_dir = tmp_path_factory.mktemp("strangers") / "run"
    patrol = Patrol(MISSION, "scenario0", "online", SPEED, free_bus(), run_dir)
    intruder = Intruder(patrol.bus)
    notes: dict[str, object] = {}
    seen: list[str] = []
    errors: list[BaseException] = []
    script = None
    started = time.monotonic()
    try:
        patrol.start(["deliberative", "reactive"])
        # The intruder joins once the launcher's monitor is on the bus, and waits to be heard: two Ivy
        # peers that start at the same moment each answer the other's broadcast, and every line
        # between them then travels twice over two connections (ivy-python 4.0 keeps both).
        intruder.bus.start()
        assert intruder.bus.wait_for(MONITOR, "patrol_reactive", "patrol_deliberative"), intruder.bus.peers
        os.mkfifo(run_dir / "fifo.xml")  # in a folder flight plans are read from
        patrol.start(["environment"])
        # The server's answers, forged before the simulator is there: aircraft 1 flies a FIFO's plan,
        # aircraft 2 /dev/null's; aircraft 3 is asked for when its first fix comes.
        ask = intruder.until(lambda l: "AIRCRAFTS_REQ" in l, 120, "the environment's AIRCRAFTS_REQ")
        intruder.send(f"{ask.split()[1]} ground AIRCRAFTS 1,2,")
        forged = {"1": (run_dir / "fifo.xml").as_uri(), "2": "file:///dev/null"}
        while forged:
            req = intruder.until(lambda l: "CONFIG_REQ" in l, 120, "the environment's CONFIG_REQ").split()
            if req[3] in forged:
                intruder.send(format_answer(req[1], "ground", CONFIG, req[3], forged.pop(req[3]), "x", "x", "x",
                                            "#ff0000", "forged"))
        patrol.start(["sim"])
        plan = read_flight_plan(run_dir / "flight_plan.xml", (run_dir,))

        def act() -> None:
            try:
                _inject(intruder, plan, run_dir, notes)
            except BaseException as e:  # reported by the tests, with the run's logs
                errors.append(e)

        script = threading.Thread(target=act, daemon=True)
        script.start()
        finished = watch(patrol, io.StringIO(), timeout=150, observer=lambda line, wall: seen.append(line))
        script.join(timeout=60)
        rejected = {str(k): v for k, v in patrol.monitor.rejected.items()}
    finally:
        intruder.bus.stop()
        patrol.stop()
    notes["errors"] = errors
    return Run(patrol, finished, time.monotonic() - started, seen, rejected, notes)


@pytest.fixture
def strangers(stranger_run: Run) -> Run:
    assert not stranger_run.notes["errors"], stranger_run.notes["errors"]
    stranger_run.assert_mission_done()
    return stranger_run


# -- the stranger's lines --------------------------------------------------------------------------------

def test_a_spoofed_land_order_is_rejected_unsigned(strangers):
    # The environment heard three forged orders: the spoofed LAND (unsigned), one replayed, one altered.
    assert rejected_by_bus(strangers.log("environment")) == {"unsigned": 2, "bad_mac": 1, "replay": 1}
    lands = [l for l in strangers.seen if " LAND " in l and l.split()[1] == "PATROL_ORDER"]
    assert all(l.split()[2] != "1000000" for l in lands)


def test_a_replayed_order_and_one_with_seq_1000000_are_rejected(strangers):
    env = strangers.log("environment")
    assert "rejected replay:" in env and "rejected bad_mac: wrong MAC" in env
    assert strangers.monitor_rejected["replay"] == 1


def test_a_plan_version_1000000000_giving_every_target_to_one_drone_is_rejected(strangers):
    journal = Journal(strangers.patrol.journal)
    try:
        plans = [r["line"] for r in journal.rows(direction="in", name=PLAN.name)]
    finally:
        journal.close()
    assert plans and not any(PLAN.parse(p).version == 1000000000 for p in plans)
    assert "PATROL_PLAN 1000000000" in strangers.log("reactive")  # logged as rejected, unsigned


def test_a_spoofed_task_result_success_is_rejected(strangers):
    env = strangers.log("environment")
    assert re.search(r"rejected unsigned: no trailer: 'patrol_payload PATROL_TASK_RESULT 1 ", env)


def test_a_spoofed_lost_ac_and_a_strangers_aircraft_die_lose_no_drone(strangers):
    victim = strangers.notes["victim"]
    assert re.search(rf"rejected unsigned: no trailer: 'patrol_env PATROL_EVENT 999 {victim} LOST_AC",
                     strangers.log("reactive"))
    assert f"aircraft {victim}: the ground station dropped it, but its telemetry goes on: kept" \
        in strangers.log("environment")
    assert "lost" not in strangers.log("launcher")


def test_three_spoofed_landed_are_rejected_and_the_drones_fly_on(strangers):
    reactive = strangers.log("reactive")
    for ac in (1, 2, 3):  # the verifier logs the first five of a burst: the plan, LOST_AC and these
        assert f"no trailer: 'patrol_env PATROL_EVENT {1000 + ac} {ac} LANDED" in reactive
    # Reactive agent: the plan, LOST_AC, three LANDED and the malformed line unsigned; the junk's trailer no trailer.
    assert rejected_by_bus(reactive) == {"unsigned": 1 + 1 + 3 + 1, "bad_mac": JUNK}


def test_a_fix_an_hour_ahead_is_rejected(strangers):
    ahead = re.findall(r"rejected \(time ahead, \d+ so far\): aircraft 1: (\d+\.\d) s, the clock is at (\d+\.\d) s",
                       strangers.log("environment"))
    assert [(t, c) for t, c in ahead if float(t) - float(c) > 3000] and len(ahead) == 1


def test_a_wind_of_1e308_is_rejected(strangers):
    assert len(re.findall(r"rejected \(wind, \d+ so far\): aircraft -: \S+ m/s, at most 1\d\.\d",
                          strangers.log("environment"))) == 1


def test_2000_junk_lines_are_rejected_and_counted(strangers):
    env = strangers.log("environment")
    assert "cur_block: 'junk" in env  # logged, at a bounded rate (core.count_rejection)
    [summary] = re.findall(r"lines rejected by the agent: (.+)", env)  # every one counted
    assert dict((r, int(n)) for r, n in (part.rsplit(" ", 1) for part in summary.split(", ")))["malformed"] == JUNK
    # The launcher's own count: the spoofed LAND, LOST_AC, three LANDED, the malformed line; the junk and
    # the altered order with a wrong trailer.
    assert strangers.monitor_rejected == {"unsigned": 1 + 1 + 3 + 1, "bad_mac": JUNK + 1, "replay": 1}


def test_a_malformed_patrol_event_is_rejected(strangers):
    assert "'patrol_env PATROL_EVENT 1 2'" not in strangers.log("launcher")  # not signed: never reached it
    assert strangers.patrol.malformed == 0


def test_forged_config_answers_naming_a_fifo_and_dev_null_are_refused(strangers):
    env = strangers.log("environment")
    assert re.search(r"aircraft 1: flight plan refused: .*fifo\.xml.*not a regular file", env), env[-3000:]
    assert re.search(r"aircraft 2: flight plan refused: .*/dev/null", env)
    assert len(re.findall(r"aircraft \d: flight plan .*flight_plan\.xml", env)) == 3  # then the server's, for all


def test_a_strangers_waypoint_move_is_detected_and_answered(strangers):
    ac, again = strangers.notes["waypoint"]
    alarm = rf"ALARM aircraft {ac}: waypoint \d+ is \d+ m from where we moved it"
    assert re.search(alarm, strangers.log("environment"))
    assert again.startswith(f"patrol_env MOVE_WAYPOINT {ac} ")


def test_a_strangers_jump_to_block_is_detected_and_answered(strangers):
    ac, jump = strangers.notes["jump"]
    assert re.search(rf"ALARM aircraft {ac}: jumped to Identify but in Scan", strangers.log("environment"))


def test_a_second_patrol_run_on_the_same_bus_is_refused(strangers):
    code, output, made = strangers.notes["second"]
    assert code == BUS_TAKEN and "already carries a patrol" in output and not made


# -- crashes ---------------------------------------------------------------------------------------------

CRASHES = ("deliberative", "reactive", "environment", "sim")


@pytest.fixture(scope="module")
def crash_run(tmp_path_factory) -> Run:
    """One mission in which each process is killed (SIGKILL) in turn, after every second success."""
    run_dir = tmp_path_factory.mktemp("crashes") / "run"
    patrol = Patrol(MISSION, "scenario0", "online", KILL_SPEED, free_bus(), run_dir)
    seen: list[str] = []
    done: set[str] = set()
    killed: dict[str, int] = {}
    started = time.monotonic()

    def successes_heard(n: int) -> Callable[[str], bool]:
        def enough(line: str) -> bool:
            seen.append(line)
            if line.split()[1] == EVENT.name:
                try:
                    e = EVENT.parse(line)
                except BadMessage:
                    return False
                if e.event == Event.SUCCESS:
                    done.add(e.target)
            return len(done) >= n
        return enough

    try:
        patrol.start()
        for n, agent in enumerate(CRASHES, 1):
            if watch(patrol, io.StringIO(), timeout=90, until=successes_heard(2 * n)):
                break  # the patrol came down first: the tests say which kill never happened
            killed[agent] = patrol.procs[agent].pid
            os.killpg(killed[agent], signal.SIGKILL)
        finished = watch(patrol, io.StringIO(), timeout=120, observer=lambda line, wall: seen.append(line))
    finally:
        patrol.stop()
    return Run(patrol, finished, time.monotonic() - started, seen, notes={"killed": killed})


@pytest.mark.parametrize("agent", CRASHES)
def test_kill_9_mid_mission(crash_run, agent):
    assert agent in crash_run.notes["killed"], "the patrol came down before this process was killed"
    crash_run.assert_mission_done()
    assert crash_run.patrol.restarts == dict.fromkeys(CRASHES, 1)
    assert f"the {agent} process stopped (exit code -9): started again (1/3)" in crash_run.log("launcher")
    if agent == "sim":
        assert "resumed from" in crash_run.log("sim")
