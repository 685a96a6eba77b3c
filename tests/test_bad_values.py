"""Bad lines and bad values: the agents take a line in whole or not at all, and every mistake of the
user's gets one clear error (the command line: exit code 2, no traceback)."""

import logging
import sqlite3
import subprocess
import sys
import threading
import time

import pytest

from patrol.agents.deliberative import agent as deliberative_agent
from patrol.agents.deliberative.agent import AnytimeWorker, Deliberative, unreachable
from patrol.agents.mission import MAX_WIND_RATIO, MissionError, Point
from patrol.agents.missionfile import default_mission, dumps_mission
from patrol.agents.problem import DroneState, Problem
from patrol.agents.protocol import EVENT, ORDER, PLAN, PLAN_REQUEST, STATE, WIND_CHANGE, encode_routes
from patrol.agents.reactive import Reactive, core as reactive_core
from patrol.agents.reactive.core import MAX_AHEAD
from patrol.agents.reactive.journal import Journal, JournaledReactive, JournalError
from patrol.agents.timing import time_table
from patrol.bench.instances import generate

MISSION = default_mission()


def ev(kind, ac, target="-", t=0.0, seq=1):
    return EVENT.format(seq, ac, kind, target, t)


def state(ac, t, endurance=1700.0, balls=1, task_end=0.0, target="-"):
    return STATE.format(ac, "flying", 43.5, 1.4, 100, 0, 17, "-", target, task_end, balls, endurance, t)


def orders(lines):
    return [ORDER.parse(line) for line in lines if line.split()[1] == ORDER.name]


def snapshot(r: Reactive):
    return (sorted(r.pending), list(r.done), r.version, r.seq, r.clock, r.wind, r.plan, dict(r.decisions),
            {d.id: dict(vars(d)) for d in r.drones.values()})


def flying(mode="reactive") -> Reactive:
    """Drone 1 on its first task at 25 s, drones 2 and 3 waiting."""
    r = Reactive(MISSION, mode)
    r.start(0.0)
    r.handle(ev("READY", 1), 0.0)
    r.handle(ev("FLYING", 1, t=25.0, seq=2), 25.0)
    assert r.drones[1].target is not None
    return r


# -- the reactive agent: a line in whole or not at all -----------------------------------------------

def test_a_wind_the_drones_cannot_fly_in_is_rejected_and_the_patrol_goes_on():
    r = flying()
    before = snapshot(r)
    for east in (-1e308, 14.0, MAX_WIND_RATIO * 14.0 + 0.1):
        assert r.handle(WIND_CHANGE.format(east, 0.0, 30.0), 30.0) == []
    assert snapshot(r) == before and r.rejected == {"wind the drones cannot fly in": 3}
    # Drones still get their orders.
    out = orders(r.handle(ev("SUCCESS", 1, r.drones[1].target, t=90.0, seq=3), 90.0))
    assert out and out[0].ac_id == 1
    assert r.handle(WIND_CHANGE.format(MAX_WIND_RATIO * 14.0 - 0.1, 0.0, 95.0), 95.0) == [] and r.wind.east > 11


@pytest.mark.parametrize("line, reason", [
    (ev("READY", 99, t=499.5), "unknown drone"),
    (ev("LANDED", 2, t=499.5), "event the rules ignore"),
    (ev("SUCCESS", 1, "T9", t=499.5), "not the drone's task"),
    (ev("READY", 2, t=-5.0), "time before the mission"),
    (ev("READY", 2, t=25.0 + MAX_AHEAD + 1), "time too far ahead"),
    (state(1, 30.0, endurance=1e6), "implausible state"),
    (state(1, 30.0, balls=50), "implausible state"),
    (state(1, 30.0, task_end=1e7), "implausible state"),
    (state(42, 499.5), "unknown drone"),
    ("patrol_env PATROL_EVENT 1 2", "malformed"),
    ("intruder PATROL_EVENT 1 1 READY - 0.0", "malformed"),
    ("garbage", "not for the reactive agent"),
], ids=lambda x: x if isinstance(x, str) and len(x) < 30 else None)
def test_a_rejected_line_changes_nothing_not_even_the_clock(line, reason):
    r = flying()
    before = snapshot(r)
    assert r.handle(line, 30.0) == [] and r.settle(30.0) == []
    assert snapshot(r) == before and r.clock == 25.0 and r.rejected == {reason: 1}
    assert r.mission_times() == {1: None, 2: None, 3: None}


def test_a_state_taken_in_moves_the_clock():
    r = flying()
    r.handle(state(2, 40.0, endurance=1800.0), 40.0)
    assert r.clock == 40.0 and r.drones[2].endurance == 1800.0 and not r.rejected


def test_a_line_the_core_fails_on_leaves_it_as_it_was_and_the_journal_replays(tmp_path, monkeypatch, caplog):
    path = tmp_path / "journal.sqlite"
    a = JournaledReactive(MISSION, "reactive", Journal(path))
    a.handle(ev("READY", 1), 0.0)
    a.handle(ev("FLYING", 1, t=25.0, seq=2), 25.0)
    target = a.drones[1].target
    before = snapshot(a)
    real = reactive_core.finish_time

    def overflow(*args, **kwargs):
        raise OverflowError("math range error")

    # SUCCESS does its target, uses a ball, then fails choosing the next one: all of it is undone.
    monkeypatch.setattr(reactive_core, "finish_time", overflow)
    caplog.set_level(logging.ERROR, logger="patrol.reactive")
    assert a.handle(ev("SUCCESS", 1, target, t=80.0, seq=3), 80.0) == []
    assert snapshot(a) == before and a.rejected == {"failed": 1}
    assert any("failed on" in r.getMessage() for r in caplog.records)
    monkeypatch.setattr(reactive_core, "finish_time", real)
    rows = len(a.journal.rows())
    a.journal.close()
    b = JournaledReactive(MISSION, "reactive", Journal(path))
    assert b.resumed and len(b.journal.rows()) == rows and snapshot(b) == before and b.rejected == {"failed": 1}
    # The environment says the event again: now it is taken in.
    assert orders(b.handle(ev("SUCCESS", 1, target, t=80.0, seq=3), 81.0))
    b.journal.close()


def test_junk_is_counted_by_reason_not_journaled():
    journal = Journal(":memory:")
    r = JournaledReactive(MISSION, "reactive", journal)
    r.handle(ev("READY", 1), 0.0)
    rows = len(journal.rows())
    for i in range(2000):
        r.handle(ev("READY", 99, t=i / 10, seq=i), 1.0)
        r.handle(f"patrol_env PATROL_EVENT {i} junk", 1.0)
    assert len(journal.rows()) == rows
    assert journal.rejections() == {"unknown drone": 2000, "malformed": 2000} == r.rejected
    assert journal.db.execute("SELECT count(*) FROM rejected").fetchone()[0] == 2
    journal.close()


def test_taking_a_line_whole_costs_well_under_a_millisecond():
    """A rejected line pays for the snapshot and for putting it back, on 20 drones and 60 targets."""
    r = Reactive(generate("MAV20-60", 0), "online")
    r.start(0.0)
    for ac in r.drones:
        r.handle(ev("READY", ac, seq=ac), 0.0)
    r.settle(0.0)
    line = state(1, 1.0, endurance=1e6)
    logging.disable(logging.WARNING)
    try:
        n = 2000
        started = time.perf_counter()
        for _ in range(n):
            r.take(line, 1.0)
        per_line = (time.perf_counter() - started) / n
    finally:
        logging.disable(logging.NOTSET)
    assert r.rejected == {"implausible state": n}
    assert per_line < 5e-4, f"{per_line * 1e6:.0f} us a line"


# -- plans: late, old, never asked for, or no longer fitting -----------------------------------------

def test_a_plan_never_asked_for_or_older_than_the_one_held_is_rejected():
    r = Reactive(MISSION, "online")
    r.start(0.0)
    routes = encode_routes({1: ("T1",), 2: ("T2",), 3: ()})
    assert r.take(PLAN.format(7, 100.0, 90.0, 0, routes), 0.0).reason == "plan never asked for"
    assert r.plan is None
    planner = Deliberative(MISSION, method="exact")
    r.handle(ev("READY", 1), 0.0)
    request = [line for line in r.settle(0.0) if line.split()[1] == PLAN_REQUEST.name][0]
    r.handle(planner.handle(request, 0.0)[0], 0.0)
    assert r.plan.version == 1
    assert r.take(PLAN.format(0, 100.0, 90.0, 0, routes), 0.0).reason == "older plan"
    assert r.plan.version == 1


def test_a_late_plan_for_an_old_state_that_no_longer_fits_is_not_followed():
    m = MISSION
    r = Reactive(m, "online")
    first = r.start(0.0)[0]
    planner = Deliberative(m, method="exact")
    for ac in (1, 2, 3):
        r.handle(ev("READY", ac, seq=ac), 0.0)
    r.settle(0.0)
    r.handle(ev("FLYING", 1, t=25.0, seq=4), 25.0)  # no plan yet: the rule decides
    assert r.decisions == {"plan": 0, "rule": 1}
    target = r.drones[1].target
    r.handle(ev("FAIL", 1, target, t=60.0, seq=5), 60.0)
    r.settle(60.0)
    # The answer to the very first request comes now: it was made before drone 1 took its target
    # and failed it; it is held (no newer one is), but the FLYING that follows is the rule's when it
    # does not fit.
    late = planner.handle(first, 60.0)[0]
    r.handle(late, 61.0)
    assert r.plan is not None and r.plan.version == 0
    r.handle(ev("LOST_AC", 3, t=62.0, seq=6), 62.0)  # drone 3 leaves: the old plan gives it targets
    r.handle(ev("FLYING", 2, t=63.0, seq=7), 63.0)
    assert r.decisions["plan"] == 0 and r.drones[2].target is not None


# -- the deliberative agent --------------------------------------------------------------------------

def _request(balls="1", wind_east=0.0) -> str:
    return PLAN_REQUEST.format(3, 10.0, 0.0, wind_east, 0.0, "T1,T2", f"1:0:0:-:0:{balls}:1800:0")


@pytest.mark.parametrize("line", [_request(balls="10000000000000000000000"), _request(wind_east=13.0),
                                  _request().replace("1:0:0:", "1:1e308:0:")])
def test_a_request_with_bad_values_is_a_logged_rejection(line, caplog):
    caplog.set_level(logging.WARNING, logger="patrol.deliberative")
    assert Deliberative(MISSION, method="exact").handle(line, 0.0) == []
    assert any("rejected" in r.getMessage() for r in caplog.records)


def test_a_planner_that_fails_logs_it_and_serves_the_next_request(monkeypatch, caplog):
    sent, planned = [], threading.Event()
    real, calls = deliberative_agent.solve, []

    def solve(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise OverflowError("boom")
        return real(*args, **kwargs)

    def send(line):
        sent.append(line)
        planned.set()

    monkeypatch.setattr(deliberative_agent, "solve", solve)
    caplog.set_level(logging.ERROR, logger="patrol.deliberative")
    worker = AnytimeWorker(Deliberative(MISSION, method="exact"), send)
    worker.handle(_request())
    worker.interrupt(wait=True)  # the thread has ended, with the failure logged
    assert sent == [] and any("request 3 rejected" in r.getMessage() for r in caplog.records)
    worker.handle(_request())
    assert planned.wait(10.0)
    worker.interrupt(wait=True)
    assert {line.split()[1] for line in sent} == {PLAN.name}


def test_bounds_of_a_planning_state():
    with pytest.raises(MissionError, match="balls"):
        DroneState(1, Point(0, 0), balls=10**22, endurance=100.0)
    with pytest.raises(MissionError, match="endurance"):
        DroneState(1, Point(0, 0), balls=0, endurance=1e300)


def test_a_target_no_drone_can_reach_is_named():
    far = MISSION.targets[0]
    from dataclasses import replace

    moved = replace(MISSION, targets=(replace(far, position=Point(40_000.0, 0.0)), *MISSION.targets[1:]))
    table = time_table(Problem.initial(moved))
    assert unreachable(table) == {far.id: "too far: no drone that can do it gets there and back within its "
                                          "endurance"}
    assert unreachable(time_table(Problem.initial(MISSION))) == {}


# -- journals ----------------------------------------------------------------------------------------

def test_a_corrupt_or_unopenable_journal_is_a_journal_error(tmp_path):
    bad = tmp_path / "journal.sqlite"
    bad.write_text("not a database at all " * 100)
    with pytest.raises(JournalError, match="not a mission journal"):
        Journal(bad)
    with pytest.raises(JournalError, match="no folder"):
        Journal(tmp_path / "missing" / "journal.sqlite")
    damaged = tmp_path / "damaged.sqlite"
    Journal(damaged).close()
    db = sqlite3.connect(damaged)
    db.execute("INSERT INTO journal (wall, time, direction, name, line) VALUES (0, 'soon', 'in', 'X', 'x')")
    db.commit()
    db.close()
    with pytest.raises(JournalError, match="damaged"):
        JournaledReactive(MISSION, "online", Journal(damaged))


# -- the command line --------------------------------------------------------------------------------

def patrol(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "patrol", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def _one_clear_error(p, *words):
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and all(w in p.stderr for w in words), p.stderr


def test_cli_corrupt_journal(tmp_path):
    (tmp_path / "mission.toml").write_text(dumps_mission(MISSION))
    (tmp_path / "journal.sqlite").write_bytes(b"\x00garbage" * 200)
    _one_clear_error(patrol("report", str(tmp_path)), "not a mission journal")
    _one_clear_error(patrol("reactive", "--journal", str(tmp_path / "journal.sqlite")), "not a mission journal")


def test_cli_bad_numbers_in_a_mission_file(tmp_path):
    text = dumps_mission(MISSION).replace("balls = 1", "balls = 10000000000000000000000", 1)
    (tmp_path / "m.toml").write_text(text)
    _one_clear_error(patrol("solve", str(tmp_path / "m.toml")), "drones[1].balls", "0..1000")


def test_cli_names_the_target_no_drone_can_reach(tmp_path):
    from dataclasses import replace

    far = MISSION.targets[0]
    moved = replace(MISSION, targets=(replace(far, position=Point(40_000.0, 0.0)), *MISSION.targets[1:]))
    (tmp_path / "m.toml").write_text(dumps_mission(moved))
    p = patrol("solve", str(tmp_path / "m.toml"), "-q")
    assert p.returncode == 1 and "Traceback" not in p.stderr
    assert f"{far.id}: too far" in p.stderr


def test_cli_missing_output_folders_and_too_fast(tmp_path):
    _one_clear_error(patrol("generate", "MAV3-8", "-o", "missing/dir/x.toml", cwd=tmp_path), "no folder missing/dir")
    _one_clear_error(patrol("bench", "fig9", "-o", "missing/x.png", cwd=tmp_path), "no folder missing")
    _one_clear_error(patrol("experiment", "table2", "-o", "missing/x.png", cwd=tmp_path), "no folder missing")
    assert list(tmp_path.iterdir()) == []
    _one_clear_error(patrol("run", "--speed", "1000", cwd=tmp_path), "at most 100")


def test_cli_corrupt_ortools_cache(tmp_path):
    cache = tmp_path / "cache.json"
    cache.write_text("{not json")
    _one_clear_error(patrol("bench", "scale", "--ortools-cache", str(cache)), "not a JSON cache")
    cache.write_text('{"a@1": "fast"}')
    _one_clear_error(patrol("bench", "mtsplib", "--ortools-cache", str(cache)), "positive numbers")
