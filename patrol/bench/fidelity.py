"""``patrol bench fidelity``: does the simulator fly what the planner counted?

With ``nav="paparazzi"`` (the default) the simulator navigates as Paparazzi does (carrots,
approaching times, its eight and survey), so the timing model is measured against a flight that does
not share its geometry; ``nav="model"`` flies the model's own paths (they should agree to 1 %).

The default mission is planned (``deliberative.solve``) and flown in-process: each drone gets its
orders through ``environment.orders.commands`` the moment its previous task ends (as the reactive
agent would give them), and every take-off, leg, task and landing is timed from the simulator's
journal and set beside the timing model's prediction for the same geometry.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO
from collections.abc import Mapping, Sequence

from ..agents.environment.orders import PATROL_NAMES, commands
from ..agents.flightplan import write_flight_plan
from ..agents.mission import Mission
from ..agents.plan import Plan
from ..agents.problem import DroneState
from ..agents.timing import PhaseKind, PlannedPhase, schedule
from ..agents.vocabulary import ORDER_OF_KIND, Order
from ..sim.aircraft import mission_for
from ..sim.scenario import Scenario
from ..sim.simulator import Simulator


@dataclass
class Phase:
    drone: int
    what: PhaseKind
    label: str
    predicted: float
    flown: float | None = None

    @property
    def error(self) -> float | None:
        """Relative error of the flown duration (None when it was not flown)."""
        if self.flown is None or self.predicted <= 0:
            return None
        return (self.flown - self.predicted) / self.predicted


@dataclass
class _Drone:
    id: int
    orders: list
    phases: list[Phase]
    index: int = 0
    """Next phase to time."""
    mark: float = 0.0
    """When the phase being timed began."""
    done: bool = False
    landed_at: float | None = None


@dataclass
class Flight:
    phases: list[Phase]
    landed: dict[int, float | None]
    predicted_times: dict[int, float]
    wall: float
    sim: Simulator = field(repr=False)
    carrot: float = 0.0
    """s: the drones' carrot (their approaching time)."""


def predicted_phases(mission: Mission, drone_id: int, route: Sequence[str]) -> list[Phase]:
    """The timing model's take-off, legs, tasks and landing for ``route`` from HOME (its schedule)."""
    drone = mission.drone(drone_id)
    return [Phase(drone_id, p.kind, _label(p), p.duration)
            for p in schedule(mission, mission.wind, drone, DroneState.at_home(mission, drone), route)]


def _label(phase: PlannedPhase) -> str:
    target = phase.target
    if phase.kind is PhaseKind.LEG:
        return f"leg to {target.id if target else 'landing'}"
    if target is not None:
        return f"{target.id} {target.kind.value}"
    return "take-off" if phase.kind is PhaseKind.TAKEOFF else "landing"


def fly(mission: Mission, routes: Mapping[int, Sequence[str]], plan_path: Path, scenario: Scenario | None = None,
        limit: float = 3600.0, nav: str = "paparazzi") -> Flight:
    """Fly ``routes`` in the simulator (navigating as ``nav`` says, timed by the model of the drones
    it flies: :func:`~patrol.sim.aircraft.mission_for`), ordering each drone's next task the moment
    the last one ends."""
    mission = mission_for(mission, nav)
    write_flight_plan(mission, plan_path)
    sim = Simulator(mission, scenario, plan_path, nav=nav)
    fp = sim.plan
    blocks = {fp.block_id(n): n for n in (PATROL_NAMES.standby, PATROL_NAMES.drop, PATROL_NAMES.land)}
    drones: dict[int, _Drone] = {}
    for d in mission.drones:
        route = list(routes.get(d.id, ()))
        if not route:
            continue
        targets = [mission.target(t) for t in route]
        orders = [(Order.TOFF, None)] + [(ORDER_OF_KIND[t.kind], t) for t in targets] + [(Order.LAND, None)]
        drones[d.id] = _Drone(d.id, orders, predicted_phases(mission, d.id, route))
    started = time.perf_counter()

    def order(dr: _Drone) -> None:
        name, target = dr.orders.pop(0)
        for line in commands(name, dr.id, mission, mission.wind, mission.drone(dr.id), fp, target):
            sim.handle(line)

    sim.advance(0.0)
    for drone in drones.values():
        order(drone)
    seen = 0
    while sim.now < limit and not all(dr.done for dr in drones.values()):
        sim.advance(sim.now + sim.dt)
        for t, ac_id, what, detail in sim.journal[seen:]:
            dr = drones.get(ac_id)
            if dr is None or dr.done:
                continue
            phase = dr.phases[dr.index] if dr.index < len(dr.phases) else None
            begins = (what == "entry" and phase is not None and phase.what is PhaseKind.LEG
                      or what == "stage" and detail[1] == 1 and blocks.get(detail[0]) in (PATROL_NAMES.drop,
                                                                                          PATROL_NAMES.land))
            if (what == "block" and blocks.get(detail[0]) == PATROL_NAMES.standby and phase
                    and phase.what is PhaseKind.TAKEOFF):
                phase.flown, dr.mark, dr.index = t - dr.mark, t, dr.index + 1
                order(dr)
            elif begins and phase is not None and phase.what is PhaseKind.LEG:
                phase.flown, dr.mark, dr.index = t - dr.mark, t, dr.index + 1
            elif what == "result" and phase is not None and phase.what is PhaseKind.TASK:
                phase.flown, dr.mark, dr.index = t - dr.mark, t, dr.index + 1
                order(dr)
            elif what == "landed" and phase is not None and phase.what is PhaseKind.LANDING:
                phase.flown, dr.index, dr.done, dr.landed_at = t - dr.mark, dr.index + 1, True, t
            elif what == "crash":
                dr.done = True
        seen = len(sim.journal)
    wall = time.perf_counter() - started
    return Flight([p for dr in drones.values() for p in dr.phases], {k: dr.landed_at for k, dr in drones.items()},
                  {k: sum(p.predicted for p in dr.phases) for k, dr in drones.items()}, wall, sim,
                  max((d.carrot for d in mission.drones), default=0.0))


def plan_default(time_limit: float = 5.0, nav: str = "paparazzi",
                 mission: Mission | None = None) -> tuple[Mission, Plan]:
    """``mission`` (the default mission when None) as the patrol plans it for ``nav``, and its plan."""
    from ..agents.deliberative import solve
    from ..agents.missionfile import default_mission
    from ..agents.problem import Problem

    mission = mission_for(mission or default_mission(), nav)
    result = solve(Problem.initial(mission), method="auto", time_limit=time_limit)
    if result.plan is None:
        raise RuntimeError(f"no plan for {mission.name or 'the mission'}: {result.message}")
    return mission, result.plan


def report(flight: Flight, out: TextIO = sys.stdout) -> dict:
    """Print the table of predicted and flown durations; returns the figures."""
    print(f"{'drone':>5}  {'phase':<22} {'predicted s':>11} {'flown s':>9} {'error':>8}", file=out)
    for p in flight.phases:
        flown = f"{p.flown:9.2f}" if p.flown is not None else f"{'-':>9}"
        err = f"{100 * p.error:+7.2f}%" if p.error is not None else f"{'-':>8}"
        print(f"{p.drone:>5}  {p.label:<22} {p.predicted:11.2f} {flown} {err}", file=out)
    figures: dict = {}
    for what in PhaseKind:
        errs = [abs(p.error) for p in flight.phases if p.what == what and p.error is not None]
        if errs:
            figures[what] = {"n": len(errs), "max": max(errs), "mean": sum(errs) / len(errs)}
    # A leg shorter than a carrot ends on an approaching check that fires within a second either
    # way: its error as a proportion is shown apart.
    carrot = max(flight.carrot, 0.0)
    long_legs = [abs(p.error) for p in flight.phases if p.what is PhaseKind.LEG and p.error is not None
                 and p.predicted > carrot]
    if carrot and long_legs:
        figures["leg > carrot"] = {"n": len(long_legs), "max": max(long_legs),
                                   "mean": sum(long_legs) / len(long_legs)}
    print(file=out)
    for what, f in figures.items():
        print(f"{what:<8} n={f['n']:<3} |error| max {100 * f['max']:.2f}%  mean {100 * f['mean']:.2f}%", file=out)
    for k, landed in flight.landed.items():
        pred = flight.predicted_times[k]
        flown = f"{landed:.1f} s ({100 * (landed - pred) / pred:+.2f}%)" if landed is not None else "did not land"
        print(f"drone {k}: mission time predicted {pred:.1f} s, flown {flown}", file=out)
    print(f"simulated in {flight.wall:.2f} s of wall time", file=out)
    figures["wall"] = flight.wall
    return figures


def bench_fidelity(out: TextIO = sys.stdout, workdir: Path | None = None, nav: str = "paparazzi",
                   mission: Mission | None = None) -> dict:
    """Plan ``mission`` (the default mission when None), fly it in the simulator, print the table."""
    import tempfile

    mission, plan = plan_default(nav=nav, mission=mission)
    print(f"navigation {nav}; {mission.name or 'default mission'}, wind {mission.wind.east:+.1f} "
          f"{mission.wind.north:+.1f} m/s; "
          f"plan makespan {plan.makespan:.1f} s: " + "; ".join(f"{d}: {','.join(r)}" for d, r in plan.routes.items()),
          file=out)
    with tempfile.TemporaryDirectory() as tmp:
        flight = fly(mission, plan.routes, Path(workdir or tmp) / "flight_plan.xml", nav=nav)
    return report(flight, out)
