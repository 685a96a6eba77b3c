"""Recordings: the line format, recording and replaying a real bus, a Paparazzi log replayed as the
server would publish it, and ``--check`` of the recorded runs in tests/data against fresh agents."""

from __future__ import annotations

import gzip
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from patrol.agents import protocol as P
from patrol.agents.auth import Signer, Verifier
from patrol.agents.bus import IvyBus, free_bus
from patrol.cli import main
from patrol.logs.ground import ground_messages
from patrol.logs.reader import Log
from patrol.recordings.check import check_plans, is_input, normalise
from patrol.recordings.format import Entry, Header, Recording, Writer, unsigned
from patrol.recordings.make_fixtures import SCENARIOS, fixture
from patrol.recordings.record import mission_time

ROOT = Path(__file__).resolve().parents[1]
LOG_2014 = "data/paparazzi/logs/14_07_20__18_46_01.data"


# -- the format ------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["r.rec", "r.rec.gz"])
def test_the_line_format_round_trips(tmp_path, name):
    header = Header("127.255.255.255:2011", 1721500000.25, run={"scenario": "scenario0", "mode": "online"},
                    mission='name = "x y"\n\n[home]\nx = 1.5\n')
    entries = [Entry(1721500000.5, 0.1 + 0.2, "ground FLIGHT_PARAM 1 -12.3  3.2"),  # a double blank is kept
               Entry(1721500000.75, None, "4242_1 ground AIRCRAFTS 1,2,"),
               Entry(1721500001.0, 1234.000001, "# not a comment: a line heard")]
    with Writer(tmp_path / name, header) as out:
        for e in entries:
            out.write(e)
    back = Recording(tmp_path / name)
    assert back.header == header
    assert list(back.entries()) == entries
    assert (tmp_path / name).read_bytes()[:2] == (b"\x1f\x8b" if name.endswith(".gz") else b"# ")


def test_gzip_when_asked_whatever_the_name(tmp_path):
    with Writer(tmp_path / "r.rec", Header("in-process", 0.0), compress=True) as out:
        out.write(Entry(0.0, 0.0, "ground NEW_AIRCRAFT 1"))
    assert (tmp_path / "r.rec").read_bytes()[:2] == b"\x1f\x8b"
    assert [e.line for e in Recording(tmp_path / "r.rec").entries()] == ["ground NEW_AIRCRAFT 1"]


def test_a_person_can_read_and_grep_it(tmp_path):
    with Writer(tmp_path / "r.rec", Header("127:2010", 10.0)) as out:
        out.write(Entry(12.5, 2.5, "patrol_env PATROL_EVENT 1 1 READY - 2.500"))
    text = (tmp_path / "r.rec").read_text().splitlines()
    assert text == ["# patrol-recording 1 bus=127:2010 start=10.000000",
                    "12.500000 2.5 patrol_env PATROL_EVENT 1 1 READY - 2.500"]


@pytest.mark.parametrize("text, message", [
    ("hello\n", "not a recording"),
    ("# patrol-recording 7 bus=x start=0\n", "version 7"),
    ("# patrol-recording 1 bus=x\n", "no bus= or start="),
    ("# patrol-recording 1 bus=x start=0\n1.0 - \n", ":2: expected"),
    ("# patrol-recording 1 bus=x start=0\nnow - ground X\n", "wall time 'now' is no number"),
    ("# patrol-recording 1 bus=x start=0\n1.0 nan ground X\n", "not finite"),
])
def test_bad_recordings_are_told_clearly(tmp_path, text, message):
    path = tmp_path / "bad.rec"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(message)):
        list(Recording(path).entries())


def test_a_cut_gzip_recording_is_told_clearly(tmp_path):
    with Writer(tmp_path / "r.rec.gz", Header("x", 0.0)) as out:
        for i in range(2000):
            out.write(Entry(i, None, f"ground FLIGHT_PARAM {i} {i * 7919 % 1000}"))
    data = (tmp_path / "r.rec.gz").read_bytes()
    (tmp_path / "cut.rec.gz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut short or corrupt"):
        list(Recording(tmp_path / "cut.rec.gz").entries())


def test_what_legitimately_differs_is_normalised():
    assert normalise("patrol_env 4242_3 CONFIG_REQ 2") == normalise("patrol_env env_3 CONFIG_REQ 2")
    assert normalise("4242_3 ground CONFIG 2 file:///x") == "<id>_3 ground CONFIG 2 file:///x"
    assert normalise("patrol_env PATROL_EVENT 1 1 READY - 0.000") == "patrol_env PATROL_EVENT 1 1 READY - 0.000"
    assert is_input("ground FLIGHT_PARAM 1 2") and is_input("env_1 ground AIRCRAFTS 1,")
    assert is_input("patrol_payload PATROL_TASK_RESULT 1 T1 IDENTIFY SUCCESS 3.000")
    assert not is_input("patrol_env env_1 AIRCRAFTS_REQ") and not is_input("patrol_env JUMP_TO_BLOCK 1 2")


def test_the_authentication_trailer_is_stripped_for_comparison_and_times():
    line = P.EVENT.format(1, 2, "READY", "-", 12.25)
    signed = Signer(b"k" * 32).sign(line)
    assert signed != line and Verifier(b"k" * 32).check(signed) == line
    assert unsigned(signed) == line and normalise(signed) == normalise(line)
    assert mission_time(signed) == 12.25
    assert unsigned("ground FLIGHT_PARAM 1 ~x") == "ground FLIGHT_PARAM 1 ~x"  # Paparazzi's lines are never signed


def test_the_mission_time_of_a_line_is_its_own():
    assert mission_time(P.EVENT.format(1, 2, "READY", "-", 12.25)) == 12.25
    assert mission_time("ground FLIGHT_PARAM 1 2 3") is None
    assert mission_time("patrol_env PATROL_EVENT broken") is None


# -- --check on the recorded runs ------------------------------------------------------------------

@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_recorded_runs_replay_the_same(scenario, capsys):
    path = fixture(scenario)
    assert path.stat().st_size < 250_000  # Paparazzi's navigation: telemetry that packs less tightly
    assert main(["replay", str(path), "--check"]) == 0
    out = capsys.readouterr()
    assert out.out == ""
    assert "the same" in out.err and "plan requests re-planned" in out.err


def _tampered(source: Path, target: Path) -> tuple[str, str]:
    """A copy of ``source`` with its first EIGHT order on another target; (the old, the new line)."""
    lines = gzip.decompress(source.read_bytes()).decode().splitlines()
    i = next(i for i, line in enumerate(lines) if " PATROL_ORDER " in line and " EIGHT " in line)
    wall, mission, line = lines[i].split(" ", 2)
    order = P.ORDER.parse(line)
    other = "T1" if order.target != "T1" else "T2"
    new = P.ORDER.format(order.seq, order.ac_id, order.order, other, order.lat1, order.lon1, order.lat2, order.lon2,
                         order.param, order.time)
    lines[i] = f"{wall} {mission} {new}"
    target.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    return line, new


def test_a_tampered_order_is_a_printed_difference(tmp_path, capsys):
    old, new = _tampered(fixture("scenario0"), tmp_path / "tampered.rec.gz")
    assert main(["replay", str(tmp_path / "tampered.rec.gz"), "--check"]) == 1
    out = capsys.readouterr().out
    assert "--- recorded" in out and "+++ replayed" in out
    diff = [line for line in out.splitlines() if line[:1] in "+-" and "PATROL_ORDER" in line]
    assert len(diff) == 2  # exactly the one order, as recorded and as replayed
    assert diff[0].startswith("-") and diff[0].endswith(new) and diff[1].startswith("+") and diff[1].endswith(old)
    assert "DIFFERENT" in out


def test_a_recorded_plan_worse_than_the_optimum_is_found(tmp_path):
    lines = gzip.decompress(fixture("scenario0").read_bytes()).decode().splitlines()
    i = next(i for i, line in enumerate(lines) if " PATROL_PLAN " in line)
    wall, mission, line = lines[i].split(" ", 2)
    plan = P.PLAN.parse(line)
    lines[i] = f"{wall} {mission} " + P.PLAN.format(plan.version, plan.makespan + 5.0, plan.lower_bound, 1, plan.routes)
    (tmp_path / "p.rec").write_text("\n".join(lines) + "\n")
    problems, planned = check_plans(Recording(tmp_path / "p.rec"))
    assert planned > 0
    assert problems == [f"plan {plan.version}: recorded makespan {plan.makespan + 5.0:.3f} s (optimal), "
                        f"re-planned {plan.makespan:.3f} s"]


def test_a_bus_recording_cannot_be_checked(tmp_path, capsys):
    with Writer(tmp_path / "bus.rec", Header("127:2010", 0.0)) as out:
        out.write(Entry(0.0, None, "ground NEW_AIRCRAFT 1"))
    assert main(["replay", str(tmp_path / "bus.rec"), "--check"]) == 2
    assert "not of an in-process run" in capsys.readouterr().err


def test_usage_mistakes_are_told_clearly(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.rec"), "--check"]) == 2
    assert "no recording" in capsys.readouterr().err
    assert main(["record", "-o", str(tmp_path / "x.rec"), "--heard-only"]) == 2
    assert "go with --run" in capsys.readouterr().err
    assert main(["record", "--run", "scenario0", "-b", "127:2010", "-o", str(tmp_path / "x.rec")]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.data")]) == 2
    assert "no such log data file" in capsys.readouterr().err


# -- over a real bus -------------------------------------------------------------------------------

@contextmanager
def patrol(*args: str):
    """``python -m patrol ARGS`` with its standard error read line by line into a queue; stopped
    (then killed) whatever happens."""
    proc = subprocess.Popen([sys.executable, "-m", "patrol", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True)
    reader.start()
    try:
        yield proc, lines
    finally:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _until(lines: queue.Queue[str], pattern: str, timeout: float = 30.0) -> re.Match:
    deadline, seen = time.monotonic() + timeout, []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        seen.append(line)
        m = re.search(pattern, line)
        if m:
            return m
    pytest.fail(f"{pattern!r} not printed within {timeout} s; printed: {seen[-5:]}")


@pytest.mark.bus
def test_record_hears_ground_and_our_lines_and_loses_nothing_on_ctrl_c(tmp_path):
    bus, out = free_bus(), tmp_path / "bus.rec.gz"
    sent = [P.FLIGHT_PARAM.format(1, 1.0, 2.0, 90.0, 43.5, 1.2, 15.0, 90.0, 225.0, 0.0, 50.0, 1.7e9 + i, 1000 * i, 14.0)
            for i in range(50)] + [P.EVENT.format(1, 1, "READY", "-", 12.5)]
    with patrol("record", "-b", bus, "-o", str(out)) as (proc, lines), IvyBus("test_sender", bus) as sender:
        assert sender.wait_for("patrol_record", timeout=30)
        for line in sent:
            assert sender.send(line) == 1
        _until(lines, rf"recorded {len(sent)} lines")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    recording = Recording(out)
    assert recording.header.bus == bus
    heard = list(recording.entries())
    assert [e.line for e in heard] == sent  # the last line heard too, in a complete gzip file
    assert all(e.mission is None for e in heard[:-1]) and heard[-1].mission == 12.5
    assert heard[0].line.startswith("ground ") and heard[-1].line.startswith("patrol_env ")
    assert all(a.wall <= b.wall for a, b in zip(heard, heard[1:]))
    assert abs(heard[0].wall - time.time()) < 120


@pytest.mark.bus
def test_replay_delivers_the_lines_in_order_at_the_pace_asked(tmp_path):
    bus, path = free_bus(), tmp_path / "r.rec"
    lines = [f"ground NAV_STATUS 1 {i} 0 0 0 43.5 1.2 0.0 225.0 90.0 {i}.0" for i in range(12)]
    with Writer(path, Header("elsewhere", 100.0)) as out:
        for i, line in enumerate(lines):
            out.write(Entry(100.0 + 0.2 * i, None, line))
    span, speed = 0.2 * (len(lines) - 1), 4.0
    with IvyBus("test_listener", bus) as listener:
        listener.subscribe("^ground .*")  # not the player's ready message
        with patrol("replay", str(path), "-b", bus, "--speed", str(speed), "--wait-for", "test_listener",
                    "--name", "test_player") as (proc, printed):
            got = [listener.get_stamped(timeout=30) for _ in lines]
            assert proc.wait(timeout=30) == 0
            _until(printed, rf"done, {len(lines)} lines sent")
    assert None not in got
    assert [line for _, line in got] == lines
    times = [t for t, _ in got]
    assert times == sorted(times)
    assert times[-1] - times[0] >= span / speed - 0.02  # never faster than the recording's pace / speed


@pytest.mark.bus
def test_a_paparazzi_log_replays_as_the_server_would_publish_it(shared):
    bus, path = free_bus(), shared / LOG_2014
    expected = [line for _, line in ground_messages(Log.open(path)) if " FLIGHT_PARAM " in line][:5]
    with IvyBus("test_listener", bus) as listener:
        listener.subscribe(P.FLIGHT_PARAM.pattern())
        with patrol("replay", str(path), "-b", bus, "--speed", "100") as (proc, printed):
            got = [listener.get(timeout=30) for _ in expected]
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=15) == 0
            _until(printed, r"stopped, \d+ lines sent")
    assert got == expected
    assert P.FLIGHT_PARAM.parse(got[0]).ac_id == "217"
