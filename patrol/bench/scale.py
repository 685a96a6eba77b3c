"""Against OR-Tools routing at the same time budget: generated 5 x 50 and 10 x 100 missions, and the
min-max mTSP instances of mTSPLib (m = 2, 3, 5, 7)."""

from __future__ import annotations

import sys
from pathlib import Path

from .instances import generate, mtsp_mission, read_tsplib
from .runs import pool, run_ortools, run_patrol

SALESMEN = (2, 3, 5, 7)


def versus(instances, budget: float, jobs: int = 2, out=sys.stdout) -> dict:
    """Ours (LNS) and OR-Tools routing on each (name, mission), side by side; one core each."""
    from ..tables import table

    rows, figures = [], {}
    print(f"patrol LNS vs OR-Tools routing (global span cost, guided local search), {budget:g} s each, "
          f"{jobs} process(es)", file=out, flush=True)
    with pool(jobs) as workers:
        for name, mission in instances:
            ours = workers.submit(run_patrol, mission, "lns", budget)
            theirs = workers.submit(run_ortools, mission, budget)
            a, b = ours.result(), theirs.result()
            figures[name] = {"patrol": a.makespan, "ortools": b.makespan, "first": a.first}
            rows.append((name, len(mission.drones), len(mission.targets), f"{a.makespan:.2f}", f"{b.makespan:.2f}",
                         f"{a.makespan / b.makespan:.4f}", f"{1000 * a.first:.0f}ms",
                         "yes" if a.makespan < b.makespan - 1e-6 else ("tie" if abs(a.makespan - b.makespan) <= 1e-6 else "NO")))
            print(f"  {name}: patrol {a.makespan:.2f}  ortools {b.makespan:.2f}", file=sys.stderr, flush=True)
    headers = ("instance", "M", "N", "patrol", "OR-Tools", "ratio", "1st plan", "below")
    print(table(headers, rows, "lrrrrrrl"), file=out, flush=True)
    wins = sum(r[-1] == "yes" for r in rows)
    print(f"below OR-Tools on {wins}/{len(rows)}", file=out)
    return figures


def scale_instances(seeds) -> list:
    return [(f"MAV{m}-{n} seed {s}", generate(f"MAV{m}-{n}", s)) for m, n in ((5, 50), (10, 100)) for s in seeds]


def mtsplib_instances(folder: Path, salesmen=SALESMEN, only=None) -> list:
    files = sorted(folder.glob("*.tsp"))
    if not files:
        raise FileNotFoundError(f"no .tsp files in {folder}")
    out = []
    for f in files:
        name, coords = read_tsplib(f)
        for m in salesmen:
            label = f"{f.stem}-m{m}"
            if only is None or label in only or f.stem in only:
                out.append((label, mtsp_mission(coords, m, label)))
    return out
