"""What the reactive agent believes may go wrong: the mission's priors, updated by what it sees.

- A target's failure probability: a Beta posterior whose prior is the target's ``fail`` with the
  weight of ``PRIOR_ATTEMPTS`` attempts, and whose evidence is every attempt seen at a target of the
  same kind (a failure is mostly the kind's difficulty: a symbol hard to read, a wind that carries
  the ball). Its mean is what the planner gets.
- A drone's loss rate per flight hour: a Gamma posterior whose prior is the drone's ``loss_rate``
  with the weight of ``PRIOR_HOURS`` hours, and whose evidence is the patrol's losses over its
  flight hours so far (a loss is mostly the weather's and the field's, which all drones share).

With the mission's defaults (0) and nothing seen, every belief is 0: the optimistic planner's.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

from ..mission import Mission

PRIOR_ATTEMPTS = 4.0
"""Attempts the mission's ``fail`` weighs as, against those seen."""
PRIOR_HOURS = 1.0
"""Flight hours the mission's ``loss_rate`` weighs as, against those flown."""


def fail_beliefs(mission: Mission, failed: Iterable[str], succeeded: Iterable[str]) -> dict[str, float]:
    """Each target's posterior mean probability that one attempt fails, given the targets of the
    attempts seen to fail and to succeed (one id per attempt)."""
    kind = {t.id: t.kind for t in mission.targets}
    fails = Counter(kind[t] for t in failed)
    successes = Counter(kind[t] for t in succeeded)
    return {t.id: (PRIOR_ATTEMPTS * t.fail + fails[t.kind]) / (PRIOR_ATTEMPTS + fails[t.kind] + successes[t.kind])
            for t in mission.targets}


def loss_beliefs(mission: Mission, lost: int, hours: float) -> dict[int, float]:
    """Each drone's posterior mean losses per flight hour, given ``lost`` drones in ``hours`` flown."""
    return {d.id: (PRIOR_HOURS * d.loss_rate + lost) / (PRIOR_HOURS + hours) for d in mission.drones}
