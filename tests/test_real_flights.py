"""Real flights: the report's PNGs, the laps and segments the bench finds, and the calibration."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from patrol.agents.mission import Drone, MissionError, Point, Wind
from patrol.agents.missionfile import load_mission
from patrol.agents.timing import Eight, task_path
from patrol.agents.timing.paths import flown_duration
from patrol.cli import main
from patrol.logs.flight import open_flight
from patrol.logs.reader import Log
from patrol.logs.realflights import (EXCLUSIONS, LAP, SEGMENT, Stretch, calibrate, compare, course_span,
                                     ground_velocities, predict, route_counts, stretches, summary, wind_triangle)
from patrol.logs.report import make_log_report
from patrol.logs.stages import stage_end, window

LOG_DATA = "data/paparazzi/logs/14_07_20__18_46_01.data"


@pytest.fixture(scope="module")
def flight(shared):
    return open_flight(shared / "data" / "paparazzi" / "logs" / "14_07_20__18_46_01.data")


@pytest.fixture(scope="module")
def found(flight):
    return stretches(flight)


def test_report_writes_the_pngs_of_the_2014_flight(shared, tmp_path):
    report = make_log_report(shared / "data" / "paparazzi" / "logs" / "14_07_20__18_46_01.data", tmp_path)
    names = sorted(p.name for p in report.pngs)
    assert names == ["altitude.png", "battery.png", "speeds.png", "timeline.png", "track.png"]
    for p in report.pngs:
        assert p.parent == tmp_path and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    assert report.flight.plan is not None and "STDBY" in report.flight.waypoints


def test_report_of_a_log_is_a_usage_error_when_missing(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing.data")]) == 2
    assert "no such log data file" in capsys.readouterr().err


def test_bench_finds_laps_and_segments_and_the_model_is_short_on_laps(found):
    rows = compare(found)
    kinds = {r.stretch.kind for r in rows}
    assert kinds == {LAP, SEGMENT}
    figures = summary(rows)
    assert figures["laps"] > 0 and figures["segments"] > 0
    assert all(math.isfinite(r.error) for r in rows)
    # The pitot reads high, and real circles are longer than 2 pi R: the model is short on every lap.
    assert all(r.error < 0 for r in rows if r.stretch.kind == LAP)
    assert -20 < figures["lap_mean_error"] < -8
    laps = [r.stretch for r in rows if r.stretch.kind == LAP]
    assert all(40 < s.duration < 70 and s.radius == 110 for s in laps)


def test_wind_triangle_recovers_a_known_wind():
    wind, va = Wind(6.0, -2.0), 17.0
    ground = [(va * math.cos(a) + wind.east, va * math.sin(a) + wind.north) for a in
              [2 * math.pi * k / 24 for k in range(24)]]
    fitted, airspeed = wind_triangle(ground)
    assert fitted.east == pytest.approx(6.0) and fitted.north == pytest.approx(-2.0) and airspeed == pytest.approx(17.0)


def test_calibrate_writes_a_drone_that_loads_and_beats_the_defaults(shared, tmp_path, capsys, found):
    out = tmp_path / "drone.toml"
    log = shared / "data" / "paparazzi" / "logs" / "14_07_20__18_46_01.data"
    assert main(["calibrate", str(log), "-o", str(out)]) == 0
    assert "carrot 6.00 s (the airframe's CARROT)" in capsys.readouterr().out
    drone = load_mission(out).drones[0]
    assert drone.id == 217
    assert 14 < drone.airspeed < 20
    assert 1.0 < drone.circle_factor < 1.15
    assert drone.carrot == 6.0  # the .log's airframe: <define NAME="CARROT" VALUE="6."/>, written, not fitted
    assert 1 < drone.climb_rate < 6 and 1 < drone.descent_rate < 6
    assert drone.takeoff is not None and 10 < drone.takeoff < 120
    before = summary(compare(found))
    after = summary(compare(found, drone))
    assert after["mean_abs_error"] < before["mean_abs_error"]
    laps = [abs(r.error) for r in compare(found, drone) if r.stretch.kind == LAP]
    assert sum(laps) / len(laps) < 5


def test_calibrated_on_the_first_half_it_predicts_the_second(flight, found):
    middle = (found[0].start + found[-1].end) / 2
    first, second = stretches(flight, found[0].start, middle), stretches(flight, middle)
    drone = calibrate(flight, first).drone
    assert sum(s.kind == LAP for s in second) > 2
    laps = [abs(r.error) for r in compare(second, drone) if r.stretch.kind == LAP]
    assert sum(laps) / len(laps) < 5
    assert summary(compare(second, drone))["mean_abs_error"] < summary(compare(second))["mean_abs_error"]



def test_default_drone_fields_change_no_time(mission):
    drone = replace(mission.drones[0], circle_factor=1.0, carrot=0.0)  # the default mission's carry Paparazzi's carrot
    wind = Wind(3.0, 1.0)
    path = task_path(mission.targets[0], wind)
    assert flown_duration(drone, wind, path) == path.duration(drone.airspeed, wind)


def test_the_circle_factor_lengthens_the_arcs_of_a_task_only():
    wind = Wind(2.0, 0.0)
    drone = Drone(1, 18.0, 1800.0)
    slow = replace(drone, circle_factor=1.1, carrot=2.0)
    eight = task_path_of_eight(wind)
    arcs = sum(s.duration(18.0, wind) for s in eight.segments if hasattr(s, "sweep"))
    assert flown_duration(slow, wind, eight) == pytest.approx(eight.duration(18.0, wind) + 0.1 * arcs)


def task_path_of_eight(wind):
    from patrol.agents.timing import TaskPath

    return TaskPath(Point(0, 0), Point(0, 0), Eight(Point(0, 0), 60.0, (1.0, 0.0)).path())


@pytest.mark.parametrize("field, value", [("circle_factor", 0.0), ("circle_factor", 3.0), ("carrot", -1.0),
                                          ("carrot", 100.0), ("carrot", "x")])
def test_bad_calibration_fields_are_mission_errors(field, value):
    with pytest.raises(MissionError) as e:
        Drone(1, 18.0, 1800.0, **{field: value})
    assert e.value.problems[0][0] == field


# ------------------------------------------------------------------------------------------------
# Route stages timed to a fraction of a second, the exclusions, the carrot's fit, the split.


def _straight_track(step: float = 0.5, offset: float = 0.13):
    """Fixes every ``step`` s of an aircraft flying east at 10 m/s from x = 0 at t = 0."""
    t = np.arange(offset, 12.0, step)
    return t, 10.0 * t, np.zeros_like(t), np.full_like(t, 10.0)


def test_stage_end_is_where_the_track_crosses_paparazzis_approaching_test():
    t, x, y, speed = _straight_track()
    # towards (100, 0) from (0, 0), approaching time 5 s: within 5 x 10 m of it from t = 5 s on
    end = stage_end(t, x, y, speed, (100.0, 0.0), (0.0, 0.0), 5.0, 4.6, 5.8)
    assert end.timed and end.t == pytest.approx(5.0) and (end.lo, end.hi) == (4.6, 5.8)
    late = stage_end(t, x, y, speed, (100.0, 0.0), (0.0, 0.0), 5.0, 5.2, 6.0)
    assert late.timed and late.t == 5.2  # the firmware switched after the telemetry's window opened
    elsewhere = stage_end(t, x, y, speed, (100.0, 0.0), (0.0, 0.0), 5.0, 1.0, 2.0)
    assert not elsewhere.timed and elsewhere.t == 1.5  # no crossing near the window: its middle
    past = stage_end(t, x, y, speed, (40.0, 0.0), (0.0, 0.0), 0.0, 3.0, 5.0)
    assert past.timed and past.t == pytest.approx(4.0)  # approaching time 0: when it passes the waypoint


def test_the_segment_messages_narrow_the_navigation_window():
    assert window([9.1, 10.4], [11.6], 10.0, 11.9) == (10.4, 11.6)
    assert window([], [], 10.0, 11.0) == (10.0, 11.0)
    assert window([12.5], [9.0], 10.0, 11.0) == (10.0, 11.0)  # messages outside the change say nothing


def test_course_span_tells_a_wind_triangle_it_has_enough_courses():
    around = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    assert course_span(around) == pytest.approx(2 * math.pi - 2 * math.pi / 12)
    assert course_span([(1.0, 0.0), (1.0, 0.1), (0.9, -0.1)]) < 0.3
    assert course_span([(1.0, 0.0)]) == 0.0


def test_route_segments_are_timed_within_their_telemetry_windows(flight, found):
    segs = [s for s in found if s.kind == SEGMENT]
    assert len(segs) >= 3
    for s in segs:
        assert s.bounds is not None and s.bounds[0] <= s.duration <= s.bounds[1] and s.bounds[1] - s.bounds[0] < 4.0
    # NAVIGATION alone gives whole seconds; the GPS crossing does not
    assert any(abs(s.duration - round(s.duration)) > 0.1 for s in segs)


def test_stage_ends_agree_with_the_distance_the_firmware_reported(shared, flight, found):
    """The first NAVIGATION of a new stage may still carry dist2_wp to the old waypoint, as the
    approaching test computed it when it switched: the GPS track was that far from it at our time."""
    nav = [(r.time, r.get("dist2_wp")) for r in Log.open(shared / LOG_DATA).records(("NAVIGATION",))]
    g = flight.gps
    checked = 0
    for s in (s for s in found if s.kind == SEGMENT):
        first = next(d for t, d in nav if t > s.end)
        x, y = np.interp(s.end, g.t, g["x"]), np.interp(s.end, g.t, g["y"])
        here = math.hypot(x - s.q.x, y - s.q.y)
        if abs(math.sqrt(first) - here) < 30:  # the stale value (else it is already the new waypoint's)
            assert abs(math.sqrt(first) - here) < 5.0
            checked += 1
    assert checked >= 2


def test_exclusions_are_physical_stated_and_out_of_the_means(flight, found, capsys):
    rows = compare(found)
    excluded = [r for r in rows if r.stretch.excluded]
    assert excluded and all(r.stretch.excluded in EXCLUSIONS for r in excluded)
    assert summary(rows)["n"] == len(rows) - len(excluded)
    counts = route_counts(flight)
    assert counts["block entry"] >= 2 and counts["ended by a block change"] >= 1
    assert main(["bench", "real-flights"]) == 0
    out = capsys.readouterr().out
    assert "route stages not measured" in out and "excluded, arrived off the previous leg" in out
    assert "exclusions ignored" in out


def test_without_an_airframe_carrot_it_is_fitted_to_the_segments_else_paparazzis_default(flight, found):
    assert flight.carrot == 6.0
    calibration = calibrate(replace(flight, carrot=None), found)
    drone = calibration.drone
    assert calibration.notes[0] == f"carrot {drone.carrot:.2f} s (fitted to 2 route segments: the log gives no " \
                                   "airframe CARROT)"

    def cost(carrot: float) -> float:
        rows = compare([s for s in found if s.kind == SEGMENT and not s.excluded], replace(drone, carrot=carrot))
        return sum(r.error ** 2 for r in rows)

    assert drone.carrot > 0
    assert cost(drone.carrot) < cost(drone.carrot - 0.2) and cost(drone.carrot) < cost(drone.carrot + 0.2)
    laps = [s for s in found if s.kind == LAP]
    assert calibrate(replace(flight, carrot=None), laps).drone.carrot == 5.0  # nav.h's CARROT


def test_a_segment_is_timed_as_paparazzi_flies_the_route_a_carrot_early():
    """It begins a carrot (of the previous leg's ground speed) before its start waypoint and ends a
    carrot (of its own) before its end: straight on, the leg's length at the ground speed, whatever
    the carrot; round a corner, less (the turn cuts it) but no less than the straight line between
    where it begins and ends."""
    drone = Drone(1, 18.0, 1800.0, carrot=5.0)
    line = Stretch(SEGMENT, 0.0, 1.0, 18.0, Wind(), Point(300, 0), Point(600, 0), before=Point(0, 0))
    assert predict(line, drone, Wind()) == pytest.approx(300 / 18.0)
    assert predict(line, replace(drone, carrot=8.0), Wind(4.0, 0.0)) == pytest.approx(300 / 22.0)
    corner = replace(line, q=Point(300, 300))
    cut = predict(corner, drone, Wind())
    assert math.hypot(5 * 18.0, 300 - 5 * 18.0) / 18.0 < cut < 300 / 18.0 - 1.0
    assert predict(corner, drone, Wind(4.0, 0.0)) != pytest.approx(predict(corner, drone, Wind(-4.0, 0.0)), abs=0.3)


def test_segments_take_their_route_visits_wind_triangle(flight, found):
    segs = [s for s in found if s.kind == SEGMENT]
    laps = [s for s in found if s.kind == LAP]
    own = [s for s in segs if s.visit and course_span(ground_velocities(flight, *s.visit)) >= math.pi]
    assert own and all(s.true_wind is not None for s in segs)
    for s in own:  # the route flown on every course gives its own triangle, no lap's
        assert s.true_wind == wind_triangle(ground_velocities(flight, *s.visit))[0]
        assert all(s.true_wind != lap.true_wind for lap in laps)


def test_split_calibrates_on_each_half_and_checks_the_other(capsys):
    assert main(["bench", "real-flights", "--split", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)["real_flights"][0]["split"]
    whats = [c["what"] for c in figures["checks"]]
    assert whats == ["calibrated on the first half, checked on the second half",
                     "calibrated on the second half, checked on the first half"]
    assert all(c["n"] > 0 and c["laps"] > 0 for c in figures["checks"])
    assert all(c["start"] >= figures["middle"] for c in figures["checks"][0]["rows"])
