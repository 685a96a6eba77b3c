"""Anytime large neighbourhood search (Shaw 1998) for the min-max plan.

Each step ruins and recreates the current plan, then descends on its critical route:

- **ruin and recreate**: free strings of consecutive targets in routes near a seed target (string
  removal, after Christiaens & Vanden Berghe's SISR; up to a few dozen targets, so that whole
  groups of targets can change drones), then put them back one by one, vectorised over every
  position of every route: on half the steps where the drone's new time is least (idle drones take
  work), on the others where the detour is least without passing the makespan (tight tours); 2-opt
  and or-opt on the routes that changed;
- **descent** (:meth:`.moves.Plans.descend`): relocate, swap and tail-exchange moves between the
  critical route and every other one, and or-opt within it, while one lowers the critical route;

steps are accepted by simulated annealing on makespan + a little of the total time, so the search
can cross the plateaus a min-max objective is full of. Now and then **CP-SAT** (:mod:`.cpsat`)
re-inserts a dozen related targets of the critical route and its neighbours optimally -- the
paper's neighbourhood, with a modern solver in place of its branch and bound. The search stops
early when the plan reaches the trivial lower bound (it is then optimal). Its numbers are
:class:`LNSParams`; the same seed, budget and numbers make the same random choices.
"""

from __future__ import annotations

import math

import numpy as np

from .cpsat import relatedness, repair
from .greedy import greedy
from .moves import Plans
from .params import LNSParams
from .result import Infeasible, Search


DEFAULT_PARAMS = LNSParams()
"""The search's numbers unless told otherwise (frozen, so one shared default is safe)."""


def lns(search: Search, seed: int = 0, params: LNSParams = DEFAULT_PARAMS) -> dict[str, int]:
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
    current = Plans(table, nodes, first, params)
    best = current.copy()
    span = max(1e-3, search.remaining)
    t_start, t_end = params.t_start * current.objective(), params.t_end * current.objective()
    steps = accepted = cpsat_steps = cpsat_wins = 0
    next_cpsat = search.elapsed + params.cpsat_every
    while not search.should_stop() and search.best > search.lower_bound + 1e-9:
        steps += 1
        temperature = t_start * (t_end / t_start) ** min(1.0, search.elapsed / span)
        candidate = _ruin_recreate(current, near, rng, params)
        if candidate is not None:
            candidate.descend()
            threshold = current.objective() - temperature * math.log(max(rng.random(), 1e-300))
            if candidate.objective() < threshold:
                current = candidate
                accepted += 1
                if current.better_than(best):
                    best = current.copy()
                    search.offer(best.routes)
        if search.elapsed >= next_cpsat and search.remaining > params.cpsat_min_left:
            cpsat_steps += 1
            if _intensify(search, best, related, rng, params):
                cpsat_wins += 1
                assert search.routes is not None  # the greedy plan was offered first
                best = Plans(table, nodes, search.routes, params)
                current = best.copy()
            next_cpsat = search.elapsed + params.cpsat_every
    return {"steps": steps, "accepted": accepted, "cpsat_steps": cpsat_steps, "cpsat_improvements": cpsat_wins}


def _ruin_recreate(plans: Plans, near: np.ndarray, rng: np.random.Generator, params: LNSParams) -> Plans | None:
    """Free strings of targets around a seed in routes near it, then re-insert them."""
    new = plans.copy()
    where = {t: k for k, r in enumerate(new.routes) for t in r}
    critical = int(np.argmax(new.costs))
    if new.routes[critical] and rng.random() < params.seed_on_critical:
        seed = int(rng.choice(new.routes[critical]))
    else:
        seed = int(rng.integers(plans.table.n_targets))
    assigned = [r for r in new.routes if r]
    mean_len = sum(map(len, assigned)) / max(1, len(assigned))
    string_max = max(1, min(params.string_max, int(mean_len)))
    strings_max = max(1, int(4 * params.mean_freed / (1 + string_max)) - 1)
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
    if order < params.shuffled:
        rng.shuffle(freed)
    else:
        start = plans.table.start.min(axis=0)
        far_first = order < params.shuffled + params.far_first
        freed.sort(key=lambda t: -start[t] if far_first else start[t])
    ceiling = plans.makespan if rng.random() < params.detour_share else None
    for t in freed:
        if not new.insert(t, rng, ceiling=ceiling):
            return None
    for k in {k for k, r in enumerate(new.routes) if set(r) & set(freed)}:
        new.polish(k)
    return new


def _intensify(search: Search, best: Plans, related: np.ndarray, rng: np.random.Generator,
               params: LNSParams) -> bool:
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
        score.append(closeness / max(can, 1e-3) * rng.uniform(1 / params.cpsat_jitter, params.cpsat_jitter))
    extra = int(rng.integers(params.cpsat_neighbours_min, params.cpsat_neighbours_max + 1))
    drones = [critical] + [int(j) for j in np.argsort(score)[:extra] if np.isfinite(score[j])]
    pool = [t for k in drones for t in routes[k]]
    count = min(len(pool), int(rng.integers(params.cpsat_freed_min, params.cpsat_freed_max + 1)))
    seed = int(rng.choice(mine))
    freed = set(int(t) for t in sorted(pool, key=lambda t: related[seed, t])[:count])
    others = [k for k in range(len(routes)) if k not in drones]
    floor = float(costs[others].max()) if others else 0.0
    new = repair(table, routes, drones, freed, floor, min(params.cpsat_limit, search.remaining),
                 seed=int(rng.integers(1 << 30)))
    if new is None:
        return False
    for k, r in new.items():
        routes[k] = r
    return search.offer(routes)
