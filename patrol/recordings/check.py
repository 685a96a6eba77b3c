"""``patrol replay NAME --check``: a recorded in-process run replayed into fresh agents, and compared.

The recording's ground messages, request answers and task results play the simulator's part, at
the mission times they were heard, on patrol.runner's clock (a turn every ``step``, the agents'
ticks after the telemetry of each turn). A fresh environment and reactive agent answer, and so
does the deliberative agent's part, with a twist: the plans of a run depend on the planner's time
budget, so the reactive agent is fed the *recorded* ``PATROL_PLAN`` lines (those answering the
request version it asked), which makes the replay deterministic. The planner is checked apart:
each recorded request is planned again with the exact method and its makespan compared with the
recorded plan's (equal within :data:`TOLERANCE` when the recorded plan was proved optimal, else
no worse).

What legitimately differs is normalised away before comparing: the authentication trailer of our
lines (patrol.agents.auth: its boot, sequence and clock differ from run to run) and the request ids
(``<pid>_<n>`` on a bus, ``env_<n>`` in-process).
"""

from __future__ import annotations

import difflib
import math
import re
import tempfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from ..agents import protocol as P
from ..agents.core import AgentCore
from ..agents.deliberative.agent import Deliberative
from ..agents.deliberative.solve import AUTO_EXACT_TARGETS
from ..agents.environment.core import Environment
from ..agents.flightplan import write_flight_plan
from ..agents.mission import Mission
from ..agents.missionfile import loads_mission
from ..agents.reactive import MODES
from ..agents.reactive.journal import Journal, JournaledReactive
from ..runner import InProcessBus, Part
from ..sim.shell import SUBSCRIPTIONS as SIM_SUBSCRIPTIONS
from .format import Recording, unsigned
from .record import REQUEST_PREFIX, heard_patterns

TOLERANCE = 0.01
"""s of makespan by which a re-planned request may differ from the recorded optimal plan (the
makespan travels as %.3f)."""
PLANNING_TIME = 60.0
"""Wall seconds at most per re-planned request."""
_REQUEST_ID = re.compile(r"\w+_\d+")


class CheckError(ValueError):
    """The recording cannot be checked (not an in-process run, or its header is incomplete)."""


def is_input(line: str) -> bool:
    """Whether the simulator (or Paparazzi) sent the line: ground messages, answers, task results."""
    parts = line.split(maxsplit=2)
    return parts[0] in (P.GROUND, P.PAYLOAD) or (len(parts) > 1 and _REQUEST_ID.fullmatch(parts[0]) is not None
                                                  and parts[1] == P.GROUND)


def normalise(line: str) -> str:
    """The line with what legitimately differs between two runs stripped or replaced: the
    authentication trailer goes, request ids (``<asker> <id> NAME_REQ``, ``<id> <answerer> NAME``)
    become ``<id>_<n>``."""
    parts = unsigned(line).split(" ")
    for i in (0, 1):
        if len(parts) > i + 1 and _REQUEST_ID.fullmatch(parts[i]) and (i == 0 or parts[2].endswith("_REQ")):
            parts[i] = "<id>_" + parts[i].rpartition("_")[2]
            break
    return " ".join(parts)


def with_flight_plan(line: str, uri: str) -> str:
    """A CONFIG answer pointing at the flight plan ``uri`` (the run's own was a temporary file)."""
    request_id, config = P.parse_answer(line, P.CONFIG)
    values = [uri if f.name == "flight_plan" else getattr(config, f.name) for f in P.CONFIG.fields]
    return P.format_answer(request_id, config.sender, P.CONFIG, *values)


class RecordedGround(AgentCore):
    """The simulator's part, played by the recording: a request gets the answer recorded under its
    id (a CONFIG pointing at ``flight_plan``); commands get nothing (their effect is in the
    recorded telemetry)."""

    subscriptions = SIM_SUBSCRIPTIONS

    def __init__(self, answers: dict[str, list[str]], flight_plan: Path) -> None:
        self.answers = {request_id: [with_flight_plan(line, flight_plan.as_uri()) if line.split()[2] == P.CONFIG.name
                                     else line for line in lines] for request_id, lines in answers.items()}

    def handle(self, line: str, now: float) -> list[str]:
        parts = line.split()
        if len(parts) > 2 and parts[2].endswith("_REQ"):
            return self.answers.pop(parts[1], [])
        return []


class RecordedPlanner(AgentCore):
    """The deliberative agent's part, played by the recording: a request gets the plans recorded for
    its version."""

    subscriptions = Deliberative.subscriptions

    def __init__(self, plans: dict[int, list[str]]) -> None:
        self.plans = plans

    def handle(self, line: str, now: float) -> list[str]:
        if line.split()[1:2] != [P.PLAN_REQUEST.name]:
            return []
        try:
            return self.plans.pop(P.PLAN_REQUEST.parse(line).version, [])
        except P.BadMessage:
            return []


@dataclass
class Check:
    """What a check found: the unified diff of the agents' lines, and the planner's differences."""

    lines: int
    diff: list[str]
    plans: list[str]
    planned: int

    @property
    def equal(self) -> bool:
        return not self.diff and not self.plans


def _run_of(recording: Recording) -> tuple[Mission, str, float]:
    h = recording.header
    if not h.run or h.mission is None:
        raise CheckError(f"{recording.path} is a recording of a bus, not of an in-process run: only a run "
                         "(patrol record --run) replays deterministically (on a bus, lines race between processes)")
    mode, step = h.run.get("mode"), h.run.get("step")
    if mode not in MODES or step is None:
        raise CheckError(f"{recording.path}: the run header needs mode= (one of {', '.join(MODES)}) and step=")
    try:
        return loads_mission(h.mission, str(recording.path)), mode, float(step)
    except ValueError as e:
        raise CheckError(f"{recording.path}: {e}") from None


def replay_run(recording: Recording) -> tuple[list[tuple[float, str]], list[tuple[float, str]]]:
    """(recorded, replayed): the agents' lines of the recording, and those fresh agents send when the
    recording's inputs are played to them, each with its mission time. The environment reads the
    mission's flight plan, written again as the run wrote it, in a temporary folder."""
    mission, _, _ = _run_of(recording)
    with tempfile.TemporaryDirectory(prefix="patrol-check-") as tmp:
        return _replay(recording, write_flight_plan(mission, Path(tmp) / "flight_plan.xml"))


def _replay(recording: Recording, flight_plan: Path) -> tuple[list[tuple[float, str]], list[tuple[float, str]]]:
    mission, mode, step = _run_of(recording)
    recorded, inputs = [], []
    answers: dict[str, list[str]] = defaultdict(list)
    plans: dict[int, list[str]] = defaultdict(list)
    for e in recording.entries():
        t = e.mission if e.mission is not None else math.nan
        if not is_input(e.line):
            recorded.append((t, e.line))
            if e.line.split()[1:2] == [P.PLAN.name]:
                plans[P.PLAN.parse(e.line).version].append(e.line)
        elif e.line.split()[1] == P.GROUND:
            answers[e.line.split()[0]].append(e.line)
        else:
            inputs.append((t, e.line))
    asked = (line.split()[1] for _, line in recorded if line.split()[2:3] == [P.AIRCRAFTS_REQ.name])
    prefix = next(asked, REQUEST_PREFIX + "_").rpartition("_")[0]  # the environment asks as it did
    ground = Part("ground", RecordedGround(answers, flight_plan))
    reactive = JournaledReactive(mission, mode, Journal(":memory:"))
    environment = Environment(mission, request_prefix=prefix, flight_plans=(flight_plan.parent,))
    parts = [ground, Part("environment", environment), Part("reactive", reactive),
             Part("deliberative", RecordedPlanner(plans))]
    bus = InProcessBus(parts)
    for part in parts:
        bus.publish(part.core.start(0.0), 0.0, part)
    ticking = [part for part in parts if part.core.ticks]
    end = max((t for t, _ in inputs + recorded if math.isfinite(t)), default=0.0)
    now, i = 0.0, 0
    while now < end and not reactive.finished:
        now += step
        while i < len(inputs) and inputs[i][0] <= now + 1e-6:
            bus.publish([inputs[i][1]], inputs[i][0], ground)
            i += 1
        for part in ticking:
            bus.publish(part.core.tick(now), now, part)
    replayed = [(t, line) for t, line in bus.seen if not is_input(line)]
    if recording.header.run.get("heard-only") == "1":
        heard = heard_patterns(mission)
        replayed = [(t, line) for t, line in replayed if any(p.match(line) for p in heard)]
    return recorded, replayed


def check_plans(recording: Recording, planning_time: float = PLANNING_TIME) -> tuple[list[str], int]:
    """Each recorded plan request planned again with the exact method, against the last plan recorded
    for it: (the differences, one line each; how many requests were planned)."""
    mission, _, _ = _run_of(recording)
    requests: dict[int, str] = {}
    last: dict[int, P.Message] = {}
    for e in recording.entries():
        name = e.line.split()[1:2]
        if name == [P.PLAN_REQUEST.name]:
            requests[P.PLAN_REQUEST.parse(e.line).version] = e.line
        elif name == [P.PLAN.name]:
            plan = P.PLAN.parse(e.line)
            last[plan.version] = plan
    planner = Deliberative(mission, method="exact", max_time=planning_time)
    problems, planned = [], 0
    for version, line in sorted(requests.items()):
        recorded = last.get(version)
        if recorded is None or len(P.decode_list(P.PLAN_REQUEST.parse(line).pending)) > AUTO_EXACT_TARGETS:
            continue  # never answered (a newer request came first), or beyond the exact method's reach
        planned += 1
        out = planner.handle(line, 0.0)
        if not out:
            problems.append(f"plan {version}: recorded makespan {recorded.makespan:.3f} s, re-planned: no plan")
            continue
        makespan = P.PLAN.parse(out[0]).makespan
        worse = makespan - recorded.makespan > TOLERANCE
        if worse or (recorded.optimal and abs(makespan - recorded.makespan) > TOLERANCE):
            problems.append(f"plan {version}: recorded makespan {recorded.makespan:.3f} s"
                            f"{' (optimal)' if recorded.optimal else ''}, re-planned {makespan:.3f} s")
    return problems, planned


def check(recording: Recording, planning_time: float = PLANNING_TIME) -> Check:
    """Replay the run and re-plan its requests; the differences found."""
    recorded, replayed = replay_run(recording)
    def text(lines: list[tuple[float, str]]) -> list[str]:
        return [f"{t:.3f} {normalise(line)}" for t, line in lines]
    diff = list(difflib.unified_diff(text(recorded), text(replayed), "recorded", "replayed", lineterm=""))
    plans, planned = check_plans(recording, planning_time)
    return Check(len(recorded), diff, plans, planned)
