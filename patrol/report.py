"""``patrol report RUN_DIR``: what a run's journal says: per-drone times, a map and a Gantt chart."""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .agents.mission import Mission
from .agents.missionfile import load_mission
from .agents.problem import DroneState
from .agents.protocol import EVENT, ORDER, STATE, BadMessage
from .agents.reactive.journal import Journal, JournalError, JournaledReactive
from .agents.timing import Arc, schedule
from .agents.vocabulary import Event
from .outcome import Bar, Outcome


class ReportError(Exception):
    """A run folder without what a report needs."""


@dataclass
class Report:
    """What ``patrol report`` read (the outcome, with the lost drones in ``outcome.lost``) and wrote."""

    outcome: Outcome
    map_png: Path
    gantt_png: Path


def _polyline(segments, step: float = 5.0):
    xs, ys = [], []
    for seg in segments:
        if isinstance(seg, Arc):
            n = max(2, int(abs(seg.sweep) * seg.radius / step))
            for i in range(n + 1):
                p = seg.point(seg.start_angle + seg.sweep * i / n)
                xs.append(p.x)
                ys.append(p.y)
        else:
            xs += [seg.start.x, seg.end.x]
            ys += [seg.start.y, seg.end.y]
    return xs, ys


def planned_tracks(mission: Mission, routes: dict[int, tuple[str, ...]]) -> dict[int, list]:
    """For each drone, the polylines of its planned flight from HOME: take-off, legs, tasks, landing."""
    out: dict[int, list] = {}
    for drone_id, route in routes.items():
        drone = mission.drone(drone_id)
        phases = schedule(mission, mission.wind, drone, DroneState.at_home(mission, drone), route, segments=True)
        out[drone_id] = [_polyline(p.segments or ()) for p in phases]
    return out


def make_report(run_dir: Path) -> Report:
    """Read ``run_dir`` (mission.toml, journal.sqlite) and write map.png and gantt.png into it."""
    run_dir = Path(run_dir)
    if not (run_dir / "journal.sqlite").is_file() or not (run_dir / "mission.toml").is_file():
        raise ReportError(f"{run_dir} is not a run folder (it needs mission.toml and journal.sqlite)")
    mission = load_mission(run_dir / "mission.toml")
    try:
        journal = Journal(run_dir / "journal.sqlite")
    except JournalError as e:
        raise ReportError(str(e)) from None
    try:
        mode = journal.meta("mode")
        if mode is None:
            raise ReportError(f"{run_dir / 'journal.sqlite'} is empty")
        core = JournaledReactive(mission, mode, journal)
        rows = journal.rows()
    except JournalError as e:
        raise ReportError(str(e)) from None
    except (sqlite3.Error, ValueError) as e:  # a damaged file, or a mode no agent has
        raise ReportError(f"{run_dir / 'journal.sqlite'} cannot be read as a mission journal ({e})") from None
    finally:
        journal.close()
    try:
        return _draw(run_dir, core.mission, mode, core, rows)  # with the targets the operator added
    except (BadMessage, KeyError) as e:
        raise ReportError(f"{run_dir / 'journal.sqlite'} holds a line that does not fit the mission ({e})") from None


def _draw(run_dir: Path, mission: Mission, mode: str, core: JournaledReactive, rows: list) -> Report:
    from .plots import gantt, mission_map

    frame = mission.frame
    flown: dict[int, tuple[list, list]] = {}
    ordered: dict[int, list[str]] = {}
    for *_, name, line in rows:
        if name == STATE.name:
            s = STATE.parse(line)
            if s.lat or s.lon:
                x, y = frame.to_xy(s.lat, s.lon)
                xs, ys = flown.setdefault(s.ac_id, ([], []))
                xs.append(x)
                ys.append(y)
        elif name == ORDER.name:
            o = ORDER.parse(line)
            if o.target != "-":
                ordered.setdefault(o.ac_id, []).append(o.target)
    outcome = Outcome.of(core, run_dir=run_dir)
    map_png, gantt_png = run_dir / "map.png", run_dir / "gantt.png"
    title = f"{mission.name}: {mode}"
    mission_map(mission, planned_tracks(mission, {d: tuple(r) for d, r in ordered.items()}), flown, map_png,
                title + " (model paths dashed, flown solid)", lost=outcome.lost)
    gantt(task_bars(rows, [d.id for d in mission.drones]), gantt_png, title, lost=outcome.lost)
    return Report(outcome, map_png, gantt_png)


def task_bars(rows: Sequence[Sequence], drones: list[int]) -> dict[int, list[Bar]]:
    """Each drone's tasks, from the journal's ``rows``: a bar from each order to the next event of its drone."""
    bars: dict[int, list[Bar]] = {d: [] for d in drones}
    open_bar: dict[int, tuple[float, str, str]] = {}
    for *_, name, line in rows:
        if name == ORDER.name:
            o = ORDER.parse(line)
            open_bar[o.ac_id] = (o.time, o.order, o.target)
        elif name == EVENT.name:
            e = EVENT.parse(line)
            if e.ac_id in open_bar and e.event != Event.READY:
                t0, order, target = open_bar.pop(e.ac_id)
                bars.setdefault(e.ac_id, []).append(Bar(t0, max(e.time, t0 + 1e-6), "" if target == "-" else target,
                                                        order, e.event))
    return bars
