"""``patrol bench uncertainty``: the four approaches flown in sampled futures of failures and losses.

For each mission (the default one, generated MAV3-12 and MAV4-16), failure probability per attempt
(0, 0.1, 0.2, 0.3) and drone loss rate per flight hour (0, 1), ``futures`` futures are drawn (seeded
by the setting and the future's number, so every approach flies the very same ones): how many times
each target fails before it succeeds (a scenario :class:`~patrol.sim.scenario.Failure`) and when
each drone crashes (a :class:`~patrol.sim.scenario.Crash` at that time, if within the mission).
The mission carries the same probabilities as its priors (``fail``, ``loss_rate``): the
failure-aware planner starts from them, the others ignore them. Each future is flown in-process
(:func:`patrol.runner.run_mission`) by reactive, offline, optimistic online (the paper's) and
failure-aware online (``planning="robust"``). The paper's scenarios 2 and 5 (known failure counts,
scenario 5 with a crash) are flown too, on the default mission with priors 0.3 and 1 an hour.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import random
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TextIO

from ..agents.deliberative.robust import BUDGET, Budget
from ..agents.deliberative.solve import solve
from ..agents.mission import Kind, Mission, Point, Target
from ..agents.missionfile import default_mission
from ..agents.problem import Problem
from ..agents.protocol import TARGET_ADD, target_fields
from ..agents.timing import time_table
from ..runner import run_mission
from ..sim.scenario import Crash, Failure, Scenario, load_scenario
from ..stats import quantiles
from .instances import generate

MISSIONS = ("default", "MAV3-12", "MAV4-16")
PROBABILITIES = (0.0, 0.1, 0.2, 0.3)
LOSS_RATES = (0.0, 1.0)
APPROACHES = ("reactive", "offline", "optimistic", "failure-aware")
RUN = {"reactive": ("reactive", "optimistic"), "offline": ("offline", "optimistic"),
       "optimistic": ("online", "optimistic"), "failure-aware": ("online", "robust")}
"""Each approach as (reactive mode, planning)."""
HORIZON = 3600.0
"""Crashes are drawn within the first hour of the mission (a crash after landing changes nothing)."""
MAX_FAILS = 10
"""Failed attempts drawn at most per target."""
PAPER = ("scenario2", "scenario5")
PLANNING_TIME = 2.0
"""The optimistic planner's seconds per request in the bench's flights."""
OPTIMUM_TIME = 30.0
"""Seconds to plan the optimum with the added target known at take-off (exact up to 18 targets)."""


def mission_of(name: str, fail: float, loss_rate: float) -> Mission:
    """The mission ``name`` with every target failing at ``fail`` and every drone lost at ``loss_rate``."""
    base = default_mission() if name == "default" else generate(name)
    return dataclasses.replace(
        base, targets=tuple(dataclasses.replace(t, fail=fail) for t in base.targets),
        drones=tuple(dataclasses.replace(d, loss_rate=loss_rate) for d in base.drones))


def future(mission: Mission, fail: float, loss_rate: float, seed: str) -> Scenario:
    """One sampled future: a target fails a geometric number of times, a drone crashes at an
    exponential time of its flight (take-off is within seconds of the start)."""
    rng = random.Random(seed)
    failures = []
    for t in mission.targets:
        n = 0
        while n < MAX_FAILS and rng.random() < fail:
            n += 1
        if n:
            failures.append(Failure(t.id, n))
    crashes = []
    for d in mission.drones:
        at = rng.expovariate(loss_rate / 3600.0) if loss_rate > 0 else None
        if at is not None and at < HORIZON:
            crashes.append(Crash(d.id, at=round(at, 1)))
    return Scenario(seed, "sampled future", tuple(failures), tuple(crashes))


@dataclass(frozen=True)
class Flight:
    """One flight of the bench: a setting, a future (sampled from ``seed``, or ``scenario``) and an approach."""

    mission: str
    fail: float
    loss_rate: float
    seed: str
    approach: str
    scenario: Scenario | None = None
    planning_time: float = PLANNING_TIME
    budget: Budget = BUDGET


def fly(flight: Flight) -> tuple[float | None, int]:
    """(makespan, targets left undone) of ``flight``, flown in-process."""
    mission = mission_of(flight.mission, flight.fail, flight.loss_rate)
    scenario = flight.scenario or future(mission, flight.fail, flight.loss_rate, flight.seed)
    mode, planning = RUN[flight.approach]
    outcome = run_mission(mission, scenario, mode=mode, planning=planning, planning_time=flight.planning_time,
                          budget=flight.budget)
    return outcome.makespan, len(outcome.left)


def _summary(results: list[tuple[float | None, int]]) -> dict:
    q = quantiles(m for m, _ in results if m is not None)
    return {"mean": q.get("mean"), "p90": q.get("p90"), "max": q.get("max"),
            "undone": sum(u for _, u in results) / max(1, len(results))}


def extend(earlier: dict, later: dict, first: int) -> dict:
    """``earlier``'s flights (a ``flown`` of futures 0..first-1, as ``--flown`` writes it) with
    ``later``'s (futures from ``first`` on) after them, per setting and approach; a ValueError when
    ``earlier`` does not hold exactly ``first`` futures of each setting and approach ``later`` has."""
    merged = {key: {a: [list(r) for r in results] for a, results in by.items()} for key, by in earlier.items()}
    for key, by in later.items():
        for approach, results in by.items():
            had = merged.setdefault(key, {}).setdefault(approach, [])
            if len(had) != first:
                raise ValueError(f"{key} {approach}: the file holds {len(had)} futures, so the next is {len(had)}, "
                                 f"not --first {first}")
            had.extend(list(r) for r in results)
    return merged


def summaries(flown: dict) -> dict:
    """The figures of every setting of ``flown`` (as :func:`measure` gives them)."""
    return {key: {a: _summary(results) for a, results in by.items()} for key, by in flown.items()}


def measure(futures: int = 200, missions: Sequence[str] = MISSIONS, jobs: int = 2, paper: bool = True,
            out: TextIO | None = None, planning_time: float = PLANNING_TIME, budget: Budget = BUDGET,
            flown: dict | None = None, first: int = 0, approaches: Sequence[str] = APPROACHES,
            probabilities: Sequence[float] = PROBABILITIES, loss_rates: Sequence[float] = LOSS_RATES) -> dict:
    """``{"<mission>/p<probability>/loss<rate>": {approach: {mean, p90, max, undone}}}``, and
    ``paper/<scenario>`` for the paper's scenarios; progress on ``out`` (standard error by default).
    ``planning_time``: the optimistic planner's seconds per request; ``budget``: the failure-aware one's
    (both small in tests). One job flies in this process, more in a pool of processes. ``flown``, if
    given, gets each setting's (makespan, undone) per approach and future, in the futures' order.
    ``first``: the number of the first future (a run from 20 extends one of 20 with new futures);
    ``approaches``: those to fly (the others' figures are left out); ``probabilities`` and
    ``loss_rates``: the settings flown (all of the issue's by default)."""
    out = out or sys.stderr
    settings = [(name, p, loss) for name in missions for p in probabilities for loss in loss_rates]
    figures: dict = {}
    started = time.perf_counter()
    with contextlib.ExitStack() as stack:
        run: Callable[[Callable, list[Flight]], Iterable] = map
        if jobs > 1:
            run = stack.enter_context(ProcessPoolExecutor(max_workers=jobs)).map
        for i, (name, p, loss) in enumerate(settings, 1):
            key = f"{name}/p{p:g}/loss{loss:g}"
            flights = [Flight(name, p, loss, f"{key}/{f}", a, planning_time=planning_time, budget=budget)
                       for f in range(first, first + futures) for a in approaches]
            results: dict[str, list] = {a: [] for a in approaches}
            for n, (flight, result) in enumerate(zip(flights, run(fly, flights)), 1):
                results[flight.approach].append(result)
                if n % len(approaches) == 0:
                    elapsed = time.perf_counter() - started
                    done = (i - 1) * futures + n // len(approaches)
                    left = elapsed / done * (len(settings) * futures - done)
                    print(f"\r{key}: {n // len(approaches)}/{futures} futures ({i}/{len(settings)} settings, "
                          f"{elapsed:.0f} s, about {left:.0f} s left)", end="", file=out, flush=True)
            print(file=out)
            figures[key] = {a: _summary(r) for a, r in results.items()}
            if flown is not None:
                flown[key] = results
        if paper:
            mission = mission_of("default", 0.3, 1.0)
            for sc in PAPER:
                scenario = load_scenario(sc, mission)
                flights = [Flight("default", 0.3, 1.0, sc, a, scenario, planning_time, budget) for a in approaches]
                figures[f"paper/{sc}"] = {a: _summary([r]) for a, r in zip(approaches, run(fly, flights))}
                print(f"paper {sc} done", file=out)
    return figures


ADDED = "X1"
"""The added target's name."""


def added_target(mission: Mission, seed: str, horizon: float) -> tuple[float, Target]:
    """(when, what) of a target the operator adds: an identify at a random place within the box of
    the mission's targets, at a random time of the first ``horizon`` s."""
    rng = random.Random(seed)
    xs, ys = [t.center.x for t in mission.targets], [t.center.y for t in mission.targets]
    place = Point(round(rng.uniform(min(xs), max(xs)), 1), round(rng.uniform(min(ys), max(ys)), 1))
    return round(rng.uniform(0.0, horizon), 1), Target(ADDED, Kind.IDENTIFY, place)


@dataclass(frozen=True)
class AddedFlight:
    """One future of the added-target run: the target added at ``at`` s, or known at take-off."""

    mission: str
    seed: str
    horizon: float
    known: bool
    planning_time: float = PLANNING_TIME


def fly_added(flight: AddedFlight) -> tuple[float | None, int, float | None, bool]:
    """(makespan, targets left undone, the optimum planned with the target known at take-off, whether
    proven optimal), flown online (optimistic, nothing fails)."""
    mission = default_mission() if flight.mission == "default" else generate(flight.mission)
    at, target = added_target(mission, flight.seed, flight.horizon)
    whole = dataclasses.replace(mission, targets=(*mission.targets, target))
    best = solve(Problem.initial(whole), "auto", time_limit=OPTIMUM_TIME)
    optimum = None if best.plan is None else best.plan.makespan
    if flight.known:
        outcome = run_mission(whole, mode="online", planning_time=flight.planning_time)
    else:
        line = TARGET_ADD.format(1, *target_fields(target, mission.frame))
        outcome = run_mission(mission, mode="online", planning_time=flight.planning_time, operator=[(at, line)])
    return outcome.makespan, len(outcome.left), optimum, best.optimal


def measure_added(futures: int = 200, mission: str = "default", jobs: int = 2, out: TextIO | None = None,
                  planning_time: float = PLANNING_TIME) -> dict:
    """``{"added/<mission>": {"added", "known", "optimum": {mean, p90, max, undone}, "ratio", "proven"}}``:
    the makespan with the target added in flight, with it known at take-off (flown), and the optimum
    planned with it known; ``ratio`` the mean added makespan over the mean optimum, ``proven`` the
    share of optima proven. The target comes at a random time before the last task of a drone that
    could do it ends in the optimum without it (later, every such drone may be on its way down, and
    the reactive agent sends none up again)."""
    out = out or sys.stderr
    base = default_mission() if mission == "default" else generate(mission)
    table = time_table(Problem.initial(base))
    plan = solve(table, "auto", time_limit=OPTIMUM_TIME).plan
    if plan is None:
        raise ValueError(f"{mission}: no plan without the added target")
    camera = [k for k, d in enumerate(table.drone_ids) if base.drone(d).camera]
    horizon = max((table.route_cost(k, r) - table.land[k, r[-1]] for k, r in enumerate(plan.indices(table))
                   if r and k in camera), default=0.0)
    flights = [AddedFlight(mission, f"added/{mission}/{f}", float(horizon), known, planning_time)
               for f in range(futures) for known in (False, True)]
    results: dict[bool, list] = {False: [], True: []}
    started = time.perf_counter()
    with contextlib.ExitStack() as stack:
        run: Callable[[Callable, list[AddedFlight]], Iterable] = map
        if jobs > 1:
            run = stack.enter_context(ProcessPoolExecutor(max_workers=jobs)).map
        for n, (flight, result) in enumerate(zip(flights, run(fly_added, flights)), 1):
            results[flight.known].append(result)
            if n % 2 == 0:
                print(f"\radded/{mission}: {n // 2}/{futures} futures ({time.perf_counter() - started:.0f} s)",
                      end="", file=out, flush=True)
    print(file=out)
    optima = [(r[2], 0) for r in results[False]]
    added, known, optimum = (_summary([r[:2] for r in results[False]]), _summary([r[:2] for r in results[True]]),
                             _summary(optima))
    ratio = None if added["mean"] is None or not optimum["mean"] else added["mean"] / optimum["mean"]
    return {f"added/{mission}": {"added": added, "known": known, "optimum": optimum, "ratio": ratio,
                                 "proven": sum(r[3] for r in results[False]) / max(1, futures)}}


def paired(flown: dict, a: str = "failure-aware", b: str = "optimistic") -> dict[str, tuple[float, float, int]]:
    """Per setting, (mean, standard error, futures) of ``a``'s makespan minus ``b``'s over the futures
    both flew to the end: the difference of two approaches on the very same futures."""
    out = {}
    for key, by in flown.items():
        d = [x[0] - y[0] for x, y in zip(by[a], by[b]) if x[0] is not None and y[0] is not None]
        n = len(d)
        mean = sum(d) / n if n else math.nan
        error = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1) / n) if n > 1 else math.nan
        out[key] = (mean, error, n)
    return out


def paired_table(figures: dict, flown: dict) -> str:
    """Failure-aware minus optimistic online per setting: mean difference, its standard error, in s
    and as a share of optimistic's mean."""
    from ..tables import table as render

    rows = []
    if not {"failure-aware", "optimistic"} <= set(_flown(figures)):
        return ""
    for key, (mean, error, n) in paired(flown).items():
        base = figures[key]["optimistic"]["mean"] or math.nan
        rows.append((key, f"{mean:+.1f} ± {error:.1f}", f"{100 * mean / base:+.2f} ± {100 * error / base:.2f} %",
                     str(n)))
    return render(("setting", "failure-aware − optimistic (s)", "share", "futures"), rows, "lrrr")


def _flown(figures: dict) -> list[str]:
    """The approaches the figures hold, in the bench's order."""
    return [a for a in APPROACHES if all(a in by for by in figures.values())]


def table(figures: dict) -> str:
    """One row per setting: each approach's mean / p90 / max makespan and targets undone."""
    from ..tables import table as render

    here = _flown(figures)
    head = ("setting", *(f"{a} mean/p90/max (undone)" for a in here))
    rows = []
    for key, by in figures.items():
        cells = []
        for a in here:
            s = by[a]
            cells.append("—" if s["mean"] is None else
                         f"{s['mean']:.0f}/{s['p90']:.0f}/{s['max']:.0f} ({s['undone']:.2f})")
        rows.append((key, *cells))
    return render(head, rows, "l" + "r" * len(here))


def added_table(figures: dict) -> str:
    """One row per mission: mean / p90 / max makespan added in flight, known at take-off, the optimum."""
    from ..tables import table as render

    head = ("run", "added in flight mean/p90/max (undone)", "known at take-off", "optimum", "added / optimum",
            "optima proven")
    rows = []
    for key, by in figures.items():
        cells = [f"{by[w]['mean']:.0f}/{by[w]['p90']:.0f}/{by[w]['max']:.0f} ({by[w]['undone']:.2f})"
                 if by[w]["mean"] is not None else "—" for w in ("added", "known", "optimum")]
        ratio = "—" if by["ratio"] is None else f"{by['ratio']:.3f}"
        rows.append((key, *cells, ratio, f"{100 * by['proven']:.0f} %"))
    return render(head, rows, "lrrrrr")


def plot(figures: dict, path: Path) -> None:
    """Mean and p90 makespan against the failure probability, per mission and loss rate."""
    from ..plots import plt

    keys = [k for k in figures if not k.startswith("paper/")]
    panels = sorted({(k.split("/")[0], k.split("/")[2]) for k in keys}, key=lambda x: (MISSIONS.index(x[0])
                                                                                      if x[0] in MISSIONS else 9, x[1]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 4.0), squeeze=False)
    for ax, (name, loss) in zip(axes[0], panels):
        here = sorted((k for k in keys if k.startswith(f"{name}/") and k.endswith(f"/{loss}")),
                      key=lambda k: float(k.split("/")[1][1:]))
        ps = [float(k.split("/")[1][1:]) for k in here]
        for a in _flown(figures):
            line, = ax.plot(ps, [figures[k][a]["mean"] for k in here], marker="o", label=f"{a} mean")
            ax.plot(ps, [figures[k][a]["p90"] for k in here], linestyle="--", color=line.get_color(), linewidth=1.0)
        ax.set_title(f"{name}, {loss.replace('loss', 'loss ')} / h")
        ax.set_xlabel("failure probability per attempt")
        ax.set_ylabel("makespan (s; dashed: p90)")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Makespan in sampled futures of failures and losses")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
