"""Paparazzi server logs of every era read leniently, and the ground messages the server would have sent."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter

import pytest
from pyproj import Transformer

from patrol.agents.environment.paparazzi import PaparazziLink
from patrol.agents.environment.tracker import AircraftState
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import AP_STATUS, FLIGHT_PARAM, NAV_STATUS, WIND
from patrol.cli import main
from patrol.logs.definitions import read_definitions
from patrol.logs.ground import GPS_EPOCH, ground_messages, latlon_of_utm, wind_fit
from patrol.logs.reader import Log

FLIGHT = "data/paparazzi/logs/14_07_20__18_46_01.data"
OLD = "data/paparazzi/logs/2005/test.data"
RECENT = "data/paparazzi/logs/2020/20_06_02__14_19_30.data"
MESSAGES = "data/pprzlink/messages.xml"


def _read(log: Log) -> list:
    return list(log.records())


@pytest.fixture(scope="session")
def flight(shared):
    """The 2014 flight read once: its log, its records, and what the server derived from it."""
    log = Log.open(shared / FLIGHT)
    records = _read(log)
    counts = log.counts
    ground = list(ground_messages(Log.open(shared / FLIGHT)))
    return log, records, counts, ground


def test_2014_flight_reads_with_its_counts(flight):
    log, records, counts, _ = flight
    assert counts.lines == 37003 and counts.good == 37003
    assert counts.messages["217", "GPS"] == 2484
    assert not counts.unknown and not counts.malformed
    assert log.aircraft["217"].name == "VivifyMK1" and log.aircraft["217"].ground_alt == 292.0
    gps = next(r for r in records if r.name == "GPS" and r.get("mode") == 3)
    assert len(gps.definition.fields) == 11 and gps.definition.fields[4].unit == "mm"
    assert gps.get("alt", "m") == pytest.approx(int(gps.texts[4]) / 1000)  # mm by the definition
    assert 250 < gps.get("alt", "m") < 700  # the field is about 300 m above sea level
    energy = next(r for r in records if r.name == "ENERGY")
    assert len(energy.definition.fields) == 4 and energy.get("bat", "V") > 5


def test_2005_log_oldest_layouts(shared):
    log = Log.open(shared / OLD)
    records = _read(log)
    assert log.counts.lines == 20080 and not log.counts.unknown and not log.counts.malformed
    assert {ac for ac, _ in log.counts.messages} == {"4", "9"}
    gps = next(r for r in records if r.name == "GPS" and r.get("mode") == 3)
    assert len(gps.definition.fields) == 9 and gps.definition.fields[4].unit == "cm"
    assert gps.get("alt", "m") == pytest.approx(int(gps.texts[4]) / 100)  # cm by the definition
    assert len(next(r for r in records if r.name == "PPRZ_MODE").texts) == 7
    bat = next(r for r in records if r.name == "BAT")
    assert bat.get("voltage", "V") == pytest.approx(int(bat.texts[1]) / 10)  # unit "1e-1V"


def test_2020_data_with_messages_xml(shared):
    with pytest.raises(ValueError, match="messages"):
        Log.open(shared / RECENT)
    log = Log.open(shared / RECENT, shared / MESSAGES)
    records = _read(log)
    assert log.counts.lines == 9268
    # today's ENERGY has 7 fields, this firmware sent 6: counted as malformed, not guessed
    assert log.counts.malformed["ENERGY with 6 fields (its definition has 7)"] == 193
    assert log.counts.good + sum(log.counts.malformed.values()) == log.counts.lines
    gps = next(r for r in records if r.name == "GPS")
    assert gps.definition.fields[4].unit == "mm"


LENIENT_LOG = r'''<!-- logged with runtime paparazzi_version v1 -->
<configuration time_of_day="1000000000.5" data_file="x.data">
  <conf>
    <aircraft name="Tux" ac_id="7">
      <flight_plan name="a \"quoted\" plan" ground_alt="120" lat0="-33.9" lon0="151.2">
        <exception cond="(estimator_z < ground_alt + 10) && (x > 3)" deroute="Land"/>
        <block name="loop" pre_call="if (a<b && c>d) {}"/>
      </flight_plan>
    </aircraft>
  </conf>
  <protocol>
    <class name="telemetry">
      <message name="GPS" id="8">
        <field name="mode" type="uint8"/>
        <field name="utm_east" type="int32" unit="cm"/>
        <field name="utm_north" type="int32" unit="cm"/>
        <field name="course" type="int16" unit="decideg"/>
        <field name="alt" type="int32" unit="mm"/>
        <field name="speed" type="uint16" unit="cm/s"/>
        <field name="climb" type="int16" unit="cm/s"/>
        <field name="itow" type="uint32" unit="ms"/>
        <field name="utm_zone" type="uint8"/>
      </message>
      <message name="NAVIGATION_REF" id="9" doc="east && north, <in m>">
        <field name="utm_east" type="int32" unit="m"/>
        <field name="utm_north" type="int32" unit="m"/>
        <field name="utm_zone" type="uint8"/>
      </message>
      <message name="ALIVE" id="2"><field name="md5sum" type="uint8[]"/></message>
      <message name="PPRZ_MODE" id="11">
        <field name="ap_mode" type="uint8" values="MANUAL|AUTO1|AUTO2"/>
        <field name="ap_gaz" type="uint8"/><field name="ap_lateral" type="uint8"/>
        <field name="ap_horizontal" type="uint8"/>
      </message>
      <message name="NAVIGATION" id="10">
        <field name="cur_block" type="uint8"/><field name="cur_stage" type="uint8"/>
        <field name="dist2_wp" type="float" unit="m^2"/>
      </message>
    </class>
  </protocol>
</configuration>
'''
SYDNEY = (334000, -3752000, 56)
"""A UTM position south of the equator as Paparazzi writes it: negative northing, no false northing."""


def _south(north_cm: int, east_cm: int, zone: int) -> tuple[float, float]:
    """The same position by pyproj's southern zone (false northing 10,000 km)."""
    lon, lat = Transformer.from_crs(f"EPSG:{32700 + zone}", "EPSG:4326", always_xy=True).transform(
        east_cm / 100, north_cm / 100 + 10_000_000)
    return lat, lon


@pytest.fixture
def synthetic(tmp_path):
    """A lenient .log and a .data with good, unknown and malformed lines and a reference that moves."""
    (tmp_path / "x.log").write_text(LENIENT_LOG)
    e, n, z = SYDNEY
    lines = [
        "1.000 7 ALIVE 1,2,3,4", "1.100 7 PPRZ_MODE 2 3 3 1", f"1.200 7 NAVIGATION_REF {e} {n} {z}",
        "1.300 7 NAVIGATION 1 0 400.",
        f"2.000 7 GPS 3 {e * 100} {n * 100} 900 150000 1500 -20 345600000 {z}",
        "2.100 7 NO_SUCH_MESSAGE 1 2", "2.200 7 GPS 3 1 2", "garbage", "x.y 7 NAVIGATION 1 0 4.",
        "2.300 7 NAVIGATION 1 zero 4.", "",
        f"10.000 7 NAVIGATION_REF {e + 1000} {n - 2000} {z}",
        f"11.000 7 GPS 3 {(e + 1000) * 100} {(n - 2000) * 100} 1800 151000 1600 0 345609000 {z}",
        "12.000 7 NAVIGATION 2 1 900.",
    ]
    (tmp_path / "x.data").write_text("\n".join(lines) + "\n")
    return tmp_path / "x.data"


def test_lenient_log_definitions_and_configuration(synthetic):
    log = Log.open(synthetic)
    assert set(log.definitions) == {"GPS", "NAVIGATION_REF", "ALIVE", "PPRZ_MODE", "NAVIGATION"}
    assert len(log.definitions["GPS"].fields) == 9
    assert log.start == 1000000000.5
    assert log.aircraft["7"].name == "Tux" and log.aircraft["7"].ground_alt == 120.0
    text = read_definitions(LENIENT_LOG)  # the same text, straight
    assert text["PPRZ_MODE"].fields[0].values == ("MANUAL", "AUTO1", "AUTO2")


def test_unknown_and_malformed_lines_are_counted(synthetic):
    log = Log.open(synthetic)
    records = _read(log)
    c = log.counts
    assert c.lines == 13 and len(records) == 9 == c.good
    assert c.unknown == Counter({"NO_SUCH_MESSAGE": 1})
    assert c.malformed == Counter({"GPS with 3 fields (its definition has 9)": 1, "fewer than 3 words": 1,
                                   "time not a number": 1})
    alive = records[0]
    assert alive.get("md5sum") == [1, 2, 3, 4]  # an array
    bad = next(r for r in records if r.time == 2.3)
    with pytest.raises(ValueError, match="zero"):
        bad.get("cur_stage")
    assert bad.get("cur_block") == 1
    ground = list(ground_messages(log))
    assert log.counts.malformed["NAVIGATION: NAVIGATION.cur_stage: 'zero' is not a uint8"] == 1
    assert [t for t, _ in ground] == sorted(t for t, _ in ground)


def test_southern_utm_and_a_reference_that_moves(synthetic):
    e, n, z = SYDNEY
    lat, lon = latlon_of_utm(e, n, z)
    want = _south(n * 100, e * 100, z)
    assert lat < 0 and (lat, lon) == pytest.approx(want, abs=1e-7)
    ground = list(ground_messages(Log.open(synthetic)))
    params = [(t, FLIGHT_PARAM.parse(line)) for t, line in ground if " FLIGHT_PARAM " in line]
    before = next(m for t, m in params if 2.0 < t < 10.0)
    after = params[-1][1]
    assert (before.lat, before.long) == pytest.approx(want, abs=1e-7)
    assert (after.lat, after.long) == pytest.approx(_south((n - 2000) * 100, (e + 1000) * 100, z), abs=1e-7)
    assert before.alt == pytest.approx(150.0) and before.agl == pytest.approx(30.0)  # mm, over the plan's 120 m
    assert before.speed == pytest.approx(15.0) and before.course == pytest.approx(90.0)
    navs = [NAV_STATUS.parse(line) for t, line in ground if " NAV_STATUS " in line]
    assert navs[0].dist_to_wp == pytest.approx(20.0) and navs[-1].cur_block == 2
    assert AP_STATUS.parse(next(line for _, line in ground if " AP_STATUS " in line)).ap_mode == "AUTO2"
    week = (1000000000.5 - GPS_EPOCH) // 604800  # the log's start gives the GPS week of a message without one
    assert before.unix_time == GPS_EPOCH + week * 604800 + 345600 and before.itow == 345600000


def test_ground_stream_of_the_2014_flight(flight):
    log, records, _, ground = flight
    assert [t for t, _ in ground] == sorted(t for t, _ in ground)
    fixes = [(r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("utm_zone")) for r in records
             if r.name == "GPS" and r.get("mode") == 3]
    lats, lons = zip(*(latlon_of_utm(*f) for f in fixes))
    params = [FLIGHT_PARAM.parse(line) for _, line in ground if " FLIGHT_PARAM " in line]
    fixed = [p for p in params if p.unix_time > 0]
    assert len(params) > 2500 and len(fixed) > 2000  # every 0.5 s for 25 min
    for p in fixed:
        assert min(lats) - 1e-7 <= p.lat <= max(lats) + 1e-7 and min(lons) - 1e-7 <= p.long <= max(lons) + 1e-7
    assert max(lats) - min(lats) < 0.02 and max(lons) - min(lons) < 0.03  # one field, not the world
    assert max(p.speed for p in fixed) > 10 and max(p.alt for p in fixed) > 350
    modes = Counter(AP_STATUS.parse(line).ap_mode for _, line in ground if " AP_STATUS " in line)
    assert modes["AUTO2"] > modes["MANUAL"] > 0
    winds = [WIND.parse(line) for _, line in ground if " WIND " in line]
    assert winds and all(0 <= w.dir < 360 and 0 <= w.wspeed < 25 for w in winds)


def test_wind_fit_finds_a_known_wind():
    wind, airspeed = (3.0, -4.0), 15.0
    speeds = [(wind[0] + airspeed * math.sin(c), wind[1] + airspeed * math.cos(c))
              for c in (i * 2 * math.pi / 12 for i in range(12))]
    w, mean, stddev = wind_fit(speeds, (0.0, 0.0))
    assert w == pytest.approx(wind, abs=0.1) and mean == pytest.approx(airspeed, abs=0.1) and stddev <= 0


def test_ground_stream_feeds_the_environment_link(flight):
    _, _, _, ground = flight
    base = default_mission()
    # The patrol's mission placed on the flight's field (its telemetry farther than 10 km is implausible).
    mission = dataclasses.replace(base, lat0=50.725, lon0=7.55,
                                  drones=(dataclasses.replace(base.drones[0], id=217), *base.drones[1:]))
    link = PaparazziLink(mission, request_prefix="9")
    states = []
    for _, line in ground:
        try:
            _, news = link.handle(line)
        except ValueError:
            continue  # ground messages the environment does not read (WAYPOINT_MOVED, ...)
        states += [n for n in news if isinstance(n, AircraftState)]
    assert len(states) > 5000 and {s.ac_id for s in states} == {217}
    assert any(s.automatic for s in states) and any(not s.automatic for s in states)
    flying = [s for s in states if s.speed > 10]
    assert flying and all(50.7 < s.lat < 50.75 and 7.5 < s.lon < 7.6 for s in flying)


def test_log_info_command(shared, capsys):
    assert main(["log", "info", str(shared / FLIGHT)]) == 0
    out = capsys.readouterr().out
    assert "aircraft 217 (VivifyMK1)" in out and "GPS 2484" in out and "AUTO2" in out
    assert main(["log", "info", str(shared / RECENT)]) == 2
    assert "--messages" in capsys.readouterr().err
    assert main(["log", "info", str(shared / RECENT), "--messages", str(shared / MESSAGES)]) == 0
    assert "malformed: ENERGY with 6 fields (its definition has 7): 193" in capsys.readouterr().out
