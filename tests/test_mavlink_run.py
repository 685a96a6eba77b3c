"""MAVLink end to end (docs/mavlink.md, "End to end"): ``patrol run --link mavlink``, and bad frames
at both ends of the link -- the environment's adapter and the simulator's vehicles -- counted, logged
a few times, and never a crash."""

import logging
import os
import re
import signal
import socket
import threading
from collections import Counter

import pytest

from patrol.agents import mavmission as mm
from patrol.agents.bus import free_bus
from patrol.agents.environment.core import Environment
from patrol.agents.environment.mavlink import LINE, MavlinkLink, mission_items
from patrol.agents.environment.tracker import Command
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.mavmission import Count, Item, ItemMessage, Request, Result, mavlink
from patrol.agents.mission import Kind
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import ENVIRONMENT, EVENT, ORDER
from patrol.agents.reactive.journal import Journal
from patrol.agents.timing import survey_of
from patrol.agents.vocabulary import Event, Order
from patrol.bench.instances import generate
from patrol.bench.latency import Stamps, Tap
from patrol.launch import DONE, exit_code, launch, mavlink_pair
from patrol.runner import run_mission
from patrol.sim.mavlink import Vehicles, shape_of
from patrol.sim.scenario import load_scenario
from patrol.sim.simulator import Simulator
from tests.test_launcher import Launcher, _agent_pid, _processes_of, _successes

GCS = mm.parser(255, 190)
TOLERANCE = 0.05
TIMED_SPEED = 20.0
"""The speed of runs whose times are compared with the in-process run's: each upload's round trips
(tens of ms of wall time, more on a loaded machine) are that many times longer in mission time, and
at x50 a busy machine moved the reactive agent's decisions (a drone 18 s late, another route)."""
"""Per-drone mission times over MAVLink within 5 % of the in-process (Ivy) run's."""


def corrupt(frame: bytes) -> bytes:
    bad = bytearray(frame)
    bad[-2] ^= 0x55  # the CRC
    return bytes(bad)


def unknown_message(frame: bytes) -> bytes:
    bad = bytearray(frame)
    bad[7:10] = b"\xf0\xff\x00"  # a message id no dialect has
    return bytes(bad)


def bad_frames(system: int) -> dict[str, bytes]:
    """One datagram for each reason a frame is refused, as if from ``system``."""
    beat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 10,
                                             mavlink.MAV_STATE_ACTIVE, 3).pack(mm.parser(system, 1))
    return {"bad frame": corrupt(beat), "truncated": beat[:8], "unknown message": unknown_message(beat),
            "unknown system": mavlink.MAVLink_heartbeat_message(1, 3, 0, 10, 4, 3).pack(mm.parser(99, 1))}


# -- in-process: the environment's adapter ----------------------------------------------------------

class Clock:
    def __init__(self) -> None:
        self.wall = 0.0

    def __call__(self) -> float:
        return self.wall


def heard(env: Environment, data: bytes) -> list[str]:
    return env.handle(f"{LINE} 10.0.0.1:5000 {data.hex()}", 0.0)


def frames_of(lines: list[str]) -> list:
    """The MAVLink messages in the environment's datagram lines."""
    return [m for line in lines if line.startswith(LINE)
            for m in mm.datagram(mm.parser(0, 0), bytes.fromhex(line.split()[2]))[0]]


def vehicle_one(env: Environment) -> mm.mavlink.MAVLink:
    """Drone 1 heard by its heartbeat, timed and placed: the adapter knows it."""
    codec = mm.parser(1, 1)
    m = env.mission
    lat, lon = m.frame.to_latlon(m.home.x, m.home.y)
    for msg in (mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                  0, 10, mavlink.MAV_STATE_STANDBY, 3),
                mavlink.MAVLink_system_time_message(1_700_000_000_000_000, 1000),
                mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND),
                mavlink.MAVLink_global_position_int_message(1000, int(lat * 1e7), int(lon * 1e7),
                                                            int(m.ground_alt * 1000), 0, 0, 0, 0, 0)):
        heard(env, msg.pack(codec))
    return codec


def test_the_adapter_counts_and_logs_each_bad_frame_and_a_flood_logs_few_lines(caplog):
    env = Environment(default_mission(), link="mavlink")
    link: MavlinkLink = env.links["mavlink"]  # type: ignore[assignment]
    link.clock = Clock()
    vehicle_one(env)
    assert 1 in link.vehicles and link.rejected == {}
    with caplog.at_level(logging.WARNING, logger="patrol.environment"):
        for reason, data in bad_frames(1).items():
            assert heard(env, data) == [], reason
            assert link.rejected[reason] == 1, reason
        for _ in range(2000):  # a flood of bad CRCs
            heard(env, bad_frames(1)["bad frame"])
    assert link.rejected["bad frame"] == 2001
    flood_lines = [r for r in caplog.records if "rejected (bad frame)" in r.getMessage()]
    assert len(flood_lines) == 10 + 2000 // 100  # the first 10, then one in 100
    for reason in ("truncated", "unknown message", "unknown system"):
        assert any(f"rejected ({reason})" in r.getMessage() for r in caplog.records), reason
    # A malformed datagram line is the core's to count, not a crash either.
    assert env.handle(f"{LINE} 10.0.0.1:5000 not-hex", 0.0) == [] and env.rejected["malformed"] == 1


def test_a_request_for_an_item_out_of_range_fails_the_upload_which_is_sent_again():
    env = Environment(default_mission(), link="mavlink")
    link: MavlinkLink = env.links["mavlink"]  # type: ignore[assignment]
    link.clock = Clock()
    codec = vehicle_one(env)
    assert link.carries_out(1)
    order = ORDER.format(1, 1, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0)
    [count] = [m for m in frames_of(env.handle(order, 0.0)) if m.get_type() == "MISSION_COUNT"]
    out = frames_of(heard(env, mm.to_wire(Request(count.count + 5), (255, 190)).pack(codec)))
    refused = [m for m in out if m.get_type() == "MISSION_ACK"]
    assert [m.type for m in refused] == [Result.INVALID_SEQUENCE]
    assert link.failed["upload"] == 1
    assert [m.count for m in out if m.get_type() == "MISSION_COUNT"] == [count.count]  # uploaded again
    # An item out of range sent to us while we upload is no transition of ours: ignored, counted.
    item = Item(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=int(95e7), y=0)
    assert heard(env, mm.to_wire(ItemMessage(item), (255, 190)).pack(codec)) == []
    assert link.vehicles[1].upload.transfer.ignored == 1


# -- in-process: the simulator's vehicles ----------------------------------------------------------

@pytest.fixture
def vehicles(tmp_path) -> Vehicles:
    m = default_mission()
    return Vehicles(Simulator(m, None, write_flight_plan(m, tmp_path / "fp.xml")), clock=Clock())


def answers(vehicles: Vehicles, data: bytes) -> list:
    return [m for f in vehicles.receive(data) for m in mm.datagram(mm.parser(0, 0), f)[0]]


def test_the_vehicles_count_and_log_each_bad_frame_and_a_flood_logs_few_lines(vehicles, caplog):
    count = mm.to_wire(Count(2), (1, 1)).pack(GCS)
    with caplog.at_level(logging.WARNING, logger="patrol.sim"):
        for reason, data in {"bad frame": corrupt(count), "truncated": count[:9],
                             "unknown message": unknown_message(count),
                             "unknown system": mm.to_wire(Count(2), (77, 1)).pack(GCS)}.items():
            assert vehicles.receive(data) == [], reason
            assert vehicles.rejected[reason] == 1, reason
        for _ in range(1000):
            vehicles.receive(unknown_message(count))
    assert vehicles.rejected["unknown message"] == 1001
    assert len([r for r in caplog.records if "rejected (unknown message)" in r.getMessage()]) == 10 + 1000 // 100
    assert [m.get_type() for m in answers(vehicles, count)] == ["MISSION_REQUEST_INT"]  # still serving


@pytest.mark.parametrize("x,y,result", [(int(95e7), 0, Result.INVALID_PARAM5_X),
                                        (int(43e7), int(-181e7), Result.INVALID_PARAM6_Y)])
def test_an_item_out_of_range_ends_the_upload_refused_and_the_mission_unchanged(vehicles, x, y, result):
    before = list(vehicles.vehicles[1].mission)
    assert [m.seq for m in answers(vehicles, mm.to_wire(Count(2), (1, 1)).pack(GCS))] == [0]
    far = Item(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=x, y=y)
    [ack] = answers(vehicles, mm.to_wire(ItemMessage(far), (1, 1)).pack(GCS))
    assert ack.get_type() == "MISSION_ACK" and ack.type == result
    assert vehicles.rejected["item out of range"] == 1 and vehicles.vehicles[1].mission == before
    # The next item of that closed upload is a stray, counted; a new upload is served.
    near = Item(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=int(43e7), y=int(1e7))
    assert vehicles.receive(mm.to_wire(ItemMessage(near), (1, 1)).pack(GCS)) == []
    assert vehicles.rejected["stray mission message"] == 1


def test_a_survey_flown_from_its_sweeps_covers_its_targets_rectangle(tmp_path):
    # Generated targets' widths are no multiples of their grid: the sweeps alone end the survey on
    # the grid, and the payload would name no target (the scan counted as failed, planned again).
    m = generate("MAV20-60", 0)
    sim = Simulator(m, None, write_flight_plan(m, tmp_path / "fp.xml"))
    scans = [t for t in m.targets if t.kind is Kind.SCAN]
    assert any(abs(t.ne.x - t.sw.x - survey_of(t).grid * len(survey_of(t).sweeps)) > 5.0 for t in scans)  # the case
    for t in scans:
        lines = shape_of(mission_items(Command(1, Order.SCAN, m.wind, t), m, m.drone(1), None).items, sim, 1).lines
        corners = [m.frame.to_xy(float(w[4]), float(w[5])) for w in (line.split() for line in lines)
                   if w[1] == "MOVE_WAYPOINT"]
        assert corners[0] == pytest.approx((t.sw.x, t.sw.y), abs=1.0), t.id
        assert corners[1] == pytest.approx((t.ne.x, t.ne.y), abs=1.0), t.id


# -- real processes: patrol run --link mavlink -------------------------------------------------------

@pytest.mark.bus
def test_scenario0_over_mavlink_does_every_target_in_the_in_process_runs_times(tmp_path):
    # The reactive mode: no planner racing the clock, so both runs take the same decisions and the
    # comparison measures the link (the online planner's plan depends on the CPU it is given).
    m = default_mission()
    ivy = run_mission(m, load_scenario("scenario0", m), "reactive")
    out = tmp_path / "out.txt"
    with open(out, "w") as shown:
        outcome = launch(m, "scenario0", "reactive", TIMED_SPEED, free_bus(), tmp_path / "run", out=shown,
                         link="mavlink")
    assert outcome.finished and outcome.left == [] and exit_code(outcome) == DONE, out.read_text()
    for drone, t in ivy.drone_times.items():
        assert t is not None and outcome.drone_times[drone] == pytest.approx(t, rel=TOLERANCE), (drone, t)
    assert "over MAVLink" in (tmp_path / "run" / "launcher.log").read_text()


@pytest.mark.bus
def test_a_flood_of_bad_frames_at_the_environment_is_counted_and_the_patrol_flies_on(tmp_path):
    m = default_mission()
    endpoints = mavlink_pair()
    port = int(endpoints[1].rpartition(":")[2])
    flooded = threading.Event()

    def flood(line: str, received: float) -> None:
        if flooded.is_set() or line.split()[1] != EVENT.name or EVENT.parse(line).event != Event.FLYING:
            return
        flooded.set()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(200):
                for data in bad_frames(1).values():
                    s.sendto(data, ("127.0.0.1", port))
    with open(tmp_path / "out.txt", "w") as shown:
        outcome = launch(m, "scenario0", "reactive", 50.0, free_bus(), tmp_path / "run", out=shown,
                         observer=flood, link="mavlink", endpoints=endpoints)
    assert flooded.is_set()
    assert outcome.finished and outcome.left == [], (tmp_path / "out.txt").read_text()
    launcher = (tmp_path / "run" / "launcher.log").read_text()
    assert "restarts deliberative 0, reactive 0, environment 0, sim 0" in launcher  # nobody crashed
    log = (tmp_path / "run" / "environment.log").read_text()
    # The run signs its frames: a well-formed frame of an unknown system, unsigned, is refused as unsigned
    # before its system is looked at (docs/mavlink.md, "Signing").
    for reason in ("bad frame", "truncated", "unknown message", "unsigned"):
        assert f"rejected ({reason})" in log, reason
    assert log.count("rejected (bad frame)") <= 10 + 200 // 100  # the flood logged a few times only


# -- the latency bench's relay ---------------------------------------------------------------------

def test_the_bench_relay_forwards_both_ways_and_stamps_each_vehicles_accepted_mission():
    stamps = Stamps()
    stamps.observe(EVENT.format(4, 2, Event.READY, "-", 1.0, sender=ENVIRONMENT), 0.0)
    with Tap(stamps) as tap, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground:
        ground.bind(tap.ground)
        for s in (vehicle, ground):
            s.settimeout(5.0)
        accepted = mm.to_wire(mm.Ack(Result.ACCEPTED), (255, 190)).pack(mm.parser(2, 1))
        refused = mm.to_wire(mm.Ack(Result.DENIED), (255, 190)).pack(mm.parser(3, 1))
        for data in (refused, accepted):
            vehicle.sendto(data, ("127.0.0.1", tap.port))
            assert ground.recvfrom(65535)[0] == data
        answer = mm.to_wire(Count(3), (2, 1)).pack(GCS)
        ground.sendto(answer, ("127.0.0.1", tap.port))
        assert vehicle.recvfrom(65535)[0] == answer  # back to the vehicles, wherever they sent from
    assert list(stamps.accepted) == [2]  # drone 3's refusal is no mission accepted
    assert stamps.to_accepted(2, 4) is not None and stamps.to_accepted(2, 5) is None


# -- patrol run --link mavlink as a process: restarts, exit codes, signals --------------------------

@pytest.fixture
def mavlink_run(tmp_path):
    """``patrol run --link mavlink`` as a process; it and every process of its run stopped at the end."""
    made = []

    def start(*args: str):
        made.append(Launcher(tmp_path / f"run{len(made)}", "--link", "mavlink", *args))
        return made[-1]
    yield start
    for launched in made:
        launched.kill()


@pytest.mark.bus
def test_over_mavlink_a_killed_agent_comes_back_and_the_run_exits_done(mavlink_run):
    run = mavlink_run("--speed", "15")
    run.wait_for("aircraft over MAVLink")
    for n, agent in enumerate(("environment", "reactive", "deliberative"), 1):
        run.wait_for(" SUCCESS ", count=2 * n)
        os.kill(_agent_pid(run.run_dir, agent), signal.SIGKILL)
        run.wait_for(f"the {agent} process stopped (exit code -9): started again (1/3)")
    assert run.finish() == DONE, run.output
    assert set(_successes(run.run_dir).values()) == {1} and len(_successes(run.run_dir)) == 10  # each once
    assert _processes_of(run.run_dir) == {}


@pytest.mark.bus
def test_over_mavlink_a_killed_simulator_resumes_its_vehicles_from_its_state_file(mavlink_run):
    run = mavlink_run("--speed", "15")
    run.wait_for(" SUCCESS ", count=2)  # the vehicles in the air, missions of ours flying
    os.kill(_agent_pid(run.run_dir, "sim"), signal.SIGKILL)
    run.wait_for("the sim process stopped (exit code -9): started again (1/3)")
    assert run.finish() == DONE, run.output
    log = (run.run_dir / "sim.log").read_text()
    resumed = float(re.search(r"resumed from \S+ at t=([0-9.]+) s", log).group(1))
    assert resumed > 0  # not started over: on the ground, every vehicle would have said READY again
    assert _events(run.run_dir, Event.READY) == {d.id: 1 for d in default_mission().drones}
    assert set(_successes(run.run_dir).values()) == {1} and len(_successes(run.run_dir)) == 10  # each once
    assert _processes_of(run.run_dir) == {}


def _events(run_dir, event: Event) -> Counter[int]:
    """How many times the journal says each drone had ``event`` (each once: repeats share their seq)."""
    journal = Journal(run_dir / "journal.sqlite")
    try:
        said = [EVENT.parse(row["line"]) for row in journal.rows(direction="in", name=EVENT.name)]
    finally:
        journal.close()
    return Counter(ac for ac, _ in {(e.ac_id, e.seq) for e in said if e.event == event})


@pytest.mark.bus
def test_over_mavlink_sigterm_stops_every_process(mavlink_run):
    run = mavlink_run("--speed", "20")
    run.wait_for("FLYING")
    run.proc.send_signal(signal.SIGTERM)
    assert run.finish(timeout=30) == 128 + signal.SIGTERM, run.output
    assert _processes_of(run.run_dir) == {}
