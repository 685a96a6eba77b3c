"""What a user reads of a run: the progress lines of ``patrol run``, and the report of a run folder."""

import pytest

from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import ENVIRONMENT, EVENT, ORDER
from patrol.launch import Progress
from patrol.report import make_report
from patrol.runner import run_mission
from patrol.sim.scenario import load_scenario

MISSION = default_mission()
PNG = b"\x89PNG\r\n\x1a\n"


def event(seq, drone, kind, target="-", time=10.0):
    return EVENT.format(seq, drone, kind, target, time, sender=ENVIRONMENT)


def order(seq, drone, kind="EIGHT", target="T1", time=10.0):
    return ORDER.format(seq, drone, kind, target, 43.5, 1.25, 0.0, 0.0, 0.0, time)


@pytest.fixture(scope="module")
def crashed(tmp_path_factory):
    """Scenario 3 flown in-process into a run folder, and its report."""
    run_dir = tmp_path_factory.mktemp("scenario3")
    scenario = load_scenario("scenario3", MISSION)
    outcome = run_mission(MISSION, scenario, "online", run_dir=run_dir)
    return scenario, outcome, make_report(run_dir)


def test_the_report_writes_both_charts(crashed):
    _, _, report = crashed
    for png in (report.map_png, report.gantt_png):
        assert png.read_bytes()[:8] == PNG and png.stat().st_size > 10_000


def test_the_report_lists_the_lost_drone_and_when_it_was_lost(crashed):
    scenario, outcome, report = crashed
    (crash,) = scenario.crashes
    assert set(report.outcome.lost) == {crash.drone} and report.outcome.lost == outcome.lost
    assert report.outcome.lost[crash.drone] > crash.at  # counted out once its telemetry fell silent
    assert report.outcome.drone_times[crash.drone] is None
    assert f"lost at {report.outcome.lost[crash.drone]:.0f} s" in report.outcome.table()


def test_the_lost_drones_cut_task_ends_where_it_was_lost(crashed):
    from patrol.agents.reactive.journal import Journal
    from patrol.report import task_bars

    scenario, outcome, report = crashed
    drone = scenario.crashes[0].drone
    journal = Journal(report.map_png.parent / "journal.sqlite")
    try:
        bars = task_bars(journal.rows(), [d.id for d in MISSION.drones])
    finally:
        journal.close()
    last = bars[drone][-1]
    assert last.outcome == "LOST_AC" and last.target and last.end == pytest.approx(outcome.lost[drone])
    others = [b for d, row in bars.items() if d != drone for b in row]
    assert others and all(b.outcome != "LOST_AC" for b in others)


def test_a_nominal_run_has_no_lost_drone(tmp_path):
    run_mission(MISSION, load_scenario("scenario0", MISSION), "offline", run_dir=tmp_path)
    report = make_report(tmp_path)
    assert report.outcome.lost == {} and "lost" not in report.outcome.table()


def test_progress_shows_a_repeated_line_once():
    p = Progress(targets=3, hold=0.0)
    for _ in range(4):  # the environment says a final event again (FINAL_REPEATS)
        p.take(event(9, 2, "LANDED", time=400.0), 1.0)
    assert len(p.due(1.0)) == 1


def test_progress_shows_lines_in_mission_time_order_events_first():
    p = Progress(targets=3, hold=0.5)
    p.take(order(2, 1, "EIGHT", "T2", time=90.0), 10.000)  # overtook its event on the other connection
    p.take(event(5, 1, "SUCCESS", "T1", time=90.0), 10.001)
    p.take(event(4, 3, "LOST_AC", "T3", time=80.0), 10.002)  # heard late
    assert p.due(10.4) == []  # still held
    shown = p.due(10.6)
    assert [line.split("]", 1)[1].split()[2:4] for line in shown] == [["LOST_AC", "T3"], ["SUCCESS", "T1"],
                                                                      ["->", "EIGHT"]]
    assert shown[2].endswith("(targets left: 2)")  # counts the success shown before it


def test_an_order_stamped_a_little_before_its_event_comes_after_it():
    p = Progress(targets=1, hold=0.0)
    p.take(event(1, 1, "READY", time=0.5), 1.0)
    p.take(order(1, 1, "TOFF", "-", time=0.48), 1.0)  # the reactive agent's clock, a little behind
    shown = p.due()
    assert "READY" in shown[0] and "-> TOFF" in shown[1] and "[    0.5 s]" in shown[1]


def test_table2_compares_online_with_the_proved_optimum():
    from patrol.experiment import optimum, verdicts

    best = optimum(MISSION)
    assert best.optimal
    figures = {0: {"reactive": [400.0, 420.0, 430.0], "offline": [380.0, 390.0, 395.0],
                   "online": [300.0, 310.0, 1.01 * best.makespan]}}
    (line,) = [v for v in verdicts(figures, best) if "optimum" in v]
    assert "1.0 % above the proved optimum" in line and f"{best.makespan:.1f} s" in line


def test_an_in_process_run_for_table2_keeps_the_agents_log_lines_off_the_terminal(capfd):
    from patrol.experiment import _agents_quiet

    with _agents_quiet():
        outcome = run_mission(MISSION, load_scenario("scenario3", MISSION), "reactive")
    assert outcome.lost  # the environment logged the loss...
    assert capfd.readouterr().err == ""  # ...and none of it reached stderr
