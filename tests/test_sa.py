"""FCA-SA internals: batched candidate evaluation, the sequential acceptance within a batch, the
conflict table, and the multiplicative penalty."""

import itertools
import math

import numpy as np
import pytest

from gcs.model.kinematics import Kinematics
from gcs.planner.assignment import assign
from gcs.planner.collision import closest_approach, closest_approach_xyz, count_transition_conflicts
from gcs.planner.sa import SAParams
from gcs.planner.sa_energy import Energy, penalised, rank
from gcs.planner.sa_moves import Mover, propose_swaps
from gcs.planner.sa_state import TABLE_MAX_N, SAState


def _crowd(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    side = 0.45 * math.sqrt(n)  # crowded: plans have many close pairs at 0.5 m
    starts = np.c_[rng.uniform(0, side, (n, 2)), np.zeros(n)]
    slots = np.c_[rng.uniform(0, side, (n, 2)), np.ones(n)]
    cost = np.asarray(Kinematics().duration(np.linalg.norm(slots[None] - starts[:, None], axis=2)))
    return starts, slots, cost


def _fresh(cost: np.ndarray, starts: np.ndarray, slots: np.ndarray, perm: np.ndarray) -> SAState:
    state = SAState(cost, starts, slots, 0.5)
    state.set(perm)
    return state


def _additive(n: int) -> Energy:
    """The additive energy the polish and repair tests score with (bound and reference 1)."""
    return Energy(
        penalty="additive",
        limits=(),
        fixed_violations=0,
        makespan_bound=1.0,
        reference=1.0,
        conflict_weight=0.1,
        tie_weight=0.05,
        n=n,
    )


def test_kernel_is_bitwise_the_public_closest_approach() -> None:
    rng = np.random.default_rng(0)
    w0, u = rng.normal(size=(2, 500, 3)) * 3
    s, d = closest_approach(w0, u)
    s2, d2 = closest_approach_xyz([w0[:, k] for k in range(3)], [u[:, k] for k in range(3)])
    assert np.array_equal(s, s2) and np.array_equal(d, d2)


@pytest.mark.parametrize("n", [9, TABLE_MAX_N + 4])  # the look-up table and the direct kernel
def test_batched_swaps_match_recomputation(n: int) -> None:
    starts, slots, cost = _crowd(n, n)
    rng = np.random.default_rng(n)
    state = _fresh(cost, starts, slots, rng.permutation(n))
    assert (state.table is not None) == (n <= TABLE_MAX_N)
    for _ in range(20):
        i, j = propose_swaps(state, rng, 25, 0.5)
        assert np.all(i != j)
        makespan, sumsq, new_i, new_j, _, _ = state.swap_costs(i, j)
        hits, conflicts, _ = state.swap_hits(i, j)
        for b in range(i.size):
            perm = state.perm.copy()
            perm[[i[b], j[b]]] = perm[[j[b], i[b]]]
            fresh = _fresh(cost, starts, slots, perm)
            assert makespan[b] == fresh.makespan
            assert sumsq[b] == pytest.approx(fresh.sumsq, rel=1e-9)
            assert (new_i[b], new_j[b]) == (fresh.times[i[b]], fresh.times[j[b]])
            assert conflicts[b] == count_transition_conflicts(starts, slots[perm], 0.5)
            assert np.array_equal(hits[2 * b], fresh.hit[i[b]])
            assert np.array_equal(hits[2 * b + 1], fresh.hit[j[b]])
        state.set(rng.permutation(n))
    assert state.conflicts > 0


def test_table_and_kernel_agree() -> None:
    n = 10
    starts, slots, cost = _crowd(n, 3)
    table = SAState(cost, starts, slots, 0.5)
    kernel = SAState(cost, starts, slots, 0.5)
    kernel.table = None
    rng = np.random.default_rng(3)
    for _ in range(30):
        perm = rng.permutation(n)
        rows = rng.choice(n, 4, replace=False)
        a = table.pair_hits(rows, perm[rows], np.arange(n), perm)
        b = kernel.pair_hits(rows, perm[rows], np.arange(n), perm)
        assert np.array_equal(a, b)


@pytest.mark.parametrize(("n", "penalty"), [(8, "additive"), (24, "multiplicative")])
def test_steps_keep_exact_bookkeeping(n: int, penalty: str) -> None:
    # every step's sequential evaluation predicts the plan it applies, and the incrementally
    # updated state equals one recomputed from scratch
    starts, slots, cost = _crowd(n, 40 + n)
    rng = np.random.default_rng(n)
    state = _fresh(cost, starts, slots, rng.permutation(n))
    energy = Energy(
        penalty=penalty,
        limits=(),
        fixed_violations=0,
        makespan_bound=0.0,
        reference=float(cost.min(axis=1).max()),
        conflict_weight=0.1,
        tie_weight=0.05,
        n=n,
    )
    mover = Mover(state, energy, rng, focus=0.5, chain=0.05)
    current = energy.energy(state.makespan, state.sumsq, state.conflicts)
    applied = 0
    for k in range(400):
        before = mover.version
        new = mover.step(3 * n, np.full(3 * n, 200.0 * 0.98**k), current)
        if new is None:
            assert mover.version == before
            continue
        applied += 1
        for entry in mover.trail:  # every plan the step passed through is known exactly
            seen = _fresh(cost, starts, slots, mover.perm_of(entry))
            assert entry[1:4] == (seen.makespan, pytest.approx(seen.sumsq), seen.conflicts)
            assert entry[0] == pytest.approx(energy.energy(seen.makespan, seen.sumsq, entry[3]))
        assert np.array_equal(mover.perm_of(mover.trail[-1]), state.perm)
        fresh = _fresh(cost, starts, slots, state.perm)
        assert sorted(state.perm.tolist()) == list(range(n))
        assert np.array_equal(state.hit, fresh.hit)
        assert state.conflicts == fresh.conflicts
        assert state.makespan == fresh.makespan
        assert new == pytest.approx(energy.energy(fresh.makespan, fresh.sumsq, fresh.conflicts))
        current = new
    assert applied > 50


def test_penalty_forms() -> None:
    assert penalised(2.0, 0, "multiplicative") == 2.0
    assert penalised(2.0, 2, "multiplicative") == pytest.approx(2.0e6)
    assert penalised(2.0, 2, "additive") == 2002.0
    assert penalised(2.0, 500, "multiplicative") == math.inf  # overflow: ranked by its log
    assert rank(2.0, 500, "multiplicative") < rank(2.0, 501, "multiplicative")
    assert rank(3.0, 1, "multiplicative") > rank(2.0, 1, "multiplicative")
    with pytest.raises(ValueError, match="penalty"):
        SAParams(penalty="quadratic")
    with pytest.raises(ValueError, match="batch"):
        SAParams(batch=0)


def test_multiplicative_objective_and_repair() -> None:
    starts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    slots = starts + np.array([0.0, 0.0, 1.0])
    kin = Kinematics("constant", v_max=1.0)
    init = np.array([2, 1, 0])  # UAVs 0 and 2 meet head-on in the middle
    start = assign(starts, slots, "fca-sa", kinematics=kin, init=init, iters=1, tf=999.0)
    r = assign(
        starts, slots, "fca-sa", kinematics=kin, init=init, iters=1, penalty="multiplicative"
    )
    assert r.perm.tolist() == [0, 1, 2] and r.objective == pytest.approx(1.0)
    late = assign(starts, slots, "fca-sa", kinematics=kin, time_limit=0.5, penalty="multiplicative")
    assert late.objective == pytest.approx(late.makespan * 1000.0)
    assert start.objective >= r.objective


@pytest.mark.parametrize("seed", range(4))
def test_multiplicative_finds_the_conflict_free_optimum_of_small_cases(seed: int) -> None:
    n = 6
    rng = np.random.default_rng(300 + seed)
    cells = np.c_[np.arange(n) % 3, np.arange(n) // 3].astype(float)
    starts = np.c_[0.8 * cells, np.zeros(n)]  # pads on a grid, slots a turned, shifted grid
    yaw = rng.uniform(0, 2 * np.pi)
    turn = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    slots = np.c_[0.6 * cells @ turn + rng.uniform(-0.5, 1.5, 2), np.ones(n)]
    perms = np.array(list(itertools.permutations(range(n))))
    legs = np.linalg.norm(slots[perms] - starts[None], axis=2).max(axis=1)
    free = np.array([count_transition_conflicts(starts, slots[p], 0.3) == 0 for p in perms])
    best = Kinematics().duration(legs[free].min())
    r = assign(starts, slots, "fca-sa", safety=0.3, seed=seed, penalty="multiplicative")
    assert r.conflicts == 0 and r.makespan == pytest.approx(best, rel=1e-12)
    assert r.objective == pytest.approx(r.makespan)


def test_batched_runs_are_reproducible() -> None:
    starts, slots, _ = _crowd(30, 8)
    full = {"safety": 0.5, "seed": 3, "iters": 40, "stop_at_bound": False}
    a = assign(starts, slots, "fca-sa", **full)
    b = assign(starts, slots, "fca-sa", **full)
    assert a.perm.tolist() == b.perm.tolist() and a.iterations == b.iterations
    c = assign(starts, slots, "fca-sa", **full, batch=7)
    assert c.iterations == a.iterations == 135 * 40  # every level evaluates `iters` proposals


def _pads(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    cells = np.c_[np.arange(n) % 3, np.arange(n) // 3].astype(float)
    starts = np.c_[0.8 * cells, np.zeros(n)]  # pads on a grid, slots a turned, shifted grid
    yaw = rng.uniform(0, 2 * np.pi)
    turn = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    return starts, np.c_[0.6 * cells @ turn + rng.uniform(-0.5, 1.5, 2), np.ones(n)]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("repair", "polish"), [("local", 4), ("local", 0), ("all", 4)])
def test_repair_scopes_reach_the_brute_force_optimum(seed: int, repair: str, polish: int) -> None:
    n = 7
    starts, slots = _pads(n, 400 + seed)
    perms = np.array(list(itertools.permutations(range(n))))
    legs = np.linalg.norm(slots[perms] - starts[None], axis=2).max(axis=1)
    free = np.array([count_transition_conflicts(starts, slots[p], 0.3) == 0 for p in perms])
    best = Kinematics().duration(legs[free].min())
    options = {"safety": 0.3, "seed": seed, "repair": repair, "polish": polish}
    r = assign(starts, slots, "fca-sa", **options)
    assert r.conflicts == 0 and r.makespan == pytest.approx(best, rel=1e-12)
    again = assign(starts, slots, "fca-sa", **options)
    assert again.perm.tolist() == r.perm.tolist() and again.iterations == r.iterations
    auto = assign(starts, slots, "auto", **options)
    assert auto.conflicts == 0 and auto.makespan == pytest.approx(best, rel=1e-12)


@pytest.mark.parametrize("local", [True, False])
def test_polish_removes_conflicts_at_the_makespan_and_keeps_exact_bookkeeping(local: bool) -> None:
    starts, slots, cost = _crowd(40, 11)
    state = _fresh(cost, starts, slots, np.random.default_rng(2).permutation(40))
    energy = _additive(40)
    mover = Mover(state, energy, np.random.default_rng(5), 0.5, 0.05, local)
    makespan, conflicts = state.makespan, state.conflicts
    assert conflicts > 0
    current = energy.energy(state.makespan, state.sumsq, state.conflicts)
    after = mover.polish(current, 4)
    assert after is not None and after < current and mover.trail
    assert state.conflicts < conflicts and state.makespan <= makespan
    fresh = _fresh(cost, starts, slots, state.perm)
    assert np.array_equal(fresh.hit, state.hit) and fresh.conflicts == state.conflicts
    assert fresh.sumsq == pytest.approx(state.sumsq) and fresh.makespan == state.makespan
    assert state.conflicts == count_transition_conflicts(starts, slots[state.perm], 0.5)
    last = mover.trail[-1]
    assert mover.perm_of(last).tolist() == state.perm.tolist() and last[3] == state.conflicts


def test_repair_and_polish_options_are_checked() -> None:
    with pytest.raises(ValueError, match="repair"):
        SAParams(repair="some")
    with pytest.raises(ValueError, match="polish"):
        SAParams(polish=-1)
    assert SAParams().repair == "all" and SAParams().polish == 4


def test_local_repair_keeps_exact_bookkeeping_in_a_crowded_plan() -> None:
    n = 60
    starts, slots, cost = _crowd(n, 13)
    state = _fresh(cost, starts, slots, np.random.default_rng(4).permutation(n))
    assert np.count_nonzero(state.degree) > 20  # crowded: the local scope applies
    energy = _additive(n)
    mover = Mover(state, energy, np.random.default_rng(6), 0.5, 0.05, True)
    before = state.perm.copy()
    rows = np.array([0, 1, 2])  # a 3-cycle of slots, then its repair
    cols = before[[1, 2, 0]]
    hit, _ = state.move_hits(rows, cols)
    state.apply(rows, cols, hit)
    makespan = state.makespan
    current = energy.energy(state.makespan, state.sumsq, state.conflicts)
    after = mover._repair(current, before)
    assert after <= current and state.makespan <= makespan
    fresh = _fresh(cost, starts, slots, state.perm)
    assert np.array_equal(fresh.hit, state.hit) and fresh.conflicts == state.conflicts
    assert state.conflicts == count_transition_conflicts(starts, slots[state.perm], 0.5)
    assert after == pytest.approx(energy.energy(fresh.makespan, fresh.sumsq, fresh.conflicts))


def test_hot_levels_get_a_share_of_the_default_proposals() -> None:
    # 1000 * 0.95^k > 300 for k = 0 .. 23 (ln 0.3 / ln 0.95 = 23.47): 24 hot levels of 135
    local = SAParams(repair="local")  # what assign runs for fca-sa with the additive penalty
    assert local.level_proposals(100).tolist() == [200] * 24 + [800] * 111
    assert SAParams().level_proposals(100).tolist() == [800] * 135  # repair="all": as before
    assert SAParams(repair="local", hot=1.0).level_proposals(100).tolist() == [800] * 135
    assert SAParams(hot=0.5, warm=300.0).level_proposals(10).tolist() == [40] * 24 + [80] * 111
    assert local.warm_temperature() == 300.0 and SAParams().warm_temperature() == math.inf
    assert SAParams(warm=2000.0, hot=0.5).level_proposals(10).tolist() == [80] * 135
    assert SAParams(hot=0.01, warm=300.0).level_proposals(10)[:24].tolist() == [1] * 24
    assert SAParams(repair="local", iters=50).level_proposals(100).tolist() == [50] * 135
    assert SAParams(repair="local", warm=math.inf).level_proposals(100).tolist() == [800] * 135
    for bad in ({"hot": 0.0}, {"hot": 1.5}, {"warm": -1.0}, {"warm": math.nan}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SAParams(**bad)
    starts, slots, _ = _crowd(12, 5)
    full = assign(starts, slots, "fca-sa", safety=0.5, seed=1, stop_at_bound=False)
    assert full.iterations == 24 * 24 + 111 * 96  # 8 n = 96 proposals, a quarter when hot


def test_no_repair_after_an_exchange_in_a_hot_crowded_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[float, int]] = []  # (temperature, conflicting UAVs before) of each repair
    original, repair = Mover._chain_step, Mover._repair
    crowd: list[int] = []

    def spy(self: Mover, temperature: float, current: float) -> bool:
        crowd[:] = [int(np.count_nonzero(self.state.degree))]
        calls = len(seen)
        out = original(self, temperature, current)
        if len(seen) > calls:
            seen[calls:] = [(temperature, crowd[0])]
        return out

    def count(self: Mover, current: float, before: np.ndarray | None, passes: int = 2) -> float:
        seen.append((0.0, 0))
        return repair(self, current, before, passes)

    monkeypatch.setattr(Mover, "_chain_step", spy)
    monkeypatch.setattr(Mover, "_repair", count)
    starts, slots, _ = _crowd(30, 9)
    options = {"safety": 0.5, "seed": 2, "stop_at_bound": False, "polish": 0}
    assign(starts, slots, "fca-sa", **options, warm=300.0)
    hot = [c for t, c in seen if t > 300.0]
    assert seen and all(c <= 20 for c in hot)  # repairs, none while hot with > 20 conflicting
    assert any(c > 20 for t, c in seen)  # crowded plans were repaired once cooler
    seen.clear()
    assign(starts, slots, "fca-sa", **options, warm=math.inf, hot=1.0)
    assert any(t > 300.0 and c > 20 for t, c in seen)  # the previous rule: repaired always
