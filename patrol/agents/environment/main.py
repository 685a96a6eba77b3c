"""The environment agent as a process on an Ivy bus."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from ..bus import IvyBus
from ..mission import Mission
from ..protocol import ENVIRONMENT, REACTIVE
from ..shell import MissionClock, run, stop_on_signals
from .core import Environment, read_journal
from .mavlink import MavlinkBus

log = logging.getLogger("patrol.environment")


def serve(mission: Mission, bus: str, speed: float = 1.0, lost_after: float = 10.0,
          stop: threading.Event | None = None, flight_plans: Sequence[Path] | None = None,
          journal: Path | None = None, key: bytes | None = None, link: str = "paparazzi",
          endpoint: str | None = None, mavlink_key: bytes | None = None) -> None:
    """Run the environment agent until stopped; with ``key``, its lines of ours are signed and checked.
    ``link``: that of the drones the mission does not place; the drones on MAVLink are reached on
    ``endpoint`` (ValueError if it is none), their frames signed and checked with ``mavlink_key``
    (None: unsigned).

    ``journal``: the reactive agent's, read once to resume the patrol (a restarted agent); its
    latest mission time moves on by the wall time since it was written, times ``speed``."""
    stop = stop or threading.Event()
    stop_on_signals(stop)
    view = read_journal(journal) if journal is not None and journal.exists() else None
    clock = view.time + max(0.0, time.time() - view.wall) * speed if view is not None and view.wall else None
    core = Environment(mission, lost_after=lost_after, flight_plans=flight_plans, journal=view, clock=clock,
                       link=link, mavlink_key=mavlink_key)
    shell: IvyBus
    if "mavlink" not in core.links:
        shell = IvyBus(ENVIRONMENT, bus, key=key)
    elif endpoint is None:
        raise ValueError("drones on MAVLink need an endpoint")
    else:  # the MAVLink shell carries our Ivy lines too: a patrol on MAVLink alone or mixed
        shell = MavlinkBus(ENVIRONMENT, bus, endpoint, key=key)
    drones = ", ".join(f"{ac} on {on}" for ac, on in mission.links(link).items())
    log.info("environment agent on %s, drones %s%s", bus, drones,
             f", MAVLink on {endpoint}" if "mavlink" in core.links else "")
    # Events sent before the reactive agent is on the bus are lost (they are said again, later).
    run(core, shell, MissionClock(speed), stop, wait_for=(REACTIVE,))
