"""Anytime large neighbourhood search (Shaw 1998) for the min-max plan.

Two neighbourhood solvers share the work:

- **ruin and recreate** (thousands of steps a second): free strings of consecutive targets in
  routes near a seed target (string removal, after Christiaens & Vanden Berghe's SISR), then put
  them back one by one where the makespan suffers least, vectorised over every position of every
  route; steps are accepted by simulated annealing on makespan + a little of the total time, so
  the search can cross the plateaus a min-max objective is full of;
- **CP-SAT** (:mod:`.cpsat`), now and then, on the best plan: the drone that lands last and the
  drones flying near it, a dozen related targets freed, re-inserted and the kept chains re-ordered
  optimally -- the paper's neighbourhood, with a modern solver in place of its branch and bound.
"""

from __future__ import annotations

import math

import numpy as np

from ..timing import TimeTable
from .cpsat import relatedness, repair
from .greedy import greedy
from .result import Infeasible, Search

SUM_WEIGHT = 0.1
"""Weight of the mean drone time next to the makespan in the annealed objective."""
STRING_MAX = 10
"""Longest string of consecutive targets freed in one route."""
MEAN_FREED = 10
"""Targets freed per ruin step, on average."""
CPSAT_EVERY = 1.0
"""Seconds of ruin and recreate between two CP-SAT steps."""
CPSAT_LIMIT = 0.5
"""Most seconds one CP-SAT step may take."""


class _Plans:
    """The routes of one solution with their times, and what recreating needs of them."""

    def __init__(self, table: TimeTable, nodes: np.ndarray, routes: list[list[int]]):
        self.table, self.nodes = table, nodes
        self.routes = [list(r) for r in routes]
        self.costs = np.array([table.route_cost(k, r) for k, r in enumerate(routes)])
        self.drops = np.array([int(table.is_drop[r].sum()) if r else 0 for r in routes])

    def copy(self) -> "_Plans":
        other = object.__new__(_Plans)
        other.table, other.nodes = self.table, self.nodes
        other.routes = [list(r) for r in self.routes]
        other.costs, other.drops = self.costs.copy(), self.drops.copy()
        return other

    @property
    def makespan(self) -> float:
        return float(self.costs.max(initial=0.0))

    def objective(self) -> float:
        return self.makespan + SUM_WEIGHT * float(self.costs.mean()) if len(self.costs) else 0.0

    def remove(self, k: int, start: int, length: int) -> list[int]:
        """Take targets start..start+length-1 out of route k (its time updated)."""
        route = self.routes[k]
        out = route[start:start + length]
        del route[start:start + length]
        self.costs[k] = self.table.route_cost(k, route)
        self.drops[k] -= int(self.table.is_drop[out].sum())
        return out

    def two_opt(self, k: int) -> None:
        """Reverse the best stretch of route k while that shortens it (asymmetric times allowed)."""
        n = self.table.n_targets
        mat = self.nodes[k]
        while len(self.routes[k]) >= 2:
            seq = np.array([n, *self.routes[k], n + 1])
            ahead, behind = mat[seq[:-1], seq[1:]], mat[seq[1:], seq[:-1]]
            behind[[0, -1]] = 0.0  # arcs into the start and out of the landing are never reversed
            fwd = np.concatenate([[0.0], np.cumsum(ahead)])
            back = np.concatenate([[0.0], np.cumsum(behind)])
            i, j = np.triu_indices(len(seq) - 2, 1)
            i, j = i + 1, j + 1  # reverse seq[i..j], both targets
            delta = (mat[seq[i - 1], seq[j]] + mat[seq[i], seq[j + 1]] - mat[seq[i - 1], seq[i]]
                     - mat[seq[j], seq[j + 1]] + (back[j] - back[i]) - (fwd[j] - fwd[i]))
            best = int(np.argmin(delta))
            if delta[best] > -1e-9:
                return
            a, b = int(i[best]) - 1, int(j[best])
            self.routes[k][a:b] = self.routes[k][a:b][::-1]
            self.costs[k] = self.table.route_cost(k, self.routes[k])

    def insert(self, t: int, rng, blink: float) -> bool:
        """Put target t where :func:`_score` is least; False if it fits nowhere."""
        table, matrices = self.table, self.nodes
        n = table.n_targets
        lengths = np.array([len(r) + 1 for r in self.routes])
        drone = np.repeat(np.arange(len(self.routes)), lengths)
        seq = [np.array([n, *r, n + 1]) for r in self.routes]
        prev = np.concatenate([s[:-1] for s in seq])
        nxt = np.concatenate([s[1:] for s in seq])
        delta = matrices[drone, prev, t] + matrices[drone, t, nxt] - matrices[drone, prev, nxt]
        new = self.costs[drone] + delta
        ok = (table.allowed[drone, t] & (new <= table.endurance[drone] + 1e-9)
              & (~table.is_drop[t] | (self.drops[drone] < table.balls[drone])))
        if blink:
            ok &= rng.random(len(ok)) >= blink
        if not ok.any():
            return False
        score = np.where(ok, _score(new, delta), np.inf)
        best = int(np.argmin(score))
        k = int(drone[best])
        position = best - int(lengths[:k].sum())
        self.routes[k].insert(position, t)
        self.costs[k] = new[best]
        self.drops[k] += int(table.is_drop[t])
        return True


def _score(new, delta):
    """Where a freed target goes: the drone whose new time is smallest, its detour breaking ties.

    (Balancing on the new time, rather than on how far a drone would pass the makespan, lets idle
    drones, take-off and landing included, take work from busy ones.)
    """
    return new + 0.1 * delta


def lns(search: Search, seed: int = 0) -> dict:
    """Improve the incumbent until the search stops; returns statistics of the search."""
    table = search.table
    n, m = table.n_targets, table.n_drones
    first = greedy(table)
    if first is None:
        raise Infeasible("greedy construction could not place every target; no start for the search")
    search.offer(first)
    if n == 0:
        return {"steps": 0}
    rng = np.random.default_rng(seed)
    related = relatedness(table)
    near = np.argsort(related, axis=1)
    nodes = np.stack([table.matrix(k) for k in range(m)])
    current = _Plans(table, nodes, first)
    best = current.copy()
    span = max(1e-3, search.remaining)
    t_start, t_end = 0.003 * current.objective(), 0.0001 * current.objective()
    steps = accepted = cpsat_steps = cpsat_wins = 0
    next_cpsat = search.elapsed + CPSAT_EVERY
    while not search.should_stop():
        steps += 1
        temperature = t_start * (t_end / t_start) ** min(1.0, search.elapsed / span)
        candidate = _ruin_recreate(current, near, rng)
        if candidate is not None:
            threshold = current.objective() - temperature * math.log(max(rng.random(), 1e-300))
            if candidate.objective() < threshold:
                current = candidate
                accepted += 1
                if _better(current, best):
                    best = current.copy()
                    search.offer(best.routes)
        if search.elapsed >= next_cpsat and search.remaining > 0.05:
            cpsat_steps += 1
            if _intensify(search, best, related, rng):
                cpsat_wins += 1
                best = _Plans(table, nodes, search.routes)
                current = best.copy()
            next_cpsat = search.elapsed + CPSAT_EVERY
    return {"steps": steps, "accepted": accepted, "cpsat_steps": cpsat_steps, "cpsat_improvements": cpsat_wins}


def _better(a: _Plans, b: _Plans) -> bool:
    return a.makespan < b.makespan - 1e-9 or (a.makespan <= b.makespan + 1e-9 and a.costs.sum() < b.costs.sum() - 1e-9)


def _ruin_recreate(plans: _Plans, near: np.ndarray, rng) -> _Plans | None:
    """Free strings of targets around a seed in routes near it, then re-insert them."""
    new = plans.copy()
    where = {t: k for k, r in enumerate(new.routes) for t in r}
    critical = int(np.argmax(new.costs))
    if new.routes[critical] and rng.random() < 0.5:
        seed = int(rng.choice(new.routes[critical]))
    else:
        seed = int(rng.integers(plans.table.n_targets))
    assigned = [r for r in new.routes if r]
    mean_len = sum(map(len, assigned)) / max(1, len(assigned))
    string_max = max(1, min(STRING_MAX, int(mean_len)))
    strings_max = max(1, int(4 * MEAN_FREED / (1 + string_max)) - 1)
    strings = int(rng.integers(1, strings_max + 1))
    freed: list[int] = []
    touched: set[int] = set()
    for t in near[seed]:
        if len(touched) >= strings:
            break
        k = where.get(int(t))
        if k is None or k in touched or int(t) in freed:
            continue
        route = new.routes[k]
        length = int(rng.integers(1, min(len(route), string_max) + 1))
        pos = route.index(int(t))
        first = int(rng.integers(max(0, pos - length + 1), min(pos, len(route) - length) + 1))
        freed += new.remove(k, first, length)
        touched.add(k)
    order = rng.random()
    if order < 0.5:
        rng.shuffle(freed)
    else:
        start = plans.table.start.min(axis=0)
        freed.sort(key=lambda t: -start[t] if order < 0.85 else start[t])
    for t in freed:
        if not new.insert(t, rng, blink=0.01):
            return None
    for k in {k for k, r in enumerate(new.routes) if set(r) & set(freed)}:
        new.two_opt(k)
    return new


def _intensify(search: Search, best: _Plans, related: np.ndarray, rng) -> bool:
    """One CP-SAT step on the best plan: the last drone to land and its neighbours."""
    table = search.table
    routes = [list(r) for r in best.routes]
    costs = best.costs
    critical = int(np.argmax(costs))
    if not routes[critical]:
        return False
    mine = routes[critical]
    score = []
    for j in range(len(routes)):
        if j == critical:
            score.append(np.inf)
            continue
        can = table.allowed[j, mine].mean()
        closeness = float(related[np.ix_(mine, routes[j])].min()) if routes[j] else float(np.median(related))
        score.append(closeness / max(can, 1e-3) * rng.uniform(0.8, 1.25))
    extra = int(rng.integers(1, 3))
    drones = [critical] + [int(j) for j in np.argsort(score)[:extra] if np.isfinite(score[j])]
    pool = [t for k in drones for t in routes[k]]
    count = min(len(pool), int(rng.integers(6, 13)))
    seed = int(rng.choice(mine))
    freed = set(int(t) for t in sorted(pool, key=lambda t: related[seed, t])[:count])
    others = [k for k in range(len(routes)) if k not in drones]
    floor = float(costs[others].max()) if others else 0.0
    new = repair(table, routes, drones, freed, floor, min(CPSAT_LIMIT, search.remaining),
                 seed=int(rng.integers(1 << 30)))
    if new is None:
        return False
    for k, r in new.items():
        routes[k] = r
    return search.offer(routes)
