"""Which UAV flies to which formation slot: FCA-SA and exact solvers behind one entry point.

UAV i flies a straight leg from ``starts[i]`` to ``slots[perm[i]]``; its leg time is
``kinematics.duration(distance)``. Transitions are synchronised (everyone starts and arrives
together, docs/geometry.md), so the transition's makespan is the longest leg's time.

Fitness (``AssignmentResult.objective``, the same for every solver):
``makespan + 1000 * violations``: one violation if a start or a slot lies outside ``arena`` (it
does not depend on the permutation: straight legs between points of a box stay in it), one if the
makespan exceeds ``time_limit``, one if it exceeds ``endurance``, and one per pair of UAVs that
come closer than ``safety`` on the synchronised straight transition
(``gcs.planner.collision.count_transition_conflicts``). With the FCA-SA option
``penalty="multiplicative"`` (``fca-sa`` and ``auto``) it is the paper's
``makespan * 1000 ** violations`` instead (``gcs.planner.sa_energy``).

Solvers:

- ``bottleneck``: exact min-max assignment (the makespan optimum), ``gcs.planner.bottleneck``.
- ``hungarian``: minimum sum of squared distances (scipy ``linear_sum_assignment``); with
  synchronised flight such plans keep pairs >= spacing/sqrt(2) apart (CAPT), but their longest leg
  is not minimal.
- ``lexicographic``: bottleneck-optimal, then minimum sum of squared distances among the
  assignments whose every leg is at most the bottleneck distance.
- ``fca-sa``: the paper's simulated annealing (``gcs.planner.sa``), from ``init`` or a random
  permutation, minimising the fitness above. Options: those of ``SAParams``. It stops as soon as
  it holds a plan at the bottleneck makespan with no avoidable violation (nothing beats it;
  ``stop_at_bound=False`` runs the whole schedule).
- ``auto`` (default): ``lexicographic``, checked for conflicts; if it has any, FCA-SA started
  from it searches with the collision penalty (at most 200 proposals per temperature unless
  ``iters`` is given, and stopping as soon as it holds a conflict-free plan at the bottleneck
  makespan, which nothing beats), and the better of the two by fitness is returned. The repair
  starts at T0 = 200 unless ``t0`` is given: it starts from the optimal-makespan exact plan,
  which the paper's T0 = 1000 (a move doubling the makespan accepted with probability 1/e)
  would first walk away from (measured at n = 100 on 30 conflicting instances: median 521 ms ->
  40 ms, at the bound on 18 -> 22 of them; docs/assignment.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from gcs.model.kinematics import Kinematics
from gcs.model.mission import SOLVERS
from gcs.planner.bottleneck import bottleneck_assignment, lower_bound
from gcs.planner.collision import count_transition_conflicts
from gcs.planner.sa import SAParams, anneal
from gcs.planner.sa_energy import penalised, rank

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

SA_OPTIONS: tuple[str, ...] = tuple(f.name for f in fields(SAParams))
AUTO_MAX_ITERS = 200  # proposals per temperature of auto's repair search (unless given)
AUTO_T0 = 200.0  # initial temperature of auto's repair search (unless given)


@dataclass(frozen=True)
class AssignmentResult:
    perm: IntArray  # perm[i] = slot of UAV i
    objective: float  # fitness: makespan + 1000 x violations (or x 1000^violations)
    times: FloatArray  # leg time of each UAV
    solver: str  # the solver that produced perm ("auto" reports "auto/<solver>")
    iterations: int  # matching tests (exact solvers) or proposals (fca-sa)
    elapsed: float  # seconds
    conflicts: int  # pairs closer than the safety distance on the transition
    makespan: float  # longest leg time


@dataclass(frozen=True)
class _Evaluation:
    makespan: float
    times: FloatArray
    conflicts: int
    hard: int  # violations that are not conflicts (arena, time limit, endurance)
    penalty: str

    @property
    def fitness(self) -> float:
        return penalised(self.makespan, self.hard + self.conflicts, self.penalty)

    @property
    def rank(self) -> float:
        """Ordered like the fitness, finite (see ``gcs.planner.sa_energy.rank``)."""
        return rank(self.makespan, self.hard + self.conflicts, self.penalty)


@dataclass(frozen=True)
class _Problem:
    starts: FloatArray
    slots: FloatArray
    dist: FloatArray  # dist[i, j] = |slots[j] - starts[i]|
    kinematics: Kinematics
    safety: float
    limits: tuple[float, ...]  # caps on the makespan (time limit, endurance)
    fixed_violations: int  # 1 if a point lies outside the arena
    penalty: str = "additive"  # form of the fitness (FCA-SA's ``penalty`` option)
    _seen: dict[bytes, _Evaluation] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.starts.shape[0])

    def times(self, perm: IntArray) -> FloatArray:
        return np.asarray(self.kinematics.duration(self.dist[np.arange(self.n), perm]))

    def conflicts(self, perm: IntArray) -> int:
        if self.safety <= 0 or self.n < 2:
            return 0
        return count_transition_conflicts(self.starts, self.slots[perm], self.safety)

    def evaluate(self, perm: IntArray) -> _Evaluation:
        """Fitness, makespan, leg times and conflicts of a permutation (memoised)."""
        key = np.asarray(perm, dtype=np.intp).tobytes()
        if key not in self._seen:
            self._seen[key] = self._evaluate(perm)
        return self._seen[key]

    def _evaluate(self, perm: IntArray) -> _Evaluation:
        times = self.times(perm)
        makespan = float(times.max())
        conflicts = self.conflicts(perm)
        hard = self.fixed_violations + sum(1 for cap in self.limits if makespan > cap)
        return _Evaluation(makespan, times, conflicts, hard, self.penalty)


def assign(
    starts: ArrayLike,
    slots: ArrayLike,
    solver: str = "auto",
    *,
    kinematics: Kinematics | None = None,
    safety: float = 0.3,
    seed: int = 0,
    init: ArrayLike | None = None,
    time_limit: float | None = None,
    endurance: float | None = None,
    arena: Any = None,
    **options: Any,
) -> AssignmentResult:
    """Assign every UAV (row of ``starts``) to one slot (row of ``slots``); see the module doc.

    ``arena`` is an object with ``xmin xmax ymin ymax zmin zmax`` attributes or a sequence of
    those six numbers. ``options`` go to FCA-SA (``fca-sa`` and ``auto``): the fields of
    ``SAParams`` (t0, tf, cooling, iters, stall, focus, chain, tie_weight, conflict_weight,
    penalty, batch, stop_at_bound).
    ``init`` starts FCA-SA (for ``auto`` it is one more candidate and the repair's start if
    better). ``iterations`` counts matching tests plus FCA-SA proposals.
    """
    t_begin = time.perf_counter()
    problem = _problem(starts, slots, kinematics, safety, time_limit, endurance, arena)
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    start_perm = _check_init(init, problem.n)
    if solver in ("fca-sa", "auto"):
        unknown = sorted(set(options) - set(SA_OPTIONS))
        if unknown:
            raise ValueError(
                f"unknown option(s) {', '.join(unknown)} for solver {solver!r}; "
                f"FCA-SA takes {', '.join(SA_OPTIONS)}"
            )
        params = SAParams(**options)
        if solver == "fca-sa" and params.penalty == "additive" and "repair" not in options:
            # measured faster at n = 100 with the same optimum rate; it slowed auto's repair
            # (3.4x the proposals) and cost the multiplicative form an optimum at n = 100
            params = replace(params, repair="local")
        problem = replace(problem, penalty=params.penalty, _seen={})
    elif options:
        raise ValueError(f"solver {solver!r} takes no options, got {', '.join(sorted(options))}")
    if start_perm is not None and solver not in ("fca-sa", "auto"):
        raise ValueError(f"init is a starting point for FCA-SA; solver {solver!r} ignores it")

    if solver == "bottleneck":
        sol = bottleneck_assignment(problem.dist)
        return _result(problem, sol.perm, solver, sol.tests, t_begin)
    if solver == "hungarian":
        _, cols = linear_sum_assignment(problem.dist**2)
        return _result(problem, cols, solver, 1, t_begin)
    if solver == "lexicographic":
        perm, tests = _lexicographic(problem.dist)
        return _result(problem, perm, solver, tests, t_begin)
    rng = np.random.default_rng(int(seed))
    if solver == "fca-sa":
        if start_perm is None:
            start_perm = rng.permutation(problem.n).astype(np.intp)
        target = _bound(problem) if params.stop_at_bound else None
        perm, evaluated = _anneal(problem, start_perm, rng, params, target)
        return _result(problem, perm, solver, evaluated, t_begin)
    # auto
    lex, tests = _lexicographic(problem.dist)
    lex_eval = problem.evaluate(lex)
    candidates = [(lex_eval.rank, lex, "auto/lexicographic")]
    if start_perm is not None:
        candidates.append((problem.evaluate(start_perm).rank, start_perm, "auto/init"))
    if lex_eval.conflicts > 0:
        seed_perm = min(candidates, key=lambda c: c[0])[1]
        if "iters" not in options:  # a repair from the exact plan: bounded effort at large n
            params = replace(params, iters=min(params.proposals(problem.n), AUTO_MAX_ITERS))
        if "t0" not in options and params.tf < AUTO_T0:  # a repair: start near the exact plan
            params = replace(params, t0=AUTO_T0)
        # nothing beats the bottleneck makespan without conflicts: stop there
        target = penalised(lex_eval.makespan, lex_eval.hard, problem.penalty)
        perm, evaluated = _anneal(problem, seed_perm, rng, params, target)
        tests += evaluated
        candidates.append((problem.evaluate(perm).rank, perm, "auto/fca-sa"))
    best = min(candidates, key=lambda c: c[0])  # stable: ties keep the exact solution
    return _result(problem, best[1], best[2], tests, t_begin)


def _anneal(
    problem: _Problem,
    init: IntArray,
    rng: np.random.Generator,
    params: SAParams,
    target: float | None = None,
) -> tuple[IntArray, int]:
    cost = np.asarray(problem.kinematics.duration(problem.dist))
    reference = float(problem.kinematics.duration(lower_bound(problem.dist)))
    if reference <= 0:
        reference = max(float(cost.max()), 1e-9)
    out = anneal(
        cost,
        problem.starts,
        problem.slots,
        safety=problem.safety,
        limits=problem.limits,
        fixed_violations=problem.fixed_violations,
        init=init,
        rng=rng,
        reference=reference,
        params=params,
        target=target,
    )
    # the annealer keeps its global best from init on; guard against any drift anyway
    if problem.evaluate(out.perm).rank > problem.evaluate(init).rank:
        return init.copy(), out.iterations
    return out.perm, out.iterations


def _bound(problem: _Problem) -> float:
    """Lowest fitness any plan can have: the bottleneck makespan with only the violations
    that it (hence every plan) incurs."""
    makespan = float(problem.kinematics.duration(bottleneck_assignment(problem.dist).value))
    hard = problem.fixed_violations + sum(1 for cap in problem.limits if makespan > cap)
    return penalised(makespan, hard, problem.penalty)


def _lexicographic(dist: FloatArray) -> tuple[IntArray, int]:
    """Bottleneck-optimal permutation of minimum sum of squared distances."""
    sol = bottleneck_assignment(dist)
    allowed = dist <= sol.value
    squares = dist**2
    big = float(squares[allowed].sum()) + 1.0  # more than any all-allowed assignment costs
    _, cols = linear_sum_assignment(np.where(allowed, squares, big))
    if not np.all(allowed[np.arange(dist.shape[0]), cols]):  # pragma: no cover - safety net
        return sol.perm, sol.tests + 1
    return cols.astype(np.intp), sol.tests + 1


def _result(
    problem: _Problem, perm: ArrayLike, solver: str, iterations: int, t_begin: float
) -> AssignmentResult:
    p = np.asarray(perm, dtype=np.intp)
    ev = problem.evaluate(p)
    return AssignmentResult(
        perm=p,
        objective=float(ev.fitness),
        times=ev.times,
        solver=solver,
        iterations=int(iterations),
        elapsed=time.perf_counter() - t_begin,
        conflicts=ev.conflicts,
        makespan=ev.makespan,
    )


def _points(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be an (n, 3) array of positions, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty: at least one UAV and one slot are needed")
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if bad.size:
        raise ValueError(f"{name} has NaN or infinite coordinates in row {int(bad[0])}")
    return arr


def _optional_positive(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number of seconds, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return float(value)


def _problem(
    starts: ArrayLike,
    slots: ArrayLike,
    kinematics: Kinematics | None,
    safety: float,
    time_limit: float | None,
    endurance: float | None,
    arena: Any,
) -> _Problem:
    p0 = _points("starts", starts)
    p1 = _points("slots", slots)
    if p0.shape[0] != p1.shape[0]:
        raise ValueError(
            f"starts and slots must have the same number of rows (one slot per UAV), "
            f"got {p0.shape[0]} and {p1.shape[0]}"
        )
    kin = Kinematics() if kinematics is None else kinematics
    if not isinstance(kin, Kinematics):
        raise ValueError(f"kinematics must be a Kinematics, got {type(kin).__name__}")
    if (
        isinstance(safety, bool)
        or not isinstance(safety, int | float | np.integer | np.floating)
        or not math.isfinite(safety)
        or safety < 0
    ):
        raise ValueError(f"safety must be a non-negative distance in metres, got {safety!r}")
    limits = tuple(
        v
        for v in (
            _optional_positive("time_limit", time_limit),
            _optional_positive("endurance", endurance),
        )
        if v is not None
    )
    fixed = 0
    if arena is not None:
        lo, hi = _arena_bounds(arena)
        fixed = int(bool(np.any((p0 < lo) | (p0 > hi)) or np.any((p1 < lo) | (p1 > hi))))
    return _Problem(p0, p1, cdist(p0, p1), kin, float(safety), limits, fixed)


def _arena_bounds(arena: Any) -> tuple[FloatArray, FloatArray]:
    names = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
    if all(hasattr(arena, k) for k in names):
        values: Sequence[Any] = [getattr(arena, k) for k in names]
    else:
        try:
            values = [float(v) for v in arena]
        except (TypeError, ValueError):
            raise ValueError(
                "arena must have xmin xmax ymin ymax zmin zmax, or be a sequence of those six"
            ) from None
    if len(values) != 6:
        raise ValueError(f"arena needs six bounds (xmin xmax ymin ymax zmin zmax), got {values}")
    v = np.asarray(values, dtype=float)
    lo, hi = v[0::2], v[1::2]
    if not np.all(np.isfinite(v)) or np.any(lo >= hi):
        raise ValueError(f"arena bounds must be finite with min < max, got {values}")
    return lo, hi


def _check_init(init: ArrayLike | None, n: int) -> IntArray | None:
    if init is None:
        return None
    arr = np.asarray(init)
    if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"init must be a permutation of 0..{n - 1} (n integers), got {arr!r}")
    if not np.array_equal(np.sort(arr), np.arange(n)):
        raise ValueError(f"init must be a permutation of 0..{n - 1}, got {arr.tolist()}")
    return arr.astype(np.intp)
