"""The whole patrol in-process: simulator and the three agents' cores on a discrete-event clock."""

from functools import cache

import pytest

from patrol.agents.missionfile import default_mission
from patrol.agents.reactive import MODES
from patrol.report import make_report
from patrol.runner import run_mission
from patrol.sim.scenario import load_scenario

MISSION = default_mission()
ALL = sorted(t.id for t in MISSION.targets)


@cache
def flown(scenario: int, mode: str):
    """The in-process run of a scenario in a mode, flown once for all the tests that read it (runs are
    deterministic: a test below checks it)."""
    return run_mission(MISSION, load_scenario(f"scenario{scenario}", MISSION), mode)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("scenario", range(6))
def test_every_target_is_done_in_every_scenario_and_mode(scenario, mode):
    result = flown(scenario, mode)
    assert result.finished
    assert sorted(result.done) == ALL and result.left == []  # each target exactly once
    crashed = {3} if scenario >= 3 else set()
    for drone, time in result.drone_times.items():
        if drone in crashed:
            assert time is None
        else:
            assert time is not None and 200.0 < time < 1800.0
    if mode == "reactive":
        assert result.decisions["plan"] == 0
    else:
        assert result.decisions["plan"] > 0


def test_in_process_runs_are_deterministic():
    a = flown(4, "online")
    b = run_mission(MISSION, load_scenario("scenario4", MISSION), "online")
    assert a.drone_times == b.drone_times and a.events == b.events


def test_planning_beats_the_rules_when_nothing_goes_wrong():
    times = {mode: flown(0, mode).makespan for mode in MODES}
    assert times["online"] <= times["offline"] + 1e-6
    assert times["online"] < times["reactive"]


def test_run_folder_holds_the_journal_and_the_report(tmp_path):
    result = run_mission(MISSION, load_scenario("scenario1", MISSION), "online", run_dir=tmp_path)
    assert (tmp_path / "journal.sqlite").stat().st_size > 0
    report = make_report(tmp_path)
    assert report.outcome.drone_times == result.drone_times
    assert report.outcome.done == result.done
    for png in (report.map_png, report.gantt_png):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
