"""Exact min-max planning over subsets: Held-Karp per drone, then set partitioning by counting.

1. For every drone and every subset S of the pending targets, ``f_k(S)``: the best time for drone k
   to fly S in any order from its start to its landing (Held-Karp, vectorised over subsets with
   numpy), infinite where the drone's camera, balls or endurance forbid it.
2. The makespan is the smallest C such that the targets can be split into S_1..S_M with
   ``f_k(S_k) <= C``. For a given C, the number of M-tuples of feasible sets covering all targets is
   an inclusion-exclusion sum over subsets (Bjorklund, Husfeldt & Koivisto 2009) of products of
   zeta transforms. Counting modulo enough primes that their product exceeds any possible count
   makes the zero test exact. A binary search over the values f can take finds the optimum; every
   "no" is a proved lower bound, every "yes" gives a plan (found back from suffix counts).

Covering equals partitioning when a subset of a feasible set is feasible, that is when ``f`` is
monotone: leaving a target out of a route never makes it longer (the triangle inequality). Straight
legs in uniform wind guarantee it; turn-straight-turn legs almost always keep it, but not by
construction (a point task, with no course, lets a drone turn for free), so the code checks it on
every instance. If it fails, covers of ``f`` still give the lower bound, and up to
:data:`RANKED_TARGETS` targets exact partitions are counted (ranked by set size) to prove the
optimum; above that, the plan comes from the monotone hull of ``f`` and no optimality is claimed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np

from ..timing import TimeTable
from .greedy import greedy
from .result import Infeasible, Search

MAX_TARGETS = 22
"""Held-Karp keeps (2^N x N) times per drone: 740 MB at N = 22."""
RANKED_TARGETS = 16
"""Up to this many targets, subset times that are not monotone are still solved exactly, by counting
partitions (ranked by set size) rather than covers: N^2 / 2 times the work of counting covers."""


def _is_prime(n: int) -> bool:
    if n < 2:
        return False
    for p in (2, 3, 5, 7):
        if n % p == 0:
            return n == p
    d, s = n - 1, 0
    while d % 2 == 0:
        d, s = d // 2, s + 1
    for a in (2, 3, 5, 7):  # deterministic below 3.2e9
        x = pow(a, d, n)
        if x in (1, n - 1):
            continue
        for _ in range(s - 1):
            x = x * x % n
            if x == n - 1:
                break
        else:
            return False
    return True


@lru_cache(maxsize=1)
def _primes() -> tuple[int, ...]:
    """Primes below 2^31, so that a product of two residues fits in int64."""
    out: list[int] = []
    n = 2**31 - 1
    while len(out) < 64:
        if _is_prime(n):
            out.append(n)
        n -= 2
    return tuple(out)


def _primes_for(families: list[np.ndarray]) -> tuple[int, ...]:
    """Enough primes that their product exceeds the number of M-tuples of feasible sets."""
    bits = sum(math.log2(max(1, int(f.sum()))) for f in families) + 1
    primes, have = [], 0.0
    for p in _primes():
        if have > bits:
            break
        primes.append(p)
        have += math.log2(p)
    return tuple(primes)


@lru_cache(maxsize=2)
def _subsets(n: int):
    """Popcounts of all masks, the masks grouped by popcount, and the signs (-1)^(n - |X|)."""
    size = 1 << n
    pop = np.zeros(size, np.int64)
    for b in range(n):
        pop[1 << b: 1 << (b + 1)] = pop[: 1 << b] + 1
    order = np.argsort(pop, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(pop, minlength=n + 1))])
    layers = [order[bounds[p]: bounds[p + 1]] for p in range(n + 1)]
    sign = np.where((n - pop) % 2 == 0, 1, -1).astype(np.int64)
    return pop, layers, sign


@lru_cache(maxsize=2)
def _steps(n: int) -> list[list[np.ndarray]]:
    """For each popcount p >= 2 and target j, the masks of size p that contain j."""
    _, layers, _ = _subsets(n)
    return [[masks[(masks >> j) & 1 == 1] for j in range(n)] for masks in layers[2:]]


def _zeta(a: np.ndarray, n: int) -> np.ndarray:
    """Sum over subsets, in place."""
    for b in range(n):
        v = a.reshape(-1, 2, 1 << b)
        v[:, 1, :] += v[:, 0, :]
    return a


def _mobius_mod(a: np.ndarray, n: int, p: int) -> np.ndarray:
    """Inverse of the zeta transform modulo p, in place."""
    for b in range(n):
        v = a.reshape(-1, 2, 1 << b)
        v[:, 1, :] -= v[:, 0, :]
        v[:, 1, :] %= p
    return a


def _max_zeta(a: np.ndarray, n: int) -> np.ndarray:
    """Max over subsets, in place: the smallest monotone function above ``a``."""
    for b in range(n):
        v = a.reshape(-1, 2, 1 << b)
        np.maximum(v[:, 1, :], v[:, 0, :], out=v[:, 1, :])
    return a


def held_karp(start: np.ndarray, arc: np.ndarray, land: np.ndarray, empty: float,
              should_stop: Callable[[], bool] | None = None) -> np.ndarray | None:
    """Best time to fly every subset of targets (start -> targets in any order -> landing).

    Returns an array over masks; ``None`` if ``should_stop()`` turned true on the way.
    """
    n = len(start)
    if n == 0:
        return np.array([empty])
    dp = np.full((1 << n, n), np.inf)
    dp[1 << np.arange(n), np.arange(n)] = start
    for layer in _steps(n):
        for j, sel in enumerate(layer):
            dp[sel, j] = (dp[sel ^ (1 << j)] + arc[:, j]).min(axis=1)
        if should_stop is not None and should_stop():
            return None
    f = (dp + land).min(axis=1)
    f[0] = empty
    return f


def best_order(start: np.ndarray, arc: np.ndarray, land: np.ndarray) -> tuple[float, list[int]]:
    """Held-Karp with back-pointers on a small set: the best order of all its targets."""
    n = len(start)
    if n == 0:
        return 0.0, []
    size = 1 << n
    dp = np.full((size, n), np.inf)
    parent = np.full((size, n), -1, np.int64)
    dp[1 << np.arange(n), np.arange(n)] = start
    for layer in _steps(n):
        for j, sel in enumerate(layer):
            vals = dp[sel ^ (1 << j)] + arc[:, j]
            i = vals.argmin(axis=1)
            dp[sel, j] = vals[np.arange(len(sel)), i]
            parent[sel, j] = i
    full = size - 1
    j = int(np.argmin(dp[full] + land))
    cost = float(dp[full, j] + land[j])
    order, mask = [], full
    while j >= 0:
        order.append(j)
        mask, j = mask ^ (1 << j), int(parent[mask, j])
    return cost, order[::-1]


class _Families:
    """For each drone, the subset costs f (for bounds) and their monotone hull g (for plans)."""

    def __init__(self, table: TimeTable, search: Search):
        n = table.n_targets
        self.n = n
        ar = np.arange(1 << n)
        pop, _, self.sign = _subsets(n)
        self.ar, self.pop = ar, pop
        drop_mask = sum(1 << j for j in range(n) if table.is_drop[j])
        drops = pop[ar & drop_mask]
        self.f: list[np.ndarray] = [None] * table.n_drones  # type: ignore[list-item]
        for group in table.groups():
            k0 = group[0]
            base = held_karp(table.start[k0], table.arc[k0], table.land[k0], float(table.empty[k0]),
                             search.should_stop)
            if base is None:
                raise TimeoutError
            for k in group:
                allowed = sum(1 << j for j in range(n) if table.allowed[k, j])
                f = base.copy()
                f[(ar & ~allowed) != 0] = np.inf
                f[drops > table.balls[k]] = np.inf
                f[f > table.endurance[k] + 1e-9] = np.inf
                self.f[k] = f
        self.g = [_max_zeta(f.copy(), n) for f in self.f]
        self.monotone = all(_same(f, g) for f, g in zip(self.f, self.g))

    def coverable(self, c: float, costs: list[np.ndarray] | None = None) -> bool:
        """Whether one set per drone, each of cost <= c, can cover all the targets (by default with the
        monotone hull; with ``costs`` = f, a "no" is a lower bound whatever f is)."""
        families = [g <= c for g in (costs or self.g)]
        zetas = [_zeta(fam.astype(np.int64), self.n) for fam in families]
        for p in _primes_for(families):
            prod = np.ones_like(zetas[0])
            for z in zetas:
                prod = (prod * (z % p)) % p
            if int((prod * self.sign).sum()) % p:
                return True
        return False

    def partition(self, c: float) -> list[int]:
        """Disjoint target masks, one per drone, each within c (the monotone hull must cover at c)."""
        n, m = self.n, len(self.g)
        families = [g <= c for g in self.g]
        zetas = [_zeta(fam.astype(np.int64), n) for fam in families]
        primes = _primes_for(families)
        # coverable[k][U]: the drones k.. can cover exactly U.
        coverable = [np.zeros(1 << n, bool) for _ in range(m)]
        for p in primes:
            suffix = np.ones_like(zetas[0])
            for k in range(m - 1, -1, -1):
                suffix = (suffix * (zetas[k] % p)) % p
                coverable[k] |= _mobius_mod(suffix.copy(), n, p) != 0
        ar = np.arange(1 << n)
        left = (1 << n) - 1
        masks = []
        for k in range(m - 1):
            subs = ar[(ar & ~left) == 0]
            ok = families[k][subs] & coverable[k + 1][left ^ subs]
            choice = subs[ok]
            s = int(choice[np.argmin(self.g[k][choice])])
            masks.append(s)
            left ^= s
        masks.append(left)
        return masks

    # -- exact partitions, for subset times that are not monotone -------------------------------

    def _ranked(self, families: list[np.ndarray]) -> list[np.ndarray]:
        """Per drone, (N+1, 2^N): how many feasible sets of each size lie within each set."""
        out = []
        for fam in families:
            z = np.zeros((self.n + 1, 1 << self.n), np.int64)
            z[self.pop, self.ar] = fam
            for row in z:
                _zeta(row, self.n)
            out.append(z)
        return out

    @staticmethod
    def _times(a: np.ndarray, b: np.ndarray, p: int) -> np.ndarray:
        """Product of polynomials in the set size (rows), modulo p, cut at the number of targets."""
        n = a.shape[0] - 1
        out = np.zeros_like(a)
        for i in range(n + 1):
            if a[i].any():
                for j in range(n + 1 - i):
                    out[i + j] = (out[i + j] + a[i] * b[j]) % p
        return out

    def _partition_counts(self, c: float, first: int) -> tuple[list[np.ndarray], np.ndarray]:
        """The feasible families at c and, for every set U, whether drones ``first``.. can split U
        exactly (disjoint sets whose sizes add up to |U|)."""
        families = [f <= c for f in self.f]
        ranked = self._ranked(families)
        split = np.zeros(1 << self.n, bool)
        for p in _primes_for(families):
            product = ranked[first] % p
            for z in ranked[first + 1:]:
                product = self._times(product, z % p, p)
            for r in range(self.n + 1):
                size = self.pop == r
                split[size] |= _mobius_mod(product[r].copy(), self.n, p)[size] != 0
        return families, split

    def partitionable(self, c: float) -> bool:
        """Whether the targets split into one set per drone, each of cost <= c (any f)."""
        return bool(self._partition_counts(c, 0)[1][-1])

    def exact_partition(self, c: float) -> list[int]:
        """Disjoint target masks, one per drone, each of cost <= c (``partitionable(c)`` must hold)."""
        m = len(self.f)
        left, masks = (1 << self.n) - 1, []
        for k in range(m - 1):
            families, rest = self._partition_counts(c, k + 1)
            subs = self.ar[(self.ar & ~left) == 0]
            choice = subs[families[k][subs] & rest[left ^ subs]]
            s = int(choice[np.argmin(self.f[k][choice])])
            masks.append(s)
            left ^= s
        masks.append(left)
        return masks


def exact(search: Search) -> tuple[bool, str]:
    """Solve to proved optimality unless stopped; returns (optimal, message)."""
    table = search.table
    n = table.n_targets
    if n > MAX_TARGETS:
        raise ValueError(f"the exact method handles at most {MAX_TARGETS} targets, got {n}")
    first = greedy(table)
    if first is not None:
        search.offer(first)
    try:
        fam = _Families(table, search)
    except TimeoutError:
        return False, "stopped during Held-Karp"
    values = np.unique(np.concatenate([g[np.isfinite(g)] for g in fam.g]))
    if search.routes is not None:
        values = values[values <= search.best + 1e-9]
    values = values[values >= max(float(g[0]) for g in fam.g)]
    if len(values) == 0 or not fam.coverable(float(values[-1])):
        if not fam.monotone:
            return _not_monotone(search, table, fam)
        if search.routes is None:
            raise Infeasible("no split of the pending targets fits the drones' payload and endurance")
        return False, "the incumbent could not be found back from the subset times"
    lo, hi = 0, len(values) - 1  # values[hi] is coverable; below values[lo] is proved impossible
    if search.routes is None or values[hi] < search.best:
        _offer(search, table, fam, float(values[hi]))
    while lo < hi:
        if search.should_stop():
            return False, "stopped during the partition search"
        mid = (lo + hi) // 2
        c = float(values[mid])
        if fam.coverable(c):
            hi = mid
            _offer(search, table, fam, c)
        else:
            lo = mid + 1
            if fam.monotone:
                search.bound(float(values[lo]))
    if fam.monotone:
        search.bound(float(values[lo]))
        return True, ""
    return _not_monotone(search, table, fam)


def _not_monotone(search: Search, table: TimeTable, fam: _Families) -> tuple[bool, str]:
    """Subset times that are not monotone: covers give a lower bound; up to ``RANKED_TARGETS``,
    counting exact partitions between that bound and the incumbent finds the optimum."""
    values = np.unique(np.concatenate([f[np.isfinite(f)] for f in fam.f]))
    values = values[values <= search.best + 1e-9]
    if len(values) == 0 or not fam.coverable(float(values[-1]), fam.f):
        raise Infeasible("no split of the pending targets fits the drones' payload and endurance")
    lo, hi = 0, len(values) - 1
    while lo < hi:  # the least c at which the f-sets cover: nothing below can be split
        if search.should_stop():
            return False, "stopped during the lower bound search"
        mid = (lo + hi) // 2
        if fam.coverable(float(values[mid]), fam.f):
            hi = mid
        else:
            lo = mid + 1
    search.bound(float(values[lo]))
    if table.n_targets > RANKED_TARGETS:
        return False, (f"subset times are not monotone: the plan comes from their monotone hull, the bound "
                       f"from covers (exact partitions are counted up to {RANKED_TARGETS} targets)")
    hi = len(values) - 1
    if search.routes is None and not fam.partitionable(float(values[hi])):
        raise Infeasible("no split of the pending targets fits the drones' payload and endurance")
    while lo < hi:
        if search.should_stop():
            return False, "stopped during the partition search"
        mid = (lo + hi) // 2
        if fam.partitionable(float(values[mid])):
            hi = mid
        else:
            lo = mid + 1
            search.bound(float(values[lo]))
    c = float(values[lo])
    _offer(search, table, fam, c, fam.exact_partition(c))
    search.bound(c)
    return True, ""


def _same(f: np.ndarray, g: np.ndarray) -> bool:
    """f equals its monotone hull g, up to rounding."""
    finite = np.isfinite(f)
    if not np.array_equal(finite, np.isfinite(g)):
        return False
    return bool(np.all(g[finite] - f[finite] <= 1e-9 * np.maximum(1.0, np.abs(f[finite]))))


def _offer(search: Search, table: TimeTable, fam: _Families, c: float, masks: list[int] | None = None) -> None:
    routes: list[list[int]] = []
    for k, mask in enumerate(masks if masks is not None else fam.partition(c)):
        idx = [j for j in range(table.n_targets) if mask >> j & 1]
        if not idx:
            routes.append([])
            continue
        sub = np.array(idx)
        _, order = best_order(table.start[k, sub], table.arc[k][np.ix_(sub, sub)], table.land[k, sub])
        routes.append([idx[i] for i in order])
    search.offer(routes)
