"""Exact bottleneck (min-max) assignment: threshold search over a Hopcroft-Karp matching.

The bottleneck value b* of a square cost matrix is the smallest threshold t such that the
bipartite graph of the entries ``cost <= t`` has a perfect matching. It is one of the matrix
entries and at least the lower bound ``max(max_i min_j c_ij, max_j min_i c_ij)`` (every row and
every column needs one edge).

Search: test the lower bound first (on geometric instances it often is b*). When a threshold t
fails, the maximum matching leaves a Hall witness: the rows S reachable from the unmatched rows
by alternating paths, whose allowed columns N(S) are fewer than S. No perfect matching exists
below the cheapest edge leaving S towards a column outside N(S), so that entry is a new, exact
lower bound (and the next threshold to test: if it succeeds, it is b*). After a few such jumps
the search gallops over the sorted entries above the bound and bisects the last gap, tightening
the lower end with the Hall bound of every failed test.

Each feasibility test is warm-started from the maximum matching of the largest infeasible
threshold (its edges stay valid at any higher threshold). A test grows the matching with
Hopcroft-Karp phases (vectorised breadth-first layering, depth-first augmentation that marks dead
ends) while many rows are unmatched, then with single augmenting-path searches whose layers are
whole numpy frontiers. (scipy's ``maximum_bipartite_matching`` is not used: it can take
exponential time on some layered graphs.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

_DEAD = -2
_FEW_FREE = 64  # below this many unmatched rows, augment one path at a time
_HALL_JUMPS = 3  # exact lower-bound jumps before galloping over the sorted entries


def max_matching(
    allowed: BoolArray, match_l: IntArray, match_r: IntArray
) -> tuple[int, BoolArray, BoolArray]:
    """Grow ``match_l``/``match_r`` (in place) into a maximum matching of ``allowed``.

    ``allowed[u, v]`` says whether left vertex u may take right vertex v; ``match_l[u]`` is the
    right vertex of u or -1, ``match_r`` the inverse. The given matching must use allowed edges
    only. Returns the size of the maximum matching and the Hall witness (S, N(S)) as boolean
    masks: the left vertices reachable from the unmatched ones by alternating paths, and their
    allowed right vertices (all empty when the matching covers every left vertex).
    """
    while True:
        free = np.flatnonzero(match_l < 0)
        if free.size <= _FEW_FREE or not _hopcroft_karp_phase(allowed, match_l, match_r, free):
            break
    while True:
        found, rows, cols = augment_one(allowed, match_l, match_r)
        if not found:
            return int(np.count_nonzero(match_l >= 0)), rows, cols


def augment_one(
    allowed: BoolArray, match_l: IntArray, match_r: IntArray
) -> tuple[bool, BoolArray, BoolArray]:
    """One augmenting path by breadth-first search from all unmatched rows at once."""
    n_left, n_right = allowed.shape
    row_seen = np.zeros(n_left, dtype=bool)
    col_seen = np.zeros(n_right, dtype=bool)
    frontier = np.flatnonzero(match_l < 0)
    if frontier.size == 0:
        return False, row_seen, col_seen
    row_seen[frontier] = True
    parent = np.full(n_right, -1, dtype=np.intp)
    while frontier.size:
        sub = allowed[frontier] & ~col_seen
        cols = np.flatnonzero(sub.any(axis=0))
        if cols.size == 0:
            break
        parent[cols] = frontier[sub[:, cols].argmax(axis=0)]
        col_seen[cols] = True
        owners = match_r[cols]
        open_cols = cols[owners < 0]
        if open_cols.size:
            v = int(open_cols[0])
            while True:
                u = int(parent[v])
                previous = int(match_l[u])
                match_l[u] = v
                match_r[v] = u
                if previous < 0:
                    return True, row_seen, col_seen
                v = previous
        # a matched column's owner is reached only through that column: never seen before
        frontier = owners
        row_seen[frontier] = True
    return False, row_seen, col_seen


def _hopcroft_karp_phase(
    allowed: BoolArray, match_l: IntArray, match_r: IntArray, free: IntArray
) -> bool:
    """One Hopcroft-Karp phase: shortest vertex-disjoint augmenting paths. False if none."""
    n_left = allowed.shape[0]
    layer = np.full(n_left, -1, dtype=np.intp)
    layer[free] = 0
    col_seen = np.zeros(allowed.shape[1], dtype=bool)
    frontier = free
    depth = 0
    limit = -1
    while frontier.size:
        cols = np.flatnonzero(allowed[frontier].any(axis=0) & ~col_seen)
        if cols.size == 0:
            break
        col_seen[cols] = True
        owners = match_r[cols]
        if np.any(owners < 0):
            limit = depth
            break
        frontier = owners
        depth += 1
        layer[frontier] = depth
    if limit < 0:
        return False
    return _augment_layered(allowed, match_l, match_r, layer, limit, free.tolist()) > 0


def _augment_layered(
    allowed: BoolArray,
    match_l: IntArray,
    match_r: IntArray,
    layer: IntArray,
    limit: int,
    roots: list[int],
) -> int:
    """Vertex-disjoint augmenting paths along the BFS layers (iterative DFS, dead ends marked)."""
    candidates: dict[int, list[int]] = {}
    cursor: dict[int, int] = {}

    def cands(u: int) -> list[int]:
        c = candidates.get(u)
        if c is None:
            cols = np.flatnonzero(allowed[u])
            owners = match_r[cols]
            if layer[u] == limit:
                keep = owners < 0
            else:
                keep = owners >= 0
                keep[keep] = layer[owners[keep]] == layer[u] + 1
            c = cols[keep].tolist()
            candidates[u] = c
            cursor[u] = 0
        return c

    augmented = 0
    for root in roots:
        path_u = [root]
        path_v: list[int] = []
        while path_u:
            u = path_u[-1]
            c = cands(u)
            i = cursor[u]
            nxt = -1
            done = False
            while i < len(c):
                v = c[i]
                i += 1
                w = int(match_r[v])
                if w < 0:
                    if layer[u] == limit:
                        path_v.append(v)
                        done = True
                        break
                elif layer[w] == layer[u] + 1:
                    path_v.append(v)
                    nxt = w
                    break
            cursor[u] = i
            if done:
                for uu, vv in zip(path_u, path_v, strict=True):
                    match_l[uu] = vv
                    match_r[vv] = uu
                augmented += 1
                break
            if nxt >= 0:
                path_u.append(nxt)
            else:
                layer[u] = _DEAD
                path_u.pop()
                if path_v:
                    path_v.pop()
    return augmented


def greedy_matching(
    cost: FloatArray, allowed: BoolArray, match_l: IntArray, match_r: IntArray, rounds: int = 6
) -> None:
    """Vectorised greedy start (in place): each unmatched row proposes its cheapest allowed
    unmatched column, each column takes its cheapest proposer; a few rounds."""
    for _ in range(rounds):
        rows = np.flatnonzero(match_l < 0)
        cols = np.flatnonzero(match_r < 0)
        if rows.size == 0:
            return
        if rows.size == cost.shape[0] and cols.size == cost.shape[1]:
            sub = np.where(allowed, cost, np.inf)
        else:
            sub = np.where(allowed[rows][:, cols], cost[rows][:, cols], np.inf)
        pick = sub.argmin(axis=1)
        value = sub[np.arange(rows.size), pick]
        ok = np.isfinite(value)
        rows, pick, value = rows[ok], cols[pick[ok]], value[ok]
        if rows.size == 0:
            return
        order = np.lexsort((value, pick))
        first = np.ones(order.size, dtype=bool)
        first[1:] = pick[order][1:] != pick[order][:-1]
        won = order[first]
        match_l[rows[won]] = pick[won]
        match_r[pick[won]] = rows[won]
        if won.size * 20 < rows.size:
            return


@dataclass(frozen=True)
class BottleneckSolution:
    value: float  # b*: the smallest achievable maximum cost
    perm: IntArray  # perm[i] = column of row i, every cost[i, perm[i]] <= value
    tests: int  # number of matching feasibility tests


def lower_bound(cost: FloatArray) -> float:
    """max(max_i min_j c_ij, max_j min_i c_ij): no assignment has a smaller maximum."""
    return float(max(cost.min(axis=1).max(), cost.min(axis=0).max()))


class _Search:
    """Feasibility tests at increasing thresholds, sharing the warm-start matching."""

    def __init__(self, cost: FloatArray) -> None:
        n = cost.shape[0]
        self.cost = cost
        self.n = n
        self.base_l = np.full(n, -1, dtype=np.intp)
        self.base_r = np.full(n, -1, dtype=np.intp)
        self.tests = 0
        self.bound = lower_bound(cost)  # exact lower bound on b*

    def test(self, threshold: float) -> IntArray | None:
        """Perfect matching of the entries <= threshold, or None (and tighten the bound)."""
        self.tests += 1
        ml, mr = self.base_l.copy(), self.base_r.copy()
        allowed = self.cost <= threshold
        if self.tests == 1:
            greedy_matching(self.cost, allowed, ml, mr)
        size, rows, cols = max_matching(allowed, ml, mr)
        if size == self.n:
            return ml
        self.base_l, self.base_r = ml, mr
        hall = float(self.cost[np.ix_(rows, ~cols)].min())
        self.bound = max(self.bound, hall)
        return None


def bottleneck_assignment(cost: FloatArray) -> BottleneckSolution:
    """Exact min-max assignment of a square, finite cost matrix."""
    if cost.ndim != 2 or cost.shape[0] != cost.shape[1] or cost.shape[0] == 0:
        raise ValueError(f"cost must be a non-empty square matrix, got shape {cost.shape}")
    search = _Search(cost)
    for _ in range(_HALL_JUMPS + 1):
        threshold = search.bound
        perm = search.test(threshold)
        if perm is not None:  # the threshold is a lower bound: it is b*
            return BottleneckSolution(threshold, perm, search.tests)
    # gallop in value above the bound, then bisect the sorted entries of the last gap
    first = lower_bound(cost)
    step = max(search.bound - first, 1e-9 * max(abs(search.bound), 1.0))
    top = float(cost.max())
    while True:
        threshold = min(search.bound + step, top)
        best = search.test(threshold)
        if best is not None:
            break
        step *= 2.0
    entries = np.unique(cost[(cost >= search.bound) & (cost <= threshold)])
    lo = 0  # b* is in entries[lo..hi]
    hi = entries.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        perm = search.test(float(entries[mid]))
        if perm is not None:
            hi, best = mid, perm
        else:
            lo = int(np.searchsorted(entries, search.bound))
    return BottleneckSolution(float(entries[hi]), best, search.tests)
