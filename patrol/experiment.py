"""The paper's Table 2: six scenarios x three approaches on the default mission, ours beside the paper's."""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO
from collections.abc import Iterator

from .agents.deliberative.result import Result
from .agents.mission import Mission
from .agents.missionfile import default_mission

# The paper's per-drone mission times (s); None for the drone that crashed.
PAPER: dict[int, dict[str, list[int | None]]] = {
    0: {"reactive": [431, 416, 747], "offline": [461, 487, 487], "online": [461, 487, 487]},
    1: {"reactive": [452, 621, 589], "offline": [377, 554, 600], "online": [592, 567, 566]},
    2: {"reactive": [602, 1216, 772], "offline": [940, 796, 722], "online": [907, 718, 903]},
    3: {"reactive": [707, 568, None], "offline": [649, 690, None], "online": [567, 611, None]},
    4: {"reactive": [669, 773, None], "offline": [673, 821, None], "online": [629, 592, None]},
    5: {"reactive": [1174, 1229, None], "offline": [1171, 1205, None], "online": [1038, 1248, None]},
}
ORDERED = ("reactive", "offline", "online")


def _makespan(times) -> float | None:
    values = [t for t in times if t is not None]
    return max(values) if values else None


def _fmt(times) -> str:
    return " ".join("—" if t is None else f"{t:.0f}" for t in times)


def table2(bus: bool = False, speed: float = 10.0, out_png: Path | None = None, out: TextIO = sys.stdout,
           nav: str = "paparazzi") -> dict:
    """Run the 18 combinations (the simulator navigating as ``nav`` says); print the table and the
    verdicts; returns {scenario: {mode: times}}."""
    from .plots import table2_bars
    from .sim.scenario import load_scenario
    from .tables import table

    from .sim.aircraft import mission_for

    mission = mission_for(default_mission(), nav)  # and its proved optimum, for the drones flown
    ids = [d.id for d in mission.drones]
    figures: dict[int, dict[str, list]] = {}
    rows = []
    where = ("over the real Ivy bus at x" + format(speed, "g") if bus else "in-process") + f", navigation {nav}"
    print(f"Table 2 on the default mission, {where}", file=out, flush=True)
    for s in PAPER:
        scenario = load_scenario(f"scenario{s}", mission)
        figures[s] = {}
        for mode in ORDERED:
            if bus:
                from .agents.bus import free_bus
                from .launch import launch

                with tempfile.TemporaryDirectory(prefix="patrol-table2-") as tmp, open(os.devnull, "w") as quiet:
                    result = launch(mission, f"scenario{s}", mode, speed, free_bus(), Path(tmp), out=quiet, nav=nav)
            else:
                from .runner import run_mission

                with _agents_quiet():
                    result = run_mission(mission, scenario, mode, nav=nav)
            times = [result.drone_times.get(d) for d in ids]
            figures[s][mode] = times
            left = f"{len(result.left)}" + (f" ({' '.join(result.left)})" if result.left else "")
            rows.append((s, mode, _fmt(times), f"{_makespan(times):.0f}" if _makespan(times) else "—",
                         _fmt(PAPER[s][mode]), f"{_makespan(PAPER[s][mode]):.0f}", left))
            print(f"  scenario {s} {mode:8s} {_fmt(times)}", file=sys.stderr, flush=True)
    print(table(("scen.", "mode", "patrol (s)", "makespan", "paper (s)", "paper", "targets left"), rows,
                "rlrrrrr"), file=out)
    print("", file=out)
    for line in verdicts(figures, optimum(mission)):
        print(line, file=out)
    if out_png is not None:
        table2_bars(figures, PAPER, out_png)
        print(f"wrote {out_png}", file=out)
    return {str(s): {m: v for m, v in modes.items()} for s, modes in figures.items()}


@contextmanager
def _agents_quiet() -> Iterator[None]:
    """Keep the agents' cores' log lines (a drone lost, a task failed: what the table shows) off the
    terminal during an in-process run; over the bus they go to each agent's log file."""
    patrol_log = logging.getLogger("patrol")
    quiet = logging.NullHandler()
    patrol_log.addHandler(quiet)
    propagate, patrol_log.propagate = patrol_log.propagate, False
    try:
        yield
    finally:
        patrol_log.removeHandler(quiet)
        patrol_log.propagate = propagate


def optimum(mission: Mission, time_limit: float = 60.0) -> Result:
    """The mission planned before take-off by the exact method: its proved optimum (timing model)."""
    from .agents.deliberative import solve
    from .agents.problem import Problem

    return solve(Problem.initial(mission), "exact", time_limit)


def verdicts(figures: dict, best: Result) -> list[str]:
    """The targets of the issue, each with what the run shows; scenario 0 against the proved optimum ``best``."""
    lines = []
    for s, modes in figures.items():
        on, off, re_ = (_makespan(modes[m]) for m in ("online", "offline", "reactive"))
        if on is None or off is None or re_ is None:
            lines.append(f"scenario {s}: a mode left no drone landed")
            continue
        if s <= 4:
            ok = on <= off + 1e-6 and on <= re_ + 1e-6 and (s == 0 or on < off - 1e-6)
            strict = "" if s == 0 else " (strictly below offline)"
            lines.append(f"scenario {s}: online {on:.0f} <= offline {off:.0f}, reactive {re_:.0f}{strict}: "
                         f"{'yes' if ok else 'NO'}")
        else:
            ok = on <= min(off, re_) + 1e-6
            lines.append(f"scenario {s}: online {on:.0f} no worse than offline {off:.0f} or reactive {re_:.0f}: "
                         f"{'yes' if ok else 'NO'}")
        if s == 0:
            if best.plan is None or not best.optimal:
                lines.append(f"scenario 0: the exact method proved no optimum in time ({best.message or 'no proof'})")
            else:
                gap = 100 * (on / best.makespan - 1)
                lines.append(f"scenario 0: online {on:.1f} s is {abs(gap):.1f} % {'above' if gap >= 0 else 'below'} "
                             f"the proved optimum {best.makespan:.1f} s (exact method, before take-off, timing model)")
    return lines
