"""The simulator on an Ivy bus, in real time or accelerated: the imperative shell around the core.

It joins the bus as ``Paparazzi server`` (ready message ``READY``), as the real server does, so an
agent waits for the same peer whether it faces the simulator or a ground station. Each wall-clock
tick it advances the core to ``speed`` x the elapsed wall time and publishes what came out; each
command received is handed to the core at the sim time it arrived, and its answers go out at once.

With a state file, it keeps the core's state there (:func:`save_state`: at once after a command or
anything the core journals, else every ``STATE_EVERY`` wall seconds), so that a simulator that died
is started again where it was (:func:`load_state`, ``patrol sim --resume``).
"""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..agents import protocol as P
from ..agents.bus import IvyBus
from ..stats import quantiles
from .simulator import Simulator

AGENT_NAME = P.GROUND_STATION
TICK = 0.02
"""Wall seconds at most between two advances of the core (it wakes sooner when output falls due)."""

STATE_EVERY = 0.2
"""Wall seconds at most between two writes of the state file."""
BUILT = ("mission", "scenario", "flight_plan_path", "plan", "compiled", "frame", "aircraft")
"""What a simulator is built from (and its aircraft, kept apart): a resumed one builds these again."""
AIRCRAFT_BUILT = ("drone", "plan", "_functions", "_env")
"""What an aircraft is built from, and its expression functions (closures over the aircraft itself)."""

SUBSCRIPTIONS = (P.JUMP_TO_BLOCK.pattern(), P.MOVE_WAYPOINT.pattern(), P.DL_SETTING.pattern(),
                 P.request_pattern(P.AIRCRAFTS_REQ), P.request_pattern(P.CONFIG_REQ), P.TARGET.pattern())


@dataclass
class Lag:
    """How far sim time falls behind wall time x speed when a line goes out (sim seconds)."""

    samples: list[float] = field(default_factory=list)
    sent: int = 0

    def add(self, value: float) -> None:
        self.samples.append(value)

    def summary(self) -> dict:
        return quantiles(self.samples)


def status_line(sim: Simulator) -> str:
    """One short line per aircraft: block, altitude, ground speed, battery."""
    parts = [f"t={sim.now:7.1f}s"]
    for k, ac in sim.aircraft.items():
        a = ac.aircraft
        if ac.crashed:
            parts.append(f"{k}: crashed")
            continue
        block = sim.plan.blocks[a.block].name
        speed = 0.0 if a.on_ground else a.air.course_and_speed(a.wind)[1]
        link = "" if ac.linked else " NO LINK"
        parts.append(f"{k}: {block} {a.air.alt - sim.plan.ground_alt:4.0f}m {speed:4.1f}m/s {a.volts:.1f}V{link}")
    return "  ".join(parts)


def _built(sim: Simulator) -> dict:
    """What names the simulator a state belongs to: its mission, scenario and flight plan (the file's
    digest: a plan written again elsewhere, as a restarted ``patrol sim`` does, is the same plan)."""
    return {"mission": sim.mission.name, "scenario": sim.scenario.name,
            "flight_plan": hashlib.sha256(sim.flight_plan_path.read_bytes()).hexdigest()}


def _state(sim: Simulator) -> dict:
    """What the simulator flew: everything but what it is built from (pickled; lambdas are not)."""
    return {**_built(sim),
            "simulator": {k: v for k, v in vars(sim).items() if k not in BUILT},
            "aircraft": {k: ({a: v for a, v in vars(ac).items() if a != "aircraft"},
                             {a: v for a, v in vars(ac.aircraft).items() if a not in AIRCRAFT_BUILT})
                         for k, ac in sim.aircraft.items()}}


def save_state(sim: Simulator, path: Path, shell: dict | None = None) -> None:
    """Write the simulator's state to ``path`` at once (a file beside it, then renamed: never half a
    state); ``shell``: what the shell around the core keeps too (the MAVLink vehicles')."""
    part = path.with_name(path.name + ".part")
    part.write_bytes(pickle.dumps({**_state(sim), "shell": shell}))
    os.replace(part, path)


def load_state(sim: Simulator, path: Path) -> dict | None:
    """Put ``sim`` (just built from the same mission, scenario and flight plan) where the state in
    ``path`` left it; returns what the shell kept with it (None: the Ivy shell's). A pickle: read
    only the state files this shell wrote (the run folder's)."""
    try:
        state = pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise ValueError(f"cannot read the simulator state {path}: {e}") from None
    built = _built(sim)
    if not isinstance(state, dict) or {k: state.get(k) for k in built} != built:
        raise ValueError(f"{path} is not the state of this simulator (mission {built['mission']}, scenario "
                         f"{built['scenario']}, flight plan {sim.flight_plan_path})")
    if set(state["aircraft"]) != set(sim.aircraft):
        raise ValueError(f"{path} holds aircraft {sorted(state['aircraft'])}, the mission {sorted(sim.aircraft)}")
    vars(sim).update(state["simulator"])
    for k, (server, flying) in state["aircraft"].items():
        vars(sim.aircraft[k]).update(server)
        vars(sim.aircraft[k].aircraft).update(flying)
    return state.get("shell")


def clock_start(now: float, start: float | None) -> tuple[float, float]:
    """The ``time.monotonic()`` and the sim time a simulator's clock runs from: the moment and ``now``
    (the simulator's time), or sim time 0 at the Unix time ``start`` (waited for; one past, as a
    restarted simulator's, is caught up). Two simulators given the same ``start`` fly in step: the
    two of a patrol that mixes the links."""
    if start is None:
        return time.monotonic(), now
    late = time.time() - start
    if late < 0:
        time.sleep(-late)
    return time.monotonic() - max(0.0, late), 0.0


def run(sim: Simulator, bus: str, speed: float = 1.0, *, duration: float | None = None,
        status_every: float | None = 10.0, say: Callable[[str], None] = print, lag: Lag | None = None,
        should_stop: Callable[[], bool] = lambda: False, key: bytes | None = None,
        state: Path | None = None, start: float | None = None) -> Lag:
    """Run ``sim`` on ``bus`` until ``duration`` sim seconds have passed (None: until interrupted),
    keeping its state in ``state`` (if given); sim time 0 is the Unix time ``start`` (None: its clock
    runs from now, :func:`clock_start`).

    With ``key``, the task results it sends as the payload agent are signed (docs/messages.md)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, got {speed!r}")
    lag = lag or Lag()
    ivy = IvyBus(AGENT_NAME, bus, ready="READY", key=key)
    for pattern in SUBSCRIPTIONS:
        ivy.subscribe(pattern)
    ivy.start()
    try:
        wall0, sim0 = clock_start(sim.now, start)
        next_status = time.monotonic() + (status_every or math.inf)
        end = math.inf if duration is None else sim0 + duration
        saved, next_save = len(sim.journal), time.monotonic()
        while sim.now < end and not should_stop():
            commanded = False
            due = wall0 + (min(sim.next_output, end) - sim0) / speed
            line = ivy.get(timeout=max(0.0, min(TICK, due - time.monotonic())))
            target = min(end, sim0 + (time.monotonic() - wall0) * speed)
            for t, out in sim.advance(target):
                ivy.send(out)
                lag.add(sim0 + (time.monotonic() - wall0) * speed - t)
                lag.sent += 1
            while line is not None:
                commanded = True
                for answer in sim.handle(line):
                    ivy.send(answer)
                line = ivy.get(timeout=0)
            if state is not None and (commanded or len(sim.journal) != saved or time.monotonic() >= next_save):
                save_state(sim, state)
                saved, next_save = len(sim.journal), time.monotonic() + STATE_EVERY
            if status_every and time.monotonic() >= next_status:
                next_status += status_every
                say(status_line(sim))
    finally:
        ivy.stop()
    return lag
