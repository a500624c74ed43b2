"""FCA-SA's fitness (what plans are ranked by) and energy (what the annealing walks on).

Fitness of a plan with makespan m and v violations, by penalty form:

- ``additive`` (default): ``m + 1000 v``. Comparable across solvers (``AssignmentResult.objective``
  of the exact solvers is the same formula), finite for any v, and violations rank first as long
  as makespans stay below 1000 s.
- ``multiplicative`` (the paper's): ``m x 1000^v``, each violation multiplies the time by 1000.
  It ranks plans like the additive form whenever makespans are within a factor 1000 of each
  other, but it overflows to infinity past about 100 violations (a random plan of 1000 UAVs has
  hundreds of close pairs) and hides every violation of a zero makespan. Plans are compared on
  its logarithm, ``ln m + v ln 1000``, which stays finite.

Energy, in thousandths of a reference makespan (a lower bound of the optimum), charges a conflict
softly (``conflict_weight``: 0.1 reference makespan added per conflict, or a factor 1.1 per
conflict in the multiplicative form) so that moves can pass through a conflicting state, adds
``tie_weight`` x the RMS leg time, and leaves out the violations no plan can avoid (those of
``fixed_violations`` and the limits below the makespan lower bound): with the additive form they
are a constant, with the multiplicative one a constant factor that would freeze the schedule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

PENALTY = 1000.0
PENALTIES: tuple[str, ...] = ("additive", "multiplicative")
_LOG_PENALTY = math.log(PENALTY)
_MAX_EXPONENT = 700.0  # exp() of more overflows: the multiplicative energy saturates there


def penalised(makespan: float, violations: int, penalty: str = "additive") -> float:
    """Fitness of a plan: makespan with ``violations`` penalties, in the given form."""
    if penalty == "additive":
        return makespan + PENALTY * violations
    if makespan <= 0.0 or violations == 0:
        return makespan
    exponent = math.log(makespan) + violations * _LOG_PENALTY
    return math.exp(exponent) if exponent < _MAX_EXPONENT else math.inf


def rank(makespan: float, violations: int, penalty: str = "additive") -> float:
    """A finite number ordered like ``penalised`` (its logarithm for the multiplicative form)."""
    if penalty == "additive":
        return makespan + PENALTY * violations
    if makespan <= 0.0:
        return -math.inf
    return math.log(makespan) + violations * _LOG_PENALTY


class Energy:
    """Energy and fitness of candidate plans, vectorised over makespans and conflict counts."""

    def __init__(
        self,
        *,
        penalty: str,
        limits: Sequence[float],
        fixed_violations: int,
        makespan_bound: float,
        reference: float,
        conflict_weight: float,
        tie_weight: float,
        n: int,
    ) -> None:
        self.penalty = penalty
        self.limits = tuple(float(cap) for cap in limits)
        self.fixed = int(fixed_violations)
        # limits below the makespan lower bound are violated by every plan
        self.steer = tuple(cap for cap in self.limits if cap >= makespan_bound)
        self.scale = 1000.0 / reference
        self.soft = conflict_weight * reference
        self.log_soft = math.log1p(conflict_weight)
        self.tie = tie_weight
        self.n = n
        self._plain = penalty == "additive" and not self.steer  # energy() without the general path

    def violations(self, makespan: float, conflicts: int) -> int:
        return self.fixed + conflicts + sum(1 for cap in self.limits if makespan > cap)

    def fitness(self, makespan: float, conflicts: int) -> float:
        return penalised(makespan, self.violations(makespan, conflicts), self.penalty)

    def rank(self, makespan: float, conflicts: int) -> float:
        return rank(makespan, self.violations(makespan, conflicts), self.penalty)

    def target_rank(self, target: float | None) -> float | None:
        """``target`` (a fitness) on the scale of ``rank``."""
        if target is None or self.penalty == "additive":
            return target
        return math.log(target) if target > 0 else -math.inf

    def energies(self, makespan: FloatArray, sumsq: FloatArray, conflicts: IntArray) -> FloatArray:
        """Energy of plans with these makespans, sums of squared leg times and conflicts."""
        late = np.zeros(makespan.shape)
        for cap in self.steer:
            late += makespan > cap
        rms = np.sqrt(sumsq / self.n)
        if self.penalty == "additive":
            fit = makespan + PENALTY * late + self.soft * conflicts
        else:
            exponent = np.minimum(late * _LOG_PENALTY + conflicts * self.log_soft, _MAX_EXPONENT)
            fit = makespan * np.exp(exponent)
        return self.scale * (fit + self.tie * rms)

    def energy(self, makespan: float, sumsq: float, conflicts: int) -> float:
        """``energies`` of one plan (plain floats: the same value, computed without numpy)."""
        if self._plain:  # the operations below with late = 0 (adding 0.0 changes no makespan)
            fit = makespan + self.soft * conflicts
            return self.scale * (fit + self.tie * math.sqrt(sumsq / self.n))
        late = sum(1 for cap in self.steer if makespan > cap)
        rms = math.sqrt(sumsq / self.n)
        if self.penalty == "additive":
            fit = makespan + PENALTY * late + self.soft * conflicts
        else:
            exponent = min(late * _LOG_PENALTY + conflicts * self.log_soft, _MAX_EXPONENT)
            fit = makespan * math.exp(exponent)
        return self.scale * (fit + self.tie * rms)
