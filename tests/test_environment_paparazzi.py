"""The environment's Paparazzi link alone: ground lines become aircraft states, commands become ground lines."""

import pytest

from patrol.agents.environment.orders import OrderNames
from patrol.agents.environment.paparazzi import ASK_AGAIN_TICKS, PaparazziLink, stages
from patrol.agents.environment.tracker import AircraftState, Command, Dropped, Stage
from patrol.agents.flightplan import read_flight_plan, write_flight_plan
from patrol.agents.mission import EIGHT_RADIUS, Wind
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (AIRCRAFT_DIE, AP_STATUS, CONFIG, DL_SETTING, FLIGHT_PARAM, JUMP_TO_BLOCK,
                                    MOVE_WAYPOINT, NAV_STATUS, WIND, BadMessage, format_answer)
from patrol.agents.vocabulary import Order

MISSION = default_mission()
EPOCH = 1_000_000.0


@pytest.fixture
def plan(tmp_path):
    return write_flight_plan(MISSION, tmp_path / "flight_plan.xml")


@pytest.fixture
def link(plan):
    """A link that has found aircraft 1 and read its flight plan."""
    link = PaparazziLink(MISSION, request_prefix="42", flight_plans=(plan.parent,))
    assert link.start(0.0) == ["patrol_env 42_1 AIRCRAFTS_REQ"]
    asked, news = link.handle("42_1 ground AIRCRAFTS 1,replay1,99,")
    assert asked == ["patrol_env 42_2 CONFIG_REQ 1"] and news == []  # replay1 and 99 are not the mission's
    assert not link.carries_out(1)
    asked, news = link.handle(format_answer("42_2", "ground", CONFIG, "1", f"file://{plan}", "file:///dev/null",
                                            "file:///dev/null", "file:///dev/null", "#ff0000", "ac1"))
    assert asked == [] and news == [AircraftState(1)]  # nothing seen yet: no fix, no stage
    assert link.carries_out(1)
    return link


def nav(block: int) -> str:
    return NAV_STATUS.format("1", block, 0, 0, 0, 43.5, 1.2, 0, 225, 0, 0)


def test_ground_lines_become_the_aircraft_state(link, plan):
    asked, [s] = link.handle(FLIGHT_PARAM.format("1", 0, 0, 90, 43.4601234, 1.2701234, 14.5, 87.5, 190.0, 0, 0,
                                                 EPOCH + 12.0, 0, 15.0))
    assert asked == []  # configured already
    assert (s.time, s.lat, s.lon, s.course, s.speed, s.alt, s.stage) == (0.0, 43.4601234, 1.2701234, 87.5, 14.5,
                                                                         190.0, None)
    _, [s] = link.handle(FLIGHT_PARAM.format("1", 0, 0, 90, 43.46, 1.27, 14.5, 87.5, 190.0, 0, 0, EPOCH + 14.5, 0, 15))
    assert s.time == 2.5  # mission time counts from the first fix
    _, [s] = link.handle(AP_STATUS.format("1", "AUTO2", "COURSE", "WAYPOINT", "ALT", "3D", "OFF", 42, "OK"))
    assert (s.automatic, s.killed, s.flight_time) == (True, False, 42.0)
    _, [s] = link.handle(AP_STATUS.format("1", "MANUAL", "COURSE", "WAYPOINT", "ALT", "3D", "ON", 43, "OK"))
    assert (s.automatic, s.killed) == (False, True)
    fp = read_flight_plan(plan)
    expected = {"Holding point": Stage.HOLDING, "Takeoff": Stage.TAKING_OFF, "Standby": Stage.STANDBY,
                "Identify": Stage.TASK, "Drop": Stage.TASK, "Scan": Stage.TASK, "Land": Stage.LANDING,
                "Landed": Stage.LANDED, "HOME": None}
    for name, stage in expected.items():
        _, [s] = link.handle(nav(fp.block_id(name)))
        assert s.stage is stage, name
    assert link.handle(nav(len(fp.blocks))) == ([], [])  # no such block: logged, nothing changes


def test_other_aircraft_and_other_lines(link):
    assert link.handle(FLIGHT_PARAM.format("replay1", 0, 0, 90, 43.5, 1.2, 0, 90, 175, 0, 0, EPOCH, 0, 0)) == ([], [])
    assert link.handle(NAV_STATUS.format("2", 0, 0, 0, 0, 43.5, 1.2, 0, 225, 0, 0)) == ([], [])  # no plan yet
    asked, news = link.handle(FLIGHT_PARAM.format("3", 0, 0, 90, 43.5, 1.2, 0, 90, 175, 0, 0, EPOCH, 0, 0))
    assert asked == ["patrol_env 42_3 CONFIG_REQ 3"] and news[0].ac_id == 3  # seen before it was listed
    assert link.handle(AIRCRAFT_DIE.format("1", sender="ground")) == ([], [Dropped(1)])
    assert link.handle(WIND.format("1", 270.0, 4.0, 15.0, 0.0)) == ([], [Wind.from_paparazzi(270.0, 4.0)])
    with pytest.raises(BadMessage, match="not for the environment agent"):
        link.handle("ground TELEMETRY_STATUS 1 x 0 0 0 0 0 0 0 0 0 0")
    with pytest.raises(BadMessage):
        link.handle("ground FLIGHT_PARAM 1 2 3")


def test_the_server_is_asked_again_until_it_answers():
    link = PaparazziLink(MISSION, request_prefix="7")
    link.start(0.0)
    assert link.tick(0.5) == []
    assert link.tick(1.0) == ["patrol_env 7_2 AIRCRAFTS_REQ"]
    link.handle("7_2 ground AIRCRAFTS 1,")
    assert link.tick(5.0) == []


def test_before_any_telemetry_the_server_is_asked_again_though_mission_time_stands_still():
    """The first request may go out before the server's handshake (Ivy drops it): the mission clock
    does not move before a first fix, so the ticks count."""
    link = PaparazziLink(MISSION, request_prefix="7")
    link.start(0.0)
    asked = [link.tick(0.0) for _ in range(ASK_AGAIN_TICKS)]
    assert asked[:-1] == [[]] * (ASK_AGAIN_TICKS - 1) and asked[-1] == ["patrol_env 7_2 AIRCRAFTS_REQ"]


def test_commands_become_ground_lines_with_the_flight_plans_ids(link, plan):
    fp = read_flight_plan(plan)
    t4 = MISSION.target("T4")
    lines = link.commands(Command(1, Order.EIGHT, MISSION.wind, target=t4))
    moved = [MOVE_WAYPOINT.parse(l).wp_id for l in lines if " MOVE_WAYPOINT " in l]
    assert moved == [fp.waypoint_id("EIGHT_C"), fp.waypoint_id("EIGHT_T")]
    setting = DL_SETTING.parse(lines[-2])
    assert (setting.index, setting.value) == (fp.setting_index("eight_radius"), t4.radius or EIGHT_RADIUS)
    assert JUMP_TO_BLOCK.parse(lines[-1]) == {"ac_id": "1", "block_id": fp.block_id("Identify")}
    assert all(l.startswith("patrol_env ") for l in lines)
    land = link.commands(Command(1, Order.LAND, MISSION.wind))
    assert JUMP_TO_BLOCK.parse(land[-1]).block_id == fp.block_id("Land")
    with pytest.raises(ValueError, match="aircraft 2 has no flight plan"):
        link.commands(Command(2, Order.TOFF, MISSION.wind))


def test_blocks_that_make_events_must_be_distinct():
    assert stages(OrderNames())["Standby"] is Stage.STANDBY
    with pytest.raises(ValueError, match="holding, standby and landed blocks must differ"):
        PaparazziLink(MISSION, OrderNames(landed="Holding point"))
