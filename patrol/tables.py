"""Plain-text tables for the terminal: missions, plans, benchmark rows."""

from __future__ import annotations

from collections.abc import Sequence

from .agents.deliberative.result import Result
from .agents.mission import Kind, Mission


def describe_mission(mission: Mission) -> str:
    kinds = {k: sum(t.kind is k for t in mission.targets) for k in Kind}
    direction, speed = mission.wind.to_paparazzi()
    wind = f"wind {speed:.1f} m/s from {direction:.0f} deg" if speed else "no wind"
    return (f"{mission.name or 'mission'}: {len(mission.drones)} drones, {len(mission.targets)} targets "
            f"({kinds[Kind.IDENTIFY]} identify, {kinds[Kind.DROP]} drop, {kinds[Kind.SCAN]} scan), {wind}")


def table(headers: Sequence[str], rows: Sequence[Sequence], align: str | None = None) -> str:
    """A fixed-width table; ``align`` has one of 'l'/'r' per column (numbers right by default)."""
    cells = [[str(h) for h in headers]] + [["" if c is None else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    if align is None:
        align = "".join("r" if all(_numeric(r[i]) for r in cells[1:] if r[i]) else "l" for i in range(len(headers)))
    out = []
    for j, r in enumerate(cells):
        out.append("  ".join(c.rjust(w) if a == "r" else c.ljust(w) for c, w, a in zip(r, widths, align)).rstrip())
        if j == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def _numeric(text: str) -> bool:
    try:
        float(text.rstrip("%sx"))
        return True
    except ValueError:
        return text in ("-", "—")


def plan_table(result: Result) -> str:
    if result.plan is None:
        return f"no plan ({result.method}): {result.message or 'none found in time'}"
    plan = result.plan
    rows = [(d, f"{plan.drone_times[d]:.1f}", " ".join(plan.routes[d]) or "(stays home)") for d in plan.routes]
    status = "proved optimal" if result.optimal else f"gap {100 * result.gap:.2f} %"
    lines = [table(("drone", "time (s)", "route"), rows, "rrl"), "",
             f"makespan {plan.makespan:.1f} s   lower bound {result.lower_bound:.1f} s   {status}   "
             f"({result.method}, {result.runtime:.2f} s)"]
    if result.message:
        lines.append(result.message)
    return "\n".join(lines)

