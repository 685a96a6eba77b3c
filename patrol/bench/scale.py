"""Against OR-Tools routing at the same time budget: generated 5 x 50 and 10 x 100 missions, and the
min-max mTSP instances of mTSPLib (m = 2, 3, 5, 7)."""

from __future__ import annotations

import json
import sys
from collections.abc import Container, Iterable
from pathlib import Path
from typing import TextIO

from ..agents.mission import Mission

from .instances import generate, mtsp_mission, read_tsplib
from .runs import Run, pool, run_ortools, run_patrol

SALESMEN = (2, 3, 5, 7)


class CacheError(ValueError):
    """An ``--ortools-cache`` file that cannot be used: say which and why, rather than guess."""


def load_cache(cache: Path) -> dict[str, float]:
    """OR-Tools' makespans by ``instance@budget`` from ``cache``, empty if the file is not there yet."""
    if not cache.parent.is_dir():
        raise CacheError(f"--ortools-cache {cache}: no folder {cache.parent}")
    if not cache.exists():
        return {}
    try:
        known = json.loads(cache.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CacheError(f"--ortools-cache {cache} is not a JSON cache of makespans ({e}); "
                         "remove it to run OR-Tools again") from None
    if not isinstance(known, dict) or not all(
            isinstance(v, float | int) and not isinstance(v, bool) and v > 0 for v in known.values()):
        raise CacheError(f"--ortools-cache {cache} must map instance@budget to makespans (positive numbers); "
                         "remove it to run OR-Tools again")
    return {str(k): float(v) for k, v in known.items()}


def versus(instances: Iterable[tuple[str, Mission]], budget: float, jobs: int = 2, out: TextIO = sys.stdout,
           cache: Path | None = None) -> dict:
    """Ours (LNS) and OR-Tools routing on each (name, mission), side by side; one core each.

    With ``cache`` (a JSON file), OR-Tools' makespans are read from it when there and written to it
    when not: they do not change while our solver does, so a rerun only needs to run ours.
    """
    from ..tables import table

    rows, figures = [], {}
    known = load_cache(cache) if cache is not None else {}
    print(f"patrol LNS vs OR-Tools routing (global span cost, guided local search), {budget:g} s each, "
          f"{jobs} process(es)", file=out, flush=True)
    with pool(jobs) as workers:
        for name, mission in instances:
            key = f"{name}@{budget:g}"
            ours = workers.submit(run_patrol, mission, "lns", budget)
            theirs = None if key in known else workers.submit(run_ortools, mission, budget)
            a = ours.result()
            b = Run(known[key], float("nan"), float("nan"), budget) if theirs is None else theirs.result()
            if cache is not None and theirs is not None:
                known[key] = b.makespan
                cache.write_text(json.dumps(known, indent=1))
            figures[name] = {"patrol": a.makespan, "ortools": b.makespan, "first": a.first,
                             "lower_bound": a.lower_bound, "optimal": a.optimal}
            rows.append((name, len(mission.drones), len(mission.targets), f"{a.makespan:.2f}", f"{b.makespan:.2f}",
                         f"{a.makespan / b.makespan:.4f}", f"{a.lower_bound:.2f}", f"{1000 * a.first:.0f}ms",
                         _below(a, b)))
            print(f"  {name}: patrol {a.makespan:.2f}  ortools {b.makespan:.2f}", file=sys.stderr, flush=True)
    headers = ("instance", "M", "N", "patrol", "OR-Tools", "ratio", "lower bound", "1st plan", "below")
    print(table(headers, rows, "lrrrrrrrl"), file=out, flush=True)
    counts = {verdict: sum(r[-1] == verdict for r in rows) for verdict in ("yes", "tie, optimal", "tie")}
    print(f"below OR-Tools on {counts['yes']}/{len(rows)}; ties at a proved optimum {counts['tie, optimal']}, "
          f"other ties {counts['tie']}", file=out)
    return figures


def _below(ours, theirs) -> str:
    """yes / NO, or "tie, optimal" where both reach the lower bound and nothing can be below."""
    if ours.makespan < theirs.makespan - 1e-6:
        return "yes"
    if ours.optimal and theirs.makespan <= ours.makespan + 1e-6:
        return "tie, optimal"
    return "tie" if abs(ours.makespan - theirs.makespan) <= 1e-6 else "NO"


def scale_instances(seeds: Iterable[int]) -> list[tuple[str, Mission]]:
    return [(f"MAV{m}-{n} seed {s}", generate(f"MAV{m}-{n}", s)) for m, n in ((5, 50), (10, 100)) for s in seeds]


def mtsplib_instances(folder: Path, salesmen: Iterable[int] = SALESMEN,
                      only: Container[str] | None = None) -> list[tuple[str, Mission]]:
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
