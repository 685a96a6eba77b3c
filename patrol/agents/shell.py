"""The imperative shell around an agent's core on a real Ivy bus.

One loop per process: lines from the bus inbox go to ``core.handle(line, now)``, what it returns is
sent; ``core.tick(now)`` runs a few times a second. ``now`` is mission time, which the cores read
from the messages themselves (telemetry carries simulated time); the shell only extrapolates it
between messages at the given ``speed``, for timers.
"""

from __future__ import annotations

import logging
import signal
import threading
import time

from collections.abc import Callable, Iterable

from .bus import IvyBus
from .core import AgentCore

log = logging.getLogger("patrol.shell")


class MissionClock:
    """Mission time: the latest time seen in a message, moved on by wall time x speed since then
    (and standing still until a first time has been seen: the mission has not started)."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = speed
        self.seen: float | None = None
        self.wall = time.monotonic()

    def observe(self, mission_time: float) -> None:
        if self.seen is None or mission_time >= self.seen:
            self.seen, self.wall = mission_time, time.monotonic()

    def now(self) -> float:
        if self.seen is None:
            return 0.0
        return self.seen + (time.monotonic() - self.wall) * self.speed


def stop_on_signals(stop: threading.Event) -> None:
    """SIGTERM and SIGINT end the loop cleanly (the launcher stops agents with SIGTERM)."""
    def handler(signum: int, frame: object) -> None:
        stop.set()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, handler)


def run(core: AgentCore, bus: IvyBus, clock: MissionClock, stop: threading.Event, tick: float = 0.2,
        wait_for: tuple[str, ...] = (), on_line: Callable[[str], object] | None = None) -> None:
    """Serve ``core`` on ``bus`` until ``stop`` is set.

    ``wait_for``: agents that must be on the bus before the core's first lines are sent (Ivy drops
    what is sent before the handshake). The core's ``clock`` (mission time it read from the messages)
    sets the shell's clock; ``joined`` hears of agents that join the bus after it started; ``settle``
    is called each time the inbox is empty (the lines that came together have all been handled).
    """
    core.warm()
    for pattern in core.subscriptions:
        bus.subscribe(pattern)
    bus.start()
    try:
        if wait_for and not bus.wait_for(*wait_for, timeout=30.0):
            log.warning("%s: still waiting for %s; going on", bus.name, ", ".join(sorted(set(wait_for) - bus.peers)))
        changes, present = bus.peer_changes, bus.peers
        _send(bus, core.start(clock.now()))
        next_tick = time.monotonic()
        while not stop.is_set():
            if bus.peer_changes != changes:
                changes, now_present = bus.peer_changes, bus.peers
                for agent in sorted(now_present - present):
                    try:
                        _send(bus, core.joined(agent, clock.now()))
                    except Exception:  # as for a line: a bug must not take the agent down
                        log.exception("%s: hearing that %s joined failed", bus.name, agent)
                present = now_present
            # A core without a tick has nothing to do until a line comes: wait the whole tick.
            wait = min(tick, next_tick - time.monotonic()) if core.ticks else tick
            line = bus.get(timeout=max(0.0, wait))
            if line is not None:
                if on_line is not None:
                    on_line(line)
                try:
                    _send(bus, core.handle(line, clock.now()))
                except Exception:  # a bug must not take the agent down: log it with the line
                    log.exception("%s: failed on %r", bus.name, line[:120])
                if core.clock:  # None or 0.0: the mission has not started
                    clock.observe(core.clock)
                if bus.waiting() == 0:
                    try:
                        _send(bus, core.settle(clock.now()))
                    except Exception:
                        log.exception("%s: settling failed", bus.name)
            if core.ticks and time.monotonic() >= next_tick:
                next_tick = time.monotonic() + tick
                try:
                    _send(bus, core.tick(clock.now()))
                except Exception:
                    log.exception("%s: tick failed", bus.name)
    finally:
        counts = core.rejected
        if counts:
            log.info("%s: lines rejected by the agent: %s", bus.name,
                     ", ".join(f"{reason} {n}" for reason, n in sorted(counts.items())))
        bus.stop()


def _send(bus: IvyBus, lines: Iterable[str]) -> None:
    for line in lines:
        if bus.send(line) == 0:
            log.debug("nobody listens to %s", line[:60])
