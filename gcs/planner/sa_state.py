"""FCA-SA's state: a permutation with its leg times, makespan, sum of squares and conflicts.

The conflict matrix ``hit[i, k]`` (UAVs i and k come closer than the safety distance on the
synchronised straight transition) is kept for the current permutation and updated for the rows a
move changes. Separations come from ``gcs.planner.sa_cpa.Kernel``, the operations of
``gcs.planner.collision.closest_approach_xyz`` (the kernel of the final conflict count) in the same
order on the same coordinate differences, so the annealer's count agrees with
``count_transition_conflicts`` to the last bit. Below ``TABLE_MAX_N`` UAVs every (UAV, slot) x
(UAV, slot) separation is computed once up front (n^4 pairs) and a conflict row is a table look-up;
above it rows are evaluated on demand.

Candidate swaps are evaluated in batches (numpy over the batch): the makespan without the two
swapped UAVs comes from the three longest legs, the sum of squares is updated incrementally, and
the exact conflict rows of the two UAVs are computed against everybody else's current leg (and
each other's new one).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.planner.collision import closest_approach_xyz, too_close
from gcs.planner.sa_cpa import Kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

TABLE_MAX_N = 20  # n^4 = 160 000 separations at most (a few ms, 160 kB)


class SAState:
    """Current permutation of the annealer and everything derived from it."""

    def __init__(
        self, cost: FloatArray, starts: FloatArray, slots: FloatArray, safety: float
    ) -> None:
        self.cost = cost
        self.n = cost.shape[0]
        self.rows = np.arange(self.n)
        self.safety = safety
        self.checks = safety > 0 and self.n > 1
        # legs[c, i, a]: coordinate c of slot a minus start i; gaps[c, i, k]: start i minus start k
        self.legs = np.stack([slots[None, :, c] - starts[:, None, c] for c in range(3)])
        self.gaps = np.stack([starts[:, None, c] - starts[None, :, c] for c in range(3)])
        self.flat_legs = self.legs.reshape(3, -1)
        self.kernel = Kernel(safety)
        self.table: BoolArray | None = None
        if self.checks and self.n <= TABLE_MAX_N:
            self.table = self._table()
        self.perm = np.arange(self.n)
        self.times = np.zeros(self.n)
        self.makespan = 0.0
        self.sumsq = 0.0
        self.hit = np.zeros((self.n, self.n), dtype=bool)
        self.degree = np.zeros(self.n, dtype=np.intp)
        self.conflicts = 0

    def _table(self) -> BoolArray:
        """Flat table: entry (i n + a) n^2 + k n + b says UAV i at slot a, k at b conflict."""
        n = self.n
        gaps = [g[:, None, :, None] for g in self.gaps]  # (i, 1, k, 1)
        u = [leg[:, :, None, None] - leg[None, None, :, :] for leg in self.legs]  # (i, a, k, b)
        w0 = [np.broadcast_to(g, (n, n, n, n)) for g in gaps]
        _, d = closest_approach_xyz(w0, u)
        hit = too_close(d, self.safety)
        hit[self.rows, :, self.rows, :] = False  # a UAV with itself
        return hit.reshape(-1)

    def pair_hits(
        self, rows: IntArray, row_slots: IntArray, cols: IntArray, col_slots: IntArray
    ) -> BoolArray:
        """hit[r, c]: UAV rows[r] flying to row_slots[r] and UAV cols[c] flying to col_slots[c]
        conflict. Shape (len(rows), len(cols))."""
        n = self.n
        if self.table is not None:
            base = (rows * n + row_slots) * (n * n)
            hits: BoolArray = self.table[np.add.outer(base, cols * n + col_slots)]
            return hits
        mine = self.flat_legs[:, rows * n + row_slots]  # (3, R)
        theirs = self.flat_legs[:, cols * n + col_slots]  # (3, C)
        u = self.kernel.scratch("u", (3, rows.size, cols.size))
        np.subtract(mine[:, :, None], theirs[:, None, :], out=u)
        w0 = self.gaps.reshape(3, -1)[:, np.add.outer(rows * n, cols)]
        hit = self.kernel.hits(w0, u)
        hit &= np.not_equal.outer(rows, cols)
        return hit

    def rows_hits(self, rows: IntArray, row_slots: IntArray, perm: IntArray) -> BoolArray:
        """``pair_hits`` of ``rows`` against every UAV, UAV k flying to ``perm[k]``."""
        if self.table is not None:
            return self.pair_hits(rows, row_slots, self.rows, perm)
        n = self.n
        mine = self.flat_legs[:, rows * n + row_slots]  # (3, R)
        theirs = self.flat_legs[:, self.rows * n + perm]  # (3, n)
        u = self.kernel.scratch("u", (3, rows.size, n))
        np.subtract(mine[:, :, None], theirs[:, None, :], out=u)
        w0 = self.kernel.scratch("w0", (3, rows.size, n))
        np.take(self.gaps, rows, axis=1, out=w0)
        hit = self.kernel.hits(w0, u)
        hit[np.arange(rows.size), rows] = False
        return hit

    def set(self, perm: IntArray) -> None:
        """Become ``perm``, recomputing everything."""
        self.perm = np.array(perm, dtype=np.intp)
        self.times = self.cost[self.rows, self.perm]
        self.makespan = float(self.times.max())
        self.sumsq = float(np.dot(self.times, self.times))
        if self.checks:
            self.hit = self.rows_hits(self.rows, self.perm, self.perm)
            self.degree = self.hit.sum(axis=1)
            self.conflicts = int(self.degree.sum()) // 2

    # --- batches of swaps ------------------------------------------------------------------

    def swap_costs(
        self, i: IntArray, j: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray]:
        """(makespan, sumsq, new time of i, new time of j, change of sumsq, conflicts involving
        i or j) if UAVs i[b] and j[b] exchanged their slots, for every b (nothing is applied).
        One-dimensional numpy only: on batches of a few dozen, broadcasting costs more than it
        computes."""
        n, flat = self.n, self.cost.reshape(-1)
        pi, pj = self.perm[i], self.perm[j]
        new_i = flat[i * n + pj]
        new_j = flat[j * n + pi]
        square = self.times * self.times
        gain = (new_i * new_i + new_j * new_j) - (square[i] + square[j])
        sumsq = np.maximum(self.sumsq + gain, 0.0)  # rounding when every leg is (nearly) 0
        makespan = np.maximum(np.maximum(new_i, new_j), self._max_without(i, j))
        involved = self.degree[i] + self.degree[j] - self.hit.reshape(-1)[i * n + j]
        return makespan, sumsq, new_i, new_j, gain, involved

    def _max_without(self, i: IntArray, j: IntArray) -> FloatArray:
        """Longest leg of the UAVs other than i[b] and j[b] (from the three longest legs)."""
        if self.n <= 2:
            return np.full(i.shape, -np.inf)
        top = np.argpartition(self.times, self.n - 3)[-3:]
        top = top[np.argsort(-self.times[top], kind="stable")].tolist()
        v0, v1, v2 = self.times[top].tolist()
        second = np.where((i != top[1]) & (j != top[1]), v1, v2)
        best: FloatArray = np.where((i != top[0]) & (j != top[0]), v0, second)
        return best

    def swap_hits(
        self, i: IntArray, j: IntArray, pairs: bool = False
    ) -> tuple[BoolArray, IntArray, BoolArray | None]:
        """Conflict rows of i[b] and j[b] after their swap, shape (2 B, n) (rows i0, j0, i1, ...),
        the conflict count after each swap, and with ``pairs`` (the UAVs must then be distinct)
        the conflicts between the moved UAVs all on their new legs, shape (2 B, 2 B): what
        ``pair_hits`` of the moved UAVs on their new slots gives, from the same kernel call
        (None from the look-up table, where ``pair_hits`` costs a look-up)."""
        n, b = self.n, i.size
        rows = np.empty(2 * b, dtype=np.intp)
        rows[0::2], rows[1::2] = i, j
        partner = np.empty_like(rows)
        partner[0::2], partner[1::2] = j, i
        mine = self.perm[partner]  # each row's new slot: its partner's
        at = np.arange(2 * b)
        both: BoolArray | None = None
        if self.table is not None:
            base = (rows * n + mine) * (n * n)
            key = np.add.outer(base, self.rows * n + self.perm)
            key[at, partner] = base + partner * n + self.perm[rows]
            hit = self.table[key]  # (``both`` is left to the caller: a look-up when needed)
        else:
            moved = self.flat_legs[:, rows * n + mine]  # (3, 2B)
            now = self.flat_legs[:, self.rows * n + self.perm]  # (3, n)
            width = n + 2 * b if pairs else n
            u = self.kernel.scratch("u", (3, 2 * b, width))
            np.subtract(moved[:, :, None], now[:, None, :], out=u[:, :, :n])
            u[:, at, partner] = moved - moved[:, at ^ 1]
            w0 = self.kernel.scratch("w0", (3, 2 * b, width))
            if pairs:
                w0[:, :, :n] = self.gaps[:, rows]
                np.subtract(moved[:, :, None], moved[:, None, :], out=u[:, :, n:])
                w0[:, :, n:] = w0[:, :, rows]
            else:
                np.take(self.gaps, rows, axis=1, out=w0)
            full = self.kernel.hits(w0, u)
            full[at, rows] = False
            hit = full[:, :n]
            if pairs:
                both = full[:, n:]
                both[at, at] = False
        per_row = hit.sum(axis=1)
        twice = hit[2 * np.arange(b), j]  # the pair (i, j) itself
        now_count = per_row[0::2] + per_row[1::2] - twice
        involved = self.degree[i] + self.degree[j] - self.hit.reshape(-1)[i * n + j]
        return hit, self.conflicts - involved + now_count, both

    # --- general moves (cyclic exchanges, jumps to a stored permutation) ---------------------

    def move_costs(self, rows: IntArray, cols: IntArray) -> tuple[float, float]:
        """(makespan, sumsq) if UAVs ``rows`` took slots ``cols``."""
        times = self.times.copy()
        times[rows] = self.cost[rows, cols]
        return float(times.max()), float(np.dot(times, times))

    def move_hits(self, rows: IntArray, cols: IntArray) -> tuple[BoolArray, int]:
        """Conflict rows of ``rows`` after they took ``cols`` (shape (len(rows), n)) and the
        conflict count after the move."""
        perm = self.perm.copy()
        perm[rows] = cols
        hit = self.rows_hits(rows, cols, perm)
        return hit, self.conflicts - self.involved(rows) + self.pairs_of(rows, hit)

    def involved(self, rows: IntArray) -> int:
        """Conflicting pairs (current permutation) with at least one UAV in ``rows``."""
        block = self.hit[rows]
        return int(block.sum()) - int(block[:, rows].sum()) // 2

    @staticmethod
    def pairs_of(rows: IntArray, hit: BoolArray) -> int:
        """Conflicting pairs with at least one UAV in ``rows``, given their rows ``hit``."""
        return int(hit.sum()) - int(hit[:, rows].sum()) // 2

    def apply(self, rows: IntArray, cols: IntArray, hit: BoolArray | None) -> None:
        """UAVs ``rows`` take slots ``cols``; ``hit`` are their conflict rows afterwards."""
        self.perm[rows] = cols
        self.times[rows] = self.cost[rows, cols]
        self.makespan = float(self.times.max())
        self.sumsq = float(np.dot(self.times, self.times))
        if self.checks and hit is not None:
            self.degree += hit.sum(axis=0) - self.hit[rows].sum(axis=0)
            self.hit[rows, :] = hit
            self.hit[:, rows] = hit.T
            self.degree[rows] = hit.sum(axis=1)
            self.conflicts = int(self.degree.sum()) // 2

    def snapshot(self) -> tuple[IntArray, FloatArray, BoolArray, IntArray, float, float, int]:
        return (
            self.perm.copy(),
            self.times.copy(),
            self.hit.copy(),
            self.degree.copy(),
            self.makespan,
            self.sumsq,
            self.conflicts,
        )

    def restore(
        self, saved: tuple[IntArray, FloatArray, BoolArray, IntArray, float, float, int]
    ) -> None:
        perm, times, hit, degree, self.makespan, self.sumsq, self.conflicts = saved
        self.perm, self.times, self.hit, self.degree = perm, times, hit, degree

    def move_to(self, perm: IntArray) -> None:
        """Become ``perm``, updating only the UAVs whose slot changes when they are few."""
        rows = np.flatnonzero(perm != self.perm)
        if rows.size * 4 > self.n:
            self.set(perm)
        elif rows.size:
            cols = perm[rows]
            hit = self.move_hits(rows, cols)[0] if self.checks else None
            self.apply(rows, cols, hit)
