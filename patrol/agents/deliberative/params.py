"""The LNS's numbers, in one validated object (as PyVRP's ``IteratedLocalSearchParams``): the search
and its moves read them from here, so none is written twice and a bad one fails on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class LNSParams:
    """The search's numbers, checked on construction (a bad one is a ValueError that names it)."""

    # -- ruin ----------------------------------------------------------------------------------
    seed_on_critical: float = 0.5
    """Share of the ruins seeded on a target of the critical route (the others on any target)."""
    string_max: int = 20
    """Longest string of consecutive targets freed in one route."""
    mean_freed: int = 30
    """Targets freed per ruin step, on average (10 was too few to leave a deep local optimum:
    berlin52-m3 stayed at 3112 on every seed; at 30 it reaches 3069.6)."""
    # -- recreate ------------------------------------------------------------------------------
    shuffled: float = 0.5
    """Share of the ruins whose freed targets go back in random order."""
    far_first: float = 0.35
    """Share that put the freed targets back farthest from the start first (the rest nearest first)."""
    detour_share: float = 0.5
    """Share of the steps that re-insert on detour under the makespan rather than on new drone time."""
    blink: float = 0.01
    """Chance that an insertion skips a place (SISR's blinks)."""
    detour_weight: float = 0.1
    """Weight of the detour next to the drone's new time when inserting on new time (so idle drones,
    take-off and landing included, take work)."""
    ceiling_penalty: float = 10.0
    """Weight of the time past the makespan when inserting on detour."""
    # -- acceptance and objective --------------------------------------------------------------
    t_start: float = 0.003
    """Annealing temperature at the start of the budget, as a share of the objective."""
    t_end: float = 0.0001
    """Annealing temperature at the end of the budget, as a share of the objective."""
    sum_weight: float = 0.1
    """Weight of the mean drone time next to the makespan in the objective."""
    strings: tuple[int, ...] = (1, 2, 3)
    """Lengths of the strings of targets that or-opt and relocation move."""
    # -- CP-SAT --------------------------------------------------------------------------------
    cpsat_every: float = 2.0
    """Seconds of ruin and recreate between two CP-SAT steps."""
    cpsat_limit: float = 0.25
    """Most seconds one CP-SAT step may take."""
    cpsat_min_left: float = 0.05
    """Fewest seconds left in the budget for a CP-SAT step to start."""
    cpsat_freed_min: int = 6
    """Fewest targets one CP-SAT step frees."""
    cpsat_freed_max: int = 12
    """Most targets one CP-SAT step frees."""
    cpsat_neighbours_min: int = 1
    """Fewest routes a CP-SAT step takes beside the critical one."""
    cpsat_neighbours_max: int = 2
    """Most routes a CP-SAT step takes beside the critical one."""
    cpsat_jitter: float = 1.25
    """The neighbour routes' closeness is multiplied by a random factor in [1 / jitter, jitter]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "strings":
                if not (isinstance(value, tuple) and value and all(_is_int(v) and v >= 1 for v in value)
                        and list(value) == sorted(set(value))):
                    raise ValueError(f"LNSParams.strings must be a tuple of increasing string lengths >= 1, "
                                     f"got {value!r}")
            elif f.type == "int":
                if not (_is_int(value) and value >= 1):
                    raise ValueError(f"LNSParams.{f.name} must be a whole number >= 1, got {value!r}")
            elif not (_is_number(value) and value >= 0):
                raise ValueError(f"LNSParams.{f.name} must be a finite number >= 0, got {value!r}")
        for share in ("seed_on_critical", "shuffled", "far_first", "detour_share", "blink"):
            if getattr(self, share) > 1:
                raise ValueError(f"LNSParams.{share} is a share: it must be in [0, 1], got {getattr(self, share)!r}")
        if self.shuffled + self.far_first > 1:
            raise ValueError(f"LNSParams.shuffled + far_first must be at most 1 (shares of the ruins), "
                             f"got {self.shuffled!r} + {self.far_first!r}")
        if not 0 < self.t_end <= self.t_start:
            raise ValueError(f"LNSParams temperatures must cool: 0 < t_end <= t_start, "
                             f"got t_start={self.t_start!r}, t_end={self.t_end!r}")
        if self.cpsat_limit <= 0:
            raise ValueError(f"LNSParams.cpsat_limit must be a positive number of seconds, got {self.cpsat_limit!r}")
        if self.cpsat_jitter < 1:
            raise ValueError(f"LNSParams.cpsat_jitter must be >= 1, got {self.cpsat_jitter!r}")
        for low, high in (("cpsat_freed_min", "cpsat_freed_max"), ("cpsat_neighbours_min", "cpsat_neighbours_max")):
            if getattr(self, low) > getattr(self, high):
                raise ValueError(f"LNSParams.{low} ({getattr(self, low)!r}) must not exceed "
                                 f"{high} ({getattr(self, high)!r})")


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
