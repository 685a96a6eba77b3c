"""The reactive agent's rules, message in, messages out (no bus, no simulator)."""

import pytest

from patrol.agents.deliberative.agent import Deliberative
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT, ORDER, PLAN, PLAN_REQUEST, PLAN_STOP, STATE, decode_routes, encode_routes
from patrol.agents.reactive import Reactive
from patrol.agents.reactive.journal import Journal, JournaledReactive
from patrol.agents.vocabulary import DroneStatus


def ev(kind, ac, target="-", t=0.0, seq=1):
    return EVENT.format(seq, ac, kind, target, t)


def orders(lines):
    return [ORDER.parse(l) for l in lines if l.split()[1] == ORDER.name]


def test_reactive_mode_takes_off_then_does_the_soonest_target_then_lands():
    m = default_mission()
    r = Reactive(m, "reactive")
    assert r.start(0.0) == []
    out = orders(r.handle(ev("READY", 1), 0.0))
    assert [(o.ac_id, o.order) for o in out] == [(1, "TOFF")]
    out = orders(r.handle(ev("FLYING", 1, t=25.0), 25.0))
    assert len(out) == 1 and out[0].order in ("EIGHT", "DROP", "SCAN") and out[0].target in {t.id for t in m.targets}
    first = out[0].target
    assert first not in r.pending and len(r.pending) == 9
    # A failure puts the target back; the rule picks at once again (the same target is the soonest).
    out = orders(r.handle(ev("FAIL", 1, first, t=80.0), 80.0))
    assert out[0].target == first
    # Success on everything: each time a new target, until none is left that it can do, then LAND.
    t = 100.0
    out = []
    while not out or out[0].order != "LAND":
        out = orders(r.handle(ev("SUCCESS", 1, r.drones[1].target, t=t), t))
        t += 60
    # One ball: it did one drop and every camera target, and leaves the other drop to someone else.
    assert len(r.done) == 9 and len(r.pending) == 1 and m.target(r.pending.pop()).kind.value == "drop"
    r.handle(ev("LANDED", 1, t=t), t)
    assert r.drones[1].status == "landed"


def test_lost_drone_gives_its_target_back():
    r = Reactive(default_mission(), "reactive")
    r.handle(ev("READY", 2), 0.0)
    target = orders(r.handle(ev("FLYING", 2, t=25.0), 25.0))[0].target
    r.handle(ev("LOST_AC", 2, t=40.0), 40.0)
    assert target in r.pending and r.drones[2].status == "lost"


def test_online_asks_for_a_plan_and_follows_it_while_it_fits():
    m = default_mission()
    r = Reactive(m, "online")
    planner = Deliberative(m, method="exact")
    request = r.start(0.0)
    assert [l.split()[1] for l in request] == [PLAN_REQUEST.name]
    plan_line = planner.handle(request[0], 0.0)[0]
    r.handle(plan_line, 0.0)
    routes = decode_routes(PLAN.parse(plan_line).routes)
    assert sorted(t for route in routes.values() for t in route) == sorted(t.id for t in m.targets)
    for ac in (1, 2, 3):
        out = r.handle(ev("READY", ac), 0.0)
        assert [o.order for o in orders(out)] == ["TOFF"] and len(out) == 1
        # The deliberation restarts once the events that came together are all in.
        assert [l.split()[1] for l in r.settle(0.0)] == [PLAN_STOP.name, PLAN_REQUEST.name]
        assert r.settle(0.0) == []
    out = r.handle(ev("FLYING", 1, t=25.0), 25.0)
    assert orders(out)[0].target == routes[1][0]
    assert r.decisions["plan"] == 1


def test_a_burst_of_events_makes_one_plan_request_after_every_order():
    r = Reactive(default_mission(), "online")
    r.start(0.0)
    out = [l for ac in (1, 2, 3) for l in r.handle(ev("READY", ac, seq=ac), 0.0)]
    assert [o.order for o in orders(out)] == ["TOFF"] * 3 and len(out) == 3
    settled = r.settle(0.0)
    assert [l.split()[1] for l in settled] == [PLAN_STOP.name, PLAN_REQUEST.name]
    assert PLAN_REQUEST.parse(settled[1]).version == r.version == 3


def test_a_deliberative_agent_that_joins_late_gets_the_open_request():
    m = default_mission()
    r = Reactive(m, "online")
    r.start(0.0)
    r.handle(ev("READY", 1), 0.0)
    latest = [l for l in r.settle(0.0) if l.split()[1] == PLAN_REQUEST.name]
    assert r.joined("patrol_deliberative", 0.1) == latest
    assert r.joined("patrol_env", 0.1) == []
    assert Reactive(m, "reactive").joined("patrol_deliberative", 0.0) == []


def test_online_falls_back_on_the_rule_when_the_plan_no_longer_fits():
    m = default_mission()
    r = Reactive(m, "online")
    r.start(0.0)
    # A plan that forgets a target does not fit: the rule decides.
    routes = {1: ("T1",), 2: ("T2",), 3: ()}
    r.handle(PLAN.format(0, 100.0, 90.0, 0, encode_routes(routes)), 0.0)
    r.handle(ev("READY", 1), 0.0)
    out = orders(r.handle(ev("FLYING", 1, t=25.0), 25.0))
    assert out and r.decisions == {"plan": 0, "rule": 1}


def _flying_online(m):
    """An online core with its three drones up and following a plan: (core, planner, drone 1's target)."""
    r = Reactive(m, "online")
    planner = Deliberative(m, method="greedy")
    for line in r.start(0.0):
        for answer in planner.handle(line, 0.0):
            r.handle(answer, 0.0)
    for ac in (1, 2, 3):
        r.handle(ev("READY", ac, seq=ac), 0.0)
    first = None
    for ac in (1, 2, 3):
        out = orders(r.handle(ev("FLYING", ac, t=25.0, seq=10 + ac), 25.0))
        first = first or out[0].target
    return r, planner, first


def test_online_a_failed_drone_awaits_the_re_plan_and_takes_its_target_from_it():
    from patrol.agents.reactive.core import PLAN_WAIT

    m = default_mission()
    r, planner, target = _flying_online(m)
    out = r.handle(ev("FAIL", 1, target, t=80.0, seq=20), 80.0)
    assert orders(out) == [] and r.drones[1].status is DroneStatus.HOLDING and target in r.pending
    requests = [l for l in r.settle(80.0) if l.split()[1] == PLAN_REQUEST.name]
    plan_line = planner.handle(requests[0], 80.0)[0]
    planned = decode_routes(PLAN.parse(plan_line).routes)[1]
    out = orders(r.handle(plan_line, 80.0))
    assert [o.target for o in out] == [planned[0]] and r.drones[1].status is DroneStatus.FLYING
    # No plan in time: the rule decides at the first state heard once PLAN_WAIT has passed.
    r, _, target = _flying_online(m)
    r.handle(ev("FAIL", 1, target, t=80.0, seq=20), 80.0)
    rule = r.decisions["rule"]

    def state(t):
        return STATE.format(1, "task", 43.5, 1.24, 225, 0, 14, "EIGHT", target, t, 1, 1500, t)

    assert orders(r.handle(state(80.0 + PLAN_WAIT / 2), 85.0)) == [] and r.drones[1].status is DroneStatus.HOLDING
    late = orders(r.handle(state(80.0 + PLAN_WAIT), 90.0))
    assert late and r.decisions["rule"] == rule + 1 and r.drones[1].status is DroneStatus.FLYING


def test_bad_lines_and_strangers_are_ignored():
    r = Reactive(default_mission(), "reactive")
    assert r.handle("patrol_env PATROL_EVENT 1 2", 0.0) == []
    assert r.handle("intruder PATROL_EVENT 1 1 READY - 0.0", 0.0) == []
    assert r.handle("patrol_env PATROL_EVENT 1 99 READY - 0.0", 0.0) == []
    assert r.handle("patrol_env PATROL_EVENT 1 1 READY - nan", 0.0) == []
    assert r.handle("garbage", 0.0) == []
    assert all(d.status == "waiting" for d in r.drones.values())


def test_unknown_mode():
    with pytest.raises(ValueError, match="unknown mode"):
        Reactive(default_mission(), "psychic")


def test_journal_resume_rebuilds_the_same_state(tmp_path):
    m = default_mission()
    path = tmp_path / "journal.sqlite"
    a = JournaledReactive(m, "online", Journal(path))
    planner = Deliberative(m, method="exact")
    lines = a.start(0.0)
    lines += a.handle(planner.handle(lines[0], 0.0)[0], 0.0)
    for ac in (1, 2, 3):
        a.handle(ev("READY", ac), 0.0)
    a.settle(0.0)
    a.handle(ev("FLYING", 1, t=25.0), 25.0)
    req = [l for l in a.settle(25.0) if l.split()[1] == PLAN_REQUEST.name][0]
    a.handle(planner.handle(req, 25.0)[0], 25.0)
    a.handle(ev("FLYING", 2, t=26.0), 26.0)
    before = (set(a.pending), {d: (x.status, x.target) for d, x in a.drones.items()}, a.seq)
    a.journal.close()
    b = JournaledReactive(m, "online", Journal(path))
    assert b.resumed and b.unsent == []
    after = (set(b.pending), {d: (x.status, x.target) for d, x in b.drones.items()}, b.seq)
    assert after == before
    # Resumed, it goes on from there: the next FLYING gets a target no other drone has.
    out = orders(b.handle(ev("FLYING", 3, t=27.0), 27.0))
    others = {x.target for d, x in b.drones.items() if d != 3}
    assert out[0].target in before[0] and out[0].target not in others and None not in others | {out[0].target}


def test_a_drone_found_again_after_it_was_lost_is_brought_home():
    r = Reactive(default_mission(), "reactive")
    r.handle(ev("READY", 1, seq=1), 0.0)
    r.handle(ev("FLYING", 1, seq=2, t=25.0), 25.0)
    target = r.drones[1].target
    r.handle(ev("LOST_AC", 1, seq=3, t=60.0), 60.0)
    assert r.drones[1].status == DroneStatus.LOST and target in r.pending
    out = r.handle(ev("FOUND_AC", 1, seq=4, t=80.0), 80.0)
    assert [o.order for o in orders(out)] == ["LAND"]
    assert r.drones[1].status == DroneStatus.LANDING and target in r.pending  # it takes no more
    r.handle(ev("LANDED", 1, seq=5, t=200.0), 200.0)
    assert r.mission_times()[1] == 200.0
