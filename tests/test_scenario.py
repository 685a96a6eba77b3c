"""Scenario files: the paper's six ship with the package; a bad file is reported whole."""

import pytest

from patrol.agents.mission import Wind
from patrol.agents.missionfile import default_mission
from patrol.cli import main
from patrol.sim.scenario import Crash, Failure, LinkLoss, ScenarioError, WindChange, load_scenario, scenario_from_dict


def test_the_papers_scenarios():
    mission = default_mission()
    s = [load_scenario(f"scenario{i}", mission) for i in range(6)]
    assert not s[0].failures and not s[0].crashes
    assert sorted(f.times for f in s[1].failures) == [1, 1]
    assert all(mission.target(f.target).kind.value == "identify" for f in s[1].failures)
    kinds = sorted((mission.target(f.target).kind.value, f.times) for f in s[2].failures)
    assert kinds == [("identify", 1), ("identify", 1), ("identify", 1), ("identify", 4), ("scan", 4)]
    for i in (3, 4, 5):
        assert s[i].failures == s[i - 3].failures
        assert s[i].crashes == (Crash(drone=3, at=150.0),)


def test_a_full_scenario():
    s = scenario_from_dict({
        "name": "storm", "fail": [{"target": "T1", "times": 2}],
        "crash": [{"drone": 1, "after_tasks": 2}],
        "link_loss": [{"drone": 2, "at": 100, "duration": 30}],
        "wind": [{"at": 300, "east": 6.0}, {"at": 200, "north": -2}],
    })
    assert s.failures == (Failure("T1", 2),)
    assert s.crashes == (Crash(1, None, 2),)
    assert s.link_losses == (LinkLoss(2, 100.0, None, 30.0),)
    assert s.winds == (WindChange(200.0, Wind(0.0, -2.0)), WindChange(300.0, Wind(6.0, 0.0)))


def test_every_problem_at_once(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("""
name = 3
colour = "red"
[[fail]]
target = "T1"
times = 0
[[fail]]
times = 1
[[crash]]
drone = 3
[[crash]]
drone = 2
at = 10
after_tasks = 1
[[link_loss]]
drone = 1
at = 5
duration = -1
[[wind]]
at = -1
east = "x"
""")
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    fields = [f for f, _ in e.value.problems]
    assert fields == ["colour", "name", "fail[1].times", "fail[2].target", "crash[1]", "crash[2]",
                      "link_loss[1].duration", "wind[1].at", "wind[1].east"]
    assert e.value.source == str(bad)


def test_checked_against_the_mission(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[fail]]\ntarget = "T9"\ntimes = 1\n[[crash]]\ndrone = 7\nat = 1\n[[wind]]\nat = 5\neast = 20\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(f, default_mission())
    assert [p for p, _ in e.value.problems] == ["fail[1].target", "crash[1].drone", "wind[1]"]
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    f.write_text("[[fail]\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(f)


def test_cli_reports_a_bad_scenario_with_exit_2(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[[crash]]\ndrone = "three"\nat = 1\n')
    assert main(["sim", "--scenario", str(f), "-b", "127.255.255.255:2999"]) == 2
    err = capsys.readouterr().err
    assert "bad scenario" in err and "crash[1].drone: must be an integer" in err and "Traceback" not in err
    assert main(["sim", "--scenario", "scenario9"]) == 2
    assert "shipped scenario" in capsys.readouterr().err
