"""Targets added and withdrawn by the operator while the patrol flies: the messages, the reactive
agent's handling (mission view, pendings, journal, plan requests), the deliberative agent and the
simulator learning added targets, the in-process run, and ``patrol target`` over the real bus."""

import io
import subprocess
import sys
from dataclasses import replace

import pytest

from patrol.agents import protocol as P
from patrol.agents.auth import Reason, Signer, Verifier
from patrol.agents.bus import free_bus
from patrol.agents.deliberative.agent import Deliberative
from patrol.agents.mission import Kind, Point, Target
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (EVENT, ORDER, PLAN, PLAN_REQUEST, TARGET, TARGET_ACK, TARGET_ADD,
                                    TARGET_WITHDRAW, Answer, decode_list, decode_routes, target_fields)
from patrol.agents.reactive import Reactive
from patrol.agents.reactive.journal import Journal, JournaledReactive
from patrol.report import make_report
from patrol.runner import run_mission
from patrol.sim.scenario import load_scenario

MISSION = default_mission()
ALL = sorted(t.id for t in MISSION.targets)
T9 = Target("T9", Kind.IDENTIFY, position=Point(700.0, 250.0))


def add_line(target=T9, seq=7, sender=None):
    return TARGET_ADD.format(seq, *target_fields(target, MISSION.frame), sender=sender)


def ev(kind, ac, target="-", t=0.0, seq=1):
    return EVENT.format(seq, ac, kind, target, t)


def named(lines, definition):
    return [definition.parse(line) for line in lines if line.split()[1] == definition.name]


def flying(r, ac=1, t=25.0):
    """Drone ``ac`` ready, taken off and flying its first target (at ``t``); the orders it got."""
    r.handle(ev("READY", ac, seq=ac), 0.0)
    return named(r.handle(ev("FLYING", ac, t=t, seq=10 + ac), t), ORDER)


# -- the messages ------------------------------------------------------------------------------------

@pytest.mark.parametrize("target", [T9, Target("D9", Kind.DROP, position=Point(-100.0, 50.0)),
                                    Target("S9", Kind.SCAN, sw=Point(0.0, 0.0), ne=Point(300.0, 200.0), grid=60.0),
                                    Target("R9", Kind.IDENTIFY, position=Point(10.0, 20.0), radius=55.0)])
def test_an_added_target_round_trips_through_its_messages(target):
    m = TARGET_ADD.parse(add_line(target))
    assert (m.sender, m.seq, m.target, m.kind) == (P.OPERATOR, 7, target.id, target.kind)
    back = P.decode_target(m, MISSION.frame)
    assert back.kind is target.kind and (back.radius, back.grid) == (target.radius, target.grid)
    assert abs(back.center.x - target.center.x) < 0.05 and abs(back.center.y - target.center.y) < 0.05
    # Announced by the reactive agent with the operator's very numbers: everyone decodes the same target.
    announced = TARGET.format(*(m[f.name] for f in TARGET.fields))
    assert P.decode_target(TARGET.parse(announced), MISSION.frame) == back


def test_withdraw_and_answers_round_trip_the_reason_with_its_blanks():
    w = TARGET_WITHDRAW.parse(TARGET_WITHDRAW.format(3, "T4"))
    assert (w.sender, w.seq, w.target) == (P.OPERATOR, 3, "T4")
    line = TARGET_ACK.format(3, Answer.REJECTED, "T4", "target done:  target T4 is done already")
    a = TARGET_ACK.parse(line)
    assert (a.seq, a.answer, a.target, a.reason) == (3, Answer.REJECTED, "T4", "target done: target T4 is done already")
    assert TARGET_ACK.parse(TARGET_ACK.format(3, "ACCEPTED", "T4", "-")).reason == "-"
    with pytest.raises(P.BadMessage, match="empty text"):
        TARGET_ACK.format(3, Answer.ACCEPTED, "T4", "  ")


def test_an_unsigned_or_forged_operator_line_never_reaches_the_agent():
    key, other = bytes(range(32)), bytes(range(1, 33))
    verifier = Verifier(key, name=P.REACTIVE)
    assert verifier.verify(add_line()) is None
    assert verifier.verify(Signer(other).sign(add_line(seq=8))) is None
    assert verifier.verify(Signer(key).sign(add_line(seq=9))) == add_line(seq=9)
    assert verifier.rejected[Reason.UNSIGNED] == 1 and verifier.rejected[Reason.BAD_MAC] == 1


# -- the reactive agent ------------------------------------------------------------------------------

def test_an_added_target_becomes_pending_is_announced_and_restarts_the_deliberation():
    r = Reactive(MISSION, "online")
    r.start(0.0)
    flying(r)
    r.settle(25.0)
    out = r.handle(add_line(), 30.0)
    ack = named(out, TARGET_ACK)
    assert [(a.seq, a.answer, a.target) for a in ack] == [(7, Answer.ACCEPTED, "T9")]
    assert [t.target for t in named(out, TARGET)] == ["T9"]
    assert "T9" in r.pending and r.mission.target("T9").kind is Kind.IDENTIFY
    request = named(r.settle(30.0), PLAN_REQUEST)
    assert len(request) == 1 and "T9" in decode_list(request[0].pending)
    # Said again (the operator repeats until answered): the same answer, nothing changes.
    version = r.version
    assert r.handle(add_line(), 31.0) == [ack[0].definition.format(7, Answer.ACCEPTED, "T9", "-")]
    assert r.version == version and r.settle(31.0) == []


def test_the_deliberative_agent_plans_an_added_target_once_announced():
    r = Reactive(MISSION, "online")
    planner = Deliberative(MISSION, method="greedy")
    r.start(0.0)
    out = r.handle(add_line(), 0.0)
    for line in out:
        planner.handle(line, 0.0)
    request = named(r.settle(0.0), PLAN_REQUEST)[0]
    plan = PLAN.parse(planner.handle(PLAN_REQUEST.format(*request.values()), 0.0)[0])
    assert "T9" in {t for route in decode_routes(plan.routes).values() for t in route}
    # A deliberative agent that joins late hears of the added target before the open request.
    assert [line.split()[1] for line in r.joined(P.DELIBERATIVE, 1.0)] == [TARGET.name, PLAN_REQUEST.name]


@pytest.mark.parametrize("line, reason", [
    (add_line(sender=P.ENVIRONMENT), "not from the operator"),
    (add_line(sender="patrol_stranger"), "not from the operator"),
    (TARGET_WITHDRAW.format(1, "T1", sender=P.DELIBERATIVE), "not from the operator"),
])
def test_a_strangers_target_line_is_rejected_unanswered(line, reason):
    r = Reactive(MISSION, "online")
    assert r.handle(line, 0.0) == []
    assert r.rejected[reason] == 1 and "T9" not in r.pending and "T1" in r.pending


@pytest.mark.parametrize("line, reason, words", [
    (add_line(Target("T1", Kind.IDENTIFY, position=Point(0.0, 0.0))), "duplicate target", "already"),
    (add_line(Target("T9", Kind.IDENTIFY, position=Point(0.0, 0.0), radius=5.0)), "bad target", "tighter than drone"),
    (TARGET_ADD.format(7, "T9", "identify", 60.0, 1.245, 0, 0, 0), "bad target", "must be at most"),
    (TARGET_ADD.format(7, "T9", "scan", 43.54, 1.25, 43.53, 1.24, 0), "bad target", "north and east"),
])
def test_a_bad_or_duplicate_target_is_rejected_with_its_reason(line, reason, words):
    r = Reactive(MISSION, "online")
    r.start(0.0)
    before = (set(r.pending), r.mission, r.version)
    out = r.take(line, 0.0)
    assert out.reason == reason and words in out.detail
    assert (set(r.pending), r.mission, r.version) == before and r.rejected[reason] == 1
    ack = named(r.handle(line, 0.0), TARGET_ACK)
    assert [(a.seq, a.answer) for a in ack] == [(7, Answer.REJECTED)] and words in ack[0].reason


def test_an_added_target_no_drone_in_the_patrol_can_do_is_rejected():
    one_camera = replace(MISSION, drones=tuple(replace(d, camera=d.id == 1) for d in MISSION.drones))
    r = Reactive(one_camera, "reactive")
    r.handle(ev("READY", 1, seq=1), 0.0)
    t8 = Target("T8", Kind.IDENTIFY, position=Point(10.0, 10.0))
    assert named(r.handle(add_line(t8), 1.0), TARGET_ACK)[0].answer is Answer.ACCEPTED
    r.handle(ev("LOST_AC", 1, t=5.0, seq=2), 5.0)  # the only camera is gone
    out = r.take(add_line(), 7.0)
    assert out.reason == "no drone can do it" and "T9" not in r.pending and "T8" in r.pending


def test_journal_replay_rebuilds_an_added_and_a_withdrawn_target(tmp_path):
    path = tmp_path / "journal.sqlite"
    a = JournaledReactive(MISSION, "online", Journal(path))
    a.start(0.0)
    flying(a)
    a.handle(add_line(), 30.0)
    a.handle(TARGET_WITHDRAW.format(8, "T6"), 31.0)
    a.settle(31.0)
    before = (set(a.pending), a.withdrawn, a.mission.targets, a.added, a.version)
    a.journal.close()
    b = JournaledReactive(MISSION, "online", Journal(path))
    assert b.resumed and b.unsent == []
    assert (set(b.pending), b.withdrawn, b.mission.targets, b.added, b.version) == before
    assert "T9" in b.pending and "T6" not in b.pending and b.mission.target("T9") == a.mission.target("T9")
    b.journal.close()


def test_a_withdrawn_pending_target_leaves_the_next_plan_request():
    r = Reactive(MISSION, "online")
    r.start(0.0)
    flying(r)
    r.settle(25.0)
    out = r.handle(TARGET_WITHDRAW.format(5, "T5"), 30.0)
    assert [(a.answer, a.target) for a in named(out, TARGET_ACK)] == [(Answer.ACCEPTED, "T5")]
    request = named(r.settle(30.0), PLAN_REQUEST)
    assert len(request) == 1 and "T5" not in decode_list(request[0].pending)
    assert sorted(decode_list(request[0].pending)) == sorted(r.pending) and len(r.pending) == 8


def test_a_withdrawn_target_under_way_is_finished_and_a_failure_does_not_give_it_back():
    r = Reactive(MISSION, "reactive")
    first = flying(r)[0].target
    assert named(r.handle(TARGET_WITHDRAW.format(5, first), 30.0), TARGET_ACK)[0].answer is Answer.ACCEPTED
    assert r.drones[1].target == first  # its drone goes on with it
    out = named(r.handle(ev("FAIL", 1, first, t=90.0, seq=20), 90.0), ORDER)
    assert first not in r.pending and first not in r.done and out[0].target not in (first, "-")


@pytest.mark.parametrize("target, reason", [("T99", "unknown target"), ("DONE", "target done"),
                                            ("T5", "withdrawn already")])
def test_withdrawing_an_unknown_done_or_withdrawn_target_is_rejected_with_its_reason(target, reason):
    r = Reactive(MISSION, "reactive")
    done = flying(r)[0].target
    r.handle(ev("SUCCESS", 1, done, t=90.0, seq=20), 90.0)
    r.handle(TARGET_WITHDRAW.format(1, "T5" if done != "T5" else "T4"), 91.0)
    target = {"DONE": done, "T5": "T5" if done != "T5" else "T4"}.get(target, target)
    pending = set(r.pending)
    ack = named(r.handle(TARGET_WITHDRAW.format(2, target), 92.0), TARGET_ACK)
    assert [(a.seq, a.answer) for a in ack] == [(2, Answer.REJECTED)] and ack[0].reason.startswith(reason)
    assert r.rejected[reason] == 1 and set(r.pending) == pending


# -- the simulator's payload and the environment -----------------------------------------------------

def test_a_target_added_at_150_s_is_done_and_so_is_every_other_in_process(tmp_path):
    scenario = load_scenario("scenario0", MISSION)
    outcome = run_mission(MISSION, scenario, "online", run_dir=tmp_path, operator=[(150.0, add_line())])
    assert outcome.finished and outcome.left == []
    assert sorted(outcome.done) == sorted([*ALL, "T9"])
    t9 = [e for e in outcome.events if e[3] == "T9"]
    assert [e[2] for e in t9] == ["SUCCESS"] and t9[0][0] > 150.0
    # The run folder's report replays the journal: the added target is on the map and done.
    report = make_report(tmp_path)
    assert sorted(report.outcome.done) == sorted(outcome.done) and report.map_png.is_file()


def test_an_added_drop_uses_a_ball_and_a_withdrawn_target_is_never_flown_in_process():
    drop = Target("D9", Kind.DROP, position=Point(600.0, 100.0))
    richer = replace(MISSION, drones=tuple(replace(d, balls=2) for d in MISSION.drones))
    line = TARGET_ADD.format(1, *target_fields(drop, MISSION.frame))
    outcome = run_mission(richer, load_scenario("scenario0", richer), "reactive",
                          operator=[(100.0, line), (100.0, TARGET_WITHDRAW.format(2, "T5"))])
    assert outcome.finished and outcome.left == [] and "D9" in outcome.done and "T5" not in outcome.done
    assert sorted(outcome.done) == sorted([*(t for t in ALL if t != "T5"), "D9"])


# -- over the real bus -------------------------------------------------------------------------------

@pytest.mark.bus
def test_patrol_target_add_over_the_bus_at_150_s(tmp_path):
    from patrol.launch import Patrol, watch

    patrol = Patrol(MISSION, "scenario0", "online", 25.0, free_bus(), tmp_path / "run")
    try:
        patrol.start()

        def at_150(line):
            return line.split()[1] == EVENT.name and EVENT.parse(line).time >= 150.0

        assert not watch(patrol, io.StringIO(), timeout=120, until=at_150)
        x, y = T9.center.x, T9.center.y
        common = ["-b", patrol.bus, "--key", str(patrol.key_file), "--timeout", "30"]
        done = subprocess.run([sys.executable, "-m", "patrol", "target", "add", *common, "--mission",
                               str(patrol.run_dir / "mission.toml"), "--id", "T9", "--kind", "identify",
                               "--x", str(x), "--y", str(y)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        assert "T9 added: accepted" in done.stdout
        again = subprocess.run([sys.executable, "-m", "patrol", "target", "add", *common, "--id", "T9",
                                "--kind", "identify", "--x", "0", "--y", "0"], capture_output=True, text=True,
                               timeout=60)
        assert again.returncode == 3 and "duplicate target" in again.stderr
        assert watch(patrol, io.StringIO(), timeout=180)
    finally:
        patrol.stop()
    outcome = patrol.outcome()
    assert outcome.left == [] and sorted(outcome.done) == sorted([*ALL, "T9"])
