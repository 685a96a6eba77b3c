"""``patrol bench latency``: how long after an event its order reaches the environment, over the real bus.

A patrol of 20 drones (a generated mission) flies with the simulator and the three agents as
processes; the launcher, itself on the bus, receives each event and each order as the environment
does, and stamps them as they arrive. For every event that calls for an order (READY, FLYING,
SUCCESS, FAIL), the latency is the wall time from the event to the first order for that drone after
it. Several missions (seeds) give enough samples for a p99 that means something.

Online, a drone the plan has nothing for yet holds (it goes on flying its last stage until a plan
needs it or it must land): the reactive agent decided at once, but no order goes out until then.
The journal tells those events apart; their waits are shown on their own, not counted as latency.

The event comes from the environment and the order from the reactive agent, on two connections read
by two threads of the launcher: an order may be heard a little before the event it answers. Such an
order (heard at most ``EARLY`` before the drone's next event) counts as 0 ms, and they are counted.
An event followed by another of the same drone before the launcher heard any order is left out and
counted too (the launcher joins the bus with the agents and may miss the very first lines).

Over MAVLink (``--link mavlink``) an order is not carried out until its mission is on the vehicle:
the latency runs from the event to the vehicle's MISSION_ACK (ACCEPTED) that ends the upload. The
bench relays the datagrams between the simulator and the environment (:class:`Tap`) and stamps
those acks on the launcher's clock, the one the events are stamped with; the relay's hop is in the
figures (they are an upper bound). The event-to-order figures are shown beside them.
"""

from __future__ import annotations

import math
import os
import select
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from ..agents.bus import free_bus
from ..agents.mavmission import datagram, mavlink, parser
from ..agents.protocol import EVENT, ORDER
from ..agents.reactive.journal import Journal
from ..agents.vocabulary import Event
from ..stats import quantiles
from .instances import generate

CALLS_FOR_AN_ORDER = (Event.READY, Event.FLYING, Event.SUCCESS, Event.FAIL)
EARLY = 0.05
"""s: an order heard this little before its drone's event answers that event (it came on another connection)."""
TARGET_MS = {"paparazzi": 50.0, "mavlink": 150.0}
"""The p99 each link must keep: to the order on Ivy, to the mission accepted by the vehicle over MAVLink."""


@dataclass
class Answers:
    """Pairs each event that calls for an order with the first order for its drone, as heard by one
    listener (lines in the order and at the ``time.monotonic()`` they arrived)."""

    answered: list[tuple[float, int, str, float, int]] = field(default_factory=list)
    """(ms, drone, event, mission time, event seq)"""
    unseen: list[tuple] = field(default_factory=list)
    """Events followed by another of the same drone before any order was heard."""
    early: int = 0
    """Orders heard before the event they answer: counted at 0 ms."""
    _waiting: dict[int, tuple[float, str, float, int]] = field(default_factory=dict)
    _heard_first: dict[int, float] = field(default_factory=dict)

    def observe(self, line: str, received: float) -> None:
        kind = line.split()[1]
        if kind == EVENT.name:
            e = EVENT.parse(line)
            if e.event not in CALLS_FOR_AN_ORDER:
                return
            before = self._waiting.get(e.ac_id)
            if before is not None and before[3] == e.seq:
                return  # the event said again: latency counts from the first time
            if before is None and received - self._heard_first.pop(e.ac_id, -math.inf) < EARLY:
                self.early += 1  # its order overtook it on the way here
                self.answered.append((0.0, e.ac_id, e.event, e.time, e.seq))
                return
            if before is not None:  # a new event, and no order for the last one came here
                self.unseen.append(before)
            self._waiting[e.ac_id] = (received, e.event, e.time, e.seq)
        elif kind == ORDER.name:
            o = ORDER.parse(line)
            since = self._waiting.pop(o.ac_id, None)
            if since is None:
                self._heard_first[o.ac_id] = received
            else:
                self.answered.append((1000 * (received - since[0]), o.ac_id, since[1], since[2], since[3]))


class Stamps:
    """When each event was first heard, and when each vehicle accepted a mission (MAVLink), on one clock."""

    def __init__(self) -> None:
        self.events: dict[tuple[int, int], float] = {}
        self.accepted: dict[int, list[float]] = {}
        self.lock = threading.Lock()

    def observe(self, line: str, received: float) -> None:
        if line.split()[1] == EVENT.name:
            e = EVENT.parse(line)
            self.events.setdefault((e.ac_id, e.seq), received)

    def accept(self, ac_id: int, received: float) -> None:
        with self.lock:
            self.accepted.setdefault(ac_id, []).append(received)

    def to_accepted(self, ac_id: int, seq: int) -> float | None:
        """ms from the event (drone, seq) to its vehicle's next mission accepted, None if none came."""
        heard = self.events.get((ac_id, seq))
        if heard is None:
            return None
        with self.lock:
            later = [t for t in self.accepted.get(ac_id, []) if t >= heard - EARLY]
        return max(0.0, 1000 * (min(later) - heard)) if later else None


MISSION_ACK_ID = mavlink.MAVLINK_MSG_ID_MISSION_ACK


class Tap:
    """A UDP relay between the vehicles (sending to :attr:`port`) and the environment (listening on
    ``udpin`` at :attr:`ground`) that stamps each vehicle's MISSION_ACK ACCEPTED as it passes."""

    def __init__(self, stamps: Stamps, host: str = "127.0.0.1") -> None:
        self.stamps = stamps
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.port = self.sock.getsockname()[1]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, 0))
            self.ground = (host, s.getsockname()[1])
        self.vehicles: tuple[str, int] | None = None
        self.codec = parser(0, 0)
        self.running = True
        self.thread = threading.Thread(target=self._relay, name="latency-tap", daemon=True)

    @property
    def endpoints(self) -> tuple[str, str]:
        """The simulator's and the environment's endpoints, through the relay."""
        host = self.ground[0]
        return f"udpout:{host}:{self.port}", f"udpin:{host}:{self.ground[1]}"

    def __enter__(self) -> Tap:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.running = False
        self.thread.join(timeout=2.0)
        self.sock.close()

    def _relay(self) -> None:
        while self.running:
            if select.select([self.sock], [], [], 0.2)[0]:
                self._forward()

    def _forward(self) -> None:
        """Every datagram waiting, in the order they came (one wake-up per burst of telemetry)."""
        while True:
            try:
                data, source = self.sock.recvfrom(65535, socket.MSG_DONTWAIT)
            except OSError:  # BlockingIOError: nothing more waits
                return
            received = time.monotonic()
            to = self.vehicles if source == self.ground else self.ground
            if source != self.ground:
                self.vehicles = source
            if to is not None:
                try:
                    self.sock.sendto(data, to)
                except OSError:
                    pass
            # A transfer's frame travels alone (MAVLink 2: its message id is bytes 7-9): parse only the acks.
            if source != self.ground and data[:1] == b"\xfd" and int.from_bytes(data[7:10], "little") == MISSION_ACK_ID:
                for msg in datagram(self.codec, data)[0]:
                    if msg.get_type() == "MISSION_ACK" and msg.type == mavlink.MAV_MISSION_ACCEPTED:
                        self.stamps.accept(msg.get_srcSystem(), received)


def measure(drones: int = 20, targets: int = 60, speed: float = 5.0, mode: str = "online",
            seeds: tuple[int, ...] = (0, 1, 2), out: TextIO = sys.stdout, link: str = "paparazzi") -> dict:
    """Fly ``seeds`` generated missions and print the latency figures (to the order on Ivy, to the
    mission accepted by the vehicle over MAVLink); returns them."""
    from ..launch import launch

    samples: list[tuple[float, int, int, str, float]] = []  # ms, seed, drone, event, mission time
    to_order: list[float] = []  # over MAVLink: the event-to-order ms beside them
    holds: list[float] = []  # ms from an event answered by a hold to the drone's next order
    unseen = early = missing = 0
    over = "the real Ivy bus" if link == "paparazzi" else "MAVLink (event to the mission accepted by the vehicle)"
    print(f"latency: {drones} drones, {targets} targets, mode {mode}, x{speed:g} over {over}, "
          f"seeds {' '.join(map(str, seeds))}", file=out, flush=True)
    for seed in seeds:
        answers, stamps = Answers(), Stamps()
        observe = _tee(stamps.observe, answers.observe)
        mission = generate(f"MAV{drones}-{targets}", seed)
        with tempfile.TemporaryDirectory(prefix="patrol-latency-") as tmp, open(os.devnull, "w") as quiet:
            if link == "mavlink":
                with Tap(stamps) as tap:
                    result = launch(mission, "scenario0", mode, speed, free_bus(), Path(tmp), out=quiet,
                                    observer=observe, link=link, endpoints=tap.endpoints)
            else:
                result = launch(mission, "scenario0", mode, speed, free_bus(), Path(tmp), out=quiet, observer=observe)
            held = held_events(Path(tmp) / "journal.sqlite")
        now_held = [a for a in answers.answered if (a[1], a[4]) in held]
        holds += [a[0] for a in now_held]
        ordered = [a for a in answers.answered if (a[1], a[4]) not in held]
        if link == "mavlink":
            to_order += [a[0] for a in ordered]
            accepted = [(stamps.to_accepted(a[1], a[4]), a) for a in ordered]
            missing += sum(ms is None for ms, _ in accepted)
            samples += [(ms, seed, *a[1:4]) for ms, a in accepted if ms is not None]
        else:
            samples += [(a[0], seed, *a[1:4]) for a in ordered]
        unseen, early = unseen + len(answers.unseen), early + answers.early
        print(f"  seed {seed}: {'finished' if result.finished else 'NOT finished'}, "
              f"{len(ordered)} orders, {len(now_held)} holds", file=out, flush=True)
    if not samples:
        raise RuntimeError("no event called for an order: the patrol did not fly")
    ms = sorted(s[0] for s in samples)
    q = quantiles(ms)
    target = TARGET_MS[link]
    figures = {"link": link, "events": q["n"], "p50_ms": q["p50"], "p90_ms": q["p90"], "p99_ms": q["p99"],
               "max_ms": q["max"], "mean_ms": q["mean"], "holds": len(holds), "early": early, "unseen": unseen}
    what = "orders" if link == "paparazzi" else "missions accepted"
    print(f"  {q['n']} {what}; p50 {q['p50']:.1f} ms, p90 {q['p90']:.1f} ms, p99 {q['p99']:.1f} ms, "
          f"max {q['max']:.1f} ms (target p99 <= {target:g} ms: {'yes' if q['p99'] <= target else 'NO'})", file=out)
    if link == "mavlink":
        o = quantiles(to_order)
        figures.update(order_p50_ms=o["p50"], order_p99_ms=o["p99"], not_accepted=missing)
        print(f"  event to order (on Ivy): n={o['n']} p50 {o['p50']:.1f} ms, p99 {o['p99']:.1f} ms, "
              f"max {o['max']:.1f} ms", file=out)
        if missing:
            print(f"  {missing} order(s) whose mission the relay never saw accepted: left out", file=out)
    for line in histogram(ms):
        print(line, file=out)
    for event in CALLS_FOR_AN_ORDER:
        of = quantiles(s[0] for s in samples if s[3] == event)
        if of["n"]:
            print(f"  after {event:<8} n={of['n']:<4} p50 {of['p50']:6.1f} ms  p99 {of['p99']:6.1f} ms  "
                  f"max {of['max']:6.1f} ms", file=out)
    if holds:
        print(f"  {len(holds)} event(s) answered by a hold (no order until a plan needs the drone): "
              f"{min(holds) / 1000:.1f}-{max(holds) / 1000:.1f} s to the next order", file=out)
    if early:
        print(f"  {early} order(s) heard before the event they answer (the two come on different connections): "
              "counted as 0 ms", file=out)
    if unseen:
        print(f"  {unseen} event(s) followed by another of the same drone before the launcher heard an "
              "order (an order sent before it was connected, or a holding drone reporting again): left out",
              file=out)
    print("  slowest: " + "; ".join(f"{s[0]:.0f} ms after {s[3]} of drone {s[2]} at {s[4]:.0f} s (seed {s[1]})"
                                    for s in sorted(samples, reverse=True)[:3]), file=out)
    return figures


def _tee(*observers: Callable[[str, float], None]) -> Callable[[str, float], None]:
    """One launcher observer that hands each line to every one of ``observers``."""
    def observe(line: str, received: float) -> None:
        for o in observers:
            o(line, received)
    return observe


EDGES = (1, 2, 5, 10, 20, 50, 100, 200, 500, math.inf)
"""ms: the upper edges of the histogram's bins (the first starts at 0)."""


def histogram(ms: list[float], edges: tuple[float, ...] = EDGES, width: int = 60) -> list[str]:
    """One line per bin: its range, its count and a bar proportional to the count (the fullest bin
    ``width`` long, any non-empty bin at least one ``#``)."""
    low, counts = 0.0, []
    for edge in edges:
        counts.append((low, edge, sum(low <= x < edge for x in ms)))
        low = edge
    most = max((n for *_, n in counts), default=0)
    lines = []
    for low, edge, n in counts:
        label = f"{low:g}-{edge:g} ms" if edge != math.inf else f">= {low:g} ms"
        bar = "#" * (max(1, round(width * n / most)) if n else 0)
        lines.append(f"  {label:>12}  {n:5d}  {bar}")
    return lines


def held_events(journal: Path) -> set[tuple[int, int]]:
    """(drone, event seq) of the events the reactive agent answered with no order: the drone holds."""
    log = Journal(journal)
    try:
        rows = log.rows()
    finally:
        log.close()
    held, current = set(), None
    for *_, direction, name, line in rows:
        if direction == "in":
            if current is not None:
                held.add(current)
            current = None
            if name == EVENT.name:
                e = EVENT.parse(line)
                current = (e.ac_id, e.seq) if e.event in CALLS_FOR_AN_ORDER else None
        elif name == ORDER.name and current is not None and ORDER.parse(line).ac_id == current[0]:
            current = None
    return held
