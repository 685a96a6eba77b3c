"""Flight plans read the way Paparazzi's generator numbers them: ours, real competition plans, dumps."""

import xml.etree.ElementTree as ET
from dataclasses import replace

import pytest

from patrol.agents.flightplan import (FlightPlanError, flat_stages, mission_flight_plan, parse_flight_plan,
                                      patrol_plan_path, read_flight_plan, write_flight_plan)
from patrol.agents.mission import Point
from patrol.agents.missionfile import default_mission


def test_patrol_plan_ids_are_the_contract():
    fp = read_flight_plan(patrol_plan_path())
    assert [(b.id, b.name) for b in fp.blocks] == [
        (0, "Holding point"), (1, "Takeoff"), (2, "Standby"), (3, "Identify"), (4, "Drop"), (5, "Scan"),
        (6, "Land"), (7, "Landed"), (8, "HOME")]
    assert [(w.id, w.name) for w in fp.waypoints] == list(enumerate(
        ["HOME", "STDBY", "CLIMB", "EIGHT_C", "EIGHT_T", "DROP_START", "DROP_TARGET", "DROP_END", "S1", "S2",
         "AF", "TD"], 1))
    assert fp.settings == ("eight_radius", "survey_grid") and fp.setting_index("survey_grid") == 1
    assert [(v.min, v.max) for v in fp.variables] == [(10, 200), (10, 500)]
    home = fp.waypoint("HOME")
    assert (fp.lat0, fp.lon0, fp.ground_alt, home.x, home.y) == (43.539, 1.245, 175, 100, 8.5)
    assert fp.waypoint("TD").alt == 175 and fp.waypoint("AF").alt == fp.alt == 225
    # Stage numbers as the generator gives them: eight and survey_rectangle take two (init + loop).
    assert [(s.kind, s.no) for s in fp.block("Identify").stages] == [("eight", 1)]
    assert [(s.kind, s.no) for s in fp.block("Scan").stages] == [("survey_rectangle", 1)]
    assert [s.kind for s in fp.block("Drop").stages] == ["go", "go", "call", "go", "call", "deroute"]
    eight = fp.block("Identify").stages[0]
    assert [eight.get(key) for key in ("center", "turn_around", "radius")] == ["EIGHT_C", "EIGHT_T", "eight_radius"]
    (exc,) = fp.block("Takeoff").exceptions
    assert exc.deroute == "Standby" and exc.cond == "GetPosAlt() > WaypointAlt(WP_CLIMB)"
    # Valid strict XML, as the generator's parser needs.
    root = ET.parse(patrol_plan_path()).getroot()
    assert [c.tag for c in root] == ["waypoints", "variables", "exceptions", "blocks"]


def test_emav2008_competition_plan(shared):
    path = shared / "data/paparazzi/flight_plans/EMAV2008.xml"
    with pytest.raises(ET.ParseError):  # raw && inside attributes: strict XML refuses it
        ET.parse(path)
    fp = read_flight_plan(path)
    blocks = {b.id: b.name for b in fp.blocks}
    assert blocks[0] == "Wait GPS" and blocks[1] == "Holding point" and blocks[2] == "Takeoff"
    assert blocks[3] == "Standby" and blocks[4] == "Figure 8 around wp 1" and blocks[8] == "Survey S1-S2"
    assert blocks[11] == "land" and blocks[21] == "bomb" and blocks[23] == "shoot" and blocks[29] == "HOME"
    assert len(fp.blocks) == 30
    wps = {w.id: w.name for w in fp.waypoints}
    assert [wps[i] for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 15, 16, 17, 27)] == [
        "HOME", "STDBY", "1", "2", "MOB", "S1", "S2", "AF", "TD", "BASELEG", "CLIMB", "START", "CAR", "DROP", "SF"]
    eight = fp.block("Figure 8 around wp 1").stages[0]
    assert (eight.kind, eight.get("center"), eight.get("turn_around")) == ("eight", "1", "2")
    survey = fp.block("Survey S1-S2").stages[0]
    assert survey.kind == "survey_rectangle"
    assert (survey.get("grid"), survey.get("wp1"), survey.get("wp2")) == ("150", "S1", "S2")
    (exc,) = fp.exceptions
    assert (exc.cond, exc.deroute) == ("datalink_time > 60", "Standby")
    assert fp.block("Takeoff").exceptions[0].cond == "GetPosAlt() > GetAltRef()+40"
    circle = fp.block("land").stages[1]
    assert "&&" in circle.get("until") and circle.get("wp") == "BASELEG"
    assert fp.block("flare").stages[1].kind == "deroute" and fp.block("flare").stages[1].get("block") == "flare"
    # A waypoint given by lat/lon is placed from them, in the UTM frame (CAR: lat/lon win over x/y).
    car = fp.waypoint("CAR")
    assert (car.x, car.y) == pytest.approx(fp.frame.to_xy(52.526086, 10.462278))
    assert car.x == pytest.approx(-105.8, abs=0.5)  # not the x="-97.1" written beside them


def test_mav07_competition_plan(shared):
    fp = read_flight_plan(shared / "data/paparazzi/flight_plans/mav07.xml")
    assert fp.block_id("init") == 0 and fp.block_id("identify T1") == 4 and fp.block_id("survey T3") == 7
    assert fp.block_id("shoot") == 11 and fp.blocks[-1].name == "HOME" and fp.blocks[-1].id == 21
    assert fp.waypoint_id("HOME") == 1 and fp.waypoint_id("T1") == 2 and fp.waypoint_id("TOD") == 33
    survey = fp.block("survey T3").stages[0]
    assert (survey.get("wp1"), survey.get("wp2"), survey.get("grid")) == ("T3_SW", "T3_NE", "180")
    assert [e.deroute for e in fp.exceptions] == ["kill", "standby"]
    # init: set, while (with its loop stage), set -> numbers 0, 1, 3
    assert [(s.kind, s.no) for s in fp.block("init").stages] == [("set", 0), ("while", 1), ("set", 3)]
    assert fp.block("align").exceptions[0].cond == "NavDropUpdateRelease(WP_TARGET)"


def _dump(text: str, numbers) -> str:
    """Our plan as the generator dumps it: blocks carrying no=..., HOME included, in a <dump>."""
    blocks = text.split("<blocks>")[1].split("</blocks>")[0]
    numbered = blocks
    for i, name in enumerate(numbers):
        numbered = numbered.replace(f'<block name="{name}"', f'<block no="{i}" name="{name}"', 1)
    numbered += '<block no="8" name="HOME"><home no="0"/></block>\n'
    body = text.split("<flight_plan", 1)[1].replace(blocks, numbered)
    return "<dump><flight_plan" + body + "<stages/></dump>"


def test_expanded_dump_is_read_as_it_stands():
    text = patrol_plan_path().read_text()
    names = ["Holding point", "Takeoff", "Standby", "Identify", "Drop", "Scan", "Land", "Landed"]
    fp = parse_flight_plan(_dump(text, names))
    assert [(b.id, b.name) for b in fp.blocks] == list(enumerate(names + ["HOME"]))
    swapped = _dump(text, names).replace('no="2" name="Standby"', 'no="5" name="Standby"')
    with pytest.raises(FlightPlanError, match="no=5 but is number 2"):
        parse_flight_plan(swapped)


PLAN = """<flight_plan name="t" lat0="43.5" lon0="1.2" alt="200" ground_alt="150" security_height="25"
 max_dist_from_home="1000">
  <waypoints>
    <waypoint name="HOME" x="0" y="0"/>
    <waypoint name="A" x="10" y="20"/>
  </waypoints>
  <blocks>
    <block name="one">
      BODY
    </block>
  </blocks>
</flight_plan>"""


@pytest.mark.parametrize("body, line, element, reason", [
    ('<loop wp="A"/>', 9, "loop", "unknown stage"),
    ('<go wp="B"/>', 9, "go", "'B' is not a waypoint"),
    ('<deroute block="two"/>', 9, "deroute", "unknown block 'two'"),
    ('<eight center="A" radius="10"/>', 9, "eight", "missing attribute 'turn_around'"),
    ('<exception cond="1" deroute="nowhere"/>', 9, "exception", "unknown block 'nowhere'"),
    ('<survey_rectangle wp1="A" wp2="HOME" grid="50" orientation="EW"/>', 9, "survey_rectangle", "NS or WE"),
    ('<go wp="A">', 10, "", "not well-formed"),
])
def test_what_the_reader_cannot_interpret_is_reported_with_line_and_element(body, line, element, reason):
    with pytest.raises(FlightPlanError, match=reason) as e:
        parse_flight_plan(PLAN.replace("BODY", body), "t.xml")
    assert e.value.line == line and e.value.element == element and str(e.value).startswith(f"t.xml:{line}:")


def test_plan_level_problems():
    with pytest.raises(FlightPlanError, match="HOME is required"):
        parse_flight_plan(PLAN.replace('name="HOME"', 'name="H"').replace("BODY", ""))
    with pytest.raises(FlightPlanError, match="lat0='x' is not a number") as e:
        parse_flight_plan(PLAN.replace('lat0="43.5"', 'lat0="x"').replace("BODY", ""))
    assert e.value.line == 1
    with pytest.raises(FlightPlanError, match="'p.xml' found neither next to the plan"):
        parse_flight_plan(PLAN.replace("<blocks>", '<includes><include name="x" procedure="p.xml"/></includes><blocks>')
                          .replace("BODY", ""))
    with pytest.raises(FlightPlanError, match="cannot read"):
        read_flight_plan("/nonexistent/plan.xml")


def test_mission_copy_is_placed_on_the_mission_field(tmp_path):
    mission = replace(default_mission(), lat0=48.3, lon0=7.1, home=Point(-50.0, 20.0), ground_alt=300.0, height=80.0)
    path = write_flight_plan(mission, tmp_path / "flight_plan.xml")
    ET.parse(path)  # strict XML
    fp = read_flight_plan(path)
    source = read_flight_plan(patrol_plan_path())
    assert (fp.lat0, fp.lon0, fp.ground_alt, fp.alt) == (48.3, 7.1, 300.0, 380.0)
    assert (fp.waypoint("HOME").x, fp.waypoint("HOME").y) == (-50.0, 20.0)
    assert fp.waypoint("TD").alt == 300.0 and fp.waypoint("CLIMB").alt == 380.0
    assert [(b.id, b.name) for b in fp.blocks] == [(b.id, b.name) for b in source.blocks]
    assert [(w.id, w.name) for w in fp.waypoints] == [(w.id, w.name) for w in source.waypoints]
    s0, s1 = source.waypoint("STDBY"), fp.waypoint("STDBY")  # moved with HOME
    assert (s1.x - s0.x, s1.y - s0.y) == pytest.approx((-150.0, 11.5), abs=0.06)
    assert "Takeoff" in mission_flight_plan(default_mission())


# ------------------------------------------------------------------------------------------------
# Paparazzi's preprocessing, construct by construct, on small synthetic plans.

PROCEDURE = """<procedure>
  <param name="R"/>
  <param name="H" default_value="30"/>
  <waypoints><waypoint name="P" x="50" y="0"/></waypoints>
  <exceptions><exception cond="GetPosAlt() @GT H" deroute="up"/></exceptions>
  <blocks>
    <block name="up"><circle wp="P" radius="R" until="NavCircleCount() @GT RR"/><deroute block="out"/></block>
    <block name="out"><deroute block="up"/></block>
  </blocks>
</procedure>"""


def test_include_prefixes_blocks_reroutes_and_replaces_params(tmp_path):
    (tmp_path / "proc.xml").write_text(PROCEDURE)
    text = PLAN.replace("<blocks>", '<includes><include name="I" procedure="proc.xml"><arg name="R" value="75"/>'
                                    '<with from="out" to="one"/></include></includes><blocks>').replace("BODY", "")
    (tmp_path / "plan.xml").write_text(text)
    fp = read_flight_plan(tmp_path / "plan.xml")
    assert [b.name for b in fp.blocks] == ["one", "I.up", "I.out", "HOME"]
    assert [w.name for w in fp.waypoints] == ["HOME", "A", "P"]  # waypoints keep their names (fp_proc.ml)
    circle, deroute = fp.block("I.up").stages
    assert circle.get("radius") == "75" and circle.get("until") == "NavCircleCount() @GT RR"  # whole names only
    assert deroute.get("block") == "one"  # <with from="out" to="one">
    assert fp.block("I.out").stages[0].get("block") == "I.up"  # prefixed
    (exc,) = fp.exceptions
    assert (exc.cond, exc.deroute) == ("GetPosAlt() @GT 30", "I.up")  # the default_value
    with pytest.raises(FlightPlanError, match="value required for param 'R'"):
        (tmp_path / "bad.xml").write_text(text.replace('<arg name="R" value="75"/>', ""))
        read_flight_plan(tmp_path / "bad.xml")


def test_path_becomes_go_stages():
    fp = parse_flight_plan(PLAN.replace("BODY", '<path wpts="HOME, A HOME" approaching_time="1"/><path wpts="A"/>'))
    stages = fp.block("one").stages
    assert [(s.kind, s.get("from"), s.get("wp"), s.get("hmode"), s.no) for s in stages] == [
        ("go", "HOME", "A", "route", 0), ("go", "A", "HOME", "route", 1), ("go", None, "A", None, 2)]
    assert stages[0].get("approaching_time") == "1"


def test_loops_flatten_as_the_generated_code_runs_them():
    body = '<for var="i" from="1" to="3"><while cond="x @LT 2"><go wp="A"/></while></for><go wp="HOME"/>'
    fp = parse_flight_plan(PLAN.replace("BODY", body))
    flat = flat_stages(fp.block("one").stages)
    assert [(s.kind, s.no, s.target) for s in flat] == [
        ("for_init", 0, -1), ("for", 1, 6), ("while", 2, 5), ("go", 3, -1), ("goto", 4, 2), ("goto", 5, 1),
        ("go", 6, -1)]


def test_variables_with_init_and_settings():
    fp = parse_flight_plan(PLAN.replace("<blocks>", '<variables><variable var="v" init="12.5"/>'
                                        '<variable var="s" init="3" min="0" max="9" step="1"/></variables><blocks>')
                           .replace("BODY", '<go wp="A"/>'))
    assert [(v.name, v.init, v.setting) for v in fp.variables] == [("v", "12.5", False), ("s", "3", True)]
    assert fp.settings == ("s",) and fp.setting_index("s") == 0
