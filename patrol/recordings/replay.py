"""``patrol replay``: a recording, or a Paparazzi log, played back on an Ivy bus with its timing.

A recording is sent line by line as it was heard; a Paparazzi ``.data`` log is sent as the server
would have published it (:func:`patrol.logs.ground.ground_messages`), so the environment agent,
``patrol bus-monitor`` and any Paparazzi agent see the flight. The player joins the bus as the
server does (``Paparazzi server``, ready message ``READY``) and sends nothing before a peer is there:
Ivy drops what is sent before the handshake. A MAVLink ``.tlog`` is played to a MAVLink endpoint
instead (:func:`play_tlog`): its frames as recorded, so any ground station sees the flight.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from ..agents.bus import IvyBus
from ..logs.ground import ground_messages
from ..logs.reader import Log
from .format import Entry, Recording

T = TypeVar("T")

LOG_SUFFIXES = (".data", ".log")


def is_log(path: str | Path) -> bool:
    """Whether ``path`` names a Paparazzi server log rather than a recording."""
    return Path(path).suffix in LOG_SUFFIXES


def log_entries(path: str | Path, messages: str | Path | None = None) -> Iterator[Entry]:
    """A Paparazzi log's ground messages as entries, on the log's clock (Unix time when the ``.log``
    says when it began). ValueError (from the reader) when the log cannot be opened."""
    log = Log.open(path, messages)
    start = log.start or 0.0
    return (Entry(start + t, None, line) for t, line in ground_messages(log))


def entries(path: str | Path, messages: str | Path | None = None) -> Iterator[Entry]:
    """What ``patrol replay`` plays: a log's ground messages, or a recording's entries."""
    return log_entries(path, messages) if is_log(path) else Recording(path).entries()


def wait_for_peer(bus: IvyBus, stop: threading.Event, name: str | None = None, poll: float = 0.05) -> bool:
    """Block until ``name`` (or, without one, any agent) is on the bus; False if stopped first."""
    while not stop.is_set():
        if bus.wait_for(name, timeout=poll) if name else bus.peers:
            return True
        if not name:
            stop.wait(poll)
    return False


def play(source: Iterator[Entry], bus: IvyBus, stop: threading.Event, speed: float = 1.0,
         wait_for: str | None = None, progress: Callable[[int, float], object] | None = None,
         every: float = 1.0) -> int:
    """Send every entry's line on ``bus`` (not started yet) at its time relative to the first, divided
    by ``speed``; the number of lines sent. ``progress(lines, recording seconds)`` every ``every``
    wall seconds and at the end. Stops early when ``stop`` is set (Ctrl-C)."""
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    bus.start()
    try:
        if not wait_for_peer(bus, stop, wait_for):
            return 0
        return paced(((e.wall, e.line) for e in source), bus.send, stop, speed, progress, every)
    finally:
        bus.stop()


def paced(source: Iterable[tuple[float, T]], send: Callable[[T], object], stop: threading.Event,
          speed: float = 1.0, progress: Callable[[int, float], object] | None = None, every: float = 1.0) -> int:
    """``send`` each (time, what) at its time relative to the first, divided by ``speed``; the number
    sent. ``progress(sent, recording seconds)`` every ``every`` wall seconds and at the end; stops
    early when ``stop`` is set."""
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    sent, elapsed = 0, 0.0
    first: float | None = None
    wall0 = next_show = time.monotonic()
    for when, what in source:
        if first is None:
            first = when
        elapsed = when - first
        if stop.wait(max(0.0, wall0 + elapsed / speed - time.monotonic())):
            break
        send(what)
        sent += 1
        if progress is not None and time.monotonic() >= next_show:
            progress(sent, elapsed)
            next_show = time.monotonic() + every
    if progress is not None:
        progress(sent, elapsed)
    return sent


def play_tlog(path: str | Path, endpoint: str, stop: threading.Event, speed: float = 1.0,
              progress: Callable[[int, float], object] | None = None) -> int:
    """Send a ``.tlog``'s frames, bytes as recorded, to a MAVLink endpoint (``udpout:HOST:PORT``) on
    the log's clock; the number sent. ValueError for a missing log or a bad endpoint."""
    from ..agents.mavmission import connect
    from ..logs.tlog import Tlog, replay_frames

    if not endpoint.startswith("udpout:"):
        raise ValueError(f"MAVLink endpoint {endpoint!r}: a replay speaks first, so udpout:HOST:PORT "
                         "(udpin would drop every frame until a ground station spoke)")
    frames = replay_frames(Tlog(path))
    link = connect(endpoint, (255, 0))  # the source ids are unused: we send the frames' own bytes
    try:
        return paced(frames, link.write, stop, speed, progress)
    finally:
        link.close()
