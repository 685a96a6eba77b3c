"""MAVProxy, a ground station of others, on our signed MAVLink link (docs/mavlink.md "Signing"):
the router between the simulator's vehicles and the environment, a second ground station that
lists and saves the mission the environment uploaded, and a signer with the same passphrase."""

import hashlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from patrol.agents import mavmission as mm
from patrol.agents.auth import mavlink_key
from patrol.agents.protocol import ORDER
from patrol.agents.vocabulary import Event, Order
from tests.ground import Ground
from tests.processes import ROOT, free_udp_port, stop

PASSPHRASE = "patrol-test"
KEY = mavlink_key(PASSPHRASE)
DRONE = 3
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which("mavproxy.py")

pytestmark = [pytest.mark.bus, pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (test extra)")]


class Output:
    """A process's standard output, line by line as it comes, waited on by pattern."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._reader.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()

    def wait_for(self, pattern: str, timeout: float, after: int = 0) -> re.Match | None:
        """The first line from ``after`` on that matches, or None after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for line in self.lines[after:]:
                    if m := re.search(pattern, line):
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or not self._changed.wait(left):
                    return None

    def text(self) -> str:
        return "\n".join(self.lines)


def wait_for_line(path: Path, text: str, timeout: float) -> bool:
    """Whether ``text`` appears in the file at ``path`` (a process's log) within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in path.read_text():
            return True
        time.sleep(0.05)  # polling a file written by another process: it has no event to wait on
    return text in path.read_text()


@pytest.fixture
def key_file(tmp_path) -> Path:
    path = tmp_path / "mavlink.key"
    subprocess.run([sys.executable, "-m", "patrol", "key", "mavlink", "-o", str(path), "--passphrase", PASSPHRASE],
                   cwd=ROOT, check=True, timeout=30, capture_output=True)
    return path


@pytest.fixture
def vehicles(tmp_path, key_file):
    """``patrol sim --link mavlink``, signed, sending to a free port; stopped whatever happens."""
    port = free_udp_port()
    log = tmp_path / "sim.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "patrol", "sim", "--link", "mavlink", "--endpoint",
                                 f"udpout:127.0.0.1:{port}", "--speed", "5", "--status", "0",
                                 "--mavlink-key", str(key_file)], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
    try:
        yield port, proc, log
    finally:
        stop(proc)


@pytest.fixture
def mavproxy(request, tmp_path, vehicles):
    """MAVProxy between the vehicles (its master) and a free port (its output), fed commands on its
    standard input; signing with our passphrase unless the test's parameter says ``keyless``;
    stopped whatever happens."""
    master, _, _ = vehicles
    out = free_udp_port()
    signing = [] if getattr(request, "param", None) == "keyless" else ["--cmd", f"signing key {PASSPHRASE}"]
    proc = subprocess.Popen([MAVPROXY, "--master", f"udpin:127.0.0.1:{master}", "--out", f"udpout:127.0.0.1:{out}",
                             "--no-state", "--target-system", str(DRONE), "--default-modules", "signing,wp",
                             *signing],
                            cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    output = Output(proc.stdout)

    def command(line: str) -> int:
        """Send a command; the number of output lines before it (to wait for its answer)."""
        n = len(output.lines)
        proc.stdin.write(line + "\n")
        proc.stdin.flush()
        return n

    try:
        yield out, output, command
    finally:
        if proc.poll() is None:
            proc.stdin.close()  # end of input: MAVProxy stops
        stop(proc)


def qgc_items(path: Path) -> list[list[str]]:
    """The items of a QGC WPL 110 file (MAVProxy's ``wp save``), each its tab-separated fields."""
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    return [line.split("\t") for line in lines[1:]]


def take_off(ground: Ground, sim_log: Path, output: Output) -> list[mm.Item]:
    """The drone heard through the router, a take-off uploaded, read back and started: its items."""
    assert ground.until(lambda: any(e.event == Event.READY and e.ac_id == DRONE for e in ground.events), 30.0), \
        output.text()
    ground.send(ground.env.handle(ORDER.format(1, DRONE, Order.TOFF, "-", 0, 0, 0, 0, 0, ground.env.clock), 0.0))
    assert ground.until(lambda: ground.link.vehicles[DRONE].flying is not None, 20.0), sim_log.read_text()
    assert ground.link.failed == {}
    return ground.link.vehicles[DRONE].flying.items


def test_through_mavproxy_an_upload_is_accepted_listed_and_saved_by_it_and_a_forgery_refused(
        tmp_path, vehicles, mavproxy):
    _, sim, sim_log = vehicles
    out, output, command = mavproxy
    ground = Ground(out, mavlink_key=KEY)
    try:
        uploaded = take_off(ground, sim_log, output)  # (a) the router
        # (b), (c) A second ground station, signing with the same passphrase: it lists and saves that mission.
        assert output.wait_for(f"Detected vehicle {DRONE}:1", 10.0), output.text()
        saved = tmp_path / "mission.txt"
        n = command("wp list")
        assert output.wait_for(f"Requesting {len(uploaded)} waypoints", 10.0, after=n), output.text()
        n = command(f"wp save {saved}")
        assert output.wait_for(f"Saved {len(uploaded)} waypoints to {re.escape(str(saved))}", 10.0, after=n), \
            output.text()
        rows = qgc_items(saved)
        assert [int(r[0]) for r in rows] == [i.seq for i in uploaded]
        for row, item in zip(rows[1:], uploaded[1:]):  # seq 0 is the vehicle's own home
            assert (int(row[2]), int(row[3]), int(row[11])) == (item.frame, item.command, item.autocontinue)
            assert [float(x) for x in row[4:8]] == pytest.approx(
                [item.param1, item.param2, item.param3, item.param4], abs=1e-4)
            assert float(row[8]) == pytest.approx(item.x / 1e7, abs=1e-6)
            assert float(row[9]) == pytest.approx(item.y / 1e7, abs=1e-6)
            assert float(row[10]) == pytest.approx(item.z, abs=1e-3)
        # A forged frame (signed with another key) through the router: refused and counted; nothing changes.
        manual = mm.mavlink.MAVLink_command_long_message(DRONE, 1, mm.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0,
                                                         0, 0)
        forger = mm.parser(255, 190, hashlib.sha256(b"not-the-passphrase").digest())
        ground.sock.sendto(manual.pack(forger), ground.peer)
        assert wait_for_line(sim_log, "rejected (bad signature)", 10.0), sim_log.read_text()
        beat = ground.link.vehicles[DRONE].heard_at
        assert ground.until(lambda: ground.link.vehicles[DRONE].heard_at > beat, 5.0)
        assert ground.link.vehicles[DRONE].mode != 0  # not MANUAL: the forged order was not obeyed
        assert "rejected (unsigned)" not in sim_log.read_text()  # every frame of MAVProxy's was signed
    finally:
        ground.sock.close()
    assert sim.poll() is None, sim_log.read_text()


@pytest.mark.parametrize("mavproxy", ["keyless"], indirect=True)
def test_a_router_needs_no_key_but_a_ground_station_without_it_is_refused(vehicles, mavproxy):
    _, sim, sim_log = vehicles
    out, output, command = mavproxy
    ground = Ground(out, mavlink_key=KEY)
    try:
        take_off(ground, sim_log, output)  # our signed frames pass through a router that has no key
        assert output.wait_for(f"Detected vehicle {DRONE}:1", 10.0), output.text()
        command("wp list")  # MAVProxy's own request, unsigned
        assert wait_for_line(sim_log, "rejected (unsigned)", 10.0), sim_log.read_text()
        assert "mission of" in sim_log.read_text() and "rejected (bad signature)" not in sim_log.read_text()
    finally:
        ground.sock.close()
    assert sim.poll() is None, sim_log.read_text()
