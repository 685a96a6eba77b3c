"""Failure-aware planning: plans judged on sampled futures, flown with the patrol's own recourse.

The optimistic planner minimises the makespan of a plan where every attempt succeeds and every drone
comes home. Here a plan is judged by the makespan it really leads to, in expectation (or at a
quantile) over a fixed set of sampled futures (:class:`Futures`, seeded per request: the same
futures for every candidate, so two plans differ by the plan, not by luck). A future draws how many
attempts at each target fail before one succeeds (geometric, of the request's belief) and when each
drone is lost (exponential, of its loss rate per flight hour).

:func:`fly` flies a plan in one future the way the patrol would (docs/design.md, "Planning for
failures"): each drone follows its route; a FAIL puts the target back in pendings and the drone's
next target is the decision rule's at once (:func:`patrol.agents.decision.soonest`, the reactive
agent's very rule); a lost drone's target goes back to pendings; after either, the deliberation's
re-plan is modelled by :func:`rebalance`. A drone whose route is used up takes, by the rule, what
no route holds, holds while others' routes hold work it could do, and lands otherwise. Times are the
time table's, plus the time to go round a target again after it failed.

:func:`improve` picks the best of the optimistic plan and other candidates (:func:`scenario_plans`)
on the futures, descends from it by random relocations and swaps within a budget of evaluations,
and keeps the result only if it is :func:`clearly_better` than the optimistic plan on held-out
futures. With beliefs of zero every future is the nominal one: the optimistic plan stays.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..decision import soonest
from ..problem import Problem
from ..timing import TimeTable, leg_times, task_ends
from .solve import solve

PLANNINGS = ("optimistic", "robust")
FUTURES = 32
"""Futures sampled per request."""
EVALUATIONS = 150
"""Most candidate plans judged per request."""


@dataclass(frozen=True)
class Budget:
    """How much the failure-aware search does per request: futures sampled, candidate plans judged
    (a bench or a test makes it small; a bad value fails here)."""

    futures: int = FUTURES
    evaluations: int = EVALUATIONS

    def __post_init__(self) -> None:
        for name in ("futures", "evaluations"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"the robust planner's {name} must be a whole number >= 1, got {value!r}")


BUDGET = Budget()
"""The budget of the agent on the bus and of ``patrol run``."""
BATCH = 10
"""Random moves tried per step of the search (the best one is kept if it improves)."""
UNDONE_PENALTY = 3600.0
"""Seconds a target left undone weighs in a future's cost (more than any makespan it could save)."""
CLEAR = 2.0
"""Standard errors of the paired differences by which a failure-aware plan must beat the optimistic
one on the held-out futures to be sent instead (a gain within the noise is no gain; at 1, plans the
model found better lost in flight: paper scenario 2 took 854 s instead of 781)."""
NOMINAL_REGRET = 0.02
"""How much later a failure-aware plan may end than the optimistic one when nothing goes wrong (the
likeliest single future), as a share of its makespan: on MAV4-16 at a loss rate of 1 an hour, plans
the held-out check passed ended 9 % later in every future without a loss and gained nothing in the
others (the recourse model's re-plan after a loss is not the optimistic planner's)."""
MAX_FAILS = 30
"""Failed attempts drawn at most per target (at the highest probability, 0.95, a rare tail)."""
SCENARIOS = 8
"""Futures whose own optimistic plan (:func:`scenario_plans`) is a candidate, per request."""
SCENARIO_TIME = 0.1
"""Most seconds the optimistic planner takes for one of them."""


@dataclass(frozen=True)
class Futures:
    """``fails[f, j]``: failed attempts at target j before it succeeds in future f; ``lost[f, k]``: s
    from now until drone k is lost (inf: never)."""

    fails: np.ndarray
    lost: np.ndarray

    @classmethod
    def sample(cls, fail: Sequence[float], loss_rate: Sequence[float], n: int, seed: int | Sequence[int]) -> Futures:
        """``n`` futures for targets failing with probabilities ``fail`` and drones lost at ``loss_rate``
        per flight hour."""
        rng = np.random.default_rng(seed)
        p = np.asarray(fail, float)
        fails = np.minimum(rng.geometric(1.0 - p, size=(n, len(p))) - 1, MAX_FAILS)
        rate = np.asarray(loss_rate, float) / 3600.0
        draws = rng.exponential(1.0, size=(n, len(rate)))
        lost = np.where(rate > 0, draws / np.where(rate > 0, rate, 1.0), np.inf)
        return cls(fails.astype(int), lost)

    @property
    def certain(self) -> bool:
        """Nothing goes wrong in any of them."""
        return not self.fails.any() and not np.isfinite(self.lost).any()


class Recourse:
    """The time table as plain lists (one decision at a time, numpy is slower than floats), with the
    time to go round a target again after it failed on the diagonal."""

    def __init__(self, table: TimeTable, again: np.ndarray) -> None:
        self.table, self.again = table, again
        self.start = table.start.tolist()
        arc = table.arc.copy()
        for k in range(table.n_drones):
            np.fill_diagonal(arc[k], again[k])
        self.arc = arc.tolist()
        self.land = table.land.tolist()
        self.empty = table.empty.tolist()
        self.endurance = table.endurance.tolist()
        self.balls = table.balls.tolist()
        self.allowed = table.allowed.tolist()
        self.is_drop = table.is_drop.tolist()
        self.by_id = sorted(range(table.n_targets), key=lambda j: table.target_ids[j])
        """Target positions in id order: the order the reactive rule breaks ties in."""

    @classmethod
    def of(cls, problem: Problem, table: TimeTable) -> Recourse:
        """For ``table`` of ``problem``: the time from each target's end round to its start again."""
        ends = task_ends(problem)
        again = np.empty((table.n_drones, table.n_targets))
        for k, state in enumerate(problem.drones):
            drone = problem.mission.drone(state.id)
            again[k] = leg_times(ends, k, drone, problem.wind, ends.exit_x[k], ends.exit_y[k],
                                 ends.exit_course[k]) + ends.durations[k]
        return cls(table, again)


def fly(rc: Recourse, routes: Sequence[Sequence[int]], fails: Sequence[int],
        lost: Sequence[float]) -> tuple[float, int]:
    """(makespan from now, targets left undone) of ``routes`` in one future (module docstring)."""
    m = len(routes)
    pending = set(range(len(rc.by_id)))
    left = list(fails)
    queue = [list(r) for r in routes]
    at: list[int | None] = [None] * m
    balls = list(rc.balls)
    gone = [False] * m
    free = [0.0] * m  # when each drone's task under way ends
    holding: dict[int, float] = {}
    doing: set[int] = set()
    landed: list[float] = []
    events: list[tuple[float, int, int, int, bool]] = []  # (time, order, drone, task ended or -1, failed)
    seq = 0

    def push(t: float, k: int, j: int = -1, failed: bool = False) -> None:
        nonlocal seq
        seq += 1
        heapq.heappush(events, (t, seq, k, j, failed))

    def planned() -> set[int]:
        return {j for k in range(m) if not gone[k] for j in queue[k] if j in pending}

    def can(k: int, j: int) -> bool:
        return rc.allowed[k][j] and (balls[k] > 0 or not rc.is_drop[j])

    def rule(k: int, now: float, candidates: Sequence[int]) -> int | None:
        here = at[k]
        row = rc.start[k] if here is None else rc.arc[k][here]
        allowed = [can(k, j) for j in range(len(row))]
        return soonest(candidates, row, rc.land[k], allowed, rc.endurance[k] - now)

    def release(now: float) -> None:
        for k, since in sorted(holding.items()):
            push(max(since, now), k)
        holding.clear()

    def replan(now: float) -> None:
        """The online re-plan after a FAIL or a loss: the routes rebalanced (:func:`rebalance`)."""
        active = [k for k in range(m) if not gone[k]]
        for k in holding:
            free[k] = max(holding[k], now)
        routes = {k: [j for j in queue[k] if j in pending] for k in active}
        drops = {k: balls[k] - (at[k] in doing and rc.is_drop[at[k]]) for k in active}
        routed = {j for r in routes.values() for j in r}
        rebalance(rc, routes, {k: free[k] for k in active}, {k: at[k] for k in active}, drops,
                  [j for j in rc.by_id if j in pending and j not in routed])
        for k in active:
            queue[k] = routes[k]

    def land(k: int, now: float) -> None:
        gone[k] = True
        end = now + (rc.empty[k] if at[k] is None else rc.land[k][at[k]])
        if lost[k] >= end:
            landed.append(end)

    for k in range(m):
        push(0.0, k)
        if math.isfinite(lost[k]):
            push(lost[k], k, -2)
    while events:
        now, _, k, ended, failed = heapq.heappop(events)
        if gone[k]:
            continue
        if ended == -2:  # lost: its task goes back to pendings, the others may take it
            gone[k] = True
            holding.pop(k, None)
            task = at[k]
            if task is not None and task in doing:
                pending.add(task)
                doing.discard(task)
            replan(now)
            release(now)
            continue
        doing_k = at[k] if ended >= 0 else None
        if doing_k is not None:
            doing.discard(doing_k)
            if failed:
                pending.add(doing_k)
            elif rc.is_drop[doing_k]:
                balls[k] -= 1
        if failed:
            j = rule(k, now, [j for j in rc.by_id if j in pending])
        else:
            j = next((j for j in queue[k] if j in pending), None)
            if j is None:
                taken = planned()
                j = rule(k, now, [j for j in rc.by_id if j in pending and j not in taken])
                if j is None and any(can(k, i) for i in taken):
                    holding[k] = now
                    continue
        if j is None:
            land(k, now)
            if failed:
                replan(now)
                release(now)
            continue
        pending.discard(j)
        if j in queue[k]:
            queue[k].remove(j)
        end = now + (rc.start[k][j] if at[k] is None else rc.arc[k][at[k]][j])
        at[k], free[k] = j, end
        doing.add(j)
        fail_now = left[j] > 0
        if fail_now:
            left[j] -= 1
        push(end, k, j, fail_now)
        if failed:
            replan(now)
            release(now)
    for k, since in holding.items():
        if not gone[k]:
            land(k, since)
    return max(landed, default=0.0), len(pending | doing)


def rebalance(rc: Recourse, routes: dict[int, list[int]], free: Mapping[int, float], at: Mapping[int, int | None],
              balls: Mapping[int, int], unrouted: Sequence[int]) -> None:
    """The re-plan the deliberation makes after a FAIL or a loss, approximated cheaply, in place: each
    target no route holds goes where it ends the patrol soonest, then targets of the latest drone move
    to another drone (the best place, the payload and endurance allowing it) while that lowers the
    makespan. Drone k is free at ``free[k]`` (s from the request), after its task ``at[k]``."""
    def step(k: int, a: int | None, b: int | None) -> float:
        if b is None:
            return rc.empty[k] if a is None else rc.land[k][a]
        return rc.start[k][b] if a is None else rc.arc[k][a][b]

    def finish(k: int) -> float:
        t, here = free[k], at[k]
        for j in routes[k]:
            t += step(k, here, j)
            here = j
        return t + step(k, here, None)

    def fits(k: int, j: int) -> bool:
        return rc.allowed[k][j] and (not rc.is_drop[j] or sum(rc.is_drop[i] for i in routes[k]) < balls[k])

    def best_place(k: int, j: int, base: float) -> tuple[float, int]:
        """(the drone's new finish, the place) of ``j`` put in its best place in ``k``'s route."""
        r, here = routes[k], at[k]
        best, where = math.inf, 0
        for q in range(len(r) + 1):
            a = here if q == 0 else r[q - 1]
            b = r[q] if q < len(r) else None
            f = base + step(k, a, j) + step(k, j, b) - step(k, a, b)
            if f < best:
                best, where = f, q
        return best, where

    if not routes:
        return
    finishes = {k: finish(k) for k in routes}
    for j in unrouted:
        options = [(max([f, *(finishes[i] for i in routes if i != k)]), k, q, f)
                   for k in routes if fits(k, j) for f, q in [best_place(k, j, finishes[k])]
                   if f <= rc.endurance[k] + 1e-9]
        if options:
            _, k, q, f = min(options)
            routes[k].insert(q, j)
            finishes[k] = f
    for _ in range(len(rc.by_id)):
        late = max(finishes, key=finishes.__getitem__)
        makespan = finishes[late]
        r = routes[late]
        move = None
        for i, j in enumerate(r):
            a = at[late] if i == 0 else r[i - 1]
            b = r[i + 1] if i + 1 < len(r) else None
            without = makespan - step(late, a, j) - step(late, j, b) + step(late, a, b)
            for k in routes:
                if k == late or not fits(k, j):
                    continue
                f, q = best_place(k, j, finishes[k])
                if f > rc.endurance[k] + 1e-9:
                    continue
                value = max([without, f, *(finishes[o] for o in routes if o not in (late, k))])
                if value < makespan - 1e-9 and (move is None or value < move[0]):
                    move = (value, i, k, q, without, f)
        if move is None:
            return
        _, i, k, q, without, f = move
        routes[k].insert(q, r.pop(i))
        finishes[late], finishes[k] = without, f


def costs(rc: Recourse, routes: Sequence[Sequence[int]], futures: Futures) -> np.ndarray:
    """Per future: the makespan, plus ``UNDONE_PENALTY`` for each target left undone."""
    out = np.empty(len(futures.fails))
    for f, (fails, lost) in enumerate(zip(futures.fails.tolist(), futures.lost.tolist())):
        makespan, undone = fly(rc, routes, fails, lost)
        out[f] = makespan + UNDONE_PENALTY * undone
    return out


def objective(rc: Recourse, routes: Sequence[Sequence[int]], futures: Futures, quantile: float | None = None) -> float:
    """The mean cost over the futures, or its ``quantile`` (nearest rank, as :func:`patrol.stats.quantiles`)."""
    return _at(costs(rc, routes, futures), quantile)


def neighbour(routes: list[list[int]], rc: Recourse, rng: np.random.Generator) -> list[list[int]] | None:
    """A random relocation (to any place, in any route whose payload allows it) or swap of targets."""
    filled = [k for k, r in enumerate(routes) if r]
    if not filled:
        return None
    new = [list(r) for r in routes]
    a = int(rng.choice(filled))
    i = int(rng.integers(len(new[a])))
    t = new[a][i]
    b = int(rng.integers(len(new)))
    if rng.random() < 0.3 and new[b] and b != a:  # swap
        q = int(rng.integers(len(new[b])))
        u = new[b][q]
        if not (rc.allowed[b][t] and rc.allowed[a][u]):
            return None
        new[a][i], new[b][q] = u, t
    else:
        if not rc.allowed[b][t]:
            return None
        del new[a][i]
        new[b].insert(int(rng.integers(len(new[b]) + 1)), t)
    for k, r in enumerate(new):  # a route must stay within the drone's balls and endurance
        if sum(rc.is_drop[j] for j in r) > rc.balls[k] or rc.table.route_cost(k, r) > rc.endurance[k] + 1e-9:
            return None
    return new


def _at(costs: np.ndarray, quantile: float | None) -> float:
    if quantile is None:
        return float(costs.mean())
    s = np.sort(costs)
    return float(s[max(0, math.ceil(quantile * len(s)) - 1)])


def nominal(rc: Recourse, routes: Sequence[Sequence[int]]) -> float:
    """The makespan of ``routes`` when nothing fails and no drone is lost (the time table's)."""
    return max((rc.table.route_cost(k, list(r)) for k, r in enumerate(routes) if r), default=0.0)


def clearly_better(rc: Recourse, candidate: Sequence[Sequence[int]], incumbent: Sequence[Sequence[int]],
                   check: Futures, quantile: float | None = None) -> bool:
    """Whether ``candidate`` beats ``incumbent`` on ``check``, futures the search never saw (on its own
    futures the best of many candidates looks better than it is): at the mean, by more than ``CLEAR``
    standard errors of the paired differences; at a quantile, below it with the mean no worse; and
    never ending more than ``NOMINAL_REGRET`` later when nothing goes wrong."""
    if nominal(rc, candidate) > nominal(rc, incumbent) * (1.0 + NOMINAL_REGRET) + 1e-9:
        return False
    a, b = costs(rc, incumbent, check), costs(rc, candidate, check)
    gain = a - b
    if quantile is not None:
        return _at(b, quantile) < _at(a, quantile) and gain.mean() >= 0
    error = gain.std(ddof=1) / math.sqrt(len(gain)) if len(gain) > 1 else 0.0
    return bool(gain.mean() > max(1e-9, CLEAR * error))


def scenario_plans(rc: Recourse, futures: Futures, time_limit: float = SCENARIO_TIME) -> list[list[list[int]]]:
    """The optimistic planner's plan for each future as if it were known at take-off (each target's
    failed rounds added to its times): candidates that hedge where a real future needs it (a plan
    good in many futures is often the best plan of one of them). Losses are left out."""
    table, out = rc.table, []
    for fails in futures.fails:
        if not fails.any():
            continue
        extra = fails[None, :] * rc.again
        known = dataclasses.replace(table, start=table.start + extra, arc=table.arc + extra[:, None, :])
        plan = solve(known, "auto", time_limit=time_limit).plan
        if plan is not None:
            out.append(plan.indices(table))
    return out


def improve(rc: Recourse, routes: Sequence[Sequence[int]], futures: Futures, check: Futures,
            quantile: float | None = None, time_limit: float = math.inf, evaluations: int = EVALUATIONS,
            seed: int = 0, should_stop: Callable[[], bool] = lambda: False,
            candidates: Sequence[Sequence[Sequence[int]]] = ()) -> tuple[list[list[int]], float, float]:
    """(routes, their objective, the start's objective): the best of ``routes`` and ``candidates`` on
    ``futures``, then a descent from it, kept only if it is :func:`clearly_better` than ``routes`` on
    ``check`` (else ``routes`` and the start's objective)."""
    judged: dict[tuple[tuple[int, ...], ...], float] = {}

    def judge(candidate: Sequence[Sequence[int]]) -> float:
        """The objective of ``candidate``; one judged before is not flown again (from a plan that
        no move improves, the descent draws the same neighbours again and again: 3 in 4 on the
        default mission). The budget counts it all the same, so the search is the same."""
        key = tuple(tuple(r) for r in candidate)
        if key not in judged:
            judged[key] = objective(rc, candidate, futures, quantile)
        return judged[key]

    start_routes = [list(r) for r in routes]
    best = start_routes
    start = value = judge(best)
    if futures.certain:
        return best, value, start
    rng = np.random.default_rng(seed)
    ends = time.perf_counter() + time_limit
    used = 1
    for given in candidates:
        if used >= evaluations or time.perf_counter() >= ends or should_stop():
            break
        used += 1
        v = judge(given)
        if v < value - 1e-9:
            best, value = [list(r) for r in given], v
    while used < evaluations and time.perf_counter() < ends and not should_stop():
        step_best, step_value = None, value
        for _ in range(BATCH):
            candidate = neighbour(best, rc, rng)
            if candidate is None:
                continue
            used += 1
            v = judge(candidate)
            if v < step_value - 1e-9:
                step_best, step_value = candidate, v
            if used >= evaluations or time.perf_counter() >= ends:
                break
        if step_best is not None:
            best, value = step_best, step_value
    if best is start_routes or not clearly_better(rc, best, start_routes, check, quantile):
        return start_routes, start, start
    return best, value, start


def beliefs_for(table: TimeTable, fail: Mapping[str, float],
                loss: Mapping[int, float]) -> tuple[list[float], list[float]]:
    """The request's beliefs in the table's order (what a request leaves out is 0)."""
    return [fail.get(t, 0.0) for t in table.target_ids], [loss.get(d, 0.0) for d in table.drone_ids]

