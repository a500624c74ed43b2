"""FCA-SA's conflict kernel against the plan check's: the same verdict on every pair, to the
last bit, including touching and near-threshold pairs, and conflict rows that equal an
all-pairs recount."""

import math

import numpy as np
import pytest

from gcs.model.kinematics import Kinematics
from gcs.planner.collision import (
    TOLERANCE,
    closest_approach_xyz,
    count_transition_conflicts,
    too_close,
)
from gcs.planner.sa_cpa import Kernel
from gcs.planner.sa_state import SAState

SAFETY = 0.3


def _reference(w0: np.ndarray, u: np.ndarray, safety: float) -> np.ndarray:
    """The plan check's verdict: one coordinate array each, ``closest_approach_xyz``."""
    _, d = closest_approach_xyz(list(w0), list(u))
    return too_close(d, safety)


def _near_threshold(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs whose closest approach is the safety distance give or take a few ulps: a
    direction, a perpendicular offset of length ~ safety, and a crossing motion."""
    direction = rng.normal(size=(m, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    side = np.cross(direction, rng.normal(size=(m, 3)))
    side /= np.linalg.norm(side, axis=1)[:, None]
    wobble = rng.integers(-4, 5, m) * np.spacing(SAFETY - TOLERANCE)
    offset = (SAFETY - TOLERANCE + wobble)[:, None] * side
    length = rng.uniform(0.1, 6.0, m)[:, None]
    at = rng.uniform(-0.2, 1.2, m)[:, None]  # where the perpendicular foot falls: in or out
    u = length * direction
    w0 = offset - at * u
    return w0.T.copy(), u.T.copy()


@pytest.mark.parametrize("seed", range(3))
def test_kernel_matches_the_plan_check_on_random_and_threshold_pairs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    kernel = Kernel(SAFETY)
    w0, u = _near_threshold(rng, 4000)
    mixed_w0 = np.concatenate([w0, rng.normal(size=(3, 2000)) * 0.5], axis=1)
    mixed_u = np.concatenate([u, rng.normal(size=(3, 2000)) * 2.0], axis=1)
    mixed_u[:, -100:] = 0.0  # constant separation
    mixed_u[:, -200:-100] = 1e-170  # motion whose square underflows to 0
    mixed_w0[:, -50:] = 0.0  # touching: same start, no motion
    expected = _reference(mixed_w0, mixed_u, SAFETY)
    got = kernel.hits(mixed_w0, mixed_u)
    assert got.dtype == bool and got.shape == expected.shape
    assert np.array_equal(got, expected)
    # both sides of the threshold are represented, so the comparison is not vacuous
    threshold = expected[:4000]
    assert 0 < np.count_nonzero(threshold) < threshold.size
    assert np.all(got[-50:])  # touching pairs conflict
    # the same verdicts on a 2-D block (the annealer's rows x columns layout)
    block_w0, block_u = mixed_w0.reshape(3, 60, 100), mixed_u.reshape(3, 60, 100)
    assert np.array_equal(kernel.hits(block_w0, block_u), expected.reshape(60, 100))


def test_kernel_reuses_its_buffers_without_mixing_calls() -> None:
    rng = np.random.default_rng(7)
    kernel = Kernel(SAFETY)
    big_w0, big_u = rng.normal(size=(2, 3, 40, 90))
    small_w0, small_u = rng.normal(size=(2, 3, 5, 7))
    first = kernel.hits(big_w0, big_u)
    kernel.hits(small_w0, small_u)
    again = kernel.hits(big_w0, big_u)
    assert np.array_equal(first, again)
    assert np.array_equal(first, _reference(big_w0, big_u, SAFETY))


def _grid_instance(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pads and slots on grids whose spacing is exactly the safety distance: many pairs are at
    the threshold at the start or the end of their legs."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n))
    cells = np.c_[np.arange(n) % side, np.arange(n) // side].astype(float)
    starts = np.c_[SAFETY * cells, np.zeros(n)]
    slots = np.c_[SAFETY * cells[rng.permutation(n)] + rng.uniform(-0.5, 0.5, 2), np.ones(n)]
    dist = np.linalg.norm(slots[None] - starts[:, None], axis=2)
    return starts, slots, np.asarray(Kinematics().duration(dist))


@pytest.mark.parametrize("n", [24, 60])
def test_conflict_rows_equal_an_all_pairs_recount(n: int) -> None:
    starts, slots, cost = _grid_instance(n, n)
    rng = np.random.default_rng(n)
    state = SAState(cost, starts, slots, SAFETY)
    assert state.table is None  # the kernel path
    for _ in range(10):
        perm = rng.permutation(n)
        state.set(perm)
        assert state.conflicts == count_transition_conflicts(starts, slots[perm], SAFETY)
        rows = rng.choice(n, 6, replace=False)
        cols = rng.permutation(n)[:6]
        moved = perm.copy()
        moved[rows] = perm[cols]
        moved[cols] = perm[rows]
        hit = state.rows_hits(rows, moved[rows], moved)
        for r, i in enumerate(rows):
            goals = slots[moved]
            expected = [
                k != i and count_transition_conflicts(starts[[i, k]], goals[[i, k]], SAFETY) == 1
                for k in range(n)
            ]
            assert hit[r].tolist() == expected
