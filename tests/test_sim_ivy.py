"""``patrol sim`` in its own process on a real Ivy bus, seen and commanded by an external ivy-python agent."""

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from patrol.agents import protocol as P
from patrol.agents.bus import IvyBus, free_bus
from patrol.agents.environment.orders import commands
from patrol.agents.flightplan import read_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.sim.shell import AGENT_NAME
from patrol.sim.simulator import EPOCH
from tests.processes import ROOT, patrol_process

pytestmark = pytest.mark.bus  # real processes on a real Ivy bus

GROUND = r"^ground +(NEW_AIRCRAFT|FLIGHT_PARAM|NAV_STATUS|AP_STATUS|ENGINE_STATUS|WAYPOINT_MOVED|WIND)( .*|$)"


@pytest.fixture
def sim_process(tmp_path):
    """``patrol sim`` at 10x on a bus of its own; stopped (then killed if need be) whatever happens."""
    bus = free_bus()
    log = tmp_path / "sim.err"
    with patrol_process(["sim", "-b", bus, "--speed", "10", "--status", "0"], log) as proc:
        yield bus, proc, log


class Agent:
    """The external agent: subscribes, then reads the inbox with timeouts until a condition holds."""

    def __init__(self, bus: str):
        self.ivy = IvyBus("test_agent", bus)
        self.ivy.subscribe(GROUND)
        self.ivy.subscribe(r"^\S+ +ground +(AIRCRAFTS|CONFIG)( .*|$)")
        self.ivy.start()
        self.seen: list[str] = []

    def until(self, wanted, timeout: float = 20.0):
        """The first line (after those already read) for which ``wanted(line)`` is truthy."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.ivy.get(timeout=max(0.0, deadline - time.monotonic()))
            if line is None:
                break
            self.seen.append(line)
            got = wanted(line)
            if got:
                return got
        pytest.fail(f"not seen within {timeout} s; last lines: {self.seen[-5:]}")

    def send(self, line: str) -> None:
        assert self.ivy.send(line) > 0, f"nobody received {line!r}"


def _msg(definition, ac=None):
    def wanted(line):
        parts = line.split()
        if parts[1] == definition.name and (ac is None or parts[2] == str(ac)):
            return definition.parse(line)
    return wanted


def test_an_external_agent_sees_commands_and_watches_the_aircraft_fly(sim_process):
    bus, proc, log = sim_process
    mission = default_mission()
    agent = Agent(bus)
    try:
        assert agent.ivy.wait_for(AGENT_NAME, timeout=20), "the simulator never joined the bus"
        # The ground messages, with their fields as the real server has them.
        fp = agent.until(_msg(P.FLIGHT_PARAM, 1))
        assert len(agent.seen[-1].split()) == 2 + len(P.FLIGHT_PARAM.fields) == 16
        assert fp.unix_time >= EPOCH and fp.agl == 0.0 and fp.speed == 0.0
        assert (fp.lat, fp.long) == pytest.approx(mission.frame.to_latlon(mission.home.x, mission.home.y), abs=1e-6)
        nav = agent.until(_msg(P.NAV_STATUS, 1))
        assert len(nav) == len(P.NAV_STATUS.fields) and nav.cur_block == 0
        ap = agent.until(_msg(P.AP_STATUS, 1))
        assert (ap.ap_mode, ap.kill_mode, ap.gps_mode) == ("AUTO2", "OFF", "3D")
        engine = agent.until(_msg(P.ENGINE_STATUS, 1))
        assert engine.bat == pytest.approx(12.6)
        wind = agent.until(_msg(P.WIND, 1))
        assert wind.dir == pytest.approx(293.2, abs=0.1) and wind.wspeed == pytest.approx(mission.wind.speed)

        # Requests: the aircraft list, then the flight plan of aircraft 1.
        agent.send(P.format_request("test_agent", "77_1", P.AIRCRAFTS_REQ))
        aircraft = agent.until(lambda line: line.startswith("77_1 ") and P.parse_answer(line, P.AIRCRAFTS)[1])
        assert P.decode_list(aircraft.ac_list) == ["1", "2", "3"]
        agent.send(P.format_request("test_agent", "77_2", P.CONFIG_REQ, "1"))
        config = agent.until(lambda line: line.startswith("77_2 ") and P.parse_answer(line, P.CONFIG)[1])
        assert config.flight_plan.startswith("file://")
        plan = read_flight_plan(config.flight_plan.removeprefix("file://"))

        # Take-off: waypoints moved and echoed, a jump to Takeoff, then the exception to Standby.
        for line in commands("TOFF", 1, mission, mission.wind, mission.drone(1), plan, sender="test_agent"):
            agent.send(line)
        moved = agent.until(_msg(P.WAYPOINT_MOVED, 1))
        assert moved.wp_id in (plan.waypoint_id("CLIMB"), plan.waypoint_id("STDBY"))
        agent.until(lambda line: (m := _msg(P.NAV_STATUS, 1)(line)) and m.cur_block == plan.block_id("Takeoff"))
        agent.until(lambda line: (m := _msg(P.FLIGHT_PARAM, 1)(line)) and m.agl > 10)
        agent.until(lambda line: (m := _msg(P.NAV_STATUS, 1)(line)) and m.cur_block == plan.block_id("Standby"))

        # Move the eight's centre 400 m east of HOME, jump to Identify, watch it fly there.
        target = (mission.home.x + 400.0, mission.home.y)
        lat, lon = mission.frame.to_latlon(*target)
        wp = plan.waypoint_id("EIGHT_C")
        agent.send(P.MOVE_WAYPOINT.format(1, wp, lat, lon, 225.0, sender="test_agent"))
        echo = agent.until(lambda line: (m := _msg(P.WAYPOINT_MOVED, 1)(line)) and m.wp_id == wp and m)
        assert (echo.lat, echo.long) == pytest.approx((lat, lon), abs=2e-7)
        agent.send(P.JUMP_TO_BLOCK.format(1, plan.block_id("Identify"), sender="test_agent"))
        agent.until(lambda line: (m := _msg(P.NAV_STATUS, 1)(line)) and m.cur_block == plan.block_id("Identify"))

        def distance(m):
            return math.dist(mission.frame.to_xy(m.lat, m.long), target)

        start = distance(agent.until(_msg(P.FLIGHT_PARAM, 1)))
        near = agent.until(lambda line: (m := _msg(P.FLIGHT_PARAM, 1)(line)) and distance(m) < 100 and m, timeout=30)
        assert start > 250 and near.alt == pytest.approx(225.0, abs=2.0)

        # Bad input: logged and ignored; the simulator keeps publishing and the aircraft keeps flying.
        for line in ["test_agent JUMP_TO_BLOCK 9 2", "test_agent JUMP_TO_BLOCK 1 99", "test_agent JUMP_TO_BLOCK 1",
                     "test_agent MOVE_WAYPOINT 1 99 43.54 1.25 225", "test_agent MOVE_WAYPOINT 1 4 nan nan nan",
                     "test_agent DL_SETTING 1 0 abc"]:
            agent.send(line)
        before = agent.until(_msg(P.FLIGHT_PARAM, 1))
        after = agent.until(lambda line: (m := _msg(P.FLIGHT_PARAM, 1)(line))
                            and m.unix_time >= before.unix_time + 5 and m)
        assert after.speed > 10 and after.agl > 40
        nav = agent.until(_msg(P.NAV_STATUS, 1))
        assert nav.cur_block == plan.block_id("Identify")
        assert proc.poll() is None
    finally:
        agent.ivy.stop()
    proc.terminate()
    proc.wait(timeout=10)
    assert log.read_text().count("ignored") == 6


@pytest.mark.bus
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_stops_the_simulator_cleanly_and_leaves_no_folder(tmp_path, signum):
    """Stopped by a supervisor, ``patrol sim`` leaves the bus and removes its patrol-sim-* folder."""
    bus, tmp = free_bus(), tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "patrol", "sim", "-b", bus, "--status", "0"], cwd=ROOT,
                            env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    peer = IvyBus("test_agent", bus)
    peer.start()
    try:
        assert peer.wait_for(AGENT_NAME, timeout=20), "the simulator never joined the bus"
        assert any(p.name.startswith("patrol-sim-") for p in tmp.iterdir())  # its folder, while it runs
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=20)
    finally:
        peer.stop()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, out
    assert "patrol sim: stopped" in out and "Traceback" not in out
    assert list(tmp.iterdir()) == []
