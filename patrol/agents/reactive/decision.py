"""The reactive decision rule: the target a drone can finish soonest, or none (then it lands).

Feasible means the payload allows it (camera, a ball left) and the drone can still come home
within its endurance after it. The rule is myopic on purpose: it is what the patrol falls back on
when no deliberation fits, and the whole of the purely reactive mode.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..mission import Mission, Wind
from ..problem import DroneState, Problem
from ..timing import task_ends


def soonest_target(mission: Mission, wind: Wind, drone: DroneState, pending: Iterable[str]) -> str | None:
    """Among ``pending``, the target ``drone`` can finish first and still land in time."""
    pending = sorted(pending)
    if not pending:
        return None
    ends = task_ends(Problem(mission, (drone,), tuple(pending), wind))
    finish = ends.start[0]
    ok = ends.allowed[0] & (finish + ends.land[0] <= drone.endurance + 1e-9)
    if not ok.any():
        return None
    return pending[int(np.argmin(np.where(ok, finish, np.inf)))]
