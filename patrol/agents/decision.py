"""The reactive decision rule: the target a drone can finish soonest, or none (then it lands).

Feasible means the payload allows it (camera, a ball left) and the drone can still come home
within its endurance after it. The rule is myopic on purpose: it is what the patrol falls back on
when no deliberation fits, and the whole of the purely reactive mode.

It lives beside the planning problem, not inside the reactive agent, because the failure-aware
planner (:mod:`patrol.agents.deliberative.robust`) flies its sampled futures with this very rule:
:func:`soonest` is the rule itself, over times the caller has; :func:`soonest_target` is the
reactive agent's call, with the times of the timing model.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from .mission import Mission, Wind
from .problem import DroneState, Problem
from .timing import task_ends


def soonest(candidates: Iterable[int], finish: Sequence[float], land: Sequence[float], allowed: Sequence[bool],
            endurance: float) -> int | None:
    """Among ``candidates`` (in the order ties are broken), the one with the least ``finish`` (s from
    now to the end of its task) that the payload ``allowed`` and after which the drone still lands
    (``land``, s) within ``endurance``; None if there is none."""
    best: int | None = None
    for j in candidates:
        if allowed[j] and finish[j] + land[j] <= endurance + 1e-9 and (best is None or finish[j] < finish[best]):
            best = j
    return best


def soonest_target(mission: Mission, wind: Wind, drone: DroneState, pending: Iterable[str]) -> str | None:
    """Among ``pending``, the target ``drone`` can finish first and still land in time."""
    pending = sorted(pending)
    if not pending:
        return None
    ends = task_ends(Problem(mission, (drone,), tuple(pending), wind))
    best = soonest(range(len(pending)), ends.start[0].tolist(), ends.land[0].tolist(), ends.allowed[0].tolist(),
                   drone.endurance)
    return None if best is None else pending[best]
