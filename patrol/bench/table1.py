"""The paper's Table 1 and Figure 9: exact method and LNS on generated MAV{M}-{N} instances.

The columns are explained in LEGEND, printed under the table. The paper's figures (its B&B and LNS
in FaCiLe, 2008 hardware) stand beside ours.
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

from .instances import generate
from .runs import pool, run_patrol

# Instance: (OT s, ER s, LT s, L/C %) from the paper's Table 1.
PAPER = {
    "MAV2-08": (0.2, 0.2, 2.2, 100.0), "MAV3-08": (0.1, 0.2, 0.7, 100.0), "MAV4-08": (0.1, 0.3, 0.2, 100.0),
    "MAV2-12": (7.0, 8.0, 9.0, 104.0), "MAV3-12": (0.7, 5.6, 3.0, 100.0), "MAV4-12": (4.5, 25.0, 3.9, 100.5),
    "MAV2-14": (110.0, 130.0, 56.0, 100.0), "MAV3-14": (33.0, 145.0, 3.4, 102.0),
    "MAV4-14": (126.0, 464.0, 6.0, 108.0), "MAV2-16": (540.0, 600.0, 15.0, 101.6),
    "MAV3-16": (3300.0, 4800.0, 5.6, 100.6), "MAV4-16": (10140.0, 13200.0, 50.0, 101.0),
}
BEYOND = ("MAV4-20",)
"""Rows past the paper's sizes."""
EXACT_LIMIT = 3600.0
LEGEND = """\
OT        exact method: time to its optimal plan (mean over seeds)
ER        exact method: time to the proof of optimality (mean; ER max: the slowest seed)
LT        LNS: time to its best plan within the budget (mean)
L/C       LNS makespan / optimum (mean; 100% = optimal)
1st plan  the longest time to a first plan, either method
paper ... the paper's Table 1 (its B&B and LNS in FaCiLe, 2008 hardware)"""
"""What the columns of Table 1 mean, printed under it."""


def _fmt(seconds: float) -> str:
    if seconds >= 60:
        return f"{seconds / 60:.0f}min"
    if seconds >= 10:
        return f"{seconds:.0f}s"
    if seconds >= 0.1:
        return f"{seconds:.2f}s"
    return f"{seconds * 1000:.0f}ms"


def table1(names: Iterable[str], seeds: Iterable[int], lns_budget: float, jobs: int = 2,
           out: TextIO = sys.stdout) -> dict:
    """Run every instance and seed; print a row per instance as it completes; return the figures."""
    from ..tables import table

    print(f"Table 1: exact method to proof, LNS at {lns_budget:g} s; seeds {', '.join(map(str, seeds))}; "
          f"{jobs} process(es)", file=out, flush=True)
    rows, figures = [], {}
    with pool(jobs) as workers:
        for name in names:
            missions = [generate(name, s) for s in seeds]
            exact_runs = [workers.submit(run_patrol, m, "exact", EXACT_LIMIT) for m in missions]
            lns_runs = [workers.submit(run_patrol, m, "lns", lns_budget, s) for m, s in zip(missions, seeds)]
            ex = [f.result() for f in exact_runs]
            ln = [f.result() for f in lns_runs]
            if not all(r.optimal for r in ex):
                raise RuntimeError(f"{name}: the exact method did not prove optimality")
            ot = statistics.mean(r.best_at for r in ex)
            er = [r.runtime for r in ex]
            lt = statistics.mean(r.best_at for r in ln)
            lc = statistics.mean(100.0 * l.makespan / e.makespan for l, e in zip(ln, ex))
            first = max(max(r.first for r in ex), max(r.first for r in ln))
            paper = PAPER.get(name)
            figures[name] = {"OT": ot, "ER": statistics.mean(er), "ER_max": max(er), "LT": lt, "L/C": lc,
                             "first_max": first, "optimum": [r.makespan for r in ex],
                             "paper": dict(zip(("OT", "ER", "LT", "L/C"), paper)) if paper else None}
            row = [name, _fmt(ot), _fmt(statistics.mean(er)), _fmt(max(er)), _fmt(lt), f"{lc:.1f}%", _fmt(first)]
            row += ([_fmt(paper[0]), _fmt(paper[1]), _fmt(paper[2]), f"{paper[3]:g}%"] if paper
                    else ["(beyond the paper)", "", "", ""])
            rows.append(row)
            print(f"  {name}: ER {_fmt(max(er))} max, L/C {lc:.1f}%", file=sys.stderr, flush=True)
    headers = ("instance", "OT", "ER", "ER max", "LT", "L/C", "1st plan",
               "paper OT", "paper ER", "paper LT", "paper L/C")
    print(table(headers, rows, "lrrrrrrrrrr"), file=out)
    print("\n" + LEGEND, file=out, flush=True)
    return figures


def fig9(names: Iterable[str], seed: int, budget: float, path: Path, jobs: int = 2, out: TextIO = sys.stdout) -> Path:
    """Makespan over time of the exact method and of the LNS on each instance, as a PNG."""
    from ..plots import convergence

    curves = {}
    with pool(jobs) as workers:
        for name in names:
            mission = generate(name, seed)
            ex = workers.submit(run_patrol, mission, "exact", EXACT_LIMIT)
            ln = workers.submit(run_patrol, mission, "lns", budget, seed)
            curves[name] = {"exact (Held-Karp + partition)": ex.result(), "LNS": ln.result()}
            e, l = curves[name]["exact (Held-Karp + partition)"], curves[name]["LNS"]
            print(f"{name}: exact proves {e.makespan:.1f} s in {_fmt(e.runtime)}; LNS reaches {l.makespan:.1f} s "
                  f"at {_fmt(l.best_at)} ({100 * l.makespan / e.makespan:.1f}%)", file=out, flush=True)
    convergence(curves, path, budget)
    print(f"wrote {path}", file=out)
    return path
