"""The environment agent as a process on an Ivy bus."""

from __future__ import annotations

import logging
import threading

from ..bus import IvyBus
from ..mission import Mission
from ..protocol import ENVIRONMENT, REACTIVE
from ..shell import MissionClock, run, stop_on_signals
from .core import Environment

log = logging.getLogger("patrol.environment")


def serve(mission: Mission, bus: str, speed: float = 1.0, lost_after: float = 10.0,
          stop: threading.Event | None = None, key: bytes | None = None) -> None:
    """Run the environment agent until stopped; with ``key``, its lines of ours are signed and checked."""
    stop = stop or threading.Event()
    stop_on_signals(stop)
    core = Environment(mission, lost_after=lost_after)
    log.info("environment agent on %s, %d drone(s) expected", bus, len(mission.drones))
    # Events sent before the reactive agent is on the bus are lost (they are said again, later).
    run(core, IvyBus(ENVIRONMENT, bus, key=key), MissionClock(speed), stop, wait_for=(REACTIVE,))
