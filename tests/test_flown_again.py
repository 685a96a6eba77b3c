"""A real flight flown again (patrol.bench.flownagain): the 2014 OpenUAS flight's plan and airframe
load from its .log, the replay applies the logged block changes and waypoint moves, and its laps and
segments are set against the real ones."""

import io
import math

import pytest

from patrol.bench.flownagain import TARGET, bench_flown_again, compare, fly_again, read_flight
from patrol.logs.realflights import ENTRY, OFF_LEG
from patrol.sim.nav import ROLL_RATE, read_airframe

LOG = "data/paparazzi/logs/14_07_20__18_46_01.log"


@pytest.fixture(scope="module")
def flown(shared, tmp_path_factory):
    flight = read_flight(shared / LOG, workdir=tmp_path_factory.mktemp("flown"))
    replay = fly_again(flight)
    return flight, replay, compare(flight, replay)


def test_the_logs_plan_and_airframe_load(shared, flown):
    flight, _, _ = flown
    assert flight.ac_id == "217"  # the aircraft that flew (218 is only configured)
    assert [b.name for b in flight.plan.blocks][6] == "Standby" and flight.plan.block_id("SimpleSquareRoute") == 12
    a = flight.airframe
    assert (a["CARROT"], a["NOMINAL_AIRSPEED"], a["DEFAULT_CIRCLE_RADIUS"]) == (6.0, 19.0, 110.0)
    assert a["ROLL_MAX_SETPOINT"] == pytest.approx(math.radians(70.0))
    assert read_airframe(shared / LOG) == a  # the first aircraft's airframe, read from the .log itself


def test_the_replay_finds_the_logged_block_changes_and_applies_them(flown):
    flight, replay, _ = flown
    changes = flight.block_changes()
    assert changes[0] == (276.213, 12)  # the uplinked BLOCK 12, not the next NAVIGATION (277.0)
    assert (309.5265, 7) in changes  # the datalink exception: the middle of the NAVIGATION gap
    applied = [(t, d[0]) for t, what, d in replay.applied if what == "block"]
    assert applied == [(t, b) for t, b in changes if t < flight.auto2[1]]
    entered = {(round(t, 3), b) for t, b, no in replay.stages if no == 0}
    assert all((round(t, 3), b) in entered for t, b in applied)  # the simulated aircraft went there then
    moves = [d for _, what, d in replay.applied if what == "move"]
    assert moves and all(d[0] in (3, 17, 20) for d in moves)  # STDBY, AF, TD moved by the operator
    first = replay.samples[0]  # half a second after AUTO2, from where the aircraft was
    real = min(flight.fixes, key=lambda f: abs(f.t - first.t))
    assert math.dist((first.x, first.y), (real.x, real.y)) < 20.0
    assert replay.samples[-1].t == pytest.approx(flight.auto2[1])


def test_laps_and_segments_are_matched_and_their_error_computed(flown):
    _, replay, c = flown
    laps, segments = c.measured("lap"), c.measured("segment")
    assert len(laps) > 0 and len(segments) > 0
    assert all(r.real > 0 and r.simulated > 0 for r in c.rows)
    assert all(40 < r.real < 60 for r in laps)  # a 110 m circle at 17 m/s in 8 m/s of wind
    assert c.mean_error("lap") < TARGET
    assert math.isfinite(c.mean_error()) and c.max_error() >= c.mean_error()
    assert 1.03 < replay.pitot_factor < 1.10  # the pitot reads ~7 % above the GPS wind triangle
    assert set(c.track) >= {6, 12} and all(d > 0 for _, d in c.track.values())


def test_bench_prints_the_table(shared):
    out = io.StringIO()
    figures = bench_flown_again(shared / LOG, out)
    text = out.getvalue()
    assert "circle STDBY r=110" in text and "1 -> 2" in text and "track distance" in text
    assert figures["lap"]["count"] > 0 and figures["segment"]["count"] > 0


def test_a_log_without_auto2_or_plan_is_a_clear_error(tmp_path, shared):
    data = tmp_path / "x.data"
    data.write_text("1.0 5 ALIVE 1\n")
    with pytest.raises(ValueError, match="no such log|no .*beside it|message definitions"):
        read_flight(data)


def test_block_entries_and_stages_begun_off_the_leg_are_excluded_and_printed(shared, flown):
    flight, _, c = flown
    segments = [r for r in c.rows if r.kind == "segment"]
    entries = [r for r in segments if r.excluded == ENTRY]
    # the square's first stage each time, also where a set stage came between the block change and it
    assert [r.what for r in entries] == ["1 -> 2", "1 -> 2"] and all(r.block == 12 for r in entries)
    assert all(r.excluded in ("", ENTRY, OFF_LEG) for r in segments)
    assert c.measured("segment") == [r for r in segments if not r.excluded]
    out = io.StringIO()
    bench_flown_again(shared / LOG, out)
    text = out.getvalue()
    assert "excluded, block entry" in text and "exclusions ignored" in text


def test_real_stage_ends_lie_in_the_telemetry_windows(flown):
    flight, replay, c = flown
    nav = [t for t, _, _ in flight.navigation]
    for r in (r for r in c.rows if r.kind == "segment" and not r.excluded):
        for t in (r.start, r.start + r.real):  # after the last NAVIGATION of the old stage, by the first of the new
            before = max(u for u in nav if u < t + 1e-9)
            assert t - before < 1.5 and min(u for u in nav if u >= t) - t < 1.5


def test_the_replay_flies_the_logs_roll_rate_and_true_airspeeds(flown):
    flight, replay, c = flown
    assert replay.roll_rate is not None and math.radians(15) < replay.roll_rate < ROLL_RATE
    speeds = [d[0] for _, what, d in replay.applied if what == "airspeed"]
    assert speeds and all(14.0 < v < 20.0 for v in speeds)
    assert c.mean_error("lap") < TARGET and c.mean_error("segment") < TARGET
