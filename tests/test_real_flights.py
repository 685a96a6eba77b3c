"""Real flights: the report's PNGs, the laps and segments the bench finds, and the calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from patrol.agents.mission import Drone, MissionError, Point, Wind
from patrol.agents.missionfile import load_mission
from patrol.agents.timing import Eight, task_path
from patrol.agents.timing.legs import cut_corner, leg_duration
from patrol.agents.timing.paths import flown_duration
from patrol.cli import main
from patrol.logs.flight import open_flight
from patrol.logs.realflights import LAP, SEGMENT, calibrate, compare, stretches, summary, wind_triangle
from patrol.logs.report import make_log_report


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
    drone = load_mission(out).drones[0]
    assert drone.id == 217
    assert 14 < drone.airspeed < 20
    assert 1.0 < drone.circle_factor < 1.15
    assert 0 <= drone.carrot < 6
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
    assert cut_corner(drone, 12.5) == 12.5


def test_circle_factor_and_carrot_act_where_they_should():
    wind = Wind(2.0, 0.0)
    drone = Drone(1, 18.0, 1800.0)
    slow = replace(drone, circle_factor=1.1, carrot=2.0)
    eight = task_path_of_eight(wind)
    arcs = sum(s.duration(18.0, wind) for s in eight.segments if hasattr(s, "sweep"))
    assert flown_duration(slow, wind, eight) == pytest.approx(eight.duration(18.0, wind) + 0.1 * arcs)
    p, q = Point(0, 0), Point(500, 0)
    assert leg_duration(slow, wind, p, None, q, None) == pytest.approx(leg_duration(drone, wind, p, None, q, None) - 2)
    assert cut_corner(slow, 1.0) == 0.0


def task_path_of_eight(wind):
    from patrol.agents.timing import TaskPath

    return TaskPath(Point(0, 0), Point(0, 0), Eight(Point(0, 0), 60.0, (1.0, 0.0)).path())


@pytest.mark.parametrize("field, value", [("circle_factor", 0.0), ("circle_factor", 3.0), ("carrot", -1.0),
                                          ("carrot", 100.0), ("carrot", "x")])
def test_bad_calibration_fields_are_mission_errors(field, value):
    with pytest.raises(MissionError) as e:
        Drone(1, 18.0, 1800.0, **{field: value})
    assert e.value.problems[0][0] == field
