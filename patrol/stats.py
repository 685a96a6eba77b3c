"""Quantiles of measured samples: one rule (nearest rank) for every figure the benches print."""

from __future__ import annotations

import math
from collections.abc import Iterable


def quantiles(values: Iterable[float]) -> dict:
    """n, mean, p50, p90, p95, p99 and max of ``values``; ``{"n": 0}`` when there are none.

    pXX is the nearest rank: the smallest sample with at least XX % of the samples at or below it.
    """
    s = sorted(values)
    if not s:
        return {"n": 0}

    def rank(p: float) -> float:
        return s[max(0, math.ceil(p * len(s)) - 1)]

    return {"n": len(s), "mean": sum(s) / len(s), "p50": rank(0.5), "p90": rank(0.9), "p95": rank(0.95),
            "p99": rank(0.99), "max": s[-1]}
