"""``patrol bench latency``: how long after an event its order reaches the environment, over the real bus.

A patrol of 20 drones (a generated mission) flies with the simulator and the three agents as
processes; the launcher, itself on the bus, sees each event and each order as the environment
does. For every event that calls for an order (READY, FLYING, SUCCESS, FAIL), the latency is the
wall time from the event to the first order for that drone after it.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
from pathlib import Path

from ..agents.bus import free_bus
from ..agents.protocol import EVENT, ORDER
from .instances import generate

CALLS_FOR_AN_ORDER = ("READY", "FLYING", "SUCCESS", "FAIL")


def measure(drones: int = 20, targets: int = 60, speed: float = 5.0, mode: str = "online", seed: int = 0,
            out=sys.stdout) -> dict:
    from ..launch import launch

    mission = generate(f"MAV{drones}-{targets}", seed)
    waiting: dict[int, float] = {}
    latencies: list[float] = []

    def observe(line: str, wall: float) -> None:
        kind = line.split()[1]
        if kind == EVENT.name:
            e = EVENT.parse(line)
            if e.event in CALLS_FOR_AN_ORDER:
                waiting[e.ac_id] = wall
        elif kind == ORDER.name:
            o = ORDER.parse(line)
            since = waiting.pop(o.ac_id, None)
            if since is not None:
                latencies.append(wall - since)

    print(f"latency: {drones} drones, {targets} targets, mode {mode}, x{speed:g} over the real Ivy bus",
          file=out, flush=True)
    with tempfile.TemporaryDirectory(prefix="patrol-latency-") as tmp:
        result = launch(mission, "scenario0", mode, speed, free_bus(), Path(tmp), out=open(os.devnull, "w"),
                        observer=observe)
    if not latencies:
        raise RuntimeError("no event called for an order: the patrol did not fly")
    ms = sorted(1000 * x for x in latencies)

    def pct(p: float) -> float:
        return ms[min(len(ms) - 1, int(round(p / 100 * (len(ms) - 1))))]

    figures = {"events": len(ms), "p50_ms": pct(50), "p90_ms": pct(90), "p99_ms": pct(99), "max_ms": ms[-1],
               "mean_ms": statistics.mean(ms), "finished": result.finished}
    print(f"  {len(ms)} orders; p50 {pct(50):.1f} ms, p90 {pct(90):.1f} ms, p99 {pct(99):.1f} ms, "
          f"max {ms[-1]:.1f} ms (target p99 <= 50 ms: {'yes' if pct(99) <= 50 else 'NO'})", file=out)
    edges = [1, 2, 5, 10, 20, 50, 100, 200, 500, float("inf")]
    low = 0.0
    for edge in edges:
        n = sum(low <= x < edge for x in ms)
        label = f"{low:g}-{edge:g} ms" if edge != float("inf") else f">= {low:g} ms"
        print(f"  {label:>12}  {n:5d}  {'#' * min(60, n)}", file=out)
        low = edge
    return figures
