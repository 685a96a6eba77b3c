"""The reactive agent's transition table, row by row, and the core driven at random by a state machine:
no target lost or done twice, no flying drone without an order, and a journal that replays exactly."""

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT, ORDER, PLAN, PLAN_REQUEST, STATE, encode_routes
from patrol.agents.reactive import MODES, Reactive
from patrol.agents.reactive.journal import Journal, JournaledReactive
from patrol.agents.reactive.rules import RULES, Action
from patrol.agents.vocabulary import ORDER_OF_KIND, DroneStatus, Event, Order, Phase

MISSION = default_mission()
TARGETS = [t.id for t in MISSION.targets]
DRONES = [d.id for d in MISSION.drones]


def ev(kind, ac, target="-", t=30.0, seq=1):
    return EVENT.format(seq, ac, kind, target, t)


def orders(lines):
    return [ORDER.parse(line) for line in lines if line.split()[1] == ORDER.name]


def _in(status: DroneStatus) -> tuple[Reactive, str | None]:
    """An online core whose drone 1 is in ``status``, with a task (an identify) when it flies one."""
    r = Reactive(MISSION, "online")
    drone = r.drones[1]
    drone.status = status
    target = None
    if status is DroneStatus.FLYING:
        target = "T1"
        r.pending.discard(target)
        drone.target = target
    return r, target


def _snapshot(r: Reactive):
    return (sorted(r.pending), list(r.done), r.version, r.seq,
            {d.id: (d.status, d.target, d.balls, d.finished) for d in r.drones.values()})


# -- the table, row by row ---------------------------------------------------------------------------

@pytest.mark.parametrize("status, event", list(RULES), ids=lambda x: str(x))
def test_each_row_gives_its_status_and_does_its_actions(status, event):
    rule = RULES[status, event]
    r, target = _in(status)
    drone = r.drones[1]
    out = r.handle(ev(event, 1, target or "-"), 30.0)
    assert r.version == 1
    moves_on = {Action.NEXT_FROM_PLAN, Action.NEXT_FROM_RULE, Action.AWAIT_PLAN} & set(rule.actions)
    if moves_on:
        # The next decision: a task, hold (online, with a plan) or land; here (no plan) a task.
        assert drone.status is DroneStatus.FLYING and drone.target in TARGETS
        task = orders(out)[-1]
        assert task.order is ORDER_OF_KIND[MISSION.target(drone.target).kind] and task.target == drone.target
    else:
        assert drone.status is rule.status
    if Action.TAKE_OFF in rule.actions:
        assert [(o.ac_id, o.order) for o in orders(out)] == [(1, Order.TOFF)] and drone.started == 30.0
    if Action.COMPLETE in rule.actions:
        assert r.done == [target]
    if Action.GIVE_BACK in rule.actions and target is not None:
        assert target in r.pending or drone.target == target  # back, or at once taken again by the rule
    if Action.LEAVE in rule.actions:
        assert drone.finished == 30.0 and not drone.in_patrol
    if Action.COME_HOME in rule.actions:
        assert [(o.ac_id, o.order) for o in orders(out)] == [(1, Order.LAND)] and drone.finished is None
    if not ({Action.TAKE_OFF, Action.COME_HOME} | moves_on) & set(rule.actions):
        assert orders(out) == []
    asked = [line.split()[1] for line in r.settle(30.0)]
    assert (PLAN_REQUEST.name in asked) == (Action.REPLAN in rule.actions)


IGNORED = [(s, e) for s in DroneStatus for e in Event if (s, e) not in RULES]


@pytest.mark.parametrize("status, event", IGNORED, ids=lambda x: str(x))
def test_a_pair_not_in_the_table_changes_nothing(status, event):
    r, target = _in(status)
    before = _snapshot(r)
    assert r.handle(ev(event, 1, target or "-"), 30.0) == []
    assert _snapshot(r) == before and r.settle(30.0) == []


@pytest.mark.parametrize("event", [Event.SUCCESS, Event.FAIL])
def test_a_verdict_on_another_target_than_the_drones_is_ignored(event):
    r, _ = _in(DroneStatus.FLYING)
    before = _snapshot(r)
    assert r.handle(ev(event, 1, "T2"), 30.0) == [] and _snapshot(r) == before


# -- the core at random ------------------------------------------------------------------------------

class ReactiveMachine(RuleBasedStateMachine):
    """Plausible events (the one each drone waits for) and implausible ones (any event, any drone,
    any target), plans, states, repeats, settles and restarts from the journal."""

    @initialize(mode=st.sampled_from(MODES))
    def begin(self, mode):
        self.mode, self.t, self.seq = mode, 0.0, 0
        self.journal = Journal(":memory:")
        self.r = JournaledReactive(MISSION, mode, self.journal)
        self.answers: dict[str, list[str]] = {}
        self.last_order: dict[int, tuple[Order, str]] = {}
        self._take(self.r.start(0.0))

    def teardown(self):
        self.journal.close()

    def _take(self, out: list[str]) -> list[str]:
        for o in orders(out):
            self.last_order[o.ac_id] = (o.order, o.target)
        return out

    def _event(self, kind, ac, target, dt) -> None:
        self.t += dt
        self.seq += 1
        line = ev(kind, ac, target, self.t, self.seq)
        before, clock, rejected = _snapshot(self.r), self.r.clock, self.r.rejected.total()
        out = self.r.handle(line, self.t)
        if self.r.rejected.total() > rejected:  # rejected: nothing moved, the journal counts it
            assert out == [] and _snapshot(self.r) == before and self.r.clock == clock
            assert self.journal.rejections() == self.r.rejected
        else:  # taken in: a repeat gets the same orders (a rejected line is judged afresh each time)
            self.answers[line] = [o for o in self._take(out) if o.split()[1] == ORDER.name]

    @rule(ac=st.sampled_from(DRONES), verdict=st.sampled_from([Event.SUCCESS, Event.SUCCESS, Event.FAIL]),
          dt=st.floats(0, 90))
    def plausible_event(self, ac, verdict, dt):
        drone = self.r.drones[ac]
        kind = {DroneStatus.WAITING: Event.READY, DroneStatus.TAKING_OFF: Event.FLYING,
                DroneStatus.FLYING: verdict, DroneStatus.LANDING: Event.LANDED}.get(drone.status)
        if kind is not None:
            self._event(kind, ac, drone.target or "-", dt)

    @rule(ac=st.sampled_from(DRONES), dt=st.floats(0, 60))
    def lost(self, ac, dt):
        self._event(Event.LOST_AC, ac, "-", dt)

    @rule(ac=st.sampled_from(DRONES + [99]), kind=st.sampled_from(list(Event)),
          about=st.sampled_from(TARGETS + ["-", "X9"]), dt=st.floats(0, 30))
    def any_event(self, ac, kind, about, dt):
        self._event(kind, ac, about, dt)

    @precondition(lambda self: self.answers)
    @rule(data=st.data())
    def repeated_event(self, data):
        # The same orders again (same seq: the environment does not do them twice), nothing new.
        line = data.draw(st.sampled_from(sorted(self.answers)))
        assert self.r.handle(line, self.t) == self.answers[line]

    @rule(version=st.integers(-1, 40), order=st.permutations(TARGETS), cuts=st.lists(st.integers(0, 10), max_size=3),
          keep=st.integers(7, 10), makespan=st.floats(50, 2000))
    def plan(self, version, order, cuts, keep, makespan):
        targets, cuts = order[:keep], sorted(cuts)
        bounds = [0, *cuts, len(targets)]
        ids = DRONES + [7]
        routes = {ids[i]: tuple(targets[a:b]) for i, (a, b) in enumerate(zip(bounds, bounds[1:])) if i < len(ids)}
        self._take(self.r.handle(PLAN.format(version, makespan, makespan / 2, 0, encode_routes(routes)), self.t))

    @rule(ac=st.sampled_from(DRONES), phase=st.sampled_from(list(Phase)), task_end=st.floats(0, 3000),
          endurance=st.floats(0, 1800), own=st.booleans())
    def state(self, ac, phase, task_end, endurance, own):
        target = self.r.drones[ac].target if own else "T5"
        self._take(self.r.handle(STATE.format(ac, phase, 43.5, 1.4, 100, 0, 17, "-", target or "-", task_end, 1,
                                              endurance, self.t), self.t))

    @rule()
    def settle(self):
        self._take(self.r.settle(self.t))

    @rule()
    def restart(self):
        """The agent stops and starts again on its journal: it is where it was, with nothing to resend."""
        again = JournaledReactive(MISSION, self.mode, self.journal)
        if not again.resumed:
            again.start(self.t)
        assert again.unsent == [] and _snapshot(again) == _snapshot(self.r)
        self.r = again

    @invariant()
    def no_target_lost_none_done_twice(self):
        r = self.r
        doing = [d.target for d in r.drones.values() if d.in_patrol and d.target is not None]
        assert all(d.target is None for d in r.drones.values() if not d.in_patrol)
        assert len(set(r.done)) == len(r.done)
        assert len(set(doing)) == len(doing)
        assert sorted([*r.pending, *doing, *r.done]) == sorted(TARGETS)

    @invariant()
    def every_flying_drone_has_an_order_or_holds(self):
        for d in self.r.drones.values():
            if d.status is DroneStatus.FLYING:
                assert d.target is not None
                assert self.last_order[d.id] == (ORDER_OF_KIND[MISSION.target(d.target).kind], d.target)
            elif d.status is DroneStatus.HOLDING:
                assert d.target is None and d.id in self.last_order
            elif d.status is DroneStatus.LANDING:
                assert self.last_order[d.id] == (Order.LAND, "-")


ReactiveMachine.TestCase.settings = settings(max_examples=100, stateful_step_count=40, deadline=None,
                                             suppress_health_check=[HealthCheck.too_slow])
test_reactive_core_at_random = ReactiveMachine.TestCase
