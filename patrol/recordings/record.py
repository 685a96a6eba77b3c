"""``patrol record``: every line of an Ivy bus, or of an in-process run, into a recording.

On a bus the recorder is one more agent (``patrol_record``) subscribed to everything (``^(.*)$``);
it writes each line as its loop takes it from the inbox, and on Ctrl-C / SIGTERM it leaves the bus,
writes what was still waiting and closes the file, so nothing heard is lost. Mission time on a bus
is what the line itself says (the ``time`` of our messages), else ``-``: the recorder has no
mission clock of its own. An in-process run (``--run``) records the runner's exact mission times.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from pathlib import Path

from ..agents import protocol as P
from ..agents.bus import IvyBus
from ..agents.deliberative.agent import Deliberative
from ..agents.environment.core import Environment
from ..agents.mission import Mission
from ..agents.missionfile import dumps_mission
from ..agents.reactive.core import Reactive
from ..runner import STEP, run_mission
from ..sim.scenario import load_scenario
from ..sim.shell import SUBSCRIPTIONS as SIM_SUBSCRIPTIONS
from .format import Entry, Header, Writer, unsigned

AGENT_NAME = "patrol_record"
REQUEST_PREFIX = "env"
"""The environment's request ids in an in-process run (``env_1``...), as patrol.runner sets them."""
TIMED = {d.name: d for d in (P.TASK_RESULT, P.EVENT, P.ORDER, P.STATE, P.PLAN_REQUEST, P.WIND_CHANGE)}
"""Our messages that carry their mission time (a ``time`` field)."""


def mission_time(line: str) -> float | None:
    """The mission time a line states, if it is one of our timed messages (signed or not); else None."""
    line = unsigned(line)
    parts = line.split(maxsplit=2)
    definition = TIMED.get(parts[1]) if len(parts) > 1 else None
    if definition is None:
        return None
    try:
        return definition.parse(line).time
    except P.BadMessage:
        return None


def record_bus(bus: IvyBus, path: str | Path, stop: threading.Event, compress: bool | None = None,
               progress: Callable[[int], object] | None = None, every: float = 1.0) -> int:
    """Record ``bus`` (not started yet) into ``path`` until ``stop`` is set; the number of lines.

    ``progress(count)`` is told the count every ``every`` seconds and once at the end."""
    bus.subscribe("^(.*)$")
    header = Header(bus.bus, time.time())
    wall = header.start - time.monotonic()  # the inbox stamps lines with monotonic time

    def write(stamped: tuple[float, str]) -> None:
        received, line = stamped
        out.write(Entry(received + wall, mission_time(line), line))

    bus.start()
    with Writer(path, header, compress) as out:
        shown, next_show = -1, time.monotonic() + every
        try:
            while not stop.is_set():
                stamped = bus.get_stamped(timeout=0.2)
                if stamped is not None:
                    write(stamped)
                if time.monotonic() >= next_show:
                    out.flush()
                    if progress is not None and out.count != shown:
                        progress(out.count)
                        shown = out.count
                    next_show = time.monotonic() + every
        finally:
            bus.stop()  # nothing more comes in: what is in the inbox is all there is
            while (stamped := bus.get_stamped(timeout=0)) is not None:
                write(stamped)
    if progress is not None:
        progress(out.count)
    return out.count


def heard_patterns(mission: Mission) -> list[re.Pattern]:
    """What some part of an in-process run subscribes to: the simulator's and the three agents'
    patterns. A line none of them matches changed nothing in the run (no part heard it)."""
    patterns = (SIM_SUBSCRIPTIONS + Environment(mission, request_prefix=REQUEST_PREFIX).subscriptions
                + Reactive.subscriptions + Deliberative.subscriptions)
    return [re.compile(p) for p in patterns]


def record_run(mission: Mission, scenario: str, path: str | Path, mode: str = "online", heard_only: bool = False,
               compress: bool | None = None, planning_time: float = 10.0, start: float | None = None) -> int:
    """Fly ``mission`` in-process (patrol.runner) under ``scenario`` and record every line of the run;
    with ``heard_only``, only the lines some part subscribes to (the rest, such as WAYPOINT_MOVED
    echoes, changed nothing). ``start``: the Unix time the recording says the run began (now by
    default). Returns the number of lines written."""
    sc = load_scenario(scenario, mission)
    seen: list[tuple[float, str]] = []
    start = time.time() if start is None else start
    run_mission(mission, sc, mode, planning_time=planning_time, seen=seen)
    keep = heard_patterns(mission) if heard_only else None
    header = Header("in-process", start, run={"scenario": sc.name, "mode": mode, "step": repr(STEP),
                                               "heard-only": str(int(heard_only))},
                    mission=dumps_mission(mission))
    with Writer(path, header, compress) as out:
        for t, line in seen:
            if keep is None or any(p.match(line) for p in keep):
                out.write(Entry(start + t, t, line))
    return out.count
