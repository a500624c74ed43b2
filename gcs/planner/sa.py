"""FCA-SA: the paper's simulated annealing over the assignment permutation, its bugs fixed.

Schedule (paper, Table 1): T0 = 1000, Tf = 1, T <- 0.95 T, looping while T > Tf (the paper
prints ``temperature <= final``, which never runs): 135 temperature levels. Neighbourhood: swap
the slots of two UAVs. Perturbation: when the global best has not improved for ``stall``
proposals, split the permutation at a random point and swap the two parts. Global best (what is
returned; it starts as the initial permutation, so the result is never worse than the start) and
local best (the best state of a temperature level, from which the next level continues).

Fitness (what the caller compares): makespan + 1000 x violations, where the violations are the
permutation-independent ones passed in (``fixed_violations``: e.g. a point outside the arena),
one per limit the makespan exceeds (``limits``: time limit, endurance), and one per pair of UAVs
closer than ``safety`` on the synchronised straight transition (exact closest approach,
``gcs.planner.collision.closest_approach``, updated incrementally for the UAVs a move changes).

Choices beyond the paper, each needed for the defaults to find the optimum (the paper's loop
taken literally is optimal on 1 of 30 instances at n = 10):

- Energy unit. The paper gives no unit for its temperatures. The energy is measured in
  thousandths of a reference makespan (a lower bound of the optimum), so T = 1000 accepts a move
  that doubles the makespan with probability 1/e and T = 1 one that worsens it by 0.1%: the
  schedule spans the scale of the problem, whatever the speeds and distances.
- Focused moves. A makespan is flat (only the longest leg counts), so with probability ``focus``
  a swap involves a bottleneck UAV (longest leg) and a random one, or, while conflicts remain,
  the two UAVs of a conflicting pair (which uncrosses their legs).
- Cyclic exchange. With probability ``chain`` the move is an alternating cycle through a
  bottleneck UAV: it takes a slot with a shorter leg, that slot's UAV takes another, ... until
  one takes the freed slot, every new leg shorter than the makespan (one augmenting-path search,
  ``gcs.planner.bottleneck.augment_one``). Swaps alone stall in local optima that need such
  longer cycles (seen at n = 50).
- Soft conflicts in the energy. The energy charges ``conflict_weight`` reference makespans per
  conflict instead of the fitness's 1000 s, so that the chain can pass through a conflicting
  state and uncross it afterwards; the global best is still ranked by the fitness.
- Tie-break. ``tie_weight`` x the RMS leg time is added to the energy, so that moves shortening
  non-critical legs are rewarded instead of a random walk on the plateau; among equal fitness
  the global best keeps the lower sum of squares.
- Proposals per temperature default to ``max(30, 8 n)``, ``stall`` to 20 levels' worth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.planner.bottleneck import augment_one
from gcs.planner.collision import closest_approach, too_close

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

PENALTY = 1000.0


def _is_number(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


@dataclass(frozen=True)
class SAParams:
    """Settings of FCA-SA (``None`` = a default that depends on n)."""

    t0: float = 1000.0
    tf: float = 1.0
    cooling: float = 0.95
    iters: int | None = None  # proposals per temperature level
    stall: int | None = None  # proposals without a new global best before a perturbation
    focus: float = 0.5  # probability of a swap aimed at the bottleneck or a conflicting pair
    chain: float = 0.05  # probability of a cyclic exchange through a bottleneck UAV
    tie_weight: float = 0.05  # weight of the RMS leg time in the energy
    conflict_weight: float = 0.1  # energy of one conflict, in reference makespans

    def __post_init__(self) -> None:
        for name in ("t0", "tf"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if self.tf >= self.t0:
            raise ValueError(f"tf must be below t0, got t0={self.t0!r} and tf={self.tf!r}")
        if not _is_number(self.cooling) or not 0.0 < self.cooling < 1.0:
            raise ValueError(f"cooling must be in (0, 1), got {self.cooling!r}")
        for name in ("iters", "stall"):
            value = getattr(self, name)
            if value is not None and (
                not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1
            ):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("focus", "chain"):
            value = getattr(self, name)
            if not _is_number(value) or not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        for name in ("tie_weight", "conflict_weight"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")

    def levels(self) -> int:
        """Number of temperature levels: the k with T0 * cooling^k > Tf."""
        k, t = 0, self.t0
        while t > self.tf:
            k += 1
            t *= self.cooling
        return k

    def proposals(self, n: int) -> int:
        return int(self.iters) if self.iters is not None else max(30, 8 * n)

    def stall_limit(self, n: int) -> int:
        return int(self.stall) if self.stall is not None else 20 * self.proposals(n)


@dataclass(frozen=True)
class SAOutcome:
    perm: IntArray
    fitness: float
    iterations: int  # proposals evaluated
    perturbations: int


class _State:
    """A permutation with its leg times, makespan, sum of squares and conflict matrix."""

    def __init__(
        self, cost: FloatArray, starts: FloatArray, slots: FloatArray, safety: float
    ) -> None:
        self.cost = cost
        self.starts = starts
        self.slots = slots
        self.safety = safety
        self.n = cost.shape[0]
        self.rows = np.arange(self.n)
        self.w0 = starts[:, None, :] - starts[None, :, :] if safety > 0 else None

    def set(self, perm: IntArray) -> None:
        self.perm = perm.copy()
        self.times = self.cost[self.rows, self.perm]
        self.makespan = float(self.times.max())
        self.sumsq = float(np.dot(self.times, self.times))
        self.delta = self.slots[self.perm] - self.starts
        self.conflicts = 0
        if self.w0 is not None:
            _, d = closest_approach(self.w0, self.delta[:, None, :] - self.delta[None, :, :])
            self.hit = too_close(d, self.safety)
            np.fill_diagonal(self.hit, False)
            self.degree = self.hit.sum(axis=1)  # conflicts of each UAV
            self.conflicts = int(self.degree.sum()) // 2

    def move_to(self, perm: IntArray) -> None:
        """Become ``perm``, updating only the UAVs whose slot changes when they are few."""
        rows = np.flatnonzero(perm != self.perm)
        if rows.size * 4 > self.n:
            self.set(perm)
            return
        if rows.size == 0:
            return
        cols = perm[rows]
        makespan, sumsq, new_times = self.cheap(rows, cols)
        conflicts, hit = self.conflicts, None
        if self.w0 is not None:
            conflicts, hit = self.conflict_rows(rows, cols, self.involved(rows))
        self.apply(rows, cols, new_times, makespan, sumsq, conflicts, hit)

    def cheap(self, rows: IntArray, cols: IntArray) -> tuple[float, float, FloatArray]:
        """Makespan and sum of squares if UAVs ``rows`` took slots ``cols`` (not applied)."""
        old = self.times[rows]
        new = self.cost[rows, cols]
        if old.max() < self.makespan:
            makespan = max(self.makespan, float(new.max()))
        else:
            self.times[rows] = new
            makespan = float(self.times.max())
            self.times[rows] = old
        # incremental: rounding can take it a hair below 0 when every leg is (nearly) 0
        sumsq = max(self.sumsq - float(np.dot(old, old)) + float(np.dot(new, new)), 0.0)
        return makespan, sumsq, new

    def involved(self, rows: IntArray) -> int:
        """Conflicting pairs with at least one UAV in ``rows``."""
        block = self.hit[rows]
        return int(block.sum()) - int(block[:, rows].sum()) // 2

    def conflict_rows(self, rows: IntArray, cols: IntArray, involved: int) -> tuple[int, BoolArray]:
        """Conflict count and the conflict rows of ``rows`` if they took ``cols``."""
        assert self.w0 is not None
        moved = self.slots[cols] - self.starts[rows]
        u = moved[:, None, :] - self.delta[None, :, :]
        u[:, rows] = moved[:, None, :] - moved[None, :, :]
        _, d = closest_approach(self.w0[rows], u)
        hit = too_close(d, self.safety)
        hit[np.arange(rows.size), rows] = False
        now = int(hit.sum()) - int(hit[:, rows].sum()) // 2
        return self.conflicts - involved + now, hit

    def apply(
        self,
        rows: IntArray,
        cols: IntArray,
        new_times: FloatArray,
        makespan: float,
        sumsq: float,
        conflicts: int,
        hit: BoolArray | None,
    ) -> None:
        self.perm[rows] = cols
        self.times[rows] = new_times
        self.delta[rows] = self.slots[cols] - self.starts[rows]
        self.makespan = makespan
        self.sumsq = sumsq
        if hit is not None:
            self.degree += hit.sum(axis=0) - self.hit[rows].sum(axis=0)
            self.hit[rows, :] = hit
            self.hit[:, rows] = hit.T
            self.degree[rows] = hit.sum(axis=1)
            self.conflicts = conflicts


def anneal(
    cost: FloatArray,
    starts: FloatArray,
    slots: FloatArray,
    *,
    safety: float,
    limits: Sequence[float],
    fixed_violations: int,
    init: IntArray,
    rng: np.random.Generator,
    reference: float,
    params: SAParams,
    target: float | None = None,
) -> SAOutcome:
    """Minimise the fitness over permutations; ``cost[i, j]`` = leg time of UAV i to slot j.

    ``target``: a lower bound of the fitness (e.g. the bottleneck optimum); the search stops as
    soon as the global best reaches it.
    """
    n = cost.shape[0]
    state = _State(cost, starts, slots, safety)
    state.set(init)
    if n < 2:
        return SAOutcome(state.perm.copy(), _fitness(state, limits, fixed_violations), 0, 0)
    scale = 1000.0 / reference
    soft = params.conflict_weight * reference
    weight = params.tie_weight
    iters = params.proposals(n)
    stall_limit = params.stall_limit(n)

    def energy_of(makespan: float, sumsq: float, conflicts: int) -> float:
        fit = _fitness_value(makespan, 0, limits, fixed_violations) + soft * conflicts
        return scale * (fit + weight * math.sqrt(sumsq / n))

    def energy_now() -> float:
        return energy_of(state.makespan, state.sumsq, state.conflicts)

    best_perm = state.perm.copy()
    best_key = (_fitness(state, limits, fixed_violations), state.sumsq)
    energy = energy_now()
    temperature = params.t0
    evaluated = perturbations = stall = 0
    done = target is not None and best_key[0] <= target
    while temperature > params.tf and not done:
        level_perm, level_energy = state.perm.copy(), energy
        for _ in range(iters):
            evaluated += 1
            stall += 1
            if params.chain > 0 and rng.random() < params.chain:
                move = _chain(state)
            else:
                move = _swap(state, rng, params.focus)
            # Metropolis: accept iff the energy rises by at most -T ln U, U uniform in (0, 1]
            slack = -temperature * math.log(1.0 - rng.random())
            if move is not None:
                rows, cols = move
                makespan, sumsq, new_times = state.cheap(rows, cols)
                conflicts, hit = state.conflicts, None
                accept = True
                if safety > 0:
                    involved = state.involved(rows)
                    if energy_of(makespan, sumsq, conflicts - involved) - energy > slack:
                        accept = False  # rejected even if the move removed all its conflicts
                    else:
                        conflicts, hit = state.conflict_rows(rows, cols, involved)
                if accept:
                    candidate = energy_of(makespan, sumsq, conflicts)
                    accept = candidate - energy <= slack
                if accept:
                    state.apply(rows, cols, new_times, makespan, sumsq, conflicts, hit)
                    energy = candidate
                    key = (_fitness(state, limits, fixed_violations), state.sumsq)
                    if key < best_key:
                        best_key, best_perm = key, state.perm.copy()
                        stall = 0
                        if target is not None and key[0] <= target:
                            done = True
                            break
                    if energy < level_energy:
                        level_perm, level_energy = state.perm.copy(), energy
            if stall >= stall_limit:
                cut = int(rng.integers(1, n))
                state.set(np.concatenate([state.perm[cut:], state.perm[:cut]]))
                energy = energy_now()
                level_perm, level_energy = state.perm.copy(), energy  # a fresh local search
                perturbations += 1
                stall = 0
        if level_energy < energy:
            state.move_to(level_perm)
            energy = energy_now()
        temperature *= params.cooling
    return SAOutcome(best_perm, best_key[0], evaluated, perturbations)


def _swap(state: _State, rng: np.random.Generator, focus: float) -> tuple[IntArray, IntArray]:
    n = state.n
    if focus > 0 and rng.random() < focus:
        if state.conflicts > 0 and rng.random() < 0.5:
            # uncross: the two UAVs of a conflicting pair exchange their slots
            rows = np.flatnonzero(state.degree)
            i = int(rows[rng.integers(rows.size)])
            partners = np.flatnonzero(state.hit[i])
            j = int(partners[rng.integers(partners.size)])
            return np.array([i, j]), state.perm[[j, i]]
        rows = np.flatnonzero(state.times >= state.makespan)
        i = int(rows[rng.integers(rows.size)])
    else:
        i = int(rng.integers(n))
    j = int(rng.integers(n - 1))
    if j >= i:
        j += 1
    return np.array([i, j]), state.perm[[j, i]]


def _chain(state: _State) -> tuple[IntArray, IntArray] | None:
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


def _fitness_value(
    makespan: float, conflicts: int, limits: Sequence[float], fixed_violations: int
) -> float:
    violations = fixed_violations + conflicts + sum(1 for cap in limits if makespan > cap)
    return makespan + PENALTY * violations


def _fitness(state: _State, limits: Sequence[float], fixed_violations: int) -> float:
    return _fitness_value(state.makespan, state.conflicts, limits, fixed_violations)
