"""FCA-SA's moves: one step evaluates a batch of proposals and applies the accepted ones.

A step of ``size`` proposals draws the number of cyclic exchanges among them (binomial with
probability ``chain``) and tries them one after the other on the plan the previous one left (a
rejected exchange would be proposed again unchanged, so the rest are dropped). The other
proposals are swaps, drawn from the plan as it then is: uniform, aimed at one of the longest legs,
or, while conflicts remain, the two UAVs of a conflicting pair. Each proposal has its own
Metropolis draw: accepted iff its energy rises by at most ``-T ln U``.

Swaps are filtered with numpy over the batch against the current plan (makespan from the three
longest legs, sum of squares, and the conflicts the swap could at best remove); of those that pass,
the first ones that share no UAV with an earlier one (at most max(``EXACT_MIN``, n / 4)) get their
exact conflict rows. These are then taken in proposal order, each judged against the plan with
the earlier taken ones applied: exact makespan from the sorted leg times, exact sum of squares,
and exact conflicts (the pairs between candidates, both on their new legs, are evaluated the
first time a second candidate is considered). The taken swaps are applied together, and
``trail`` lists the plan after each of them, so the caller's global and level bests see every
plan the step passed through.

A cyclic exchange that would be accepted but for the conflicts it creates is followed by a
greedy repair (swaps of a conflicting UAV with any other one that lower the energy without
raising the makespan) and accepted or undone as a whole. With ``local_repair`` and more than
``LOCAL_ABOVE`` conflicting UAVs, only the conflicts of the UAVs the exchange (and the repair so
far) moved are repaired: in a crowded plan (early, hot levels at n = 100) the other conflicts
made the repair cost several milliseconds per exchange for little gain. ``polish`` runs the same
greedy passes over every conflict (the caller uses it once the makespan is at its bound).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gcs.planner.bottleneck import augment_one
from gcs.planner.sa_energy import Energy
from gcs.planner.sa_state import SAState

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

Move = tuple[IntArray, IntArray]  # (UAVs, their new slots)

EXACT_MIN = 8  # candidates evaluated exactly per step: max(EXACT_MIN, n / 4)
LOCAL_ABOVE = 20  # repair="local": more conflicting UAVs, and only the exchange's are repaired
REPAIR_PASSES = 2  # greedy passes over the conflicting UAVs after a cyclic exchange


def propose_swaps(
    state: SAState, rng: np.random.Generator, size: int, focus: float
) -> tuple[IntArray, IntArray]:
    """``size`` swaps (i[b], j[b]), i != j: a share ``focus`` aimed (half of them, while
    conflicts remain, at a conflicting pair; the others at one of the longest legs), the rest
    uniform."""
    n = state.n
    draw = rng.random((3, size))
    i = (draw[1] * n).astype(np.intp)
    j = (draw[2] * (n - 1)).astype(np.intp)
    uncross = None
    if focus > 0:
        aimed = draw[0] < focus
        if state.conflicts > 0:
            uncross = draw[0] < 0.5 * focus
            aimed &= ~uncross
        count = int(np.count_nonzero(aimed))
        if count:
            # the bottleneck UAVs and the next longest legs, which become the bottleneck once
            # earlier candidates of the batch have shortened the longest
            ties = int(np.count_nonzero(state.times >= state.makespan))
            k = min(n, max(ties, -(-count // 4)))
            longest = np.argpartition(-state.times, k - 1)[:k] if k < n else state.rows
            i[aimed] = longest[(draw[1][aimed] * k).astype(np.intp)]
    j += j >= i
    if uncross is not None:
        count = int(np.count_nonzero(uncross))
        if count:
            rows = np.flatnonzero(state.degree)
            first = rows[(draw[1][uncross] * rows.size).astype(np.intp)]
            keys = (1.0 - rng.random((count, n))) * state.hit[first]
            i[uncross] = first
            j[uncross] = keys.argmax(axis=1)
    return i, j


def _disjoint(idx: IntArray, i: IntArray, j: IntArray, limit: int) -> IntArray:
    """The first ``limit`` candidates ``idx`` that share no UAV with an earlier one (in proposal
    order): only such candidates could be applied together, so only they are evaluated exactly.
    The scan stops as soon as every UAV some candidate has first is taken (the repair passes
    thousands of candidates, all of whose first UAVs are among a few conflicting ones)."""
    if idx.size <= 1:
        return idx
    firsts = i[idx].tolist()
    unseen = set(firsts)  # first UAVs not taken yet: none left, no later candidate can be kept
    seen: set[int] = set()
    keep: list[int] = []
    for b, u, v in zip(idx.tolist(), firsts, j[idx].tolist(), strict=True):
        if u not in seen and v not in seen:
            seen.add(u)
            seen.add(v)
            keep.append(b)
            unseen.discard(u)
            unseen.discard(v)
            if len(keep) == limit or not unseen:
                break
    return np.asarray(keep, dtype=np.intp)


def chain_move(state: SAState) -> Move | None:
    """Alternating cycle through a bottleneck UAV whose new legs are all below the makespan."""
    i = int(np.argmax(state.times))
    allowed = state.cost < state.makespan
    allowed[state.rows, state.perm] = True
    allowed[i, state.perm[i]] = False
    match_l = state.perm.copy()
    match_r = np.empty_like(match_l)
    match_r[match_l] = state.rows
    match_r[match_l[i]] = -1
    match_l[i] = -1
    found, _, _ = augment_one(allowed, match_l, match_r)
    if not found:
        return None
    rows = np.flatnonzero(match_l != state.perm)
    return rows, match_l[rows]


Trail = tuple[float, float, float, int, int]  # energy, makespan, sumsq, conflicts, source


class Mover:
    """Batched Metropolis steps on one state (see the module docstring).

    After a step, ``trail`` lists every plan the step passed through, in order (energy,
    makespan, sum of squares, conflicts, and a handle for ``perm_of``): the caller keeps its best
    plans from them, as a one-proposal-at-a-time search would from each accepted move.
    """

    def __init__(
        self,
        state: SAState,
        energy: Energy,
        rng: np.random.Generator,
        focus: float,
        chain: float,
        local_repair: bool = True,
        warm: float = math.inf,
    ) -> None:
        self.state = state
        self.energy = energy
        self.rng = rng
        self.focus = focus
        self.chain = chain
        self._chain: tuple[int, Move | None] = (-1, None)
        self.local_repair = local_repair
        self.warm = warm  # above it, no repair after an exchange in a crowded plan
        self._both_new: BoolArray | None = None  # pairs between a step's candidates, both moved
        self.version = 0  # bumped whenever the state changes (the cyclic exchange is cached)
        self.trail: list[Trail] = []
        self._sources: list[tuple[IntArray, IntArray, IntArray]] = []  # (base, rows, cols)

    def changed(self) -> None:
        self.version += 1

    def perm_of(self, entry: Trail) -> IntArray:
        """The permutation of a trail entry (a copy)."""
        base, rows, cols = self._sources[entry[4]]
        perm = base.copy()
        perm[rows] = cols
        return perm

    def _record(self, base: IntArray, rows: IntArray, cols: IntArray, values: Trail) -> None:
        self._sources.append((base, rows, cols))
        self.trail.append((*values[:4], len(self._sources) - 1))

    def step(self, size: int, temperatures: FloatArray, current: float) -> float | None:
        """Evaluate ``size`` proposals, proposal b at ``temperatures[b]``; the new energy if
        some were applied, else None."""
        state = self.state
        self.trail.clear()
        self._sources.clear()
        chains = int(self.rng.binomial(size, self.chain)) if self.chain > 0 else 0
        size -= chains
        for _ in range(chains):  # each on the plan the previous one left; a rejected one
            if not self._chain_step(float(temperatures[0]), current):  # would come back as is
                break
            self.changed()
            current = self.energy.energy(state.makespan, state.sumsq, state.conflicts)
        if size > 0 and self._swap_step(temperatures[chains:], current):
            self.changed()
            current = self.energy.energy(state.makespan, state.sumsq, state.conflicts)
        return current if self.trail else None

    def _chain_step(self, temperature: float, current: float) -> bool:
        """One cyclic exchange (with the uncrossing of the pairs it makes conflict)."""
        state = self.state
        if self._chain[0] != self.version:
            self._chain = (self.version, chain_move(state))
        slack = -temperature * math.log1p(-self.rng.random())
        move = self._chain[1]
        if move is None:
            return False
        rows, cols = move
        makespan, sumsq = state.move_costs(rows, cols)
        conflicts, hit = state.conflicts, None
        if state.checks:
            best_case = state.conflicts - state.involved(rows)
            if self.energy.energy(makespan, sumsq, best_case) - current > slack:
                return False
            hit, conflicts = state.move_hits(rows, cols)
        after = self.energy.energy(makespan, sumsq, conflicts)
        if after - current <= slack:
            base = state.perm.copy()
            state.apply(rows, cols, hit)
            self._record(base, rows, cols, (after, state.makespan, state.sumsq, conflicts, 0))
            return True
        if conflicts <= state.conflicts or (
            temperature > self.warm and np.count_nonzero(state.degree) > LOCAL_ABOVE
        ):  # (a hot, crowded plan: the repair costs milliseconds and changes little)
            return False
        # the exchange is good but for the conflicts it creates: uncross them, then judge both
        saved = state.snapshot()
        mark = len(self.trail)
        base = state.perm.copy()
        state.apply(rows, cols, hit)
        self._record(base, rows, cols, (after, state.makespan, state.sumsq, conflicts, 0))
        after = self._repair(after, saved[0])
        if after - current <= slack:
            return True
        state.restore(saved)
        del self.trail[mark:]
        return False

    def _swap_step(self, temperatures: FloatArray, current: float) -> bool:
        size = temperatures.size
        i, j = propose_swaps(self.state, self.rng, size, self.focus)
        slack = -temperatures * np.log1p(-self.rng.random(size))
        return self._try_swaps(i, j, slack, current)

    def polish(self, current: float, passes: int) -> float | None:
        """Greedy repair of every conflict at the current makespan; the new energy if some
        swaps were applied (``trail`` lists the plans), else None."""
        self.trail.clear()
        self._sources.clear()
        after = self._repair(current, None, passes)
        if not self.trail:
            return None
        self.changed()
        return after

    def _repair(
        self, current: float, before: IntArray | None, passes: int = REPAIR_PASSES
    ) -> float:
        """Greedy repair after a cyclic exchange: swaps of a conflicting UAV with any other UAV,
        in random order, each applied if it lowers the energy and keeps the makespan the exchange
        reached (``REPAIR_PASSES`` passes; uncrossing the conflicting pair itself would often
        just undo the exchange). Returns the energy afterwards."""
        state = self.state
        for _ in range(passes):
            if state.conflicts == 0:
                break
            conflicting = state.degree > 0
            if (
                self.local_repair
                and before is not None
                and np.count_nonzero(conflicting) > LOCAL_ABOVE
            ):
                # only the conflicts of the UAVs moved since ``before`` (the exchange's own)
                moved = state.perm != before
                conflicting &= moved | state.hit[moved].any(axis=0)
            bad = np.flatnonzero(conflicting)
            if bad.size == 0:
                break
            # swaps (bad[r], k), r-major: only those whose two new legs stay within the makespan
            # can keep it (bad[r] takes k's slot, k takes bad[r]'s)
            cost, perm, cap = state.cost, state.perm, state.makespan
            fits = cost[bad][:, perm] <= cap
            fits &= (cost[:, perm[bad]] <= cap).T
            fits[np.arange(bad.size), bad] = False  # not with itself
            keep = np.flatnonzero(fits)
            keep = keep[self.rng.permutation(keep.size)]
            i, j = bad[keep // state.n], keep % state.n
            zero = np.zeros(keep.size)
            if not self._try_swaps(i, j, zero, current, cap=state.makespan):
                break
            current = self.energy.energy(state.makespan, state.sumsq, state.conflicts)
        return current

    def _try_swaps(
        self, i: IntArray, j: IntArray, slack: FloatArray, current: float, cap: float = math.inf
    ) -> bool:
        """Metropolis on the swaps (i[b], j[b]) with the given slacks (see the module doc);
        none may take the makespan above ``cap``."""
        state = self.state
        makespan, sumsq, new_i, new_j, gain, involved = state.swap_costs(i, j)
        best_case = state.conflicts - involved
        ok = self.energy.energies(makespan, sumsq, best_case) - current <= slack
        if cap < math.inf:
            ok &= makespan <= cap
        idx = _disjoint(np.flatnonzero(ok), i, j, max(EXACT_MIN, state.n // 4))
        if idx.size == 0:
            return False
        i, j, slack = i[idx], j[idx], slack[idx]
        new_i, new_j, gain = new_i[idx], new_j[idx], gain[idx]
        uavs = np.empty(2 * idx.size, dtype=np.intp)
        uavs[0::2], uavs[1::2] = i, j
        slots = np.empty_like(uavs)
        slots[0::2], slots[1::2] = state.perm[j], state.perm[i]
        hits: BoolArray | None = None
        shift = [0] * idx.size
        self._both_new = None
        if state.checks:
            hits, conflicts, self._both_new = state.swap_hits(i, j, pairs=idx.size > 1)
            shift = (conflicts - state.conflicts).tolist()
        base = state.perm.copy()
        taken, values = self._sequential(
            uavs, slots, new_i, new_j, gain, shift, hits, slack, current, cap
        )
        if not taken:
            return False
        pick = np.empty(2 * len(taken), dtype=np.intp)
        pick[0::2] = 2 * np.asarray(taken)
        pick[1::2] = pick[0::2] + 1
        rows, cols = uavs[pick], slots[pick]
        hit = None
        if hits is not None:
            hit = hits[pick]
            if len(taken) > 1:  # moved pairs: both new (computed by _interplay for them all)
                assert self._both_new is not None
                hit[:, rows] = self._both_new[np.ix_(pick, pick)]
        state.apply(rows, cols, hit)
        for k, value in enumerate(values):
            self._record(base, rows[: 2 * k + 2], cols[: 2 * k + 2], value)
        return True

    def _sequential(
        self,
        uavs: IntArray,
        slots: IntArray,
        new_i: FloatArray,
        new_j: FloatArray,
        gain: FloatArray,
        shift: list[int],
        hits: BoolArray | None,
        slack: FloatArray,
        current: float,
        cap: float,
    ) -> tuple[list[int], list[Trail]]:
        """Metropolis on the candidates in proposal order, each against the plan with the
        earlier accepted ones applied (exact makespan, sum of squares and conflicts). Returns
        the accepted candidates and the plan after each."""
        state = self.state
        order = np.argsort(-state.times)
        desc = order.tolist()
        longest = state.times[order].tolist()
        n = len(desc)
        touched: set[int] = set()
        taken: list[int] = []
        values: list[Trail] = []
        top = -math.inf  # longest new leg of the accepted candidates
        sumsq, conflicts, energy, p = state.sumsq, state.conflicts, current, 0
        pairs = uavs.tolist()
        extra: list[list[int]] | None = None
        for b, (a, c, g, s) in enumerate(
            zip(new_i.tolist(), new_j.tolist(), gain.tolist(), slack.tolist(), strict=True)
        ):
            u, v = pairs[2 * b], pairs[2 * b + 1]
            q, rest = p, -math.inf
            while q < n:
                w = desc[q]
                if w != u and w != v and w not in touched:
                    rest = longest[q]
                    break
                q += 1
            makespan = max(top, a, c, rest)
            if makespan > cap:
                continue
            new_sumsq = max(sumsq + g, 0.0)
            new_conflicts = conflicts + shift[b]
            new_energy = self.energy.energy(makespan, new_sumsq, new_conflicts)
            if new_energy - energy > s:
                continue
            if taken and hits is not None:  # pairs with the UAVs of earlier accepted ones
                if extra is None:
                    extra = self._interplay(uavs, slots, hits).tolist()
                row = extra[b]
                new_conflicts += sum(row[t] for t in taken)
                new_energy = self.energy.energy(makespan, new_sumsq, new_conflicts)
                if new_energy - energy > s:
                    continue
            taken.append(b)
            touched.add(u)
            touched.add(v)
            top = max(top, a, c)
            sumsq, conflicts, energy = new_sumsq, new_conflicts, new_energy
            while p < n and desc[p] in touched:
                p += 1
            values.append(
                (energy, max(top, longest[p] if p < n else -math.inf), sumsq, conflicts, 0)
            )
        return taken, values

    def _interplay(self, uavs: IntArray, slots: IntArray, hits: BoolArray) -> IntArray:
        """extra[b, a]: conflicts candidate b adds (or removes) beyond its own count once
        candidate a is applied: pairs between their UAVs are both new, not new against old, and
        an old pair between them is removed only once."""
        state = self.state
        if self._both_new is None:
            self._both_new = state.pair_hits(uavs, slots, uavs, slots)
        both_new = self._both_new.view(np.int8)
        one_new = hits[:, uavs].view(np.int8)  # row candidate new, column candidate old
        old = state.hit[uavs][:, uavs].view(np.int8)
        pairs = both_new - one_new - one_new.T + old
        counts: IntArray = (
            pairs[0::2, 0::2] + pairs[0::2, 1::2] + pairs[1::2, 0::2] + pairs[1::2, 1::2]
        )
        return counts
