"""The MAVLink link: the mission protocol's state machine, the simulator's vehicles and the
environment's adapter, in-process and over loopback UDP (docs/mavlink.md)."""

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from patrol.agents import mavmission as mm
from patrol.agents.environment.core import Environment
from patrol.agents.environment.mavlink import GCS, LINE, MavlinkLink, mission_items
from patrol.agents.environment.tracker import Command
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.mavmission import Ack, Count, Item, ItemMessage, Request, Result, State, mavlink
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT, ORDER
from patrol.agents.vocabulary import Event, Order
from patrol.bench.instances import generate
from patrol.sim.mavlink import Vehicles, shape_of
from patrol.sim.shell import save_state
from patrol.sim.simulator import Simulator
from tests.ground import Ground
from tests.processes import ROOT, free_udp_port, patrol_process

VEHICLE, OTHER = (1, 1), (2, 1)


def items(n: int) -> list[Item]:
    return [Item(i, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=i, y=i, z=50.0)
            for i in range(n)]


# -- the state machine, driven directly ------------------------------------------------------------

@pytest.fixture
def visited(monkeypatch):
    """Every (role, state, input) the machines go through in a test."""
    seen: set = set()
    go = mm.Transfer._go  # noqa: SLF001 (recording the transitions taken)

    def record(self, what):
        seen.add((self.role, self.state, what))
        go(self, what)
    monkeypatch.setattr(mm.Transfer, "_go", record)
    return seen


def test_every_transition_of_the_table_is_taken(visited):
    # An upload end to end, both sides, with a lost item and a stray one.
    s = mm.Sender(VEHICLE, items(3), 0.0)
    r = mm.Receiver(GCS, 0.0)
    assert s.start(0.0) == [Count(3)]
    assert r.begin(3, 0.0) == [Request(0)]
    assert s.receive(VEHICLE, Request(0), 0.0) == [ItemMessage(items(3)[0])]
    assert r.receive(GCS, ItemMessage(items(3)[0]), 0.0) == [Request(1)]
    assert r.tick(0.1) == []  # not yet
    assert r.tick(0.3) == [Request(1)]  # item 1 lost: asked again
    assert r.receive(GCS, ItemMessage(items(3)[2]), 0.3) == [Request(1)]  # out of order: asked again
    assert s.tick(2.0) == [ItemMessage(items(3)[0])]  # the sender's last message again, after its time-out
    r.receive(GCS, ItemMessage(items(3)[1]), 0.4)
    assert r.receive(GCS, ItemMessage(items(3)[2]), 0.5) == [Ack(Result.ACCEPTED)]
    assert r.state is State.DONE and r.items == items(3)
    assert s.receive(VEHICLE, Ack(Result.ACCEPTED), 0.5) == [] and s.state is State.DONE
    # A refused upload, a cancelled one, and both sides giving up.
    s2 = mm.Sender(VEHICLE, items(2), 0.0)
    s2.start(0.0)
    s2.receive(VEHICLE, Ack(Result.NO_SPACE), 0.0)
    assert s2.state is State.FAILED and s2.result is Result.NO_SPACE
    r2 = mm.Receiver(GCS, 0.0)
    r2.begin(2, 0.0)
    r2.receive(GCS, Ack(Result.OPERATION_CANCELLED), 0.0)
    assert r2.state is State.FAILED
    r3 = mm.Receiver(GCS, 0.0, retries=2)
    r3.begin(2, 0.0)
    assert r3.tick(1.0) == [Request(0)] and r3.tick(2.0) == [Request(0)]
    assert r3.tick(3.0) == [Ack(Result.OPERATION_CANCELLED)] and r3.state is State.FAILED
    s3 = mm.Sender(VEHICLE, items(1), 0.0, retries=0)
    s3.start(0.0)
    assert s3.tick(5.0) == [] and s3.state is State.FAILED
    # An empty mission, an item the receiver refuses.
    assert mm.Receiver(GCS, 0.0).begin(0, 0.0) == [Ack(Result.ACCEPTED)]
    r4 = mm.Receiver(GCS, 0.0, check=lambda item: Result.INVALID_PARAM5_X)
    r4.begin(1, 0.0)
    assert r4.receive(GCS, ItemMessage(items(1)[0]), 0.0) == [Ack(Result.INVALID_PARAM5_X)]
    assert r4.state is State.FAILED
    assert visited == set(mm.TRANSITIONS)


def test_a_wrong_sysid_is_ignored_and_a_bad_request_refused():
    s = mm.Sender(VEHICLE, items(2), 0.0)
    s.start(0.0)
    assert s.receive(OTHER, Request(0), 0.0) == [] and s.ignored == 1  # another vehicle's request
    assert s.receive(VEHICLE, Request(7), 0.0) == [Ack(Result.INVALID_SEQUENCE)]
    assert s.state is State.FAILED
    r = mm.Receiver(VEHICLE, 0.0)
    assert r.receive(VEHICLE, ItemMessage(items(1)[0]), 0.0) == [] and r.ignored == 1  # no count yet: no transition
    with pytest.raises(ValueError, match="numbered"):
        mm.Sender(VEHICLE, items(3)[1:], 0.0)


def test_messages_travel_as_pymavlink_frames_and_bad_ones_are_named():
    codec, reader = mm.parser(255, 190), mm.parser(0, 0)
    for message in (Count(4), Request(2), Ack(Result.DENIED), ItemMessage(items(3)[2])):
        frame = mm.to_wire(message, (3, 1)).pack(codec)
        [msg], bad = mm.datagram(reader, frame)
        assert bad == [] and mm.from_wire(msg) == message and msg.target_system == 3
    frame = bytearray(mm.to_wire(Count(4), (3, 1)).pack(codec))
    frame[-1] ^= 0xFF
    assert mm.datagram(reader, bytes(frame))[1][0] == "bad frame"
    assert mm.datagram(reader, bytes(frame[:8]))[1] == ["truncated"]
    unknown = bytearray(mm.to_wire(Count(4), (3, 1)).pack(codec))
    unknown[7:10] = b"\xf0\xff\x00"
    assert mm.datagram(reader, bytes(unknown))[1] == ["unknown message"]
    assert mm.datagram(reader, mm.to_wire(Count(1), (3, 1)).pack(codec))[1] == []  # nothing kept from before


# -- the simulated vehicles and the environment's adapter, in-process ------------------------------

class Patrol:
    """The simulator's vehicles and an environment, their datagrams handed over directly, on one clock."""

    def __init__(self, tmp: Path) -> None:
        self.mission = default_mission()
        self.sim = Simulator(self.mission, None, write_flight_plan(self.mission, tmp / "fp.xml"))
        self.wall = 0.0
        self.vehicles = Vehicles(self.sim, clock=lambda: self.wall)
        self.env = Environment(self.mission, link="mavlink")
        self.env.links["mavlink"].clock = lambda: self.wall
        self.events: list = []
        self.sent_to: list[int] = []
        self.seq = 0
        self.t = 0.0
        self._lines(self.env.start(0.0))

    def _lines(self, lines: list[str]) -> None:
        for _ in range(100):
            back: list[bytes] = []
            for line in lines:
                if line.startswith(LINE):
                    data = bytes.fromhex(line.split()[2])
                    self.sent_to += [m.target_system for m in mm.datagram(mm.parser(0, 0), data)[0]
                                     if hasattr(m, "target_system")]
                    back += self.vehicles.receive(data)
                elif line.split()[1] == EVENT.name:
                    self.events.append(EVENT.parse(line))
            if not back:
                return
            lines = [x for f in back for x in self.env.handle(f"{LINE} 10.0.0.1:5000 {f.hex()}", self.t)]

    def order(self, ac: int, order: Order, target: str = "-") -> None:
        self.seq += 1
        lat = lon = 0.0
        if target != "-":
            c = self.mission.target(target).center
            lat, lon = self.mission.frame.to_latlon(c.x, c.y)
        self._lines(self.env.handle(ORDER.format(self.seq, ac, order, target, lat, lon, 0, 0, 0, self.t), self.t))

    def fly_until(self, done, limit: float) -> None:
        while self.t < limit and not done():
            self.t += 0.1
            self.wall += 0.1
            frames = [f for _, f in self.vehicles.advance(self.t)]
            lines = [x for f in frames for x in self.env.handle(f"{LINE} 10.0.0.1:5000 {f.hex()}", self.t)]
            self._lines(lines + self.env.tick(self.t))

    def saw(self, ac: int, event: Event) -> bool:
        return any(e.ac_id == ac and e.event == event for e in self.events)


def test_an_eight_is_flown_from_take_off_to_landing_and_no_mission_reaches_another_vehicle(tmp_path):
    p = Patrol(tmp_path)
    p.fly_until(lambda: p.saw(2, Event.READY), 5.0)
    p.order(2, Order.TOFF)
    p.fly_until(lambda: p.saw(2, Event.FLYING), 120.0)
    p.order(2, Order.EIGHT, "T1")
    p.fly_until(lambda: p.saw(2, Event.SUCCESS), 400.0)
    success = next(e for e in p.events if e.event == Event.SUCCESS)
    assert success.target == "T1"  # the payload's verdict, relayed by the vehicle
    p.order(2, Order.LAND)
    p.fly_until(lambda: p.saw(2, Event.LANDED), 700.0)
    assert p.saw(2, Event.LANDED)
    assert set(p.sent_to) == {2}  # every mission message addressed to the drone ordered
    assert [i.seq for i in p.vehicles.vehicles[1].mission] == [0]  # the others' missions untouched
    assert p.env.links["mavlink"].failed == {} and p.env.links["mavlink"].rejected == {}


@pytest.mark.parametrize("order,target,shape", [(Order.TOFF, None, "take-off"), (Order.EIGHT, "T2", "eight"),
                                                 (Order.DROP, "D1", "drop"), (Order.SCAN, "S1", "survey"),
                                                 (Order.LAND, None, "landing")])
def test_each_order_is_a_mission_the_vehicle_flies_with_the_plans_block(tmp_path, order, target, shape):
    m = default_mission()
    sim = Simulator(m, None, write_flight_plan(m, tmp_path / "fp.xml"))
    planned = mission_items(Command(1, order, m.wind, m.target(target) if target else None), m, m.drone(1), None)
    assert planned.items[0].seq == 0 and set(planned.stages) == set(range(1, len(planned.items)))
    flown = shape_of(planned.items, sim, 1)
    assert flown.name == shape
    assert flown.lines[-1].split()[1] == "JUMP_TO_BLOCK"
    if order is Order.SCAN:  # the survey's own rectangle comes back from its sweeps
        moved = [line.split() for line in flown.lines if line.split()[1] == "MOVE_WAYPOINT"]
        sw = m.frame.to_latlon(m.target("S1").sw.x, m.target("S1").sw.y)
        assert float(moved[0][4]) == pytest.approx(sw[0], abs=1e-6)


def test_bad_frames_unknown_systems_and_items_out_of_range_are_counted_not_raised(tmp_path):
    p = Patrol(tmp_path)
    gcs = mm.parser(255, 190)
    good = mm.to_wire(Count(2), (1, 1)).pack(gcs)
    corrupt = bytearray(good)
    corrupt[-2] ^= 0x55
    assert p.vehicles.receive(bytes(corrupt)) == []
    assert p.vehicles.receive(good[:7]) == []
    assert p.vehicles.receive(mm.to_wire(Count(2), (77, 1)).pack(gcs)) == []
    [request] = mm.datagram(mm.parser(0, 0), p.vehicles.receive(good)[0])[0]
    assert request.get_type() == "MISSION_REQUEST_INT" and request.target_system == 255
    far = Item(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=int(95e7), y=0)
    [ack] = mm.datagram(mm.parser(0, 0), p.vehicles.receive(mm.to_wire(ItemMessage(far), (1, 1)).pack(gcs))[0])[0]
    assert ack.get_type() == "MISSION_ACK" and ack.type == Result.INVALID_PARAM5_X
    for _ in range(2000):  # a flood
        p.vehicles.receive(bytes(corrupt))
    assert p.vehicles.rejected["bad frame"] == 2001
    assert p.vehicles.rejected["truncated"] == 1 and p.vehicles.rejected["unknown system"] == 1
    assert p.vehicles.rejected["item out of range"] == 1
    link: MavlinkLink = p.env.links["mavlink"]  # type: ignore[assignment]
    assert link.handle(f"{LINE} 1.2.3.4:5 {bytes(corrupt).hex()}") == ([], [])
    stranger = mavlink.MAVLink_heartbeat_message(1, 3, 0, 10, 4, 3).pack(mm.parser(99, 1))
    assert link.handle(f"{LINE} 1.2.3.4:5 {stranger.hex()}") == ([], [])
    assert link.rejected["bad frame"] == 1 and link.rejected["unknown system"] == 1


def _heard(frames: list[bytes]) -> list[dict]:
    """What the frames say (their fields: a new codec numbers its frames from 0 again)."""
    return [m.to_dict() for f in frames for m in mm.datagram(mm.parser(0, 0), f)[0]]


def test_vehicles_resumed_from_the_state_file_are_where_they_were_and_fly_on_as_the_first_would(tmp_path):
    p = Patrol(tmp_path)
    p.fly_until(lambda: p.saw(2, Event.READY), 5.0)
    p.order(2, Order.TOFF)
    p.fly_until(lambda: p.saw(2, Event.FLYING), 120.0)
    p.order(2, Order.DROP, "D1")
    p.fly_until(lambda: p.saw(2, Event.SUCCESS), 400.0)
    p.order(2, Order.EIGHT, "T1")  # under way when the simulator dies
    p.fly_until(lambda: False, p.t + 20.0)
    p.vehicles.save(tmp_path / "state")
    (tmp_path / "again").mkdir()  # a restarted simulator writes its flight plan elsewhere
    sim = Simulator(p.mission, None, write_flight_plan(p.mission, tmp_path / "again" / "fp.xml"))
    second = Vehicles(sim, clock=lambda: p.wall)
    second.resume(tmp_path / "state")
    first, again = p.vehicles.vehicles[2], second.vehicles[2]
    assert (again.mode, again.mission, again.seq, again.shape) == (first.mode, first.mission, first.seq, first.shape)
    assert again.shape is not None and again.shape.name == "eight" and again.mode == 10  # AUTO, flying the order
    flown, resumed = p.sim.aircraft["2"].aircraft, sim.aircraft["2"].aircraft
    assert (resumed.air.x, resumed.air.y, resumed.air.alt) == (flown.air.x, flown.air.y, flown.air.alt)
    assert resumed.balls == flown.balls == p.mission.drone(2).balls - 1  # the ball dropped stays dropped
    later = p.t + 60.0
    assert _heard([f for _, f in second.advance(later)]) == _heard([f for _, f in p.vehicles.advance(later)])
    assert sim.journal == p.sim.journal


def test_a_state_file_of_another_simulator_is_refused_with_a_clear_error(tmp_path):
    p = Patrol(tmp_path)
    save_state(p.sim, tmp_path / "ivy")  # the Ivy simulator's: no vehicles in it
    with pytest.raises(ValueError, match="the simulator on Ivy, not of MAVLink vehicles"):
        Vehicles(Simulator(p.mission, None, tmp_path / "fp.xml")).resume(tmp_path / "ivy")
    p.vehicles.save(tmp_path / "state")
    other = generate("MAV3-5", 0)
    with pytest.raises(ValueError, match="not the state of this simulator"):
        Vehicles(Simulator(other, None, write_flight_plan(other, tmp_path / "other.xml"))).resume(tmp_path / "state")


def test_patrol_sim_resumes_a_state_file_on_its_own_link_only(tmp_path):
    m = default_mission()
    sim = Simulator(m, None, write_flight_plan(m, tmp_path / "fp.xml"))
    Vehicles(sim).save(tmp_path / "vehicles")
    save_state(sim, tmp_path / "ivy")
    for args, said in ((["--resume", str(tmp_path / "vehicles")], "is the state of MAVLink vehicles"),
                       (["--link", "mavlink", "--insecure", "--resume", str(tmp_path / "ivy")],
                        "is the state of the simulator on Ivy")):
        done = subprocess.run([sys.executable, "-m", "patrol", "sim", "--duration", "1", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and said in done.stderr and "Traceback" not in done.stderr


# -- serving transfers before telemetry (the FLYING burst of the latency bench) -----------------------

def test_a_datagrams_header_tells_a_transfers_frame_from_the_rest():
    for key in (None, bytes(range(32))):
        gcs = mm.parser(255, 190, key)
        request = mm.to_wire(Request(3), VEHICLE).pack(gcs)
        assert mm.is_transfer(request) and mm.is_transfer(mm.to_wire(ItemMessage(items(1)[0]), VEHICLE).pack(gcs))
        assert not mm.is_transfer(request[:-1]) and not mm.is_transfer(request + request)  # cut, or two frames
        beat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(gcs)
        assert not mm.is_transfer(beat) and not mm.is_transfer(b"") and not mm.is_transfer(b"\xfe" + request[1:])


def test_the_environments_inbox_serves_ivy_lines_and_transfers_before_telemetry_each_in_order():
    from patrol.agents.environment.mavlink import Inbox

    vehicle = mm.parser(1, 1)
    fix = mavlink.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0).pack(vehicle)
    request = mm.to_wire(Request(0), GCS).pack(vehicle)
    lines = [f"{LINE} 10.0.0.1:5000 {fix.hex()}", f"{LINE} 10.0.0.1:5000 {request.hex()}",
             "patrol_reactive PATROL_ORDER 1 1 EIGHT", f"{LINE} 10.0.0.1:5000 {fix[:-3].hex()}",
             f"{LINE} 10.0.0.1:5000 zz"]
    inbox = Inbox()
    for n, line in enumerate(lines):
        inbox.put((float(n), line))
    assert inbox.qsize() == 5
    assert [inbox.get_nowait()[0] for _ in range(5)] == [1.0, 2.0, 0.0, 3.0, 4.0]


def test_the_environments_thread_reads_datagrams_itself_and_is_woken_by_ivy_lines():
    from patrol.agents.bus import free_bus
    from patrol.agents.environment.mavlink import MavlinkBus

    port = free_udp_port()
    bus = MavlinkBus("patrol_env", free_bus(), f"udpin:127.0.0.1:{port}")  # Ivy not started: the socket only
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
            vehicle.sendto(b"\x01\x02", ("127.0.0.1", port))
            received, line = bus.get_stamped(timeout=5.0)
            assert line == f"{LINE} 127.0.0.1:{vehicle.getsockname()[1]} 0102" and bus.waiting() == 0
        timer = threading.Timer(0.2, bus.receive, ("patrol_reactive PATROL_ORDER 1",))
        timer.start()
        started = time.monotonic()
        assert bus.get(timeout=10.0) == "patrol_reactive PATROL_ORDER 1"
        assert time.monotonic() - started < 5.0  # woken by the line, not by the time-out
        timer.join()
    finally:
        bus.stop()


class Port:
    """A pymavlink UDP connection's two calls, on lists."""

    def __init__(self, waiting: list[bytes]) -> None:
        self.waiting, self.written = waiting, []

    def recv(self):
        return self.waiting.pop(0) if self.waiting else ""

    def write(self, frame: bytes) -> None:
        self.written.append(frame)


def test_the_vehicles_answer_transfers_at_once_and_keep_commands_for_the_sims_step(tmp_path):
    from patrol.sim.mavlink import _Inbound

    p = Patrol(tmp_path)
    gcs = mm.parser(255, 190)
    count = mm.to_wire(Count(2), VEHICLE).pack(gcs)
    start = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_MISSION_START, 0, 1, 1, 0, 0, 0, 0, 0).pack(gcs)
    port = Port([count, start, mm.to_wire(Count(2), OTHER).pack(gcs)])
    inbound = _Inbound(port, p.vehicles)
    inbound.read()
    [request] = [m for f in port.written for m in mm.datagram(mm.parser(0, 0), f)[0]]
    assert request.get_type() == "MISSION_REQUEST_INT" and request.get_srcSystem() == 1  # answered at once
    assert len(inbound.later) == 2  # the command, and the count after it: in the order they came
    kinds = [m.get_type() for f in inbound.rest() for m in mm.datagram(mm.parser(0, 0), f)[0]]
    assert kinds[-1] == "MISSION_REQUEST_INT" and "COMMAND_ACK" in kinds and inbound.later == []


# -- over loopback UDP, with the simulator in its own process ----------------------------------------

@pytest.fixture
def sim_vehicles(tmp_path):
    """``patrol sim --link mavlink`` sending to a free port of ours; stopped whatever happens."""
    port = free_udp_port()
    log = tmp_path / "sim.err"
    with patrol_process(["sim", "--link", "mavlink", "--endpoint", f"udpout:127.0.0.1:{port}", "--speed", "5",
                         "--status", "0", "--insecure"], log) as proc:
        yield port, proc, log


@pytest.mark.bus
def test_over_udp_an_upload_is_accepted_and_read_back_and_silence_is_lost_ac(sim_vehicles):
    port, proc, log = sim_vehicles
    ground = Ground(port)
    try:
        link = ground.link
        assert ground.until(lambda: any(e.event == Event.READY and e.ac_id == 3 for e in ground.events), 30.0), \
            log.read_text()
        ground.send(ground.env.handle(ORDER.format(1, 3, Order.TOFF, "-", 0, 0, 0, 0, 0, ground.env.clock), 0.0))
        assert ground.until(lambda: link.vehicles[3].flying is not None, 20.0), log.read_text()
        assert link.vehicles[3].flying.order is Order.TOFF and link.failed == {}  # accepted, read back, started
        assert ground.until(lambda: any(e.event == Event.FLYING for e in ground.events), 60.0)
        # Bad frames at the vehicles' process: counted and logged, and it goes on.
        gcs = mm.parser(255, 190)
        bad = bytearray(mm.to_wire(Count(2), (3, 1)).pack(gcs))
        bad[-1] ^= 0xFF
        ground.sock.sendto(mm.to_wire(Count(2), (42, 1)).pack(gcs), ground.peer)
        for _ in range(500):  # a flood (the socket's buffer may drop some: UDP)
            ground.sock.sendto(bytes(bad), ground.peer)
        heard = link.vehicles[3].heard_at
        assert ground.until(lambda: link.vehicles[3].heard_at > heard + 1.0, 10.0)  # still alive, still beating
        proc.terminate()
        proc.wait(timeout=10)
        assert ground.until(lambda: any(e.event == Event.LOST_AC and e.ac_id == 3 for e in ground.events), 12.0)
        text = log.read_text()
        assert "rejected (bad frame)" in text and "rejected (unknown system)" in text
    finally:
        ground.close()


def test_an_unknown_link_or_endpoint_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown link"):
        Environment(default_mission(), link="carrier pigeon")
    with pytest.raises(ValueError, match="udpin:HOST:PORT"):
        mm.connect("tcp:localhost:5760", GCS)
