"""The reactive agent as a process on an Ivy bus, journaling to SQLite."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from ..bus import IvyBus
from ..mission import Mission
from ..protocol import ENVIRONMENT, REACTIVE
from ..shell import MissionClock, run, stop_on_signals
from .journal import Journal, JournaledReactive

log = logging.getLogger("patrol.reactive")


def serve(mission: Mission, bus: str, mode: str, journal: Path, speed: float = 1.0,
          stop: threading.Event | None = None, key: bytes | None = None) -> None:
    """Run the reactive agent until stopped; with ``key``, its lines of ours are signed and checked."""
    stop = stop or threading.Event()
    stop_on_signals(stop)
    core = JournaledReactive(mission, mode, Journal(journal))
    if core.resumed:
        log.info("resumed from %s: %d pending, %d sent again", journal, len(core.pending), len(core.unsent))
    log.info("reactive agent (%s) on %s, journal %s", mode, bus, journal)
    try:
        run(core, IvyBus(REACTIVE, bus, key=key), MissionClock(speed), stop, wait_for=(ENVIRONMENT,))
    finally:
        core.journal.close()
