import math
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from patrol.agents.geo import LocalFrame
from patrol.agents.mission import Drone, Kind, Mission, MissionError, Point, Target, Wind
from patrol.agents.missionfile import default_mission, dumps_mission, load_mission, loads_mission

GOOD = """
lat0 = 43.539
lon0 = 1.245
[home]
x = 0
y = 0
[wind]
east = 2.0
north = 0.0
[[drones]]
id = 1
airspeed = 14.0
endurance = 1800
camera = true
balls = 1
[[targets]]
id = "A"
kind = "identify"
x = 100
y = 200
[[targets]]
id = "B"
kind = "drop"
x = -100
y = 50
[[targets]]
id = "C"
kind = "scan"
sw = { x = 0, y = 0 }
ne = { x = 100, y = 80 }
"""


def test_default_mission_is_the_papers_table2_mission():
    m = default_mission()
    kinds = [t.kind for t in m.targets]
    assert kinds.count(Kind.SCAN) == 1 and kinds.count(Kind.DROP) == 2 and kinds.count(Kind.IDENTIFY) == 7
    assert len(m.drones) == 3 and all(d.camera and d.balls == 1 and d.endurance == 1800 for d in m.drones)
    assert 0 < m.wind.speed < min(d.airspeed for d in m.drones)
    xs = [t.center.x for t in m.targets] + [m.home.x]
    ys = [t.center.y for t in m.targets] + [m.home.y]
    assert 800 < max(max(xs) - min(xs), max(ys) - min(ys)) < 2000  # a field of about 1 km


def test_good_mission_loads():
    m = loads_mission(GOOD)
    assert [t.id for t in m.targets] == ["A", "B", "C"]
    assert m.target("C").center.x == 50 and m.target("C").center.y == 40


def test_latlon_positions_are_converted_in_the_utm_frame():
    frame = LocalFrame(43.539, 1.245)
    lat, lon = frame.to_latlon(300.0, -120.0)
    m = loads_mission(GOOD.replace('x = 100\ny = 200', f'lat = {lat}\nlon = {lon}'))
    p = m.target("A").position
    assert abs(p.x - 300.0) < 1e-3 and abs(p.y + 120.0) < 1e-3
    # The UTM frame is not an equirectangular one: 1 km east is not 1000 m * cos(lat) of longitude.
    lat1, lon1 = frame.to_latlon(1000.0, 0.0)
    assert abs(lat1 - 43.539) > 1e-5


def test_dump_and_load_round_trip():
    m = default_mission()
    again = loads_mission(dumps_mission(m))
    assert again.targets == m.targets and again.drones == m.drones and again.wind == m.wind


def test_a_drones_link_reads_back_and_the_rest_take_the_runs():
    m = default_mission()
    assert all(d.link is None for d in m.drones) and m.links() == {1: "paparazzi", 2: "paparazzi", 3: "paparazzi"}
    assert m.links("mavlink") == {1: "mavlink", 2: "mavlink", 3: "mavlink"}  # --link mavlink: every drone
    text = dumps_mission(m)
    assert "link" not in text  # a link left to the run is not written out
    mixed = loads_mission(text.replace("id = 2\n", 'id = 2\nlink = "mavlink"\n', 1))
    assert mixed.drone(2).link == "mavlink" and mixed.drone(1).link is None
    assert mixed.links() == {1: "paparazzi", 2: "mavlink", 3: "paparazzi"}
    assert mixed.links("mavlink") == {1: "mavlink", 2: "mavlink", 3: "mavlink"}  # the mission's wins
    assert mixed.links("paparazzi") == mixed.placed("paparazzi").links("mavlink")  # placed: --link changes nothing
    again = loads_mission(dumps_mission(mixed.placed()))
    assert again.drones == mixed.placed().drones and [d.link for d in again.drones] == ["paparazzi", "mavlink",
                                                                                       "paparazzi"]
    with pytest.raises(ValueError, match="unknown link 'pigeon'"):
        m.links("pigeon")
    with pytest.raises(MissionError, match="link: must be paparazzi or mavlink"):
        Drone(1, 14.0, 1800.0, link="MAVLink")


def test_paparazzi_wind_convention():
    w = Wind.from_paparazzi(270.0, 4.0)  # from the west: the air moves east
    assert abs(w.east - 4.0) < 1e-9 and abs(w.north) < 1e-9
    direction, speed = Wind(east=0.0, north=-3.0).to_paparazzi()  # moving south: from the north
    assert abs(direction - 0.0) < 1e-9 or abs(direction - 360.0) < 1e-9
    assert speed == 3.0


BAD = [
    ("unknown kind", ('kind = "identify"\nx = 100', 'kind = "idenfity"\nx = 100'), "targets[1] (A).kind",
     "unknown kind"),
    ("duplicate target", ('id = "B"', 'id = "A"'), "targets[id=A].id", "duplicate target id"),
    ("drop but no balls", ("balls = 1", "balls = 0"), "targets", "no drone carries a ball"),
    ("scan but no camera", ("camera = true", "camera = false"), "targets", "no drone has a camera"),
    ("wind too strong", ("east = 2.0", "east = 14.5"), "drones[id=1].airspeed", "too slow for the wind"),
    ("wind above 0.8 airspeed", ("east = 2.0", "east = 11.5"), "drones[id=1].airspeed", "up to 0.8 of its airspeed"),
    ("balls beyond 1000", ("balls = 1", "balls = 10000000000000000000000"), "drones[1].balls", "0..1000"),
    ("airspeed beyond 100", ("airspeed = 14.0", "airspeed = 340.0"), "drones[1].airspeed", "at most 100"),
    ("endurance beyond 1e9", ("endurance = 1800", "endurance = 1e12"), "drones[1].endurance", "at most 1e+09"),
    ("climb rate beyond 50", ("balls = 1", "balls = 1\nclimb_rate = 500"), "drones[1].climb_rate", "at most 50"),
    ("take-off beyond an hour", ("balls = 1", "balls = 1\ntakeoff = 1e7"), "drones[1].takeoff", "at most 3600"),
    ("position too far", ("x = 100\ny = 200", "x = 1e7\ny = 200"), "targets[1] (A).x", "at most 200000"),
    ("far in the west", ("x = -100", "x = -3e5"), "targets[2] (B).x", "at most 200000 in size"),
    ("radius beyond 10 km", ('kind = "identify"', 'kind = "identify"\nradius = 1e6'), "targets[1] (A).radius",
     "at most 10000"),
    ("duration beyond a day", ('kind = "drop"', 'kind = "drop"\nduration = 1e6'), "targets[2] (B).duration",
     "at most 86400"),
    ("height beyond 10 km", ("lon0 = 1.245", "lon0 = 1.245\nheight = 1e5"), "height", "at most 10000"),
    ("ground below the Dead Sea", ("lon0 = 1.245", "lon0 = 1.245\nground_alt = -1e4"), "ground_alt", "at least -500"),
    ("negative endurance", ("endurance = 1800", "endurance = -5"), "drones[1].endurance", "positive"),
    ("nan airspeed", ("airspeed = 14.0", "airspeed = nan"), "drones[1].airspeed", "finite"),
    ("infinite position", ("x = -100", "x = inf"), "targets[2] (B).x", "finite"),
    ("missing position", ("x = -100\ny = 50", ""), "targets[2] (B)", "needs a position"),
    ("unknown field", ("balls = 1", "balls = 1\nairsped = 3"), "drones[1].airsped", "unknown field"),
    ("string for a number", ("airspeed = 14.0", 'airspeed = "fast"'), "drones[1].airspeed", "must be a number"),
    ("corners inverted", ("ne = { x = 100, y = 80 }", "ne = { x = -10, y = 80 }"), "targets[3] (C).ne",
     "north and east"),
    ("bad ac_id", ("id = 1", "id = 300"), "drones[1].id", "ac_id"),
    ("bad target id", ('id = "A"', 'id = "A B"'), "targets[1] (A B).id", "letters"),
    ("both xy and latlon", ("x = 100\ny = 200", "x = 100\ny = 200\nlat = 43.5\nlon = 1.2"), "targets[1] (A)",
     "not both"),
    ("no drones", ("[[drones]]", "[[nodrones]]"), "nodrones", "unknown field"),
    ("unknown link", ("balls = 1", 'balls = 1\nlink = "pigeon"'), "drones[1].link", "paparazzi or mavlink"),
    ("link not a word", ("balls = 1", "balls = 1\nlink = 2"), "drones[1].link", "paparazzi or mavlink"),
]


@pytest.mark.parametrize("label,change,field,reason", BAD, ids=[b[0] for b in BAD])
def test_each_bad_mission_gets_its_error(label, change, field, reason):
    text = GOOD.replace(*change, 1)
    assert text != GOOD
    with pytest.raises(MissionError) as e:
        loads_mission(text)
    assert any(f == field and reason in r for f, r in e.value.problems), e.value.problems


def test_every_problem_is_reported_at_once():
    text = (GOOD.replace("airspeed = 14.0", "airspeed = -1").replace('kind = "drop"', 'kind = "bomb"')
            .replace("endurance = 1800", "endurance = nan").replace('id = "C"', 'id = "A"'))
    with pytest.raises(MissionError) as e:
        loads_mission(text)
    fields = [f for f, _ in e.value.problems]
    assert "drones[1].airspeed" in fields and "drones[1].endurance" in fields
    assert "targets[2] (B).kind" in fields and "targets[id=A].id" in fields


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(MissionError, match="not valid TOML"):
        loads_mission("lat0 = = 3")
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "nope.toml")


@pytest.mark.bus  # a real `python -m patrol.cli` process
def test_cli_reports_bad_mission_with_exit_code_2_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace('kind = "drop"', 'kind = "bomb"').replace("airspeed = 14.0", "airspeed = 0"))
    run = subprocess.run([sys.executable, "-m", "patrol.cli", "solve", str(bad)], capture_output=True, text=True)
    assert run.returncode == 2
    assert "Traceback" not in run.stderr
    assert "targets[2] (B).kind: unknown kind 'bomb'" in run.stderr
    assert "drones[1].airspeed: must be positive" in run.stderr


def test_can_do_needs_a_camera_for_identify_and_scan_and_a_ball_left_for_a_drop():
    m = loads_mission(GOOD)
    drone = m.drone(1)
    identify, drop, scan = m.target("A"), m.target("B"), m.target("C")
    assert drone.can_do(identify) and drone.can_do(scan) and drone.can_do(drop)
    assert not drone.can_do(drop, balls=0) and drone.can_do(identify, balls=0)
    no_camera = Drone(2, 14.0, 1800, camera=False, balls=0)
    assert not no_camera.can_do(identify) and not no_camera.can_do(scan) and not no_camera.can_do(drop)
    assert no_camera.can_do(drop, balls=2)


def _real(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def missions(draw) -> Mission:
    """Any mission within the model's bounds; every camera drone turns within 30 m in the wind, so the
    default eight (40 m) and survey turns (30 m) and the radii and grids drawn are all flyable."""
    position = st.builds(Point, _real(-1e5, 1e5), _real(-1e5, 1e5))
    ids = st.text("ABCXYZabc019_.-", min_size=1, max_size=6)
    targets = []
    for tid in draw(st.lists(ids, max_size=8, unique=True)):
        kind = draw(st.sampled_from(Kind))
        duration = draw(st.none() | _real(0, 1e4))
        if kind is Kind.SCAN:
            sw = draw(position)
            ne = Point(sw.x + draw(_real(1, 1e4)), sw.y + draw(_real(1, 1e4)))
            targets.append(Target(tid, kind, sw=sw, ne=ne, grid=draw(st.none() | _real(60, 1e3)), duration=duration))
        else:
            radius = draw(st.none() | _real(40, 1e3)) if kind is Kind.IDENTIFY else None
            targets.append(Target(tid, kind, position=draw(position), radius=radius, duration=duration))
    drops = sum(t.kind is Kind.DROP for t in targets)
    drones = []
    for i, ac_id in enumerate(draw(st.lists(st.integers(1, 255), min_size=1, max_size=5, unique=True))):
        drones.append(Drone(
            ac_id, draw(_real(8, 16)), draw(_real(1, 1e5)), camera=i == 0 or draw(st.booleans()),
            balls=draw(st.integers(0, 3)) + (drops if i == 0 else 0), takeoff=draw(st.none() | _real(0, 600)),
            landing=draw(st.none() | _real(0, 600)), climb_rate=draw(_real(0.1, 10)),
            descent_rate=draw(_real(0.1, 10)), max_bank=draw(_real(55, 80)), name=draw(st.text(max_size=8))))
    speed, angle = draw(_real(0, 3)), draw(_real(0, 6.3))
    return Mission(lat0=draw(_real(-80, 84)), lon0=draw(_real(-180, 180)), home=draw(position),
                   drones=tuple(drones), targets=tuple(targets),
                   wind=Wind(speed * math.cos(angle), speed * math.sin(angle)), ground_alt=draw(_real(-500, 5000)),
                   height=draw(_real(1, 1000)), name=draw(st.text(max_size=12)))


@given(missions())
def test_a_mission_dumped_then_loaded_is_the_same_mission(mission):
    assert loads_mission(dumps_mission(mission)) == mission
