"""MAVLink 2 signing of the MAVLink link (docs/mavlink.md "Signing"): the key and its derivation,
frames refused and counted, and no lock-out by a forged timestamp (shared/docs/mavlink-link.md 4.4)."""

import hashlib
import stat
import struct

import pytest

from patrol.agents import mavmission as mm
from patrol.agents.auth import KeyFileError, load_key, mavlink_key
from patrol.agents.environment.core import Environment
from patrol.agents.environment.mavlink import LINE, MavlinkLink
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.mavmission import Count, Refusal, mavlink
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT, ORDER
from patrol.agents.vocabulary import Event, Order
from patrol.cli import main
from patrol.sim.mavlink import Vehicles
from patrol.sim.simulator import Simulator

KEY = mavlink_key("patrol-test")
NOW = 1_765_000_000.0  # a Unix time: the tests' wall clock


def heartbeat(codec: mavlink.MAVLink) -> bytes:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE, 3).pack(codec)


def kinds(codec: mm.Codec, frame: bytes) -> tuple[list[str], list[str]]:
    good, bad = mm.datagram(codec, frame)
    return [m.get_type() for m in good], bad


def test_the_key_is_mavproxys_of_the_same_passphrase_and_bad_passphrases_are_refused():
    signing = pytest.importorskip("MAVProxy.modules.mavproxy_signing")
    assert mavlink_key("patrol-test") == signing.SigningModule.passphrase_to_key(None, "patrol-test")
    for bad in ("", "two words", "clé"):
        with pytest.raises(KeyFileError, match="passphrase"):
            mavlink_key(bad)


def test_patrol_key_mavlink_writes_a_key_file_for_its_owner_only(tmp_path, capsys):
    path = tmp_path / "mavlink.key"
    assert main(["key", "mavlink", "-o", str(path), "--passphrase", "patrol-test"]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and load_key(path) == KEY
    assert main(["key", "mavlink", "-o", str(path), "--passphrase", "other"]) == 2  # no --force: kept
    assert main(["key", "mavlink", "-o", str(tmp_path / "k2"), "--passphrase", "two words"]) == 2
    assert "one word" in capsys.readouterr().err and load_key(path) == KEY


def test_signing_is_on_unless_turned_off(tmp_path, capsys):
    assert main(["sim", "--link", "mavlink", "--duration", "1"]) == 2
    assert "--mavlink-key FILE" in capsys.readouterr().err
    path = tmp_path / "mavlink.key"
    main(["key", "mavlink", "-o", str(path), "--passphrase", "patrol-test"])
    assert main(["environment", "--link", "mavlink", "--insecure", "--mavlink-key", str(path)]) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_signed_frames_pass_and_unsigned_wrongly_signed_replayed_and_stale_ones_are_refused():
    clock = [NOW]
    gcs, vehicle = mm.parser(255, 190, KEY, lambda: clock[0]), mm.parser(1, 1, KEY, lambda: clock[0])
    frame = heartbeat(gcs)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
    assert kinds(vehicle, frame) == (["HEARTBEAT"], [])
    assert kinds(vehicle, frame) == ([], [Refusal.REPLAY])  # the same frame again
    assert kinds(vehicle, heartbeat(mm.parser(255, 190))) == ([], [Refusal.UNSIGNED])
    assert kinds(vehicle, heartbeat(mm.parser(255, 190, mavlink_key("other"), lambda: clock[0]))) == \
        ([], [Refusal.BAD_SIGNATURE])
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mm.parser(255, 190), force_mavlink1=True)
    assert kinds(vehicle, v1) == ([], [Refusal.UNSIGNED])  # MAVLink 1 carries no signature
    late = mm.parser(255, 191, KEY, lambda: clock[0] - mm.WINDOW - 1)
    assert kinds(vehicle, heartbeat(late)) == ([], [Refusal.OUT_OF_WINDOW])
    # Several frames in one datagram keep their own reasons, in order.
    assert kinds(vehicle, heartbeat(mm.parser(255, 190)) + heartbeat(gcs) + frame) == \
        (["HEARTBEAT"], [Refusal.UNSIGNED, Refusal.REPLAY])


def forged(frame: bytes, timestamp: int, key: bytes) -> bytes:
    """``frame`` (signed) stamped with ``timestamp`` and signed again with ``key``."""
    body = bytearray(frame[:-13]) + bytes([frame[-13]]) + struct.pack("<Q", timestamp)[:6]
    return bytes(body + hashlib.sha256(key + bytes(body)).digest()[:6]) if key else bytes(body)


@pytest.mark.parametrize("key", [mavlink_key("wrong"), KEY])
def test_a_forged_far_future_timestamp_locks_nobody_out(key):
    """The frame spoofs the ground station's stream with a timestamp a year ahead: pymavlink's own
    check stores it before verifying (and so refuses every genuine frame after it); ours moves nothing.
    Signed with the right key too (a key holder whose clock is wrong): refused as out of the window."""
    clock = [NOW]
    gcs = mm.parser(255, 190, KEY, lambda: clock[0])
    vehicle = mm.parser(1, 1, KEY, lambda: clock[0])
    assert kinds(vehicle, heartbeat(gcs)) == (["HEARTBEAT"], [])
    year = mm.stamp(NOW + 365 * 86400)
    reason = Refusal.BAD_SIGNATURE if key != KEY else Refusal.OUT_OF_WINDOW
    assert kinds(vehicle, forged(heartbeat(gcs), year, key)) == ([], [reason])
    clock[0] += 1.0
    assert kinds(vehicle, heartbeat(gcs)) == (["HEARTBEAT"], [])  # the genuine sender still heard
    assert vehicle.signing.timestamp < year
    # The same frames at pymavlink's own check: the genuine sender is locked out after a wrong-key forgery.
    plain = mavlink.MAVLink(None, 1, 1)
    plain.robust_parsing = True
    plain.signing.secret_key = KEY
    plain.signing.timestamp = mm.stamp(NOW)
    plain.parse_buffer(heartbeat(gcs))
    plain.parse_buffer(forged(heartbeat(gcs), year, mavlink_key("wrong")))
    assert [m.get_type() for m in plain.parse_buffer(heartbeat(gcs))] == ["BAD_DATA"]


def test_a_quiet_link_keeps_its_timestamps_on_the_clock():
    clock = [NOW]
    gcs = mm.parser(255, 190, KEY, lambda: clock[0])
    first = struct.unpack("<Q", heartbeat(gcs)[-12:-6] + b"\0\0")[0]
    clock[0] += 600.0  # ten quiet minutes
    later = struct.unpack("<Q", heartbeat(gcs)[-12:-6] + b"\0\0")[0]
    assert first == mm.stamp(NOW) and later == mm.stamp(NOW + 600.0)
    restarted = mm.parser(1, 1, KEY, lambda: clock[0])  # a peer that restarts takes it as a new stream
    assert kinds(restarted, heartbeat(gcs)) == (["HEARTBEAT"], [])


def test_a_signed_patrol_takes_off_and_the_strangers_frames_are_counted(tmp_path):
    """The simulator's vehicles and the environment with one key, datagrams handed over directly
    (signing on the real clock, transfers on the test's)."""
    m = default_mission()
    sim = Simulator(m, None, write_flight_plan(m, tmp_path / "fp.xml"))
    wall = [0.0]
    vehicles = Vehicles(sim, clock=lambda: wall[0], key=KEY)
    env = Environment(m, link="mavlink", mavlink_key=KEY)
    link = env.links["mavlink"]
    assert isinstance(link, MavlinkLink)
    link.clock = lambda: wall[0]
    events: list = []

    def exchange(lines: list[str], t: float) -> None:
        for _ in range(100):
            back = [f for line in lines if line.startswith(LINE)
                    for f in vehicles.receive(bytes.fromhex(line.split()[2]))]
            events.extend(EVENT.parse(line) for line in lines if not line.startswith(LINE) and EVENT.name in line)
            if not back:
                return
            lines = [x for f in back for x in env.handle(f"{LINE} 10.0.0.1:5000 {f.hex()}", t)]

    def fly(done, limit: float) -> None:
        t = 0.0
        while t < limit and not done():
            t += 0.1
            wall[0] += 0.1
            frames = [f for _, f in vehicles.advance(sim.now + 0.1)]
            exchange([x for f in frames for x in env.handle(f"{LINE} 10.0.0.1:5000 {f.hex()}", t)] + env.tick(t), t)

    exchange(env.start(0.0), 0.0)
    fly(lambda: any(e.event == Event.READY and e.ac_id == 2 for e in events), 5.0)
    exchange(env.handle(ORDER.format(1, 2, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0), 0.0), 0.0)
    fly(lambda: link.vehicles[2].flying is not None, 10.0)
    assert link.vehicles[2].flying.order is Order.TOFF and link.failed == {}
    # A stranger without the key: its count never reaches the vehicle, its heartbeat never the environment.
    stranger = mm.parser(255, 190)
    assert vehicles.receive(mm.to_wire(Count(2), (2, 1)).pack(stranger)) == []
    impostor = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 8, 3).pack(mm.parser(2, 1, mavlink_key("x")))
    assert link.handle(f"{LINE} 10.0.0.9:1 {impostor.hex()}") == ([], [])
    # A key over the air, even rightly signed: refused, the vehicles' key is their file's.
    setup = mavlink.MAVLink_setup_signing_message(2, 1, list(mavlink_key("x")), 0).pack(link.codec)
    assert vehicles.receive(setup) == []
    assert vehicles.rejected == {"unsigned": 1, "setup signing": 1} and link.rejected == {"bad signature": 1}
    assert link.vehicles[2].status != mavlink.MAV_STATE_FLIGHT_TERMINATION
