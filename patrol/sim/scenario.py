"""Scenarios: what goes wrong in a simulated mission, by simulated time or by event.

A scenario file (TOML, docs/simulator.md) lists task failures (a target's first n attempts fail,
whichever drone flies them), crashes and link losses (at a time, or right after a drone's k-th task),
and wind changes (at a time). Like mission files, a bad one is reported whole: every problem with
its field. The paper's scenarios 0-5 for the default mission ship with the package
(``scenario0`` ... ``scenario5``). They are read with the mission files' :class:`Reader`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any
from collections.abc import Iterable

from ..agents.mission import Mission, Wind
from ..agents.missionfile import Reader


class ScenarioError(ValueError):
    """A bad scenario; ``problems`` lists every (field, reason) found."""

    def __init__(self, problems: Iterable[tuple[str, str]], source: str = ""):
        self.problems, self.source = list(problems), source
        super().__init__("\n".join(f"{f}: {r}" if f else r for f, r in self.problems))


@dataclass(frozen=True)
class Failure:
    """The first ``times`` attempts at ``target`` fail."""

    target: str
    times: int


@dataclass(frozen=True)
class Trigger:
    """When something happens to ``drone``: at sim time ``at`` (s), or right after its k-th task."""

    drone: int
    at: float | None = None
    after_tasks: int | None = None


@dataclass(frozen=True)
class Crash(Trigger):
    pass


@dataclass(frozen=True)
class LinkLoss(Trigger):
    duration: float | None = None
    """How long until the link comes back (None: never)."""


@dataclass(frozen=True)
class WindChange:
    at: float
    wind: Wind


@dataclass(frozen=True)
class Scenario:
    name: str = "nominal"
    description: str = ""
    failures: tuple[Failure, ...] = ()
    crashes: tuple[Crash, ...] = ()
    link_losses: tuple[LinkLoss, ...] = ()
    winds: tuple[WindChange, ...] = ()

    def check(self, mission: Mission) -> list[tuple[str, str]]:
        """What does not fit the mission: unknown targets or drones, a wind a drone cannot fly in."""
        problems = []
        targets = {t.id for t in mission.targets}
        drones = {d.id: d for d in mission.drones}
        for i, f in enumerate(self.failures, 1):
            if f.target not in targets:
                problems.append((f"fail[{i}].target", f"no target {f.target!r} in the mission"))
        for kind, items in (("crash", self.crashes), ("link_loss", self.link_losses)):
            for i, c in enumerate(items, 1):
                if c.drone not in drones:
                    problems.append((f"{kind}[{i}].drone", f"no drone {c.drone} in the mission"))
        for i, w in enumerate(self.winds, 1):
            slow = [d.id for d in drones.values() if d.airspeed <= w.wind.speed]
            if slow:
                problems.append((f"wind[{i}]", f"{w.wind.speed:.3g} m/s is not below the airspeed of drone(s) "
                                               f"{', '.join(map(str, slow))}"))
        return problems


_TOP = {"name", "description", "fail", "crash", "link_loss", "wind"}


def _trigger(r: Reader) -> dict | None:
    drone = r.number("drone", integer=True, minimum=1)
    at = r.number("at", None, minimum=0)
    after = r.number("after_tasks", None, integer=True, minimum=1)
    if ("at" in r.table) == ("after_tasks" in r.table):
        r.problem("", "give exactly one of `at` (s) or `after_tasks` (a count)")
        return None
    if drone is None or (at is None and after is None):
        return None
    return dict(drone=drone, at=None if at is None else float(at), after_tasks=after)


def scenario_from_dict(data: dict[str, Any], source: str = "") -> Scenario:
    """A :class:`Scenario` from parsed TOML, every problem reported at once."""
    problems: list[tuple[str, str]] = []
    top = Reader(data, "", _TOP, problems)
    name = top.value("name", Path(source).stem if source else "scenario")
    description = top.value("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            top.problem(key, f"must be a string, got {value!r}")
    failures, crashes, losses, winds = [], [], [], []
    seen: set[str] = set()
    for where, t in top.tables("fail"):
        r = Reader(t, where, {"target", "times"}, problems)
        target = r.value("target")
        if target is not None and not isinstance(target, str):
            r.problem("target", f"must be a target id (a string), got {target!r}")
            target = None
        elif target is not None:
            if target in seen:
                r.problem("target", f"target {target!r} is listed twice")
            seen.add(target)
        times = r.number("times", integer=True, minimum=1)
        if target is not None and times is not None:
            failures.append(Failure(target, times))
    for where, t in top.tables("crash"):
        trig = _trigger(Reader(t, where, {"drone", "at", "after_tasks"}, problems))
        if trig:
            crashes.append(Crash(**trig))
    for where, t in top.tables("link_loss"):
        r = Reader(t, where, {"drone", "at", "after_tasks", "duration"}, problems)
        trig = _trigger(r)
        duration = r.number("duration", None)
        if duration is not None and duration <= 0:
            r.problem("duration", f"must be positive, got {duration!r}")
        elif trig:
            losses.append(LinkLoss(**trig, duration=None if duration is None else float(duration)))
    for where, t in top.tables("wind"):
        r = Reader(t, where, {"at", "east", "north"}, problems)
        at = r.number("at", minimum=0)
        east, north = r.number("east", None), r.number("north", None)
        if at is not None and "east" not in t and "north" not in t:
            r.problem("", "a wind change needs `east` and/or `north` (m/s, the vector the air moves to)")
        elif at is not None and (east is not None or "east" not in t) and (north is not None or "north" not in t):
            winds.append(WindChange(float(at), Wind(float(east or 0.0), float(north or 0.0))))
    if problems:
        raise ScenarioError(problems, source)
    return Scenario(name, description, tuple(failures), tuple(crashes), tuple(losses),
                    tuple(sorted(winds, key=lambda w: w.at)))


SHIPPED = tuple(f"scenario{i}" for i in range(6))


def load_scenario(name_or_path: str | Path | None, mission: Mission | None = None) -> Scenario:
    """A shipped scenario by name (``scenario0``...``scenario5``) or a scenario file; checked against
    ``mission`` when given. :class:`ScenarioError` lists every problem."""
    if name_or_path is None:
        scenario = Scenario()
    else:
        text_name = str(name_or_path)
        if text_name in SHIPPED:
            text = resources.files("patrol.sim.scenarios").joinpath(f"{text_name}.toml").read_text(encoding="utf-8")
            source = text_name
        else:
            path = Path(text_name)
            source = str(path)
            try:
                text = path.read_text(encoding="utf-8")
            except OSError as e:
                hint = f" (or a shipped scenario: {', '.join(SHIPPED)})" if not path.suffix else ""
                raise ScenarioError([("", f"cannot read the scenario file: {e.strerror or e}{hint}")], source) from None
            except UnicodeDecodeError:
                raise ScenarioError([("", "not a text file (expected UTF-8 TOML)")], source) from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError([("", f"not valid TOML: {e}")], source) from None
        scenario = scenario_from_dict(data, source=source)
    if mission is not None:
        problems = scenario.check(mission)
        if problems:
            raise ScenarioError(problems, str(name_or_path))
    return scenario
