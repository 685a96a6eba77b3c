"""MAVLink telemetry logs (.tlog): read, summarised, reported and replayed to a MAVLink endpoint."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from patrol.agents.mavmission import datagram, parser
from patrol.cli import main
from patrol.logs.report import make_log_report
from patrol.logs.tlog import Tlog, info, modes, open_flight, read_flight

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def vtol(shared) -> Path:
    return shared / "data" / "mavlink" / "vtol.tlog"


@pytest.fixture(scope="module")
def frames(vtol):
    tlog = Tlog(vtol)
    return tlog, list(tlog.frames())


def test_the_shared_tlog_reads_as_pymavlink_reads_it(vtol, frames):
    tlog, got = frames
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    theirs: Counter = Counter()
    conn = mavutil.mavlink_connection(str(vtol))
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            theirs[(msg.get_srcSystem(), msg.get_type())] += 1
    conn.close()
    assert tlog.counts.messages == theirs
    assert tlog.counts.messages[(1, "HEARTBEAT")] > 0 and tlog.counts.messages[(1, "GLOBAL_POSITION_INT")] > 0
    assert not tlog.counts.bad
    assert 207 < tlog.counts.last - tlog.counts.first < 209
    assert [f.time for f in got] == sorted(f.time for f in got)


def test_modes_over_time_are_arduplane_names(frames):
    tlog, _ = frames
    spans = modes(tlog)[1]
    assert [m for *_, m in spans] == ["QLOITER", "CIRCLE", "GUIDED", "QLAND"]
    assert all(a <= b for a, b, _ in spans) and all(spans[i][1] <= spans[i + 1][0] for i in range(len(spans) - 1))


def test_the_flight_has_track_altitudes_speeds_and_mission(frames):
    tlog, _ = frames
    flight = read_flight(tlog)
    assert len(flight.gps) == tlog.counts.messages[(1, "GLOBAL_POSITION_INT")]
    assert len(flight.airspeed) == tlog.counts.messages[(1, "VFR_HUD")]
    assert 0 == flight.start < flight.end and flight.end == pytest.approx(tlog.counts.last - tlog.counts.first)
    assert max(abs(flight.gps["x"]).max(), abs(flight.gps["y"]).max()) < 2000  # metres from home, not degrees
    fixes = [f.message for f in frames[1] if f.message.get_type() == "GLOBAL_POSITION_INT"]
    assert list(flight.gps["alt"]) == pytest.approx([m.alt / 1000 for m in fixes])
    assert list(flight.relative_alt["alt"]) == pytest.approx([m.relative_alt / 1000 for m in fixes])
    homes = [f.message for f in frames[1] if f.message.get_type() == "HOME_POSITION"]
    assert flight.ground_alt == pytest.approx(homes[-1].altitude / 1000)
    assert flight.relative_alt["alt"].max() > 30  # it flew
    assert flight.airspeed["airspeed"].max() > 20 and flight.gps["speed"].max() > 20
    assert [ap for _, ap, _ in flight.modes][-1] == "QLAND" and flight.modes[-1][2] == "disarmed"
    assert flight.mission_count > 0 and set(flight.mission) <= set(range(flight.mission_count))
    assert flight.mission[0].command_name == "NAV_WAYPOINT"
    assert flight.reached and all(seq in range(flight.mission_count) for _, seq in flight.reached)
    assert all(math.isnan(v) for v in flight.power["voltage"])  # the simulator has no battery monitor: 0 V


def test_report_writes_the_pngs(vtol, tmp_path):
    report = make_log_report(vtol, tmp_path)
    assert sorted(p.name for p in report.pngs) == ["altitude.png", "battery.png", "speeds.png", "timeline.png",
                                                   "track.png"]
    for p in report.pngs:
        assert p.parent == tmp_path and p.stat().st_size > 10_000


def test_report_and_log_info_from_the_command_line(vtol, frames, tmp_path, capsys):
    assert main(["report", str(vtol), "-o", str(tmp_path / "out")]) == 0
    assert len(list((tmp_path / "out").glob("*.png"))) == 5
    capsys.readouterr()
    assert main(["log", "info", str(vtol)]) == 0
    out = capsys.readouterr().out
    assert "0 bad frames" in out and "207.6 s" in out and "system 1:" in out
    assert f"GLOBAL_POSITION_INT {frames[0].counts.messages[(1, 'GLOBAL_POSITION_INT')]}," in out
    assert out.index("QLOITER") < out.index("CIRCLE") < out.index("GUIDED") < out.index("QLAND")
    assert main(["log", "info", str(vtol), "--messages", "x.xml"]) == 2
    assert main(["log", "info", str(tmp_path / "none.tlog")]) == 2


def test_a_copy_cut_mid_frame_reads_with_the_bad_frame_counted(vtol, frames, tmp_path):
    tlog, got = frames
    cut = tmp_path / "cut.tlog"
    data = vtol.read_bytes()
    end = len(data) - len(got[-1].raw) // 2  # half of the last frame
    cut.write_bytes(data[:end])
    short = Tlog(cut)
    assert len(list(short.frames())) == len(got) - 1
    assert short.counts.bad == {"cut short (end of file)": 1}
    assert "bad frames: cut short (end of file): 1" in info(short)


def test_a_corrupt_frame_is_skipped_and_the_rest_read(vtol, frames, tmp_path):
    tlog, got = frames
    data = bytearray(vtol.read_bytes())
    at = len(data) // 2
    data[at] ^= 0xFF
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(data))
    broken = Tlog(bad)
    n = len(list(broken.frames()))
    assert sum(broken.counts.bad.values()) >= 1
    assert len(got) - 3 <= n < len(got)  # one frame lost (two when a length or timestamp byte was hit)
    assert open_flight(bad).end == pytest.approx(tlog.counts.last - tlog.counts.first)


def test_a_file_that_is_no_tlog_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"not a telemetry log at all\n" * 10)
    with pytest.raises(ValueError, match="no GLOBAL_POSITION_INT"):
        open_flight(junk)
    assert main(["report", str(junk), "-o", str(tmp_path)]) == 2


@pytest.mark.bus
def test_replay_sends_the_frames_in_order_on_their_scaled_times(vtol, frames):
    """A pymavlink codec on a free UDP port gets every HEARTBEAT and GLOBAL_POSITION_INT, in file order,
    none before its time / speed."""
    _, got = frames
    speed = 50.0
    t0 = got[0].time
    wanted = [(f.message.get_type(), f.raw, (f.time - t0) / speed) for f in got
              if f.message.get_type() in ("HEARTBEAT", "GLOBAL_POSITION_INT")]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port = sock.getsockname()[1]
    arrivals: list[tuple[float, bytes]] = []
    proc = subprocess.Popen([sys.executable, "-m", "patrol", "replay", str(vtol), "--endpoint",
                             f"udpout:127.0.0.1:{port}", "--speed", str(speed)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                arrivals.append((time.monotonic(), sock.recv(65536)))
            except TimeoutError:
                if proc.poll() is not None:
                    break
        sock.setblocking(False)
        while True:  # the sender has exited: what it sent is in the socket's buffer
            try:
                arrivals.append((time.monotonic(), sock.recv(65536)))
            except BlockingIOError:
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=30)
        sock.close()
    assert proc.returncode == 0, err
    assert f"{len(got)} frames sent" in err
    codec = parser(255, 0)
    first = arrivals[0][0]
    heard = []
    for when, data in arrivals:
        msgs, bad = datagram(codec, data)
        assert not bad and len(msgs) == 1
        if msgs[0].get_type() in ("HEARTBEAT", "GLOBAL_POSITION_INT"):
            heard.append((msgs[0].get_type(), bytes(data), when - first))
    assert [(k, raw) for k, raw, _ in heard] == [(k, raw) for k, raw, _ in wanted]
    offsets = [t for *_, t in heard]
    assert offsets == sorted(offsets)
    for (_, _, at), (_, _, due) in zip(heard, wanted, strict=True):
        assert at >= due - 0.05  # never before its scaled time (the first frame went at 0)
    assert offsets[-1] == pytest.approx(wanted[-1][2], abs=2.0)


def test_replay_of_a_tlog_needs_an_endpoint_and_no_ivy_options(vtol, capsys):
    assert main(["replay", str(vtol)]) == 2
    assert "--endpoint" in capsys.readouterr().err
    assert main(["replay", str(vtol), "--endpoint", "udpout:127.0.0.1:9", "--check"]) == 2
    assert main(["replay", "run.rec.gz", "--endpoint", "udpout:127.0.0.1:9"]) == 2
