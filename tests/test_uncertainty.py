"""Failure-aware planning: the mission's priors, the reactive agent's beliefs, the plan request that
carries them, the robust evaluation (flown with the real decision rule) and the bench's shape."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from patrol.agents import decision
from patrol.agents.deliberative.agent import Deliberative
from patrol.agents.deliberative import robust
from patrol.agents.deliberative.robust import Futures, Recourse, fly, improve, objective
from patrol.agents.deliberative.solve import solve
from patrol.agents.mission import Drone, Kind, Mission, MissionError, Point, Target
from patrol.agents.missionfile import default_mission, dumps_mission, loads_mission
from patrol.agents.plan import Plan
from patrol.agents.problem import Problem
from patrol.agents.protocol import EVENT, PLAN, PLAN_REQUEST, BadMessage, decode_beliefs, encode_beliefs
from patrol.agents.reactive.core import Reactive
from patrol.agents.timing import time_table
from patrol.agents.vocabulary import Event


def test_mission_fields_round_trip_and_failures_by_kind_give_way_to_a_targets_own():
    text = dumps_mission(default_mission()).replace("[home]", "[failures]\nidentify = 0.2\nscan = 0.4\n\n[home]", 1)
    text = text.replace("[[drones]]", "[[drones]]\nloss_rate = 1.5", 1)
    first = text.index("[[targets]]")
    text = text[:first] + text[first:].replace("kind = ", "fail = 0.05\nkind = ", 1)
    mission = loads_mission(text)
    assert mission.targets[0].fail == 0.05  # its own
    assert {t.fail for t in mission.targets[1:] if t.kind is Kind.IDENTIFY} == {0.2}
    assert {t.fail for t in mission.targets if t.kind is Kind.SCAN} == {0.4}
    assert {t.fail for t in mission.targets if t.kind is Kind.DROP} == {0.0}
    assert [d.loss_rate for d in mission.drones] == [1.5, 0.0, 0.0]
    assert loads_mission(dumps_mission(mission)) == mission
    assert default_mission().targets[0].fail == 0.0 and default_mission().drones[0].loss_rate == 0.0


@pytest.mark.parametrize("bad, field", [("fail = 1.0", "fail"), ("fail = -0.1", "fail"), ('fail = "x"', "fail")])
def test_bad_failure_probabilities_are_named(bad, field):
    text = dumps_mission(default_mission())
    first = text.index("[[targets]]")
    with pytest.raises(MissionError) as e:
        loads_mission(text[:first] + text[first:].replace("kind = ", f"{bad}\nkind = ", 1))
    assert any(f.endswith(f"(T1).{field}") for f, _ in e.value.problems), e.value.problems
    with pytest.raises(MissionError, match=r"failures.identify: must be a probability"):
        loads_mission(text.replace("[home]", "[failures]\nidentify = 2\n\n[home]", 1))
    with pytest.raises(MissionError, match=r"failures.bogus: unknown field"):
        loads_mission(text.replace("[home]", "[failures]\nbogus = 0.1\n\n[home]", 1))
    with pytest.raises(MissionError, match="loss_rate"):
        Drone(1, 15.0, 1800.0, loss_rate=-1.0)


def _event(ac_id: int, event: Event, target: str, t: float, seq: int) -> str:
    return EVENT.format(seq, ac_id, event, target, t)


def _fly_first_task(r: Reactive) -> tuple[int, str]:
    """Drone 1 takes off and gets its first target from the rule; (drone, target)."""
    r.start(0.0)
    r.handle(_event(1, Event.READY, "-", 0.0, 1), 0.0)
    r.handle(_event(1, Event.FLYING, "-", 20.0, 2), 20.0)
    target = r.drones[1].target
    assert target is not None
    return 1, target


def _request_beliefs(r: Reactive, now: float) -> tuple[dict, dict]:
    (line,) = [l for l in r.settle(now) if l.split()[1] == PLAN_REQUEST.name]
    return decode_beliefs(PLAN_REQUEST.parse(line).beliefs)


def test_beliefs_update_on_fail_success_and_lost_and_ride_on_the_plan_request():
    mission = default_mission()
    mission = dataclasses.replace(mission, targets=tuple(dataclasses.replace(t, fail=0.2) for t in mission.targets),
                                  drones=tuple(dataclasses.replace(d, loss_rate=0.5) for d in mission.drones))
    r = Reactive(mission, "reactive")
    k, target = _fly_first_task(r)
    kind = mission.target(target).kind
    same = [t.id for t in mission.targets if t.kind is kind]
    fail, loss = r.beliefs(20.0)
    assert target not in fail and set(fail) == r.pending  # the pending targets only
    assert all(v == pytest.approx(0.2) for v in fail.values()) and loss[1] == pytest.approx(0.5 / (1 + 20 / 3600))
    r.handle(_event(k, Event.FAIL, target, 100.0, 3), 100.0)
    fail, _ = r.beliefs(100.0)
    assert [t for t in same if t in fail]
    assert all(fail[t] == pytest.approx((0.8 + 1) / 5) for t in same if t in fail)  # pooled by kind
    target = r.drones[k].target
    r.handle(_event(k, Event.SUCCESS, target, 200.0, 4), 200.0)
    fail, _ = r.beliefs(200.0)
    kind2 = mission.target(target).kind
    expected = (0.8 + (kind2 is kind)) / (5 + 1)
    assert all(fail[t.id] == pytest.approx(expected) for t in mission.targets if t.kind is kind2 and t.id in fail)
    r.handle(_event(2, Event.LOST_AC, "-", 210.0, 5), 210.0)
    _, loss = r.beliefs(210.0)
    assert 2 not in loss and loss[1] == pytest.approx((0.5 + 1) / (1 + 210 / 3600))  # drone 1 flew 210 s
    # Online, every request carries them (zeros left out).
    online = Reactive(mission, "online")
    (line,) = [l for l in online.start(0.0) if l.split()[1] == PLAN_REQUEST.name]
    fail, loss = decode_beliefs(PLAN_REQUEST.parse(line).beliefs)
    assert fail == {t.id: 0.2 for t in mission.targets} and loss == {d.id: 0.5 for d in mission.drones}


def test_the_beliefs_field_parses_is_checked_and_an_older_request_without_it_still_reads():
    text = encode_beliefs({"T1": 0.25, "T2": 0.0}, {3: 1.0})
    assert text == "fail=T1:0.2500;loss=3:1.0000"
    assert decode_beliefs(text) == ({"T1": 0.25}, {3: 1.0})
    assert encode_beliefs({"T1": 0.0}, {}) == "-" and decode_beliefs("-") == ({}, {})
    for bad in ("fail=T1:2", "loss=x:1", "fail=T1", "risk=T1:0.1", "fail="):
        with pytest.raises(BadMessage):
            decode_beliefs(bad)
    old = "patrol_reactive PATROL_PLAN_REQ 3 10.000 0.000 0.000 0.000 T1,T2 1:0.00:0.00:-:0.000:1:1800.00:0"
    assert PLAN_REQUEST.parse(old).beliefs == "-"
    assert PLAN_REQUEST.format(3, 10.0, 0.0, 0.0, 0.0, "T1,T2", "1:0.00:0.00:-:0.000:1:1800.00:0") == old + " -"


def _two_target_mission(fail: float) -> Mission:
    """One drone, HOME at the origin, a risky target A and a safe one B."""
    return Mission(48.0, 1.0, Point(0, 0), (Drone(1, 15.0, 3600.0, camera=True),),
                   (Target("A", Kind.IDENTIFY, Point(400, 0), duration=60.0, fail=fail),
                    Target("B", Kind.IDENTIFY, Point(450, 300), duration=60.0)))


def test_the_robust_evaluation_flies_the_real_rule(monkeypatch):
    mission = _two_target_mission(0.5)
    problem = Problem.initial(mission)
    table = time_table(problem)
    rc = Recourse.of(problem, table)
    a, b = table.target_ids.index("A"), table.target_ids.index("B")
    futures = Futures.sample([0.5 if t == "A" else 0.0 for t in table.target_ids], [0.0], 64, seed=1)
    nominal = table.route_cost(0, [a, b])
    # Every failure of A costs one more round of it: the expectation is above the nominal makespan.
    assert objective(rc, [[a, b]], futures) > nominal + 30.0
    # The recourse is the real rule's: every choice after a failure goes through decision.soonest.
    calls = []
    real = decision.soonest
    monkeypatch.setattr(robust, "soonest", lambda *args: calls.append(args) or real(*args))
    makespan, undone = fly(rc, [[a, b]], [2 if t == "A" else 0 for t in table.target_ids], [np.inf])
    # Two failures of A, two decisions by the rule over the pendings; the route used up, one over the
    # targets no route holds (none: it lands).
    assert undone == 0 and [sorted(c[0]) for c in calls] == [sorted([a, b]), sorted([a, b]), []]
    assert makespan == pytest.approx(table.start[0, a] + 2 * rc.arc[0][a][a] + table.arc[0, a, b] + table.land[0, b])


def test_with_probabilities_zero_the_robust_planner_keeps_the_optimistic_makespan():
    mission = default_mission()
    problem = Problem.initial(mission)
    table = time_table(problem)
    plan = solve(table, "auto", time_limit=5.0).plan
    rc = Recourse.of(problem, table)
    futures = Futures.sample([0.0] * table.n_targets, [0.0] * table.n_drones, 8, seed=3)
    assert futures.certain
    routes, value, start = improve(rc, plan.indices(table), futures, futures)
    assert value == start == pytest.approx(plan.makespan)
    assert max(table.route_cost(k, r) for k, r in enumerate(routes)) == pytest.approx(plan.makespan)
    # And the agent answers such a request with the very plan of the optimistic one.
    line = Reactive(mission, "online").start(0.0)[-1]
    optimistic = Deliberative(mission, max_time=5.0).handle(line, 0.0)
    robust_line = Deliberative(mission, max_time=5.0, planning="robust").handle(line, 0.0)
    assert PLAN.parse(robust_line[0]).makespan == pytest.approx(PLAN.parse(optimistic[0]).makespan)
    with pytest.raises(ValueError, match="planning"):
        Deliberative(mission, planning="hopeful")


def test_the_bench_runs_a_tiny_setting_and_prints_the_json_shape(capsys, monkeypatch, tmp_path):
    """The command's wiring and figures, with each flight's outcome made up (a real flight is the next test)."""
    from patrol.bench import uncertainty
    from patrol.cli import main

    flown = []

    def made_up(flight):
        flown.append(flight)
        f = int(flight.seed.rsplit("/", 1)[1]) - 3  # futures 3 and 4
        return 600.0 + 100 * f + 10 * uncertainty.APPROACHES.index(flight.approach), f

    monkeypatch.setattr(uncertainty, "fly", made_up)
    assert main(["bench", "uncertainty", "--futures", "2", "--first", "3", "--missions", "default", "--no-paper",
                 "--jobs", "1", "--failures", "0.3", "--losses", "1",
                 "--planning-time", "0.5", "--samples", "4", "--evaluations", "7",
                 "--json", "-o", str(tmp_path / "uncertainty.png")]) == 0
    out, err = capsys.readouterr()
    figures = json.loads(out)
    assert list(figures) == ["default/p0.3/loss1"]
    by = figures["default/p0.3/loss1"]
    assert list(by) == ["reactive", "offline", "optimistic", "failure-aware"]
    for i, s in enumerate(by.values()):  # futures 3 and 4: 600 and 700, plus 10 per approach
        assert s == {"mean": 650.0 + 10 * i, "p90": 700.0 + 10 * i, "max": 700.0 + 10 * i, "undone": 0.5}
    assert "2/2 futures" in err and "about 0 s left)" in err and (tmp_path / "uncertainty.png").stat().st_size > 0
    assert re.search(r"1/2 futures \(1/1 settings, \d+ s, about \d+ s left\)", err)
    assert {(f.mission, f.fail, f.loss_rate, f.planning_time, f.budget) for f in flown} == {
        ("default", 0.3, 1.0, 0.5, robust.Budget(4, 7))}
    assert sorted((f.seed, f.approach) for f in flown) == sorted(
        (f"default/p0.3/loss1/{n}", a) for n in (3, 4) for a in uncertainty.APPROACHES)


def test_a_run_extended_with_first_and_its_flown_file_reports_every_future(capsys, monkeypatch, tmp_path):
    """Futures 0-1, then 2-3 with --first 2 and the same --flown file: the second run reports the four
    (a run of 200 futures can be flown in parts); a file of another length is refused, by name."""
    from patrol.bench import uncertainty
    from patrol.cli import main

    def made_up(flight):
        return 600.0 + 100 * int(flight.seed.rsplit("/", 1)[1]), 0

    monkeypatch.setattr(uncertainty, "fly", made_up)
    flown = tmp_path / "flown.json"
    common = ["--missions", "default", "--no-paper", "--jobs", "1", "--failures", "0.3", "--losses", "0", "--json",
              "--flown", str(flown),
              "-o", str(tmp_path / "u.png")]
    assert main(["bench", "uncertainty", "--futures", "2", *common]) == 0
    capsys.readouterr()
    assert main(["bench", "uncertainty", "--futures", "2", "--first", "2", *common]) == 0
    figures = json.loads(capsys.readouterr().out)["default/p0.3/loss0"]
    assert figures["optimistic"]["mean"] == 750.0 and figures["optimistic"]["max"] == 900.0  # 600..900
    assert [m for m, _ in json.loads(flown.read_text())["default/p0.3/loss0"]["reactive"]] == [600, 700, 800, 900]
    assert main(["bench", "uncertainty", "--futures", "2", "--first", "2", *common]) == 2  # the file holds 4
    assert "holds 4 futures" in capsys.readouterr().err
    assert len(json.loads(flown.read_text())["default/p0.3/loss0"]["reactive"]) == 4  # left as it was


def test_a_failure_aware_flight_of_the_bench_flies_in_process():
    from patrol.bench.uncertainty import Flight, fly

    makespan, undone = fly(Flight("MAV2-3", 0.3, 0.0, "t", "failure-aware", planning_time=0.2,
                                  budget=robust.Budget(4, 5)))
    assert makespan is not None and makespan > 0 and undone == 0


@pytest.mark.parametrize("option, value", [("--failures", "1"), ("--failures", "-0.1"), ("--losses", "-1"),
                                           ("--losses", "inf")])
def test_settings_out_of_range_are_refused_before_anything_flies(option, value, capsys, monkeypatch):
    from patrol.bench import uncertainty
    from patrol.cli import main

    monkeypatch.setattr(uncertainty, "fly", lambda flight: pytest.fail("flew"))
    assert main(["bench", "uncertainty", "--futures", "1", "--missions", "default", option, value]) == 2
    assert option in capsys.readouterr().err


@pytest.mark.parametrize("futures, evaluations", [(0, 5), (4, 0), (2.5, 5)])
def test_a_bad_budget_is_named(futures, evaluations, capsys):
    from patrol.cli import main

    with pytest.raises(ValueError, match="futures|evaluations"):
        robust.Budget(futures, evaluations)
    if isinstance(futures, int):
        assert main(["bench", "uncertainty", "--samples", str(futures), "--evaluations", str(evaluations)]) == 2
        assert "must be a whole number" in capsys.readouterr().err


def _two_drone_recourse() -> tuple[Recourse, list[str]]:
    """Two drones over the default mission's identify targets (the table's order)."""
    mission = default_mission()
    mission = dataclasses.replace(mission, drones=mission.drones[:2],
                                  targets=tuple(t for t in mission.targets if t.kind is Kind.IDENTIFY))
    problem = Problem.initial(mission)
    table = time_table(problem)
    return Recourse.of(problem, table), list(table.target_ids)


def test_the_re_plan_after_a_failure_moves_work_off_the_latest_drone_and_places_what_no_route_holds():
    rc, _ = _two_drone_recourse()
    n = rc.table.n_targets
    routes = {0: list(range(n - 1)), 1: []}  # all on drone 0 but the last target, which no route holds
    before = {k: rc.table.route_cost(k, r) for k, r in routes.items()}
    robust.rebalance(rc, routes, {0: 0.0, 1: 0.0}, {0: None, 1: None}, {0: 0, 1: 0}, [n - 1])
    assert sorted(routes[0] + routes[1]) == list(range(n))  # every target once
    after = max(rc.table.route_cost(k, r) for k, r in routes.items())
    assert routes[1] and after < before[0] - 1.0
    # A drone busy until late takes nothing more.
    routes = {0: list(range(n)), 1: []}
    robust.rebalance(rc, routes, {0: 0.0, 1: 1e6}, {0: None, 1: None}, {0: 0, 1: 0}, [])
    assert routes == {0: list(range(n)), 1: []}


def test_in_a_future_the_drone_that_failed_hands_its_later_targets_over():
    """Retries early on the busier drone make it late: the modelled re-plan gives some of its later
    targets to the other drone, so the makespan grows by less than the retries (as in flight)."""
    rc, _ = _two_drone_recourse()
    table = rc.table
    routes = solve(table, "auto", time_limit=5.0).plan.indices(table)
    busy = max(range(2), key=lambda k: table.route_cost(k, routes[k]))
    first = routes[busy][0]
    fails = [3 if j == first else 0 for j in range(table.n_targets)]
    makespan, undone = fly(rc, routes, fails, [np.inf, np.inf])
    alone = table.route_cost(busy, routes[busy]) + 3 * rc.arc[busy][first][first]  # no hand-over
    assert undone == 0 and max(table.route_cost(k, r) for k, r in enumerate(routes)) < makespan < alone - 10.0


def test_a_plan_is_clearly_better_only_beyond_the_noise():
    rc, _ = _two_drone_recourse()
    table = rc.table
    good = solve(table, "auto", time_limit=5.0).plan.indices(table)
    bad = [list(reversed(good[0])), good[1]]  # a longer way round the same targets
    assert table.route_cost(0, bad[0]) > table.route_cost(0, good[0]) + 10.0
    n = table.n_targets
    check = Futures.sample([0.3] * n, [0.0, 0.0], 16, seed=5)
    assert robust.clearly_better(rc, good, bad, check)
    assert not robust.clearly_better(rc, bad, good, check)
    assert not robust.clearly_better(rc, good, good, check)  # no gain is no gain
    # improve keeps the start unless what it finds is clearly better on the held-out futures.
    futures = Futures.sample([0.3] * n, [0.0, 0.0], 16, seed=6)
    routes, value, start = improve(rc, bad, futures, check, evaluations=2, candidates=[good])
    assert routes == good and value < start
    routes, value, start = improve(rc, good, futures, check, evaluations=2, candidates=[bad])
    assert routes == good and value == start


def test_the_descent_flies_each_candidate_once_and_searches_as_if_it_flew_them_all(monkeypatch):
    """From a plan no move improves, the descent draws the same neighbours again and again: each is
    flown once, and the budget still counts every draw (the search, and its answer, are unchanged)."""
    rc, _ = _two_drone_recourse()
    table = rc.table
    good = solve(table, "auto", time_limit=5.0).plan.indices(table)
    futures = Futures.sample([0.3] * table.n_targets, [0.0, 0.0], 8, seed=6)
    real = robust.objective
    flown: list[tuple] = []

    def counted(rc_, routes, futures_, quantile=None):
        flown.append(tuple(tuple(r) for r in routes))
        return real(rc_, routes, futures_, quantile)

    drawn: list[tuple] = []
    draw = robust.neighbour

    def drawing(routes, rc_, rng):
        new = draw(routes, rc_, rng)
        if new is not None:
            drawn.append(tuple(tuple(r) for r in new))
        return new

    monkeypatch.setattr(robust, "objective", counted)
    monkeypatch.setattr(robust, "neighbour", drawing)
    routes, value, start = improve(rc, good, futures, futures, evaluations=120, seed=1)
    assert len(drawn) == 119  # the start is the 120th evaluation
    assert len(flown) == len(set(flown)) == len(set(drawn) | {tuple(tuple(r) for r in good)}) < len(drawn)


def test_a_plan_that_ends_much_later_when_nothing_goes_wrong_is_never_clearly_better(monkeypatch):
    """Even when the held-out futures favour it, a plan more than NOMINAL_REGRET later than the
    optimistic one when nothing fails is not sent (on MAV4-16 such plans lost 9 % in every future
    without a loss and won nothing back)."""
    rc, _ = _two_drone_recourse()
    table = rc.table
    good = solve(table, "auto", time_limit=5.0).plan.indices(table)
    bad = [list(reversed(good[0])), good[1]]
    assert robust.nominal(rc, bad) > robust.nominal(rc, good) * (1 + robust.NOMINAL_REGRET)
    check = Futures.sample([0.3] * table.n_targets, [0.0, 0.0], 16, seed=5)
    monkeypatch.setattr(robust, "costs", lambda rc_, routes, futures: np.full(16, 100.0 if routes == bad else 200.0))
    assert not robust.clearly_better(rc, bad, good, check)  # the futures say it gains 100 s: not enough
    monkeypatch.setattr(robust, "NOMINAL_REGRET", 10.0)
    assert robust.clearly_better(rc, bad, good, check)


def test_a_futures_own_plan_pays_for_its_retries():
    rc, ids = _two_drone_recourse()
    n = rc.table.n_targets
    fails = np.zeros((1, n), int)
    fails[0, 0] = 6  # one target fails six times
    (plan,) = robust.scenario_plans(rc, Futures(fails, np.full((1, 2), np.inf)))
    optimistic = solve(rc.table, "auto", time_limit=5.0).plan.indices(rc.table)
    assert sorted(j for r in plan for j in r) == list(range(n)) and plan != optimistic
    mine = next(k for k, r in enumerate(plan) if 0 in r)  # the drone with the retries does less
    assert len(plan[mine]) < len(plan[1 - mine])
    assert robust.scenario_plans(rc, Futures(np.zeros((2, n), int), np.full((2, 2), np.inf))) == []


def test_paired_differences_and_the_added_target_run_shape(monkeypatch):
    from patrol.bench import uncertainty

    flown = {"s": {"failure-aware": [(90.0, 0), (110.0, 0), (None, 2)], "optimistic": [(100.0, 0), (130.0, 0),
                                                                                        (120.0, 0)]}}
    mean, error, n = uncertainty.paired(flown)["s"]
    assert (mean, n) == (-15.0, 2) and error == pytest.approx(5.0)
    mission = default_mission()
    at, target = uncertainty.added_target(mission, "x", 300.0)
    assert (at, target) == uncertainty.added_target(mission, "x", 300.0) and 0 <= at <= 300.0
    assert target.id not in {t.id for t in mission.targets}
    xs = [t.center.x for t in mission.targets]
    assert min(xs) <= target.center.x <= max(xs)
    monkeypatch.setattr(uncertainty, "fly_added", lambda f: (400.0 + 20 * (not f.known), 0, 380.0, True))
    figures = uncertainty.measure_added(3, "default", jobs=1, out=open("/dev/null", "w"))
    by = figures["added/default"]
    assert by["added"]["mean"] == 420.0 and by["known"]["mean"] == 400.0 and by["optimum"]["mean"] == 380.0
    assert by["ratio"] == pytest.approx(420 / 380) and by["proven"] == 1.0
    assert "added/default" in uncertainty.added_table(figures)


def test_on_the_bus_the_worker_plans_robustly_within_its_share_of_the_budget(caplog):
    import threading

    from patrol.agents.deliberative.agent import AnytimeWorker

    mission = default_mission()
    mission = dataclasses.replace(mission, targets=tuple(dataclasses.replace(t, fail=0.3) for t in mission.targets))
    line = Reactive(mission, "online").start(0.0)[-1]
    core = Deliberative(mission, max_time=1.0, planning="robust", budget=robust.Budget(8, 20))
    judged, done = [], threading.Event()
    real = core.robust

    def robust_then_tell(*args, **kwargs):
        judged.append(args[1:])
        try:
            return real(*args, **kwargs)
        finally:
            done.set()

    core.robust = robust_then_tell  # type: ignore[method-assign]
    sent: list[str] = []
    worker = AnytimeWorker(core, sent.append)
    worker.handle(line)
    assert done.wait(10.0)
    worker.interrupt(wait=True)
    assert judged and "rejected" not in caplog.text
    assert {PLAN.parse(s).version for s in sent} == {PLAN_REQUEST.parse(line).version}


def test_two_requests_in_the_same_situation_get_the_same_plan_whatever_their_versions():
    mission = default_mission()
    problem = Problem.initial(mission)
    table = time_table(problem)
    good = solve(table, "auto", time_limit=5.0).plan.indices(table)
    # A poor start, so the search finds a clearly better plan: each drone takes every third target of the
    # good routes (with the drones' carrots, reversing the good routes is no longer clearly worse).
    plan = Plan.from_indices(table, [sum((r[i::3] for r in good), []) for i in range(3)])
    core = Deliberative(mission, planning="robust", budget=robust.Budget(8, 30))
    answers = []
    for version in (3, 4):
        core.beliefs = {version: ({t: 0.3 for t in table.target_ids}, {})}
        answer = core.robust(version, problem, table, plan, 10.0)
        answers.append(None if answer is None else dict(answer.routes))
    assert answers[0] is not None and answers[0] == answers[1]
