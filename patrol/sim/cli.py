"""``patrol sim`` (the simulator alone on a bus) and ``patrol bus-monitor`` (what is on a bus)."""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from collections.abc import Iterator
from typing import TYPE_CHECKING

from ..args import UsageError, add_signing, bus, key, load, seconds, speed, signing

if TYPE_CHECKING:
    from ..agents.mission import Mission


SIM_ENDPOINT = "udpout:127.0.0.1:14550"
"""Vehicles send to a ground station's usual port (it listens with udpin)."""


def add_parsers(sub: argparse._SubParsersAction) -> None:  # noqa: SLF001 (argparse names no public type)
    from .aircraft import NAV_HELP, NAVS

    from ..agents.bus import default_bus

    p = sub.add_parser("sim", help="the patrol simulator alone on an Ivy bus, standing in for Paparazzi's server")
    p.add_argument("--mission", help="mission file (TOML); default: the embedded default mission")
    p.add_argument("--scenario", help="scenario file or name (scenario0 ... scenario5); default: nominal")
    p.add_argument("--speed", type=speed, default=1.0, help="times real time (default 1)")
    p.add_argument("-b", "--bus", type=bus, default=None,
                   help=f"Ivy bus addr:port (default: IVY_BUS or {default_bus()})")
    p.add_argument("--flight-plan", help="fly this flight plan as it is (default: the patrol's plan placed on the "
                                         "mission's field)")
    p.add_argument("--duration", type=seconds, help="stop after this many simulated seconds")
    p.add_argument("--status", type=seconds, default=10.0, metavar="S",
                   help="wall seconds between status lines (0: none; default 10)")
    p.add_argument("--key", type=key, help="the patrol's key file (patrol key new): sign the task results")
    p.add_argument("--state", metavar="FILE", help="keep the simulator's state in FILE (rewritten several times a "
                                                   "second), for --resume after a crash")
    p.add_argument("--resume", metavar="FILE", help="start where the state in FILE (written by --state with the same "
                                                    "mission, scenario and flight plan) left off")
    p.add_argument("--nav", choices=NAVS, default="paparazzi", help=NAV_HELP)
    p.add_argument("--link", choices=("paparazzi", "mavlink"), default="paparazzi",
                   help="paparazzi: Paparazzi's server on the Ivy bus (default); mavlink: ArduPlane-like vehicles "
                        "on --endpoint (docs/mavlink.md). It flies the drones on this link: those the mission "
                        "places there, and those it does not place")
    p.add_argument("--start-at", type=float, metavar="UNIX",
                   help="sim time 0 is this Unix time (waited for; one past is caught up, a resumed state's "
                        "too): two simulators given the same fly in step, as a mixed patrol's (default: now)")
    p.add_argument("--endpoint", default=SIM_ENDPOINT,
                   help=f"with --link mavlink: udpout:HOST:PORT (send to a ground station listening there) or "
                        f"udpin:HOST:PORT (listen; the ground station speaks first) (default {SIM_ENDPOINT})")
    add_signing(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("bus-monitor", help="print what goes on an Ivy bus, each line with a wall-clock timestamp")
    p.add_argument("-b", "--bus", type=bus, default=None,
                   help=f"Ivy bus addr:port (default: IVY_BUS or {default_bus()})")
    p.add_argument("--filter", help="only lines matching this regular expression (searched anywhere in the line)")
    p.add_argument("--count", type=int, help="stop after this many lines")
    p.add_argument("--duration", type=seconds, help="stop after this many seconds")
    p.set_defaults(func=cmd_bus_monitor)


def _bus(text: str | None) -> str:
    from ..agents.bus import check_bus, default_bus

    try:
        return check_bus(text or default_bus())
    except ValueError as e:
        raise UsageError(str(e)) from None


def _scenario(name, mission):
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name, mission)
    except ScenarioError as e:
        lines = [f"bad scenario {e.source or name}:"] + [f"  {f}: {r}" if f else f"  {r}" for f, r in e.problems]
        raise UsageError("\n".join(lines)) from None


def _flies(mission: Mission, link: str) -> list[int]:
    """The ids of the drones on ``link`` (the mission's, else ``link`` itself); a usage error if none is."""
    flies = [ac for ac, on in mission.links(link).items() if on == link]
    if not flies:
        raise UsageError(f"no drone of the mission is on {link}: the mission places them all elsewhere")
    return flies


@contextmanager
def _stopped_by_signals() -> Iterator[threading.Event]:
    """An event set by SIGTERM or SIGHUP, which then stop ``patrol sim`` as Ctrl-C does: it leaves the
    bus and removes its folder (the default action would kill it on the spot and leave both behind)."""
    stopped = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stopped.set()) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield stopped
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def cmd_sim(args: argparse.Namespace) -> int:
    import logging

    from ..agents.flightplan import FlightPlanError, write_flight_plan
    from .shell import load_state, run, status_line
    from .simulator import Simulator

    logging.basicConfig(level=logging.INFO, format="%(name)s: %(levelname)s: %(message)s", stream=sys.stderr)
    if args.link == "mavlink":
        return _sim_mavlink(args)
    bus = _bus(args.bus)
    mission = load(args.mission)
    scenario = _scenario(args.scenario, mission)
    flies = _flies(mission, args.link)
    with _stopped_by_signals() as stopped, tempfile.TemporaryDirectory(prefix="patrol-sim-") as tmp:
        try:
            path = (Path(args.flight_plan) if args.flight_plan
                    else write_flight_plan(mission, Path(tmp) / "flight_plan.xml"))
            sim = Simulator(mission, scenario, path, nav=args.nav, flies=flies)
        except FlightPlanError as e:
            raise UsageError(f"bad flight plan: {e}") from None
        if args.resume:
            try:
                kept = load_state(sim, Path(args.resume))
            except ValueError as e:
                raise UsageError(str(e)) from None
            if kept is not None:
                raise UsageError(f"{args.resume} is the state of MAVLink vehicles: resume it with --link mavlink")
            print(f"patrol sim: resumed from {args.resume} at t={sim.now:.1f} s", flush=True)
        print(f"patrol sim: {len(flies)} aircraft ({', '.join(map(str, flies))}) on {bus}, "
              f"x{args.speed:g}, scenario {scenario.name}, flight plan {path}, task results "
              f"{'signed' if args.key else 'unsigned'}", flush=True)
        try:
            lag = run(sim, bus, args.speed, duration=args.duration, status_every=args.status or None,
                      say=lambda s: print(s, flush=True), should_stop=stopped.is_set, key=args.key,
                      state=Path(args.state) if args.state else None, start=args.start_at)
        except KeyboardInterrupt:
            print("patrol sim: stopped", flush=True)
            return 0
        if stopped.is_set():
            print("patrol sim: stopped", flush=True)
            return 0
        print(status_line(sim), flush=True)
        summary = lag.summary()
        if summary["n"]:
            print(f"patrol sim: {lag.sent} lines sent, lag p50 {summary['p50']:.3f} s, max {summary['max']:.3f} s "
                  f"(sim seconds)", flush=True)
    return 0


def _sim_mavlink(args: argparse.Namespace) -> int:
    """``patrol sim --link mavlink``: the aircraft as MAVLink vehicles on one UDP endpoint."""
    from .mavlink import Vehicles, run
    from .shell import status_line
    from .simulator import Simulator

    if args.flight_plan:
        raise UsageError("--link mavlink flies the patrol's own flight plan (its blocks stand for the missions' "
                         "shapes): leave --flight-plan out")
    from ..agents.flightplan import write_flight_plan

    mavlink_key = signing(args, True)
    mission = load(args.mission)
    scenario = _scenario(args.scenario, mission)
    flies = _flies(mission, args.link)
    with _stopped_by_signals() as stopped, tempfile.TemporaryDirectory(prefix="patrol-sim-") as tmp:
        sim = Simulator(mission, scenario, write_flight_plan(mission, Path(tmp) / "flight_plan.xml"), nav=args.nav,
                        flies=flies)
        vehicles = Vehicles(sim, key=mavlink_key)
        if args.resume:
            try:
                vehicles.resume(Path(args.resume))
            except ValueError as e:
                raise UsageError(str(e)) from None
            print(f"patrol sim: resumed from {args.resume} at t={sim.now:.1f} s", flush=True)
        print(f"patrol sim: {len(flies)} MAVLink vehicle(s) (system ids {', '.join(map(str, flies))}) on "
              f"{args.endpoint}, x{args.speed:g}, "
              f"scenario {scenario.name}, {'signed' if mavlink_key else 'UNSIGNED (--insecure)'}", flush=True)
        every = args.status or None
        shown = [0.0]

        def status(now: float) -> None:
            if every and time.monotonic() - shown[0] >= every:
                shown[0] = time.monotonic()
                print(status_line(sim), flush=True)

        try:
            run(vehicles, args.endpoint, args.speed, duration=args.duration, should_stop=stopped.is_set,
                status=status, state=Path(args.state) if args.state else None, start=args.start_at)
        except ValueError as e:
            raise UsageError(str(e)) from None
        except KeyboardInterrupt:
            print("patrol sim: stopped", flush=True)
            return 0
        rejected = ", ".join(f"{k} {n}" for k, n in sorted(vehicles.rejected.items())) or "none"
        print(f"patrol sim: stopped; rejected: {rejected}", flush=True)
    return 0


def cmd_bus_monitor(args: argparse.Namespace) -> int:
    from ..agents.bus import IvyBus

    bus = _bus(args.bus)
    try:
        wanted = re.compile(args.filter) if args.filter else None
    except re.error as e:
        raise UsageError(f"bad --filter {args.filter!r}: {e}") from None
    if args.count is not None and args.count < 1:
        raise UsageError("--count must be at least 1")
    ivy = IvyBus("patrol_bus_monitor", bus)
    ivy.subscribe("^.*")
    ivy.start()
    print(f"patrol bus-monitor on {bus} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    shown, deadline = 0, time.monotonic() + args.duration if args.duration is not None else math.inf
    try:
        while time.monotonic() < deadline and (args.count is None or shown < args.count):
            line = ivy.get(timeout=min(0.2, max(0.0, deadline - time.monotonic())))
            if line is None or (wanted is not None and not wanted.search(line)):
                continue
            print(f"{datetime.now().strftime('%H:%M:%S.%f')[:-3]} {line}", flush=True)
            shown += 1
    except KeyboardInterrupt:
        pass
    finally:
        ivy.stop()
    return 0
