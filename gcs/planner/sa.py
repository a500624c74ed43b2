"""FCA-SA: the paper's simulated annealing over the assignment permutation, its bugs fixed.

Schedule (paper, Table 1): T0 = 1000, Tf = 1, T <- 0.95 T, looping while T > Tf (the paper
prints ``temperature <= final``, which never runs): 135 temperature levels. Neighbourhood: swap
the slots of two UAVs. Perturbation: when the global best has not improved for ``stall``
proposals, split the permutation at a random point and swap the two parts. Global best (what is
returned; it starts as the initial permutation, so the result is never worse than the start) and
local best (the best state of a temperature level, from which the next level continues).

Fitness (what the caller compares, ``gcs.planner.sa_energy``): makespan + 1000 x violations
(``penalty="additive"``, the default) or the paper's makespan x 1000^violations
(``penalty="multiplicative"``), where the violations are the permutation-independent ones passed
in (``fixed_violations``: e.g. a point outside the arena), one per limit the makespan exceeds
(``limits``: time limit, endurance), and one per pair of UAVs closer than ``safety`` on the
synchronised straight transition (exact closest approach, the kernel of
``gcs.planner.collision``, updated for the UAVs a move changes: ``gcs.planner.sa_state``).

Choices beyond the paper, each needed for the defaults to find the optimum (the paper's loop
taken literally is optimal on 1 of 30 instances at n = 10):

- Energy unit. The paper gives no unit for its temperatures. The energy is measured in
  thousandths of a reference makespan (a lower bound of the optimum), so T = 1000 accepts a move
  that doubles the makespan with probability 1/e and T = 1 one that worsens it by 0.1%: the
  schedule spans the scale of the problem, whatever the speeds and distances.
- Focused moves. A makespan is flat (only the longest leg counts), so with probability ``focus``
  a swap involves one of the longest legs and a random UAV, or, while conflicts remain, the two
  UAVs of a conflicting pair (which uncrosses their legs).
- Cyclic exchange. A share ``chain`` of the proposals is an alternating cycle through a
  bottleneck UAV: it takes a slot with a shorter leg, that slot's UAV takes another, ... until
  one takes the freed slot, every new leg shorter than the makespan (one augmenting-path search,
  ``gcs.planner.bottleneck.augment_one``). Swaps alone stall in local optima that need such
  longer cycles (seen at n = 50). When the exchange would be accepted but for the conflicts it
  creates, the conflicting pairs are uncrossed greedily and the exchange with its repair is
  judged as one move (without it the search stalls at n >= 20 in conflict-free plans whose every
  shorter exchange crosses legs).
- Soft conflicts in the energy. The energy charges ``conflict_weight`` reference makespans per
  conflict instead of the fitness's 1000 s, so that the chain can pass through a conflicting
  state and uncross it afterwards; the global best is still ranked by the fitness.
- Tie-break. ``tie_weight`` x the RMS leg time is added to the energy, so that moves shortening
  non-critical legs are rewarded instead of a random walk on the plateau; among equal fitness
  the global best keeps the lower sum of squares.
- Proposals per temperature default to ``max(30, 8 n)``, ``stall`` to 20 levels' worth.
- Short hot levels. Above ``warm`` (T = 300: a move that lengthens the makespan by 30% is still
  accepted with probability 1/e) the plan is a random walk (at n = 100: 1.4-1.7x the optimum's
  makespan and 80-95 conflicting pairs), and those 24 of the 135 levels were 2/3 of the run's
  time. They get the share ``hot`` (a quarter) of the default proposals (an explicit ``iters``
  still sets every level), and there a cyclic exchange rejected for the conflicts it creates is
  not repaired once more than 20 UAVs conflict (a repair in such a plan cost milliseconds and
  undid little). ``hot=1, warm=inf`` is the previous schedule, seed for seed, and the default
  unless ``repair="local"`` (``assign``'s ``fca-sa`` with the additive penalty): the short hot
  levels cost the multiplicative form optima at n = 100 (15/20) and made ``auto``'s repair,
  which starts from a near-optimal plan, 5x slower.

Batches (``gcs.planner.sa_moves``): the schedule's proposals are evaluated ``batch`` at a time
(default: a level's proposals in round(n / 12) steps, one to eight; a step may span levels, each
proposal at its own level's temperature), each with its own Metropolis draw. The cyclic exchanges
of a step are tried first, one after the other. The swaps are filtered with numpy against the
plan; the ones that pass are taken in proposal order, each judged exactly against the plan with
the earlier taken ones applied (makespan from the sorted leg times, sum of squares, conflicts
including the pairs between taken swaps), and applied together. The global and level bests are
taken over every plan a step passes through. What differs from one proposal at a time: the swaps
of a step are drawn from the plan at its start, and only swaps that share no UAV with an earlier
one are evaluated exactly (at most max(8, n / 4) per step). The bookkeeping stays exact: after
every step the state equals the one recomputed from its permutation (tests check it).

Stop at the bound: ``assign`` passes the lowest fitness any plan can have (the bottleneck
optimum's makespan with the violations it cannot avoid) as ``target``; the search stops as soon
as its global best reaches it (``stop_at_bound=False`` runs the whole schedule). Whenever a step
leaves the plan at that makespan with conflicts only, ``polish`` greedy passes uncross them
(swaps that lower the energy without raising the makespan) before the schedule goes on.
Repair scope after a cyclic exchange: ``repair="all"`` (default) every conflict, as before
(with ``polish=0`` the runs are those of the previous version, seed for seed); ``"local"`` only
the conflicts of the UAVs it moved once more than 20 UAVs conflict (``assign``'s default for
``fca-sa`` with the additive penalty, where it is faster at n = 100).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.planner.bottleneck import lower_bound
from gcs.planner.sa_energy import PENALTIES, PENALTY, Energy
from gcs.planner.sa_moves import Mover
from gcs.planner.sa_state import SAState

__all__ = ["PENALTIES", "PENALTY", "SAOutcome", "SAParams", "anneal"]

REPAIRS: tuple[str, ...] = ("local", "all")

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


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
    penalty: str = "additive"  # fitness: makespan + 1000 v, or the paper's makespan x 1000^v
    batch: int | None = None  # candidate moves evaluated per step
    stop_at_bound: bool = True  # fca-sa: stop at a plan that provably nothing beats
    repair: str = "all"  # after a cyclic exchange: every conflict, or "local" (its own)
    polish: int = 4  # greedy passes over every conflict once the makespan is at the bound
    hot: float | None = None  # share of the default proposals at the levels hotter than warm
    warm: float | None = None  # above it: the share hot, no exchange repair in a crowded plan

    def __post_init__(self) -> None:
        for name in ("t0", "tf"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if self.tf >= self.t0:
            raise ValueError(f"tf must be below t0, got t0={self.t0!r} and tf={self.tf!r}")
        if not _is_number(self.cooling) or not 0.0 < self.cooling < 1.0:
            raise ValueError(f"cooling must be in (0, 1), got {self.cooling!r}")
        if not isinstance(self.penalty, str) or self.penalty not in PENALTIES:
            raise ValueError(f"penalty must be one of {', '.join(PENALTIES)}, got {self.penalty!r}")
        if not isinstance(self.stop_at_bound, bool | np.bool_):
            raise ValueError(f"stop_at_bound must be true or false, got {self.stop_at_bound!r}")
        if not isinstance(self.repair, str) or self.repair not in REPAIRS:
            raise ValueError(f"repair must be one of {', '.join(REPAIRS)}, got {self.repair!r}")
        if (
            not isinstance(self.polish, int | np.integer)
            or isinstance(self.polish, bool)
            or self.polish < 0
        ):
            raise ValueError(f"polish must be a non-negative integer, got {self.polish!r}")
        for name in ("iters", "stall", "batch"):
            value = getattr(self, name)
            if value is not None and (
                not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1
            ):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.warm is not None and (not _is_number(self.warm) or not self.warm >= 0):
            raise ValueError(f"warm must be a non-negative number, got {self.warm!r}")
        if self.hot is not None and (not _is_number(self.hot) or not 0.0 < self.hot <= 1.0):
            raise ValueError(f"hot must be in (0, 1], got {self.hot!r}")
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

    def hot_share(self) -> float:
        """``hot``, or by default a quarter with ``repair="local"`` (``assign``'s ``fca-sa`` with
        the additive penalty) and 1 (the previous schedule) otherwise."""
        if self.hot is not None:
            return float(self.hot)
        return 0.25 if self.repair == "local" else 1.0

    def warm_temperature(self) -> float:
        """``warm``, or by default 300 with ``repair="local"`` and infinity otherwise."""
        if self.warm is not None:
            return float(self.warm)
        return 300.0 if self.repair == "local" else math.inf

    def level_proposals(self, n: int) -> IntArray:
        """Proposals of every level: ``iters`` if given, else ``proposals(n)`` and the share
        ``hot`` of it (at least one) at the levels whose temperature is above ``warm``."""
        temperatures = self.t0 * self.cooling ** np.arange(self.levels(), dtype=float)
        full = self.proposals(n)
        if self.iters is not None:
            return np.full(temperatures.size, full, dtype=np.intp)
        short = max(1, math.ceil(self.hot_share() * full))
        return np.where(temperatures > self.warm_temperature(), short, full).astype(np.intp)

    def batch_size(self, n: int) -> int:
        """Proposals per step: ``batch``, or a level's proposals split in round(n / 12) steps
        (one to eight: one step per level at n = 10, eight at n >= 90)."""
        if self.batch is not None:
            return int(self.batch)
        steps = min(8, max(1, round(n / 12)))
        return -(-self.proposals(n) // steps)

    def stall_limit(self, n: int) -> int:
        return int(self.stall) if self.stall is not None else 20 * self.proposals(n)


@dataclass(frozen=True)
class SAOutcome:
    perm: IntArray
    fitness: float
    iterations: int  # proposals evaluated
    perturbations: int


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
    state = SAState(cost, starts, slots, safety)
    state.set(init)
    energy_of = Energy(
        penalty=params.penalty,
        limits=limits,
        fixed_violations=fixed_violations,
        makespan_bound=lower_bound(cost),
        reference=reference,
        conflict_weight=params.conflict_weight,
        tie_weight=params.tie_weight,
        n=n,
    )
    if n < 2:
        return SAOutcome(
            state.perm.copy(), energy_of.fitness(state.makespan, state.conflicts), 0, 0
        )
    mover = Mover(
        state,
        energy_of,
        rng,
        params.focus,
        params.chain,
        params.repair == "local",
        params.warm_temperature(),
    )
    batch = params.batch_size(n)
    stall_limit = params.stall_limit(n)
    goal = energy_of.target_rank(target)

    def key_now() -> tuple[float, float]:
        return energy_of.rank(state.makespan, state.conflicts), state.sumsq

    def energy_now() -> float:
        return energy_of.energy(state.makespan, state.sumsq, state.conflicts)

    best_perm, best_key = state.perm.copy(), key_now()
    energy = energy_now()
    levels = params.levels()
    temperatures = params.t0 * params.cooling ** np.arange(levels, dtype=float)
    ends = np.cumsum(params.level_proposals(n))  # proposal index at which each level ends
    total = int(ends[-1])
    evaluated = perturbations = stall = 0
    done = goal is not None and best_key[0] <= goal
    level_perm, level_energy = state.perm.copy(), energy
    polished = -1  # the state version last polished

    def take_trail(stall: int) -> int:
        """Global and level bests over every plan the mover passed through, in order."""
        nonlocal best_key, best_perm, done, level_perm, level_energy
        for entry in mover.trail:
            key = (energy_of.rank(entry[1], entry[3]), entry[2])
            if key < best_key:
                best_key, best_perm = key, mover.perm_of(entry)
                stall = 0
                done = goal is not None and key[0] <= goal
            if entry[0] < level_energy:
                level_perm, level_energy = mover.perm_of(entry), entry[0]
        return stall

    while evaluated < total and not done:
        # the next proposals of the schedule, possibly spanning level boundaries
        size = min(batch, total - evaluated)
        level = np.searchsorted(ends, evaluated + np.arange(size), side="right")
        first, last = int(level[0]), int(level[-1])
        evaluated += size
        stall += size
        new_energy = mover.step(size, temperatures[level], energy)
        if new_energy is not None:
            energy = new_energy
            stall = take_trail(stall)
        if (
            params.polish
            and goal is not None
            and not done
            and state.conflicts > 0
            and mover.version != polished
            and energy_of.rank(state.makespan, 0) <= goal
        ):
            # the makespan is at the bound: only conflicts stand between the plan and the goal
            new_energy = mover.polish(energy, params.polish)
            polished = mover.version
            if new_energy is not None:
                energy = new_energy
                stall = take_trail(stall)
        if stall >= stall_limit and not done:
            cut = int(rng.integers(1, n))
            state.set(np.concatenate([state.perm[cut:], state.perm[:cut]]))
            mover.changed()
            energy = energy_now()
            level_perm, level_energy = state.perm.copy(), energy  # a fresh local search
            perturbations += 1
            stall = 0
        if last > first or evaluated == ends[first]:  # a level ended: go on from its best
            if level_energy < energy:
                state.move_to(level_perm)
                mover.changed()
                energy = energy_now()
            level_perm, level_energy = state.perm.copy(), energy
    fitness = energy_of.fitness(*_measures(state, best_perm))
    return SAOutcome(best_perm, fitness, evaluated, perturbations)


def _measures(state: SAState, perm: IntArray) -> tuple[float, int]:
    """(makespan, conflicts) of ``perm`` (the state is left at ``perm``)."""
    state.move_to(perm)
    return state.makespan, state.conflicts
