"""patrol export: a solved plan as each drone's whole mission, read back by pymavlink's mavwp and
checked against the adapter's items (docs/mavlink.md, "Plan files"; mavsdk's import: test_mavsdk.py)."""

import json
import os

import pytest

from patrol.agents.deliberative import solve
from patrol.agents.environment.mavlink import mission_items
from patrol.agents.environment.tracker import Command
from patrol.agents.mavmission import mavlink
from patrol.agents.missionfile import default_mission
from patrol.agents.mission import Kind
from patrol.agents.plan import Plan
from patrol.agents.problem import Problem
from patrol.agents.vocabulary import ORDER_OF_KIND, Order
from patrol.cli import main
from patrol.export import PLAIN_FRAMES, WAITING, drone_missions

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavwp  # noqa: E402 (after MAVLINK20: mavutil reads it on import)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """The default mission solved exactly, as ``patrol solve --json`` writes it."""
    mission = default_mission()
    result = solve(Problem.initial(mission), method="exact", time_limit=10.0)
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(json.dumps(result.to_json()))
    return mission, result.plan, path


def expected_items(mission, drone_id, route):
    """The adapter's items for the drone's orders one after another, less the waiting ones, home first."""
    orders = [(Order.TOFF, None), *((ORDER_OF_KIND[mission.target(t).kind], mission.target(t)) for t in route),
              (Order.LAND, None)]
    items = []
    for order, target in orders:
        planned = mission_items(Command(drone_id, order, mission.wind, target), mission, mission.drone(drone_id), None)
        items += ([] if items else planned.items[:1]) + [i for i in planned.items[1:] if i.command not in WAITING]
    return items


def test_waypoints_files_hold_each_drones_whole_mission_as_mavwp_reads_it(solved, tmp_path):
    mission, plan, path = solved
    assert main(["export", str(path), "--format", "waypoints", "-o", str(tmp_path / "out")]) == 0
    for drone_id, route in plan.routes.items():
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(tmp_path / "out" / f"drone{drone_id}.waypoints"))
        ours = expected_items(mission, drone_id, route)
        assert n == len(ours)
        for seq, item in enumerate(ours):
            wp = loader.wp(seq)
            assert (wp.seq, wp.command, wp.frame) == (seq, item.command, PLAIN_FRAMES.get(item.frame, item.frame))
            assert (wp.current, wp.autocontinue) == (int(seq == 0), 1)
            assert [wp.param1, wp.param2, wp.param3, wp.param4, wp.z] == pytest.approx(
                [item.param1, item.param2, item.param3, item.param4, item.z])
            assert (round(wp.x * 1e7), round(wp.y * 1e7)) == (item.x, item.y)  # degE7 kept exactly
        commands = [loader.wp(i).command for i in range(n)]
        assert commands[1] == mavlink.MAV_CMD_NAV_TAKEOFF and commands[-1] == mavlink.MAV_CMD_NAV_LAND
        assert commands[-3] == mavlink.MAV_CMD_DO_LAND_START
        assert not WAITING & set(commands)  # nothing waits for a next order: one mission, flown through
        drops = sum(mission.target(t).kind is Kind.DROP for t in route)
        assert commands.count(mavlink.MAV_CMD_DO_GRIPPER) == drops


def test_a_plan_file_is_qgroundcontrols_document_for_ardupilot_fixed_wing(solved, tmp_path):
    mission, plan, path = solved
    assert main(["export", str(path), "--mission", "default", "-o", str(tmp_path)]) == 0
    for drone_id, route in plan.routes.items():
        doc = json.loads((tmp_path / f"drone{drone_id}.plan").read_text())
        assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "patrol")
        assert doc["geoFence"] == {"version": 2, "circles": [], "polygons": []}
        assert doc["rallyPoints"] == {"version": 2, "points": []}
        m = doc["mission"]
        assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 1)
        home = mission.frame.to_latlon(mission.home.x, mission.home.y)
        assert m["plannedHomePosition"] == pytest.approx([*home, mission.ground_alt], abs=1e-7)
        ours = expected_items(mission, drone_id, route)[1:]  # home is plannedHomePosition, not an item
        assert [i["doJumpId"] for i in m["items"]] == list(range(1, len(ours) + 1))
        for entry, item in zip(m["items"], ours, strict=True):
            assert entry["type"] == "SimpleItem" and entry["autoContinue"] is True
            assert (entry["command"], entry["frame"]) == (item.command, PLAIN_FRAMES.get(item.frame, item.frame))
            located = item.frame != mavlink.MAV_FRAME_MISSION
            assert ("Altitude" in entry) is located
            if located:
                assert (entry["Altitude"], entry["AltitudeMode"], entry["AMSLAltAboveTerrain"]) == (item.z, 1, None)
                assert entry["params"][4:6] == pytest.approx([item.x / 1e7, item.y / 1e7], abs=1e-9)


def test_a_drone_with_no_target_gets_no_mission():
    mission = default_mission()
    plan = Plan.of(Problem.initial(mission), {1: ["T1"]})
    assert [m.drone for m in drone_missions(plan, mission)] == [1]


def test_bad_input_is_a_clear_error_not_a_traceback(solved, tmp_path, capsys):
    mission, plan, path = solved
    toml = tmp_path / "mission.toml"
    toml.write_text("[mission]\n")
    assert main(["export", str(toml), "-o", str(tmp_path)]) == 2
    assert "not JSON: expected the output of patrol solve --json" in capsys.readouterr().err
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"routes": {"1": ["T99"]}}))
    assert main(["export", str(other), "-o", str(tmp_path)]) == 2
    assert "T99" in capsys.readouterr().err
    half = tmp_path / "half.json"
    half.write_text(json.dumps({"routes": {"1": list(plan.routes[1])}}))  # the other drones' targets missing
    assert main(["export", str(half), "-o", str(tmp_path)]) == 2
    assert "is not a plan of this mission: target" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "missing.json"), "-o", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not list(tmp_path.glob("drone*"))  # nothing written for a bad plan
