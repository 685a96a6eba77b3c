"""The routes of a plan and the moves that change them, each evaluated at every place at once (numpy).

A min-max plan is decided on its critical route, the drone that lands last: :meth:`Plans.descend`
tries the moves of :data:`MOVES` -- or-opt within it, relocating strings of its targets into the
other routes, swapping its targets with theirs, exchanging its tail with theirs -- taking the best
move on the objective among those that bring it below its time without raising another route to
that time, until there is none. Every move's new route times come from prefix sums along the
routes, so one numpy expression prices a move at every place (:class:`Candidates`).
"""

from __future__ import annotations

from typing import NamedTuple
from collections.abc import Callable

import numpy as np

from ..timing import TimeTable
from .params import LNSParams

EPS = 1e-9


def _cumsum0(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Prefix sums with a leading 0: out[i] = x[:i].sum()."""
    shape = list(x.shape)
    shape[axis] = 1
    return np.concatenate([np.zeros(shape), np.cumsum(x, axis=axis)], axis=axis)


class Candidates(NamedTuple):
    """One move priced at every place it can be made (infinite times where it may not)."""

    critical_time: np.ndarray
    """The critical route's new time, per place."""
    other_time: np.ndarray
    """The other route's new time, per place (the critical route's again for a move within it)."""
    other: np.ndarray | None
    """The other route, per place; None for a move within the critical route."""
    build: Callable[[int], dict[int, list[int]]]
    """The new routes, by drone, of the move at one place (a flat index into the times)."""


class Plans:
    """The routes of one solution with their times (and balls), and the moves on them."""

    def __init__(self, table: TimeTable, nodes: np.ndarray, routes: list[list[int]], params: LNSParams):
        self.table, self.nodes, self.params = table, nodes, params
        self.routes = [list(r) for r in routes]
        self.costs = np.array([table.route_cost(k, r) for k, r in enumerate(routes)])
        self.drops = np.array([int(table.is_drop[r].sum()) if r else 0 for r in routes])

    def copy(self) -> Plans:
        other = object.__new__(Plans)
        other.table, other.nodes, other.params = self.table, self.nodes, self.params
        other.routes = [list(r) for r in self.routes]
        other.costs, other.drops = self.costs.copy(), self.drops.copy()
        return other

    @property
    def makespan(self) -> float:
        return float(self.costs.max(initial=0.0))

    def objective(self) -> float:
        return self.makespan + self.params.sum_weight * float(self.costs.mean()) if len(self.costs) else 0.0

    def better_than(self, other: Plans) -> bool:
        """Lower makespan, or the same and less total time (the incumbent's order)."""
        return self.makespan < other.makespan - EPS or (
            self.makespan <= other.makespan + EPS and self.costs.sum() < other.costs.sum() - EPS)

    def seq(self, k: int) -> np.ndarray:
        """Route k as nodes of :meth:`TimeTable.matrix`: start, targets, landing."""
        n = self.table.n_targets
        return np.array([n, *self.routes[k], n + 1])

    def _set(self, k: int, route: list[int]) -> None:
        self.routes[k] = route
        self.costs[k] = self.table.route_cost(k, route)
        self.drops[k] = int(self.table.is_drop[route].sum()) if route else 0

    def remove(self, k: int, start: int, length: int) -> list[int]:
        """Take targets start..start+length-1 out of route k (its time updated)."""
        route = self.routes[k]
        out = route[start:start + length]
        self._set(k, route[:start] + route[start + length:])
        return out

    def two_opt(self, k: int) -> None:
        """Reverse the best stretch of route k while that shortens it (asymmetric times allowed)."""
        mat = self.nodes[k]
        while len(self.routes[k]) >= 2:
            seq = self.seq(k)
            fwd, back = _cumsum0(mat[seq[:-1], seq[1:]]), _cumsum0(_backwards(mat[None], seq)[0])
            i, j = np.triu_indices(len(seq) - 2, 1)
            i, j = i + 1, j + 1  # reverse seq[i..j], both targets
            delta = (mat[seq[i - 1], seq[j]] + mat[seq[i], seq[j + 1]] - mat[seq[i - 1], seq[i]]
                     - mat[seq[j], seq[j + 1]] + (back[j] - back[i]) - (fwd[j] - fwd[i]))
            best = int(np.argmin(delta))
            if delta[best] > -EPS:
                return
            a, b = int(i[best]) - 1, int(j[best])
            self._set(k, self.routes[k][:a] + self.routes[k][a:b][::-1] + self.routes[k][b:])

    def polish(self, k: int) -> None:
        """2-opt and or-opt on route k until neither shortens it."""
        while True:
            self.two_opt(k)
            move = or_opt(self, k, None)
            if move is None:
                return
            i = int(np.argmin(move.critical_time))
            if move.critical_time[i] >= self.costs[k] - EPS:
                return
            self._set(k, move.build(i)[k])

    def insert(self, t: int, rng: np.random.Generator, ceiling: float | None = None) -> bool:
        """Put target t where the drone's new time is least, or, given a ``ceiling`` (the makespan
        before the ruin), where the detour is least, passing the ceiling heavily penalised; each
        place is skipped with probability ``params.blink`` (SISR's blinks). False if t fits nowhere."""
        table, matrices, params = self.table, self.nodes, self.params
        lengths = np.array([len(r) + 1 for r in self.routes])
        drone = np.repeat(np.arange(len(self.routes)), lengths)
        seq = [self.seq(k) for k in range(len(self.routes))]
        prev = np.concatenate([s[:-1] for s in seq])
        nxt = np.concatenate([s[1:] for s in seq])
        delta = matrices[drone, prev, t] + matrices[drone, t, nxt] - matrices[drone, prev, nxt]
        new = self.costs[drone] + delta
        ok = (table.allowed[drone, t] & (new <= table.endurance[drone] + EPS)
              & (~table.is_drop[t] | (self.drops[drone] < table.balls[drone])))
        if params.blink:
            ok &= rng.random(len(ok)) >= params.blink
        if not ok.any():
            return False
        if ceiling is None:
            score = new + params.detour_weight * delta
        else:
            score = delta + params.ceiling_penalty * np.maximum(0.0, new - ceiling)
        score = np.where(ok, score, np.inf)
        best = int(np.argmin(score))
        k = int(drone[best])
        position = best - int(lengths[:k].sum())
        self.routes[k].insert(position, t)
        self.costs[k] = new[best]
        self.drops[k] += int(table.is_drop[t])
        return True

    # -- the critical route's moves ----------------------------------------------------------------

    def descend(self, max_moves: int = 1000) -> int:
        """Make the best move of :meth:`best_move` while one lowers the critical route; moves made."""
        made = 0
        while made < max_moves:
            move = self.best_move()
            if move is None:
                break
            for k, route in move.items():
                self._set(k, route)
            made += 1
        return made

    def best_move(self) -> dict[int, list[int]] | None:
        """The new routes of the best move of :data:`MOVES` that brings the critical route below its
        time without raising another route to it; None if there is none.

        Moves are scored on the objective (makespan + a little of the mean time), so among moves
        that end the critical route's lead the cheapest in total time wins.
        """
        a = int(np.argmax(self.costs))
        if not self.routes[a]:
            return None
        others = [b for b in range(len(self.routes)) if b != a]
        ceiling = self.costs[a] - EPS
        rest = np.sort(np.delete(self.costs, a))[::-1]
        first, second = (rest[0] if len(rest) else 0.0), (rest[1] if len(rest) > 1 else 0.0)
        view = Others(self, others) if others else None
        weight = self.params.sum_weight
        best, best_score = None, np.inf
        for move in MOVES:
            found = move(self, a, view)
            if found is None:
                continue
            new_a, new_b, b = found.critical_time, found.other_time, found.other
            pair = np.maximum(new_a, new_b)
            if b is None:
                untouched = first
                delta_sum = new_a - self.costs[a]
            else:  # the makespan of the routes the move leaves alone
                untouched = np.where(self.costs[b] >= first, second, first)
                delta_sum = new_a + new_b - self.costs[a] - self.costs[b]
            score = np.maximum(pair, untouched) + weight * delta_sum / len(self.routes)
            score = np.where(pair < ceiling, score, np.inf)
            i = int(np.argmin(score))
            if score.flat[i] < best_score:
                best_score, best = float(score.flat[i]), (found.build, i)
        if best is None:
            return None
        build, i = best
        return build(i)


class Others:
    """Every route but the critical one, flattened: its places (arcs) and its targets, with the
    prefix and suffix sums the moves need."""

    def __init__(self, plans: Plans, others: list[int]):
        table, nd = plans.table, plans.nodes
        seqs = [plans.seq(b) for b in others]
        lengths = np.array([len(s) - 1 for s in seqs])
        first = np.cumsum(lengths) - lengths
        # Place p of route b: its arc from u (start or target p-1) to v (target p or landing).
        self.drone = np.repeat(np.array(others), lengths)
        self.u = np.concatenate([s[:-1] for s in seqs])
        self.v = np.concatenate([s[1:] for s in seqs])
        self.pos = np.concatenate([np.arange(n) for n in lengths])
        self.length = np.repeat(lengths - 1, lengths)
        self.head = _within(nd[self.drone, self.u, self.v], first, lengths)  # route b's time up to u
        is_target = self.v < table.n_targets
        vt = np.where(is_target, self.v, 0)
        self.head_drops = _within((is_target & table.is_drop[vt]).astype(int), first, lengths)
        self.tail_drops = plans.drops[self.drone] - self.head_drops
        # The other routes' targets, with the nodes before and after them (for swaps).
        self.t, self.tp = self.v[is_target], self.u[is_target]
        self.tn = np.concatenate([s[2:] for s in seqs])
        self.t_drone, self.t_pos = self.drone[is_target], self.pos[is_target]
        self._first, self._lengths, self._is_target, self._vt = first, lengths, is_target, vt
        self._table, self._nodes = table, nd

    def tail_under(self, k: int) -> np.ndarray:
        """Cost from v to the landing of each place's route, flown by drone k."""
        arcs = self._nodes[k, self.u, self.v]
        total = np.repeat(np.add.reduceat(arcs, self._first) if len(arcs) else arcs, self._lengths)
        return total - _within(arcs, self._first, self._lengths) - arcs

    def tail_bad(self, k: int) -> np.ndarray:
        """How many targets from v to the end of each place's route drone k may not do."""
        bad = (self._is_target & ~self._table.allowed[k, self._vt]).astype(int)
        total = np.repeat(np.add.reduceat(bad, self._first), self._lengths)
        return total - _within(bad, self._first, self._lengths)


# -- the moves of the descent, each priced at every place of the critical route a -------------------

def or_opt(plans: Plans, a: int, view: Others | None) -> Candidates | None:
    """Strings of targets of route a (of the lengths ``params.strings``) moved elsewhere in it,
    forwards or reversed."""
    route = plans.routes[a]
    la = len(route)
    s, e = _strings(la, la - 1, plans.params.strings)
    if not len(s):
        return None
    sa, mat = plans.seq(a), plans.nodes[a]
    fwd = _cumsum0(mat[sa[:-1], sa[1:]])
    back = _cumsum0(_backwards(mat[None], sa)[0])
    p = np.arange(la + 1)  # insert between sa[p] and sa[p + 1]
    u, v = sa[p], sa[p + 1]
    gain = fwd[e + 1] - fwd[s - 1] - mat[sa[s - 1], sa[e + 1]]
    news = []
    for reverse in (False, True):
        head, tail = (sa[e], sa[s]) if reverse else (sa[s], sa[e])
        inner = (back[e] - back[s]) if reverse else (fwd[e] - fwd[s])
        add = mat[u[None, :], head[:, None]] + inner[:, None] + mat[tail[:, None], v[None, :]] - mat[u, v][None, :]
        new = plans.costs[a] - gain[:, None] + add
        new[(p[None, :] >= s[:, None] - 1) & (p[None, :] <= e[:, None])] = np.inf  # its own place
        if reverse:
            new[s == e] = np.inf  # a single target reversed is itself
        news.append(new)
    new_a = np.stack(news)  # (direction, string, place)
    new_a[new_a > plans.table.endurance[a] + EPS] = np.inf

    def build(i: int) -> dict[int, list[int]]:
        reverse, string, pos = np.unravel_index(i, new_a.shape)
        start, length = int(s[string]) - 1, int(e[string] - s[string]) + 1
        moved = route[start:start + length]
        kept = route[:start] + route[start + length:]
        at = pos if pos < start else pos - length  # place pos of the route, in the kept one
        return {a: kept[:at] + (moved[::-1] if reverse else moved) + kept[at:]}

    return Candidates(new_a.ravel(), new_a.ravel(), None, build)


def relocate(plans: Plans, a: int, view: Others | None) -> Candidates | None:
    """A string of targets of route a (of the lengths ``params.strings``) into any place of another
    route, forwards or reversed."""
    if view is None:
        return None
    route = plans.routes[a]
    la = len(route)
    s, e = _strings(la, la, plans.params.strings)
    table, sa, nd = plans.table, plans.seq(a), plans.nodes
    mat = nd[a]
    fwd = _cumsum0(mat[sa[:-1], sa[1:]])
    new_a = plans.costs[a] - (fwd[e + 1] - fwd[s - 1] - mat[sa[s - 1], sa[e + 1]])
    # The string flown by each drone, forwards and backwards: (M, strings).
    on = _cumsum0(nd[:, sa[:-1], sa[1:]])
    back = _cumsum0(_backwards(nd, sa))
    d, u, v = view.drone, view.u, view.v
    targets = np.array(route)
    bad = _cumsum0((~table.allowed[:, targets]).astype(int))  # (M, la + 1)
    drops = _cumsum0(table.is_drop[targets].astype(int))
    fits = ((bad[:, e] - bad[:, s - 1])[d] == 0).T  # (strings, places)
    room = plans.drops[d][None, :] + (drops[e] - drops[s - 1])[:, None] <= table.balls[d][None, :]
    ok = fits & room & (new_a[:, None] <= table.endurance[a] + EPS)
    news = []
    for reverse in (False, True):
        head, tail = (sa[e], sa[s]) if reverse else (sa[s], sa[e])
        inner = ((back[:, e] - back[:, s]) if reverse else (on[:, e] - on[:, s]))[d].T
        new_b = (plans.costs[d] - nd[d, u, v])[None, :] + nd[d[None, :], u[None, :], head[:, None]] + inner \
            + nd[d[None, :], tail[:, None], v[None, :]]
        new_b = np.where(ok & (new_b <= table.endurance[d][None, :] + EPS), new_b, np.inf)
        if reverse:
            new_b[s == e] = np.inf  # a single target reversed is itself
        news.append(new_b)
    new_b = np.stack(news)  # (direction, string, place)
    full_a = np.broadcast_to(new_a[None, :, None], new_b.shape)

    def build(i: int) -> dict[int, list[int]]:
        reverse, string, place = np.unravel_index(i, new_b.shape)
        start, length = int(s[string]) - 1, int(e[string] - s[string]) + 1
        b, pos = int(d[place]), int(view.pos[place])
        moved = route[start:start + length]
        other = plans.routes[b]
        return {a: route[:start] + route[start + length:],
                b: other[:pos] + (moved[::-1] if reverse else moved) + other[pos:]}

    return Candidates(full_a.ravel(), new_b.ravel(), np.broadcast_to(d, new_b.shape).ravel(), build)


def swap(plans: Plans, a: int, view: Others | None) -> Candidates | None:
    """A target of route a and a target of another route trade places."""
    if view is None:
        return None
    table, route = plans.table, plans.routes[a]
    sa, mat = plans.seq(a), plans.nodes[a]
    i = np.arange(1, len(sa) - 1)
    x, xp, xn = sa[i], sa[i - 1], sa[i + 1]
    y, yp, yn, d = view.t, view.tp, view.tn, view.t_drone
    if len(y) == 0:
        return None
    new_a = ((plans.costs[a] - mat[xp, x] - mat[x, xn])[:, None] + mat[xp[:, None], y[None, :]]
             + mat[y[None, :], xn[:, None]])
    nd = plans.nodes
    new_b = ((plans.costs[d] - nd[d, yp, y] - nd[d, y, yn])[None, :] + nd[d[None, :], yp[None, :], x[:, None]]
             + nd[d[None, :], x[:, None], yn[None, :]])
    dx, dy = table.is_drop[x].astype(int), table.is_drop[y].astype(int)
    ok = (table.allowed[a, y][None, :] & table.allowed[d[None, :], x[:, None]]
          & (plans.drops[a] - dx[:, None] + dy[None, :] <= table.balls[a])
          & (plans.drops[d][None, :] - dy[None, :] + dx[:, None] <= table.balls[d][None, :])
          & (new_a <= table.endurance[a] + EPS) & (new_b <= table.endurance[d][None, :] + EPS))
    new_a = np.where(ok, new_a, np.inf)

    def build(k: int) -> dict[int, list[int]]:
        ia, ib = divmod(k, len(y))
        b, pos = int(d[ib]), int(view.t_pos[ib])
        mine, other = list(route), list(plans.routes[b])
        mine[ia], other[pos] = other[pos], mine[ia]
        return {a: mine, b: other}

    return Candidates(new_a.ravel(), new_b.ravel(), np.broadcast_to(d[None, :], new_b.shape).ravel(), build)


def exchange_tails(plans: Plans, a: int, view: Others | None) -> Candidates | None:
    """2-opt*: route a keeps its first targets and takes another route's last ones, and back."""
    if view is None:
        return None
    table, route = plans.table, plans.routes[a]
    sa, mat, nd = plans.seq(a), plans.nodes[a], plans.nodes
    la = len(route)
    d, u, v = view.drone, view.u, view.v
    # Route a cut after sa[i], i = 0..la: its head under a, its tail under every drone.
    head_a = _cumsum0(mat[sa[:-1], sa[1:]])[: la + 1]
    on = _cumsum0(nd[:, sa[:-1], sa[1:]])
    tail_on = on[:, -1:] - on  # (M, la + 2): cost from sa[i] to the landing under each drone
    targets = np.array(route, dtype=int)
    bad_a = _cumsum0((~table.allowed[:, targets]).astype(int))  # (M, la + 1)
    drop_a = _cumsum0(table.is_drop[targets].astype(int))
    i = np.arange(la + 1)
    # a's new time: its head, the arc to the other route's tail, that tail under a.
    new_a = head_a[:, None] + mat[sa[i][:, None], v[None, :]] + view.tail_under(a)[None, :]
    new_b = (view.head[None, :] + nd[d[None, :], u[None, :], sa[i + 1][:, None]]
             + tail_on[d[None, :], (i + 1)[:, None]])
    bad_b_tail = bad_a[d[None, :], la] - bad_a[d[None, :], i[:, None]]
    drops_a_new = drop_a[i][:, None] + view.tail_drops[None, :]
    drops_b_new = view.head_drops[None, :] + (drop_a[la] - drop_a[i])[:, None]
    ok = ((view.tail_bad(a)[None, :] == 0) & (bad_b_tail == 0)
          & (drops_a_new <= table.balls[a]) & (drops_b_new <= table.balls[d][None, :])
          & (new_a <= table.endurance[a] + EPS) & (new_b <= table.endurance[d][None, :] + EPS))
    ok &= ~((i[:, None] == la) & (view.pos[None, :] == view.length[None, :]))  # nothing exchanged
    new_a = np.where(ok, new_a, np.inf)

    def build(k: int) -> dict[int, list[int]]:
        cut_a, place = divmod(k, len(u))
        b, cut_b = int(d[place]), int(view.pos[place])
        other = plans.routes[b]
        return {a: route[:cut_a] + other[cut_b:], b: other[:cut_b] + route[cut_a:]}

    return Candidates(new_a.ravel(), new_b.ravel(), np.broadcast_to(d[None, :], new_b.shape).ravel(), build)


Move = Callable[[Plans, int, Others | None], Candidates | None]
"""A move of the descent: (plans, the critical route, the other routes or None if there are none)."""
MOVES: tuple[Move, ...] = (or_opt, relocate, swap, exchange_tails)
"""The moves :meth:`Plans.descend` tries, in this order (the first of equal scores wins)."""


def _strings(size: int, longest: int, lengths: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """First and last places (1-based, as in the route's node sequence) of every string of
    ``lengths`` targets, ``longest`` at most, in a route of ``size`` targets."""
    lengths = tuple(length for length in lengths if length <= min(size, longest))
    if not lengths:
        return np.zeros(0, int), np.zeros(0, int)
    s = np.concatenate([np.arange(1, size - length + 2) for length in lengths])
    e = s + np.concatenate([np.full(size - length + 1, length - 1) for length in lengths])
    return s, e


def _within(x: np.ndarray, first: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Exclusive prefix sums of x restarted at each group (groups given by first index, length)."""
    c = np.cumsum(x) - x
    return c - np.repeat(c[first], lengths)


def _backwards(nodes: np.ndarray, seq: np.ndarray) -> np.ndarray:
    """(M, len - 1) each drone's time of each arc of ``seq`` flown the other way; 0 for the arcs
    from the start and to the landing, which are never reversed."""
    out = nodes[:, seq[1:], seq[:-1]]
    out[:, [0, -1]] = 0.0
    return out
