"""The whole patrol over the real Ivy bus: simulator and three agents as processes, a bus of its own."""

import io

import pytest

from patrol.agents.bus import free_bus
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT
from patrol.agents.reactive.journal import Journal
from patrol.launch import Patrol, launch, watch
from patrol.report import make_report

pytestmark = pytest.mark.bus

MISSION = default_mission()
ALL = sorted(t.id for t in MISSION.targets)
SPEED = 25.0


@pytest.fixture
def patrol_of(tmp_path):
    """Patrols whose processes are always stopped, whatever the test does."""
    made = []

    def make(scenario, mode):
        p = Patrol(MISSION, scenario, mode, SPEED, free_bus(), tmp_path / f"{scenario}-{mode}")
        made.append(p)
        return p

    yield make
    for p in made:
        p.stop()


def test_nominal_mission_online_over_the_bus(tmp_path):
    out = io.StringIO()
    outcome = launch(MISSION, "scenario0", "online", SPEED, free_bus(), tmp_path, out=out, timeout=120)
    assert outcome.finished, out.getvalue()
    assert sorted(outcome.done) == ALL and outcome.left == []
    assert all(t is not None and t > 200 for t in outcome.drone_times.values())
    assert "LANDED" in out.getvalue() and "-> EIGHT" in out.getvalue()
    report = make_report(tmp_path)
    assert report.outcome.drone_times == outcome.drone_times
    logs = {p.name for p in tmp_path.glob("*.log")}
    assert logs == {"sim.log", "environment.log", "reactive.log", "deliberative.log", "launcher.log"}


def test_a_crashed_drone_is_lost_and_its_work_done_by_the_others(patrol_of):
    patrol = patrol_of("scenario3", "offline")
    patrol.start()
    assert watch(patrol, io.StringIO(), timeout=120)
    patrol.stop()
    outcome = patrol.outcome()
    assert outcome.drone_times[3] is None
    assert outcome.drone_times[1] is not None and outcome.drone_times[2] is not None
    assert sorted(outcome.done) == ALL


def test_a_reactive_agent_killed_mid_mission_resumes_from_its_journal(patrol_of):
    patrol = patrol_of("scenario1", "online")
    patrol.start()
    seen: list[str] = []

    def three_successes(line):
        seen.append(line)
        return sum(" SUCCESS " in l for l in seen if l.split()[1] == EVENT.name) >= 3

    assert not watch(patrol, io.StringIO(), timeout=60, until=three_successes)
    patrol.kill("reactive")  # SIGKILL: whatever it had in memory is gone
    patrol.start(["reactive"])
    assert watch(patrol, io.StringIO(), timeout=120, observer=lambda line, wall: seen.append(line))
    patrol.stop()
    outcome = patrol.outcome()
    assert sorted(outcome.done) == ALL and outcome.left == []  # no target lost, none done twice
    successes = {}
    for line in set(seen):
        if line.split()[1] == EVENT.name:
            e = EVENT.parse(line)
            if e.event == "SUCCESS":
                successes[e.target] = successes.get(e.target, 0) + 1
    assert sorted(successes) == ALL and set(successes.values()) == {1}
    journal = Journal(patrol.journal)
    try:
        assert journal.meta("mode") == "online" and len(journal.rows(direction="in")) > 10
    finally:
        journal.close()
