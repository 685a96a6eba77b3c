"""``patrol bench sim-lag``: many aircraft, accelerated, over a real Ivy bus, on one core.

The simulator shell runs here, pinned to one core; a listener agent runs in another process (on
the other core when there is one). The listener asks for the flight plan (CONFIG_REQ), sends each
aircraft a take-off then a figure-eight over the bus, and counts what it receives. Reported: the
sender's lag (how far sim time falls behind wall time x speed when a line goes out), the
listener's lateness (the spread of wall x speed - sim time over what it received) and counts; then
the in-process wall time of the default mission.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import TextIO

from ..agents import protocol as P
from ..agents.bus import IvyBus, free_bus
from ..agents.mission import Kind, Mission
from ..agents.missionfile import default_mission
from ..agents.vocabulary import Order


def fleet(n: int) -> Mission:
    """The default mission with ``n`` drones like its first one (ids 1..n)."""
    mission = default_mission()
    first = mission.drones[0]
    return replace(mission, drones=tuple(replace(first, id=i, name=f"micro{i}") for i in range(1, n + 1)))


def listen(bus: str, n: int, seconds: float, speed: float) -> dict:
    """The listener agent: orders every aircraft over the bus, counts and times what it receives."""
    from ..agents.environment.orders import commands
    from ..agents.flightplan import read_flight_plan
    from ..sim.shell import AGENT_NAME
    from ..stats import quantiles
    from ..sim.simulator import EPOCH

    mission = fleet(n)
    identify = [t for t in mission.targets if t.kind is Kind.IDENTIFY]
    ivy = IvyBus("patrol_sim_lag_listener", bus)
    ivy.subscribe(r"^ground +\S+ .*")
    request_id = f"{os.getpid()}_1"
    ivy.subscribe(P.answer_pattern(request_id, P.CONFIG))
    ivy.start()
    try:
        if not ivy.wait_for(AGENT_NAME, timeout=30):
            return {"error": "the simulator never joined the bus"}
        while ivy.send(P.format_request("patrol_sim_lag_listener", request_id, P.CONFIG_REQ, "1")) == 0:
            time.sleep(0.05)
        counts: dict[str, int] = {}
        lateness: list[float] = []
        plan = None
        state: dict[str, str] = {}
        sent = 0
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            line = ivy.get(timeout=0.2)
            if line is None:
                continue
            parts = line.split()
            if parts[0] == request_id:
                url = P.parse_answer(line, P.CONFIG)[1].flight_plan
                plan = read_flight_plan(url.removeprefix("file://"))
                continue
            name = parts[1]
            counts[name] = counts.get(name, 0) + 1
            if name == "FLIGHT_PARAM":
                m = P.FLIGHT_PARAM.parse(line)
                lateness.append(time.monotonic() * speed - (m.unix_time - EPOCH))
            elif name == "NAV_STATUS" and plan is not None:
                m = P.NAV_STATUS.parse(line)
                k = int(m.ac_id)
                order = None
                if m.cur_block == plan.block_id("Holding point") and state.get(m.ac_id) is None:
                    order, target, state[m.ac_id] = Order.TOFF, None, "toff"
                elif m.cur_block == plan.block_id("Standby") and state.get(m.ac_id) == "toff":
                    order, target, state[m.ac_id] = Order.EIGHT, identify[k % len(identify)], "eight"
                if order:
                    for cmd in commands(order, k, mission, mission.wind, mission.drone(k), plan, target,
                                        sender="patrol_sim_lag_listener"):
                        sent += ivy.send(cmd) > 0
        base = min(lateness) if lateness else 0.0
        return {"counts": counts, "orders_sent": sent, "eights": sum(v == "eight" for v in state.values()),
                "lateness": quantiles([v - base for v in lateness])}
    finally:
        ivy.stop()


def bench_sim_lag(n: int = 20, speed: float = 20.0, seconds: float = 30.0, out: TextIO = sys.stdout) -> dict:
    from ..agents.flightplan import write_flight_plan
    from ..sim.shell import Lag, run
    from ..sim.simulator import Simulator
    from .fidelity import fly, plan_default

    bus = free_bus()
    mission = fleet(n)
    cores = sorted(os.sched_getaffinity(0))
    figures: dict = {"aircraft": n, "speed": speed, "wall_seconds": seconds, "bus": bus}
    with tempfile.TemporaryDirectory(prefix="patrol-sim-lag-") as tmp:
        sim = Simulator(mission, None, write_flight_plan(mission, Path(tmp) / "flight_plan.xml"))
        listener = subprocess.Popen([sys.executable, "-m", "patrol.bench.simlag", bus, str(n), str(seconds + 5),
                                     str(speed)], stdout=subprocess.PIPE, text=True)
        try:
            if len(cores) > 1:
                os.sched_setaffinity(listener.pid, set(cores[1:]))
            os.sched_setaffinity(0, {cores[0]})
            started, cpu0 = time.monotonic(), time.process_time()
            lag = run(sim, bus, speed, duration=seconds * speed, status_every=None, lag=Lag())
            wall, cpu = time.monotonic() - started, time.process_time() - cpu0
            heard = json.loads(listener.communicate(timeout=seconds + 60)[0] or "{}")
        finally:
            os.sched_setaffinity(0, set(cores))
            if listener.poll() is None:
                listener.kill()
                listener.wait()
    summary = lag.summary()
    figures.update(sender_lag=summary, lines_sent=lag.sent, cpu_share=cpu / wall, listener=heard,
                   sim_time=sim.now)
    print(f"{n} aircraft at {speed:g}x on one core for {wall:.1f} s of wall time ({sim.now:.0f} s simulated), "
          f"{lag.sent} lines sent ({lag.sent / wall:.0f}/s), simulator process CPU {100 * cpu / wall:.0f}% of a core",
          file=out)
    print(f"sender lag (sim s behind wall x speed): p50 {summary['p50']:.3f}  p95 {summary['p95']:.3f}  "
          f"p99 {summary['p99']:.3f}  max {summary['max']:.3f}  "
          f"(wall ms: p50 {1000 * summary['p50'] / speed:.1f}, max {1000 * summary['max'] / speed:.1f})", file=out)
    late = heard.get("lateness", {})
    if late.get("n"):
        got = sum(heard["counts"].values())
        print(f"listener (other process): {got} ground lines received, {heard['orders_sent']} order lines sent, "
              f"{heard['eights']}/{n} aircraft flying eights; lateness spread p50 {late['p50']:.3f}  "
              f"p95 {late['p95']:.3f}  max {late['max']:.3f} sim s", file=out)
    else:
        print(f"listener: {heard}", file=out)
    mission, plan = plan_default()
    with tempfile.TemporaryDirectory() as tmp:
        flight = fly(mission, plan.routes, Path(tmp) / "flight_plan.xml")
    flown = max(t for t in flight.landed.values() if t is not None)
    figures["default_mission"] = {"wall": flight.wall, "makespan_flown": flown}
    print(f"default mission in-process: {flight.wall:.2f} s of wall time for {flown:.0f} s of flight of "
          f"{len(flight.landed)} drones (target < 2 s)", file=out)
    return figures


if __name__ == "__main__":
    bus_, n_, seconds_, speed_ = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    print(json.dumps(listen(bus_, n_, seconds_, speed_)))
