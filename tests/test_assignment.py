import itertools
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from bench.assignment import pads_instance
from gcs.model.kinematics import Kinematics
from gcs.model.mission import SOLVERS
from gcs.planner.assignment import assign
from gcs.planner.bottleneck import bottleneck_assignment, max_matching
from gcs.planner.collision import count_transition_conflicts
from gcs.planner.sa import SAParams, anneal


def _instance(n: int, seed: int, grid: bool = False) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    if grid:  # many equal distances: ties everywhere
        cells = [rng.choice(16, n, replace=False) for _ in range(2)]
        starts = np.column_stack([cells[0] // 4, cells[0] % 4, np.zeros(n)]) * 0.5
        slots = np.column_stack([cells[1] // 4, cells[1] % 4, np.full(n, 2.0)]) * 0.5
        return starts, slots
    return rng.uniform(-3, 3, (n, 3)), rng.uniform(-3, 3, (n, 3))


def _legs(starts: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All permutations of n and the leg lengths of each, shape (n!, n)."""
    n = len(starts)
    perms = np.array(list(itertools.permutations(range(n))), dtype=int).reshape(-1, n)
    dist = np.linalg.norm(slots[None, :, :] - starts[:, None, :], axis=2)
    return perms, dist[np.arange(n), perms]


def _dist(starts: np.ndarray, slots: np.ndarray, perm: np.ndarray) -> np.ndarray:
    return np.linalg.norm(slots[perm] - starts, axis=1)


CASES = [(n, seed, grid) for n in range(1, 9) for seed in range(3) for grid in (False, True)]


@pytest.mark.parametrize(("n", "seed", "grid"), CASES)
def test_exact_solvers_match_brute_force(n: int, seed: int, grid: bool) -> None:
    starts, slots = _instance(n, seed, grid)
    _, legs = _legs(starts, slots)
    best_max = legs.max(axis=1).min()
    best_sum = (legs**2).sum(axis=1).min()

    b = assign(starts, slots, "bottleneck", safety=0.0)
    assert sorted(b.perm.tolist()) == list(range(n))
    assert _dist(starts, slots, b.perm).max() == pytest.approx(best_max, rel=1e-12)

    h = assign(starts, slots, "hungarian", safety=0.0)
    assert sorted(h.perm.tolist()) == list(range(n))
    assert (_dist(starts, slots, h.perm) ** 2).sum() == pytest.approx(best_sum, rel=1e-12)

    lex = assign(starts, slots, "lexicographic", safety=0.0)
    d = _dist(starts, slots, lex.perm)
    assert d.max() == pytest.approx(best_max, rel=1e-12)
    optimal = legs.max(axis=1) <= best_max * (1 + 1e-12)
    assert (d**2).sum() == pytest.approx((legs[optimal] ** 2).sum(axis=1).min(), rel=1e-12)


def test_bottleneck_on_cost_matrices_with_ties() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        cost = rng.integers(0, 4, (n, n)).astype(float)  # heavy ties
        perms = np.array(list(itertools.permutations(range(n))))
        best = cost[np.arange(n), perms].max(axis=1).min()
        sol = bottleneck_assignment(cost)
        assert sol.value == best
        assert sorted(sol.perm.tolist()) == list(range(n))
        assert cost[np.arange(n), sol.perm].max() == best


@pytest.mark.parametrize("layout", ["uniform", "clustered", "far-group"])
@pytest.mark.parametrize("n", [40, 150])
def test_bottleneck_value_is_certified_by_scipy_matching(layout: str, n: int) -> None:
    # independent oracle: a perfect matching exists at b* and none below it
    rng = np.random.default_rng(n)
    starts = rng.uniform(0, 10, (n, 3))
    slots = rng.uniform(0, 10, (n, 3))
    if layout == "clustered":
        slots = rng.normal(5, 0.5, (n, 3))
    elif layout == "far-group":  # a few slots far away: the lower bound is far from b*
        slots[: n // 10] += 30.0
    cost = np.linalg.norm(slots[None, :, :] - starts[:, None, :], axis=2)
    sol = bottleneck_assignment(cost)
    assert cost[np.arange(n), sol.perm].max() == sol.value
    assert sorted(sol.perm.tolist()) == list(range(n))
    below = maximum_bipartite_matching(csr_matrix(cost < sol.value), perm_type="column")
    assert np.count_nonzero(below >= 0) < n


def test_max_matching_size_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        n = int(rng.integers(1, 60))
        allowed = rng.random((n, n)) < rng.uniform(0.01, 0.2)
        ml = np.full(n, -1, dtype=np.intp)
        mr = np.full(n, -1, dtype=np.intp)
        size, rows, cols = max_matching(allowed, ml, mr)
        oracle = maximum_bipartite_matching(csr_matrix(allowed), perm_type="column")
        assert size == np.count_nonzero(oracle >= 0)
        matched = np.flatnonzero(ml >= 0)
        assert np.all(allowed[matched, ml[matched]])
        assert len(set(ml[matched].tolist())) == matched.size
        if size < n:  # Hall witness: S has fewer allowed columns than rows, all inside N(S)
            assert cols.sum() < rows.sum()
            assert not np.any(allowed[rows][:, ~cols])


def test_times_follow_the_kinematic_model() -> None:
    starts, slots = _instance(6, 11)
    for kin in (Kinematics("trapezoid", 1.5, 3.0), Kinematics("constant", 0.5)):
        r = assign(starts, slots, "bottleneck", kinematics=kin, safety=0.0)
        d = _dist(starts, slots, r.perm)
        assert r.times == pytest.approx(kin.duration(d))
        assert r.makespan == pytest.approx(kin.duration(d.max()))
        assert r.objective == pytest.approx(r.makespan)  # nothing violated


def test_penalties_add_1000_per_violation() -> None:
    starts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    slots = starts + np.array([0.0, 0.0, 1.0])
    kin = Kinematics("constant", v_max=1.0)
    base = assign(starts, slots, "lexicographic", kinematics=kin)
    assert base.makespan == pytest.approx(1.0) and base.objective == pytest.approx(1.0)
    outside = assign(starts, slots, "lexicographic", kinematics=kin, arena=(0, 1.5, -1, 1, 0, 2))
    assert outside.objective == pytest.approx(1001.0)
    late = assign(starts, slots, "lexicographic", kinematics=kin, time_limit=0.5, endurance=0.9)
    assert late.objective == pytest.approx(2001.0)
    # a swap of UAVs 0 and 2 makes them meet head-on in the middle
    crossing = assign(starts, slots, "fca-sa", kinematics=kin, init=np.array([2, 1, 0]), iters=1)
    assert crossing.perm.tolist() == [0, 1, 2]  # the penalty drives it back


def _sampled_min_gaps(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Closest distance of every pair (i < j) on the synchronised straight move, by sampling
    the common progress s in [0, 1] (independent of the closed-form closest approach)."""
    s = np.linspace(0.0, 1.0, 20001)[:, None, None]
    pos = starts[None] + s * (goals - starts)[None]  # (S, n, 3)
    iu, ju = np.triu_indices(len(starts), k=1)
    return np.linalg.norm(pos[:, iu] - pos[:, ju], axis=2).min(axis=0)


def test_conflicts_field_counts_pairs_at_the_given_safety() -> None:
    rng = np.random.default_rng(5)  # a crowded 2 x 2 m box: plans with 3 to 9 close pairs
    starts = np.c_[rng.uniform(0, 2, (8, 2)), np.zeros(8)]
    slots = np.c_[rng.uniform(0, 2, (8, 2)), np.full(8, 0.5)]
    counts = set()
    for solver in ("bottleneck", "hungarian", "lexicographic"):
        for safety in (0.3, 1.0):
            r = assign(starts, slots, solver, safety=safety)
            gaps = _sampled_min_gaps(starts, slots[r.perm])
            assert np.all(np.abs(gaps - safety) > 2e-3)  # sampling error is below 1e-3 here
            assert r.conflicts == int(np.count_nonzero(gaps < safety))
            assert r.objective == pytest.approx(r.makespan + 1000 * r.conflicts)
            counts.add(r.conflicts)
    assert len(counts) > 2  # the solvers' plans differ in their close pairs


def test_fca_sa_reproducible_and_seed_dependent() -> None:
    starts, slots = _instance(12, 4)
    a = assign(starts, slots, "fca-sa", seed=5, iters=5)
    b = assign(starts, slots, "fca-sa", seed=5, iters=5)
    assert a.perm.tolist() == b.perm.tolist() and a.objective == b.objective
    perms = {tuple(assign(starts, slots, "fca-sa", seed=s, iters=1).perm) for s in range(6)}
    assert len(perms) > 1


def test_fca_sa_runs_the_paper_schedule() -> None:
    levels = math.ceil(math.log(1000.0) / -math.log(0.95))  # T0 0.95^k > Tf
    assert SAParams().levels() == levels == 135
    starts, slots = _instance(7, 1)
    r = assign(starts, slots, "fca-sa", iters=13, stop_at_bound=False)
    assert r.iterations == levels * 13
    # by default it stops at a plan that provably nothing beats: the bottleneck optimum
    early = assign(starts, slots, "fca-sa", iters=13, safety=0.0)
    exact = assign(starts, slots, "bottleneck", safety=0.0)
    assert early.iterations < levels * 13 and early.makespan == pytest.approx(exact.makespan)


@pytest.mark.parametrize("seed", range(6))
def test_fca_sa_never_worse_than_its_start(seed: int) -> None:
    n = 10
    starts, slots = _instance(n, 100 + seed)
    kin = Kinematics()
    rng = np.random.default_rng(seed)
    for _ in range(3):
        init = rng.permutation(n)
        expected = float(kin.duration(_dist(starts, slots, init)).max())
        expected += 1000 * count_transition_conflicts(starts, slots[init], 0.5)
        r = assign(starts, slots, "fca-sa", init=init, safety=0.5, seed=seed, iters=2)
        assert r.objective <= expected + 1e-9
    # started at the optimum, it stays there
    exact = assign(starts, slots, "bottleneck", safety=0.0)
    r = assign(starts, slots, "fca-sa", init=exact.perm, safety=0.0, seed=seed, iters=3)
    assert r.makespan == pytest.approx(exact.makespan)


@pytest.mark.parametrize("seed", range(8))
def test_fca_sa_defaults_find_the_optimum_of_small_cases(seed: int) -> None:
    n = 5 + seed % 3
    starts, slots = _instance(n, 200 + seed)
    _, legs = _legs(starts, slots)
    best = Kinematics().duration(legs.max(axis=1).min())
    r = assign(starts, slots, "fca-sa", safety=0.0, seed=seed)
    assert r.makespan == pytest.approx(best, rel=1e-12)


def test_fca_sa_with_collisions_reaches_the_conflict_free_optimum() -> None:
    starts, slots = _crafted()
    perms, legs = _legs(starts, slots)
    free = np.array([count_transition_conflicts(starts, slots[p], 0.3) == 0 for p in perms])
    r = assign(starts, slots, "fca-sa", safety=0.3, seed=1)
    assert r.conflicts == 0
    assert _dist(starts, slots, r.perm).max() == pytest.approx(legs[free].max(axis=1).min())


def _crafted() -> tuple[np.ndarray, np.ndarray]:
    """Four UAVs whose every makespan-optimal assignment has a close pair at 0.3 m."""
    starts = np.array([[2.0, 1.0, 0.0], [1.5, 2.0, 0.0], [1.5, 1.5, 0.0], [0.0, 0.0, 0.0]])
    slots = np.array([[0.5, 1.0, 1.0], [0.0, 1.0, 1.0], [0.5, 2.0, 1.0], [0.5, 0.5, 1.0]])
    return starts, slots


def test_auto_avoids_the_conflicts_of_every_exact_plan() -> None:
    starts, slots = _crafted()
    perms, legs = _legs(starts, slots)
    conflicts = np.array([count_transition_conflicts(starts, slots[p], 0.3) for p in perms])
    optimal = legs.max(axis=1) <= legs.max(axis=1).min() * (1 + 1e-12)
    assert np.all(conflicts[optimal] > 0)  # the case is what it claims to be
    for solver in ("bottleneck", "lexicographic"):
        assert assign(starts, slots, solver, safety=0.3).conflicts > 0
    r = assign(starts, slots, safety=0.3)
    assert r.solver == "auto/fca-sa"
    assert count_transition_conflicts(starts, slots[r.perm], 0.3) == 0 == r.conflicts
    best_free = legs[conflicts == 0].max(axis=1).min()
    assert _dist(starts, slots, r.perm).max() == pytest.approx(best_free)


def test_auto_keeps_a_conflict_free_exact_plan() -> None:
    starts, slots = _instance(8, 9)
    lex = assign(starts, slots, "lexicographic", safety=0.05)
    assert lex.conflicts == 0
    r = assign(starts, slots, safety=0.05)
    assert r.solver == "auto/lexicographic"
    assert r.perm.tolist() == lex.perm.tolist()


def test_solver_names() -> None:
    assert SOLVERS == ("auto", "fca-sa", "bottleneck", "hungarian", "lexicographic")


GOOD = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.mark.parametrize(
    ("starts", "slots", "kwargs", "message"),
    [
        (GOOD, GOOD[:1], {}, "same number of rows"),
        (np.zeros((0, 3)), np.zeros((0, 3)), {}, "empty"),
        (np.zeros((2, 2)), np.zeros((2, 2)), {}, r"\(n, 3\)"),
        (np.zeros(3), np.zeros(3), {}, r"\(n, 3\)"),
        (GOOD, [[0, 0, np.nan], [1, 1, 1]], {}, "slots has NaN or infinite coordinates in row 0"),
        ([[0, 0, 0], [np.inf, 0, 0]], GOOD, {}, "starts has NaN or infinite .* row 1"),
        ([["a", 0, 0], [0, 0, 0]], GOOD, {}, "array of numbers"),
        (GOOD, GOOD, {"solver": "genetic"}, "unknown solver 'genetic'"),
        (GOOD, GOOD, {"safety": -0.1}, "safety"),
        (GOOD, GOOD, {"safety": float("nan")}, "safety"),
        (GOOD, GOOD, {"solver": "fca-sa", "init": [0, 0]}, "permutation"),
        (GOOD, GOOD, {"solver": "fca-sa", "init": [0, 1, 2]}, "permutation"),
        (GOOD, GOOD, {"solver": "fca-sa", "speed": 3}, "unknown option"),
        (GOOD, GOOD, {"solver": "fca-sa", "cooling": 1.5}, "cooling"),
        (GOOD, GOOD, {"solver": "fca-sa", "iters": 0}, "iters"),
        (GOOD, GOOD, {"solver": "bottleneck", "iters": 10}, "takes no options"),
        (GOOD, GOOD, {"solver": "hungarian", "init": [1, 0]}, "init"),
        (GOOD, GOOD, {"arena": (0, 1, 0)}, "arena"),
        (GOOD, GOOD, {"arena": (1, 0, 0, 1, 0, 1)}, "min < max"),
        (GOOD, GOOD, {"time_limit": -5}, "time_limit"),
        (GOOD, GOOD, {"endurance": float("inf")}, "endurance"),
        (GOOD, GOOD, {"kinematics": "trapezoid"}, "Kinematics"),
        (GOOD, GOOD, {"seed": 1.5}, "seed"),
    ],
)
def test_bad_input(starts: object, slots: object, kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        assign(starts, slots, **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(4))
def test_fca_sa_incremental_bookkeeping_matches_a_full_evaluation(seed: int) -> None:
    # the annealer updates times, makespan and conflicts per move; its reported fitness must be
    # the fitness of the returned permutation computed from scratch
    n = 14
    rng = np.random.default_rng(seed)
    starts = np.c_[rng.uniform(0, 1.5, (n, 2)), np.zeros(n)]
    slots = np.c_[rng.uniform(0, 1.5, (n, 2)), np.ones(n)]
    kin = Kinematics()
    cost = kin.duration(np.linalg.norm(slots[None] - starts[:, None], axis=2))
    out = anneal(
        cost,
        starts,
        slots,
        safety=0.6,
        limits=(),
        fixed_violations=0,
        init=rng.permutation(n),
        rng=rng,
        reference=1.0,
        params=SAParams(iters=10, stall=50),
    )
    expected = float(kin.duration(_dist(starts, slots, out.perm)).max())
    expected += 1000 * count_transition_conflicts(starts, slots[out.perm], 0.6)
    assert out.fitness == pytest.approx(expected, rel=1e-12)
    assert out.perturbations > 0


def test_sa_state_updates_match_recomputation() -> None:
    from gcs.planner.sa_state import SAState

    n = 12
    rng = np.random.default_rng(21)
    starts = np.c_[rng.uniform(0, 1.5, (n, 2)), np.zeros(n)]
    slots = np.c_[rng.uniform(0, 1.5, (n, 2)), np.ones(n)]
    cost = np.linalg.norm(slots[None] - starts[:, None], axis=2)
    state = SAState(cost, starts, slots, 0.5)
    state.set(rng.permutation(n))
    for _ in range(300):
        k = int(rng.integers(2, 5))
        rows = rng.choice(n, k, replace=False)
        cols = state.perm[np.roll(rows, 1)]  # a k-cycle of slots
        hit, conflicts = state.move_hits(rows, cols)
        state.apply(rows, cols, hit)
        fresh = SAState(cost, starts, slots, 0.5)
        fresh.set(state.perm)
        assert state.conflicts == conflicts == fresh.conflicts
        assert state.conflicts == count_transition_conflicts(starts, slots[state.perm], 0.5)
        assert np.array_equal(state.hit, fresh.hit)
        assert np.array_equal(state.degree, fresh.degree)
        assert state.makespan == fresh.makespan
        assert state.sumsq == pytest.approx(fresh.sumsq, rel=1e-9)
    assert fresh.conflicts > 0  # the case exercises the conflict bookkeeping


@pytest.mark.parametrize("safety", [0.0, 0.25])
def test_fca_sa_when_the_uavs_already_sit_on_the_slots(safety: float) -> None:
    # every leg of the optimum is 0: the running sum of squared leg times must not go negative
    slots = np.array([[1.0, 0.55 + 0.3 * k, 1.0] for k in range(4)])
    for seed in range(3):
        r = assign(slots, slots, "fca-sa", safety=safety, seed=seed, init=np.array([1, 0, 2, 3]))
        assert r.perm.tolist() == [0, 1, 2, 3] and r.makespan == 0.0 and r.objective == 0.0


def test_auto_repair_starts_near_the_exact_plan() -> None:
    rng = np.random.default_rng(4)
    cases = [pads_instance(30, 2 * k, rng) for k in range(30)]  # pads into a square grid
    at_bound = 0
    conflicting = []
    for starts, slots in cases:
        lex = assign(starts, slots, "lexicographic", safety=0.3)
        if not lex.conflicts:
            continue
        conflicting.append((starts, slots))
        r = assign(starts, slots, safety=0.3)
        assert r.solver == "auto/fca-sa"
        assert r.conflicts == 0 == count_transition_conflicts(starts, slots[r.perm], 0.3)
        given = assign(starts, slots, safety=0.3, t0=200.0)
        assert given.perm.tolist() == r.perm.tolist() and given.iterations == r.iterations
        paper = assign(starts, slots, safety=0.3, t0=1000.0)  # the paper's start, given
        assert r.makespan <= paper.makespan + 1e-9  # as good a plan ...
        assert r.iterations < paper.iterations  # ... for less search
        at_bound += r.makespan <= lex.makespan + 1e-9
    assert len(conflicting) >= 3 and at_bound >= 2  # the cases are what they claim to be
    # a final temperature above the repair's start keeps the schedule the caller asked for
    late = assign(*conflicting[0], safety=0.3, tf=500.0)
    asked = assign(*conflicting[0], safety=0.3, tf=500.0, t0=1000.0)
    assert late.solver == "auto/fca-sa" and late.iterations == asked.iterations
    assert late.perm.tolist() == asked.perm.tolist()
