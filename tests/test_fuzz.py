"""A fuzzer: random and malformed lines into each agent's core (in-process, many examples) and once
into a running patrol over the real bus. No core raises, every line refused is counted (the counter
grows by one per refused line), and a refused line changes nothing."""

from __future__ import annotations

import copy
import io
import random
import re
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from patrol.agents.bus import IvyBus, free_bus
from patrol.agents.deliberative.agent import Deliberative
from patrol.agents.environment.core import Environment
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import (AIRCRAFT_DIE, AP_STATUS, CONFIG, ENGINE_STATUS, ENVIRONMENT, EVENT, FLIGHT_PARAM,
                                    NAV_STATUS, NEW_AIRCRAFT, ORDER, PLAN, PLAN_REQUEST, PLAN_STOP, REACTIVE, STATE,
                                    TASK_RESULT, WAYPOINT_MOVED, WIND, WIND_CHANGE, BadMessage, Definition,
                                    format_answer, parse_answer)
from patrol.agents.reactive import Reactive
from patrol.agents.reactive.journal import Journal, JournaledReactive
from patrol.launch import Patrol, watch

MISSION = default_mission()
HOME = MISSION.frame.to_latlon(MISSION.home.x, MISSION.home.y)
EXAMPLES = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# -- lines ---------------------------------------------------------------------------------------------

NUMBERS = st.one_of(
    st.integers(-10**15, 10**15).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e999", "0x10", "1_000", "-0", "\u0663", "1,5"]),
)
WORDS = st.text(st.characters(blacklist_categories=("Cs", "Zs", "Zl", "Zp", "Cc")), min_size=1, max_size=10)
"""Any word without spaces or control characters: unicode, digits of other scripts, punctuation."""
PLAUSIBLE = st.one_of(st.sampled_from(["1", "2", "3", "-", "T1", "T5", "EIGHT", "LAND", "SUCCESS", "FAIL", "READY",
                                       "LANDED", "LOST_AC", "identify", "drop", "AUTO2", "ON", "OFF", "0",
                                       f"{HOME[0]:.7f}", f"{HOME[1]:.7f}", "225", "15", "90"]),
                      st.floats(-1000, 2000, allow_nan=False).map(lambda v: f"{v:.3f}"))
FIELD = st.one_of(PLAUSIBLE, PLAUSIBLE, NUMBERS, WORDS)


@st.composite
def line_of(draw, definition: Definition, sender: str | None = None) -> str:
    """A line of ``definition``: the right number of fields or not, each plausible, huge, nan or junk;
    sometimes truncated at any character."""
    n = len(definition.fields)
    count = draw(st.one_of(st.just(n), st.just(n), st.integers(0, n + 3)))
    fields = draw(st.lists(FIELD, min_size=count, max_size=count))
    line = " ".join([sender or definition.sender or "ground", definition.name, *fields])
    if draw(st.integers(0, 5)) == 0:
        line = line[:draw(st.integers(0, len(line)))]
    return line


def parses(definition: Definition, line: str) -> bool:
    try:
        definition.parse(line)
    except BadMessage:
        return False
    return True


# -- the reactive agent --------------------------------------------------------------------------------

REACTIVE_LINES = [EVENT, STATE, PLAN, WIND_CHANGE]


def snapshot(r: Reactive) -> tuple:
    return (sorted(r.pending), list(r.done), r.version, r.seq, r.clock, r.wind, r.plan, dict(r.decisions),
            {d.id: dict(vars(d)) for d in r.drones.values()})


def flying(r: Reactive) -> Reactive:
    r.start(0.0)
    r.handle(EVENT.format(1, 1, "READY", "-", 0.0), 0.0)
    r.handle(EVENT.format(2, 1, "FLYING", "-", 25.0), 25.0)
    return r


@EXAMPLES
@given(st.lists(st.one_of(*(line_of(d) for d in REACTIVE_LINES), WORDS, st.text(max_size=40)), max_size=25))
def test_the_reactive_core_counts_every_line_it_refuses_and_they_change_nothing(lines):
    r = flying(Reactive(MISSION, "online"))
    for line in lines:
        before, refused = snapshot(r), sum(r.rejected.values())
        out = r.take(line, 30.0)
        if isinstance(out, list):
            assert any(parses(d, line) for d in REACTIVE_LINES), line  # only a line that fits is taken in
        else:
            assert snapshot(r) == before and sum(r.rejected.values()) == refused + 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(*(line_of(d) for d in REACTIVE_LINES)), min_size=1, max_size=15))
def test_the_journaled_reactive_agent_journals_only_what_it_takes_in_and_replays(tmp_path_factory, lines):
    path = tmp_path_factory.mktemp("fuzz") / "journal.sqlite"
    a = flying(JournaledReactive(MISSION, "online", Journal(path)))
    for line in lines:
        rows, refused, before = len(a.journal.rows()), sum(a.rejected.values()), snapshot(a)
        a.handle(line, 30.0)
        if sum(a.rejected.values()) > refused:  # refused: counted once, not journaled, nothing changed
            assert len(a.journal.rows()) == rows and sum(a.rejected.values()) == refused + 1
            assert snapshot(a) == before
        else:
            assert len(a.journal.rows()) > rows
    state, rejections = snapshot(a), a.journal.rejections()
    assert sum(rejections.values()) == sum(a.rejected.values())
    a.journal.close()
    b = JournaledReactive(MISSION, "online", Journal(path))
    try:
        assert snapshot(b) == state and b.rejected == a.rejected
    finally:
        b.journal.close()


# -- the environment agent -----------------------------------------------------------------------------

GROUND_LINES = [FLIGHT_PARAM, NAV_STATUS, AP_STATUS, ENGINE_STATUS, WIND, WAYPOINT_MOVED, NEW_AIRCRAFT, AIRCRAFT_DIE]
ENV_LINES = [*GROUND_LINES, ORDER, TASK_RESULT]


def env_snapshot(e: Environment) -> tuple:
    """Everything a line may change: the tracker's aircraft and clock, the link's aircraft."""
    t, link = e.tracker, e.links["paparazzi"]
    return (t.clock, t.seq, t.wind, copy.deepcopy({i: vars(a) for i, a in t.aircraft.items()}),
            link.t0, link.listed, {i: (vars(a) | {"flight_plan": a.flight_plan is not None})
                                   for i, a in link.aircraft.items()})


@pytest.fixture(scope="module")
def plan_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plans")
    return write_flight_plan(MISSION, folder / "flight_plan.xml")


def configured(plan) -> Environment:
    """An environment that knows aircraft 1 and 2 and their plan, drone 1 flying at 10 s."""
    e = Environment(MISSION, request_prefix="42", flight_plans=(plan.parent,))
    e.start(0.0)
    e.handle("42_1 ground AIRCRAFTS 1,2,", 0.0)
    e.handle(format_answer("42_2", "ground", CONFIG, "1", plan.as_uri(), "x", "x", "x", "#f00", "a"), 0.0)
    fp = e.links["paparazzi"].aircraft[1].flight_plan
    e.handle(FLIGHT_PARAM.format("1", 0, 0, 90, HOME[0], HOME[1], 14, 90, 225, 0, 0, 1e6 + 10, 0, 15), 10.0)
    e.handle(NAV_STATUS.format("1", fp.block_id("Standby"), 0, 1, 1, HOME[0], HOME[1], 0, 225, 0, 0), 10.0)
    return e


@st.composite
def config_answer(draw) -> str:
    """An answer to the outstanding CONFIG_REQ of aircraft 2 (42_3), with random fields."""
    fields = draw(st.lists(st.one_of(FIELD, st.sampled_from(["file:///dev/null", "file:///etc/passwd",
                                                             "http://x/fp.xml", "file://host/x.xml"])),
                           min_size=0, max_size=9))
    return " ".join(["42_3", "ground", CONFIG.name, *fields])


@EXAMPLES
@given(st.lists(st.one_of(*(line_of(d) for d in ENV_LINES), config_answer(), WORDS), max_size=25))
def test_the_environment_core_counts_every_line_it_refuses_and_they_change_nothing(plan_folder, lines):
    e = configured(plan_folder)
    for line in lines:
        before, refused = env_snapshot(e), sum(e.rejected.values())
        e.handle(line, 11.0)
        fits = any(parses(d, line) for d in ENV_LINES) or _answer_fits(line)
        if sum(e.rejected.values()) > refused:
            assert sum(e.rejected.values()) == refused + 1
            # A refused flight plan marks the aircraft unconfigured (asked again): that is its whole effect.
            if not line.startswith("42_3"):
                assert env_snapshot(e) == before, line
        elif not fits and line.split()[1:2] and line.split()[1] in {d.name for d in ENV_LINES}:
            pytest.fail(f"a line that fits no message was not counted: {line!r}")


def _answer_fits(line: str) -> bool:
    try:
        parse_answer(line, CONFIG)
    except BadMessage:
        return False
    return True


# -- the deliberative agent ----------------------------------------------------------------------------

@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(line_of(PLAN_REQUEST), line_of(PLAN_STOP), WORDS, st.text(max_size=40)))
def test_the_deliberative_core_never_raises_and_answers_only_a_request_that_fits(line):
    d = Deliberative(MISSION, method="greedy", max_time=0.2)
    out = d.handle(line, 0.0)
    if out:
        assert parses(PLAN_REQUEST, line) and [PLAN.parse(o).version for o in out] == [
            PLAN_REQUEST.parse(line).version]


# -- over the real bus ---------------------------------------------------------------------------------

BUS_LINES = 300
"""Each kind: junk of ours (to the reactive agent) and malformed ground lines (to the environment)."""


def _junk(rng: random.Random, definition: Definition, sender: str) -> str:
    """A line of ``definition`` with the wrong number of ASCII fields (ivy-python drops a peer whose
    non-ASCII character a read splits: the in-process fuzzers send those)."""
    n = len(definition.fields)
    fields = [rng.choice(["nan", "inf", "1e999", "-", "x", "1", "-5", "1e308", "T1", "READY"])
              for _ in range(rng.choice([c for c in (0, 1, 2, n + 1) if c != n]))]
    return " ".join([sender, definition.name, *fields])


@pytest.mark.bus
def test_a_running_patrol_fuzzed_over_the_bus_counts_every_line_and_finishes(tmp_path):
    rng = random.Random(20260)
    patrol = Patrol(MISSION, "scenario0", "online", 25.0, free_bus(), tmp_path / "run")
    ours = [_junk(rng, rng.choice(REACTIVE_LINES[:2] + [WIND_CHANGE]), "patrol_env") for _ in range(BUS_LINES)]
    ground = [_junk(rng, rng.choice(GROUND_LINES), "ground") for _ in range(BUS_LINES)]
    failures: list[BaseException] = []
    alive: dict[str, bool] = {}

    def fuzz() -> None:
        try:
            for a, b in zip(ours, ground):
                assert fuzzer.send(a) >= 1 and fuzzer.send(b) >= 1
            alive.update({name: p.poll() is None for name, p in patrol.procs.items()})
        except BaseException as e:
            failures.append(e)

    with IvyBus("fuzzer", patrol.bus) as fuzzer:
        try:
            patrol.start()
            # The launcher's own monitor has seen the agents; the fuzzer's link to them may come later.
            assert fuzzer.wait_for(ENVIRONMENT, REACTIVE, timeout=60)
            sender = threading.Thread(target=fuzz, daemon=True)
            sender.start()
            finished = watch(patrol, io.StringIO(), timeout=120)
            sender.join(timeout=30)
        finally:
            patrol.stop()
    assert not failures, failures
    assert finished and alive == dict.fromkeys(("deliberative", "reactive", "environment", "sim"), True)
    assert patrol.restarts == dict.fromkeys(patrol.restarts, 0)
    outcome = patrol.outcome()
    assert sorted(outcome.done) == sorted(t.id for t in MISSION.targets) and outcome.left == []
    env = (tmp_path / "run" / "environment.log").read_text()
    reactive = (tmp_path / "run" / "reactive.log").read_text()
    [counted] = re.findall(r"lines rejected by the agent: (.+)", env)  # logged at a bounded rate, all counted
    assert dict((r, int(n)) for r, n in (part.rsplit(" ", 1) for part in counted.split(", ")))["malformed"] == BUS_LINES
    [summary] = re.findall(r"patrol_reactive: lines of ours rejected: (.+)", reactive)
    assert sum(int(part.split()[1]) for part in summary.split(", ")) == BUS_LINES


@pytest.mark.parametrize("ac_id", ["3", "٣"])
def test_a_refused_fix_of_an_unlisted_aircraft_leaves_no_trace(plan_folder, ac_id):
    """Found by the fuzzer: a fix refused for its position used to leave an empty aircraft behind, and an
    Arabic-Indic 3 was read as aircraft 3."""
    e = configured(plan_folder)
    before = env_snapshot(e)
    e.handle(f"ground FLIGHT_PARAM {ac_id} 1 1 1 1 1 1 1 1 1 1 1 1 1", 11.0)
    assert env_snapshot(e) == before and 3 not in e.links["paparazzi"].aircraft
