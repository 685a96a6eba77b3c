"""The deliberative agent as a process on an Ivy bus: anytime plans in a worker thread."""

from __future__ import annotations

import logging
import threading

from ..bus import IvyBus
from ..mission import Mission
from ..protocol import DELIBERATIVE
from ..shell import stop_on_signals
from .agent import AnytimeWorker, Deliberative

log = logging.getLogger("patrol.deliberative")


def serve(mission: Mission, bus: str, speed: float = 1.0, method: str = "auto", max_time: float = 10.0,
          stop: threading.Event | None = None) -> None:
    stop = stop or threading.Event()
    stop_on_signals(stop)
    core = Deliberative(mission, method=method, max_time=max_time)
    ivy = IvyBus(DELIBERATIVE, bus)
    for pattern in core.subscriptions:
        ivy.subscribe(pattern)
    worker = AnytimeWorker(core, ivy.send, speed=speed)
    ivy.start()
    log.info("deliberative agent on %s (%s, at most %g s per request)", bus, method, max_time)
    try:
        while not stop.is_set():
            line = ivy.get(timeout=0.2)
            if line is not None:
                try:
                    worker.handle(line)
                except Exception:
                    log.exception("failed on %r", line[:120])
    finally:
        worker.interrupt()
        ivy.stop()
