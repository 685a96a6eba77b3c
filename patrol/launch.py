"""``patrol run``: the simulator and the three agents as separate processes on an Ivy bus.

The launcher writes the run folder (the mission, the flight plan the simulator serves, the agents'
logs, the reactive agent's journal), starts the processes, watches the bus to show the patrol's
progress, and stops every process it started when the patrol is down -- also on Ctrl-C.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .agents.bus import IvyBus
from .agents.flightplan import write_flight_plan
from .agents.mission import Mission, dumps_mission
from .agents.protocol import DELIBERATIVE, ENVIRONMENT, EVENT, ORDER, REACTIVE
from .agents.reactive.journal import Journal, JournaledReactive
from .outcome import Outcome

AGENTS = ("sim", "deliberative", "reactive", "environment")


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "patrol.cli", *args]


def launch(mission: Mission, scenario: str, mode: str, speed: float, bus: str, run_dir: Path,
           sim_name: str, out=sys.stdout, timeout: float | None = None, observer=None) -> Outcome:
    """Fly the mission with real processes on ``bus``; returns what the journal says happened.

    ``observer(line, wall)`` sees every event and order as the launcher receives it (benchmarks).
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    mission_file = run_dir / "mission.toml"
    mission_file.write_text(dumps_mission(mission))
    plan_file = write_flight_plan(mission, run_dir / "flight_plan.xml")
    journal = run_dir / "journal.sqlite"
    common = ("--mission", str(mission_file), "-b", bus)
    commands = {
        "deliberative": _command("deliberative", *common, "--speed", str(speed)),
        "reactive": _command("reactive", *common, "--mode", mode, "--journal", str(journal), "--speed", str(speed)),
        "environment": _command("environment", *common, "--speed", str(speed)),
        "sim": _command("sim", *common, "--scenario", scenario, "--speed", str(speed), "--flight-plan",
                        str(plan_file), "--status", "0"),
    }
    monitor = IvyBus("patrol_run", bus)
    monitor.subscribe(EVENT.pattern())
    monitor.subscribe(ORDER.pattern())
    monitor.start()
    procs: dict[str, subprocess.Popen] = {}
    started = time.monotonic()
    drones = {d.id: "waiting" for d in mission.drones}
    finished = False
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        for name in ("deliberative", "reactive", "environment", "sim"):
            log = open(run_dir / f"{name}.log", "w")
            procs[name] = subprocess.Popen(commands[name], stdout=log, stderr=subprocess.STDOUT, env=env,
                                           start_new_session=True)
        if not monitor.wait_for(DELIBERATIVE, REACTIVE, ENVIRONMENT, sim_name, timeout=60.0):
            missing = {DELIBERATIVE, REACTIVE, ENVIRONMENT, sim_name} - monitor.peers
            raise RuntimeError(f"agents did not join the bus: {', '.join(sorted(missing))} "
                               f"(see the logs in {run_dir})")
        print(f"patrol on {bus}: {len(mission.drones)} drones, {len(mission.targets)} targets, "
              f"mode {mode}, scenario {scenario}, x{speed:g}", file=out, flush=True)
        limit = timeout if timeout is not None else 7200.0 / speed + 60.0
        targets_left = len(mission.targets)
        while not finished and time.monotonic() - started < limit:
            for name, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"the {name} process stopped (exit code {p.returncode}); "
                                       f"see {run_dir / (name + '.log')}")
            line = monitor.get(timeout=0.5)
            if line is None:
                continue
            if observer is not None:
                observer(line, time.monotonic())
            kind = line.split()[1]
            if kind == EVENT.name:
                e = EVENT.parse(line)
                if e.event == "SUCCESS":
                    targets_left -= 1
                drones[e.ac_id] = {"LANDED": "landed", "LOST_AC": "lost"}.get(e.event, "flying")
                what = f" {e.target}" if e.target != "-" else ""
                print(f"  [{e.time:7.1f} s] drone {e.ac_id:<3} {e.event}{what}", file=out, flush=True)
                finished = all(s in ("landed", "lost") for s in drones.values())
            elif kind == ORDER.name:
                o = ORDER.parse(line)
                what = f" {o.target}" if o.target != "-" else ""
                print(f"  [{o.time:7.1f} s] drone {o.ac_id:<3} -> {o.order}{what}   "
                      f"(targets left: {targets_left})", file=out, flush=True)
    finally:
        monitor.stop()
        stop_all(procs)
    log = Journal(journal)
    try:
        core = JournaledReactive(mission, mode, log).core
    finally:
        log.close()
    return Outcome.of(core, scenario, wall=time.monotonic() - started, run_dir=run_dir)


def stop_all(procs: dict[str, subprocess.Popen], grace: float = 5.0) -> None:
    """SIGTERM every process (its whole session), then SIGKILL what is left after ``grace`` s."""
    for p in procs.values():
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
