"""The simulator on an Ivy bus, in real time or accelerated: the imperative shell around the core.

It joins the bus as ``Paparazzi server`` (ready message ``READY``), as the real server does, so an
agent waits for the same peer whether it faces the simulator or a ground station. Each wall-clock
tick it advances the core to ``speed`` x the elapsed wall time and publishes what came out; each
command received is handed to the core at the sim time it arrived, and its answers go out at once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from collections.abc import Callable

from ..agents import protocol as P
from ..agents.bus import IvyBus
from ..stats import quantiles
from .simulator import Simulator

AGENT_NAME = "Paparazzi server"
TICK = 0.02
"""Wall seconds at most between two advances of the core (it wakes sooner when output falls due)."""

SUBSCRIPTIONS = (P.JUMP_TO_BLOCK.pattern(), P.MOVE_WAYPOINT.pattern(), P.DL_SETTING.pattern(),
                 P.request_pattern(P.AIRCRAFTS_REQ), P.request_pattern(P.CONFIG_REQ))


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


def run(sim: Simulator, bus: str, speed: float = 1.0, *, duration: float | None = None,
        status_every: float | None = 10.0, say: Callable[[str], None] = print, lag: Lag | None = None,
        should_stop: Callable[[], bool] = lambda: False, key: bytes | None = None) -> Lag:
    """Run ``sim`` on ``bus`` until ``duration`` sim seconds have passed (None: until interrupted).

    With ``key``, the task results it sends as the payload agent are signed (docs/messages.md)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, got {speed!r}")
    lag = lag or Lag()
    ivy = IvyBus(AGENT_NAME, bus, ready="READY", key=key)
    for pattern in SUBSCRIPTIONS:
        ivy.subscribe(pattern)
    ivy.start()
    try:
        wall0, sim0 = time.monotonic(), sim.now
        next_status = time.monotonic() + (status_every or math.inf)
        end = math.inf if duration is None else sim0 + duration
        while sim.now < end and not should_stop():
            due = wall0 + (min(sim.next_output, end) - sim0) / speed
            line = ivy.get(timeout=max(0.0, min(TICK, due - time.monotonic())))
            target = min(end, sim0 + (time.monotonic() - wall0) * speed)
            for t, out in sim.advance(target):
                ivy.send(out)
                lag.add(sim0 + (time.monotonic() - wall0) * speed - t)
                lag.sent += 1
            while line is not None:
                for answer in sim.handle(line):
                    ivy.send(answer)
                line = ivy.get(timeout=0)
            if status_every and time.monotonic() >= next_status:
                next_status += status_every
                say(status_line(sim))
    finally:
        ivy.stop()
    return lag
