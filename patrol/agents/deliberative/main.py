"""The deliberative agent as a process on an Ivy bus: anytime plans in a worker thread."""

from __future__ import annotations

import logging
import threading

from ..bus import IvyBus
from ..mission import Mission
from ..protocol import DELIBERATIVE, PLAN_REQUEST
from ..shell import stop_on_signals
from .agent import AnytimeWorker, Deliberative

log = logging.getLogger("patrol.deliberative")


def serve(mission: Mission, bus: str, speed: float = 1.0, method: str = "auto", max_time: float = 10.0,
          stop: threading.Event | None = None, key: bytes | None = None, planning: str = "optimistic") -> None:
    """Run the deliberative agent until stopped; with ``key``, its lines of ours are signed and checked."""
    stop = stop or threading.Event()
    stop_on_signals(stop)
    core = Deliberative(mission, method=method, max_time=max_time, planning=planning)
    ivy = IvyBus(DELIBERATIVE, bus, key=key)
    for pattern in core.subscriptions:
        ivy.subscribe(pattern)
    worker = AnytimeWorker(core, ivy.send, speed=speed)
    ivy.start()
    log.info("deliberative agent on %s (%s, %s, at most %g s per request)", bus, method, planning, max_time)
    try:
        while not stop.is_set():
            line = ivy.get(timeout=0.2)
            if line is None:
                continue
            # A burst of requests (every drone ready at once): only the last one is worth solving.
            lines = [line]
            while (more := ivy.get(timeout=0)) is not None:
                lines.append(more)
            requests = [i for i, l in enumerate(lines) if l.split()[1:2] == [PLAN_REQUEST.name]]
            for i, l in enumerate(lines):
                if requests and i < requests[-1] and i in requests:
                    continue
                try:
                    worker.handle(l)
                except Exception:
                    log.exception("failed on %r", l[:120])
    finally:
        worker.interrupt(wait=True)
        ivy.stop()
