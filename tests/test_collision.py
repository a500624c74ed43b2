"""Collision checks: closest point of approach against hand-computed encounters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.planner.collision import (
    Conflict,
    all_conflicts,
    closest_approach,
    count_transition_conflicts,
    first_conflict,
    min_separation,
    paper_crossing_conflict,
    transition_conflicts,
)
from gcs.planner.trajectory import SwarmTrajectory

# trapezoid with ramp 0.25 (hand values): peak speed 4/3, acceleration 16/3, s = 1/6 at tau = 1/4
RAMP = 0.25


def traj_from(
    waypoints: list[list[tuple[float, float, float]]],
    times: list[float],
    ramp: float | list[float] = 0.0,
    member: list[list[bool]] | None = None,
) -> SwarmTrajectory:
    """Segments between consecutive waypoint rows: waypoints[k][i] = UAV i at times[k]."""
    wp = np.array(waypoints, dtype=float)
    k, n = wp.shape[0] - 1, wp.shape[1]
    ramps = np.broadcast_to(np.asarray(ramp, dtype=float), (k,)).copy()
    mem = np.ones((k, n), dtype=bool) if member is None else np.array(member, dtype=bool)
    return SwarmTrajectory(
        uav_ids=tuple(f"u{i}" for i in range(n)),
        times=np.array(times, dtype=float),
        start=wp[:-1].copy(),
        end=wp[1:].copy(),
        ramp=ramps,
        member=mem,
    )


def gap(traj: SwarmTrajectory, t: float, i: int, j: int) -> float:
    pos, _ = traj.sample(t)
    return float(np.linalg.norm(pos[i] - pos[j]))


# --- closest_approach ----------------------------------------------------------------------


def test_closest_approach_cases() -> None:
    w0 = np.array([[-4.0, 0, 0], [-2.0, 1.0, 0], [1.0, 0, 0], [-4.0, 0, 0], [0.0, 3.0, 4.0]])
    u = np.array([[8.0, 0, 0], [4.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [0.0, 0, 0]])
    s, d = closest_approach(w0, u)
    # meet; pass 1 m abeam; moving apart (s = 0); still approaching at the end (s = 1); static
    np.testing.assert_allclose(s, [0.5, 0.5, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(d, [0.0, 1.0, 1.0, 2.0, 5.0])


def test_closest_approach_broadcasts() -> None:
    w0 = np.zeros((2, 5, 3))
    w0[..., 0] = -1.0
    w0[..., 2] = 0.5
    u = np.zeros((2, 5, 3))
    u[..., 0] = 4.0
    s, d = closest_approach(w0, u)
    assert s.shape == d.shape == (2, 5)
    np.testing.assert_allclose(s, 0.25)
    np.testing.assert_allclose(d, 0.5)


# --- single transitions (starts -> goals) ----------------------------------------------------


def test_transition_conflicts_head_on_among_three() -> None:
    starts = np.array([[-2.0, 0, 1], [2.0, 0.1, 1], [0.0, 5.0, 1]])
    goals = np.array([[2.0, 0, 1], [-2.0, 0.1, 1], [0.0, 6.0, 1]])
    hits = transition_conflicts(starts, goals, 0.3)
    assert len(hits) == 1
    i, j, s, d = hits[0]
    assert (i, j) == (0, 1)
    assert s == pytest.approx(0.5) and d == pytest.approx(0.1)
    assert count_transition_conflicts(starts, goals, 0.3) == 1
    assert count_transition_conflicts(starts, goals, 0.1) == 0  # strictly closer than safety


def test_transition_zero_length_legs() -> None:
    starts = np.array([[0.0, 0, 1], [0.2, 0, 1], [3.0, 0, 1]])
    hits = transition_conflicts(starts, starts, 0.3)
    assert [(i, j) for i, j, _, _ in hits] == [(0, 1)]
    assert hits[0][2] == 0.0 and hits[0][3] == pytest.approx(0.2)


def test_transition_bad_input() -> None:
    good = np.zeros((3, 3))
    good[:, 0] = [0, 1, 2]
    with pytest.raises(ValueError, match=r"starts and goals differ in shape: \(3, 3\) vs \(2, 3\)"):
        transition_conflicts(good, good[:2], 0.3)
    with pytest.raises(ValueError, match=r"goals must be an \(n, 3\) array, got shape \(3, 2\)"):
        count_transition_conflicts(good, good[:, :2], 0.3)
    bad = good.copy()
    bad[1, 2] = math.nan
    with pytest.raises(ValueError, match="starts contains NaN"):
        transition_conflicts(bad, good, 0.3)
    for safety in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="safety distance must be a positive finite"):
            count_transition_conflicts(good, good, safety)


# --- trajectories ----------------------------------------------------------------------------


def test_head_on_with_trapezoid() -> None:
    traj = traj_from(
        [[(-2, 0, 1), (2, 0, 1)], [(2, 0, 1), (-2, 0, 1)]], times=[1.0, 5.0], ramp=RAMP
    )
    c = first_conflict(traj, 0.5)
    assert c is not None
    assert (c.uav_a, c.uav_b, c.i, c.j, c.segment) == ("u0", "u1", 0, 1, 0)
    assert c.t == pytest.approx(3.0) and c.distance == pytest.approx(0.0, abs=1e-12)
    # |−4 + 8 s| = 0.5 at s = 0.4375 (cruise): tau = 0.4375 * 3/4 + 1/8 = 0.453125
    assert c.t_enter == pytest.approx(1.0 + 4.0 * 0.453125)
    assert gap(traj, c.t_enter, 0, 1) == pytest.approx(0.5)
    assert all_conflicts(traj, 0.5) == [c]


def test_crossing_at_the_same_time_conflicts() -> None:
    traj = traj_from(
        [[(-2, 0, 1), (0, -2, 1)], [(2, 0, 1), (0, 2, 1)]], times=[0.0, 4.0], ramp=RAMP
    )
    c = first_conflict(traj, 0.3)
    assert c is not None and c.distance == pytest.approx(0.0, abs=1e-12)
    assert c.t == pytest.approx(2.0)
    assert paper_crossing_conflict((-2, 0), (2, 0), (0, -2), (0, 2), 1.0, 1.0)


def test_crossing_at_different_times_is_safe() -> None:
    # u1 crosses the origin while u0 waits 2 m south of it, then u0 crosses while u1 waits east
    traj = traj_from(
        [
            [(0, -2, 1), (-2, 0, 1)],
            [(0, -2, 1), (2, 0, 1)],
            [(0, 2, 1), (2, 0, 1)],
        ],
        times=[0.0, 4.0, 8.0],
        ramp=RAMP,
    )
    assert first_conflict(traj, 0.5) is None
    assert all_conflicts(traj, 0.5) == []
    d, t, i, j = min_separation(traj)
    assert d == pytest.approx(2.0) and (i, j) == (0, 1)
    assert t == pytest.approx(2.0) or t == pytest.approx(6.0)
    # the same paths flown together collide
    together = traj_from(
        [[(0, -2, 1), (-2, 0, 1)], [(0, 2, 1), (2, 0, 1)]], times=[0.0, 4.0], ramp=RAMP
    )
    assert first_conflict(together, 0.5) is not None


def test_parallel_close_legs() -> None:
    traj = traj_from(
        [[(0, 0, 1), (0, 0.2, 1), (0, 0.6, 1)], [(5, 0, 1), (5, 0.2, 1), (5, 0.6, 1)]],
        times=[2.0, 7.0],
        ramp=RAMP,
    )
    hits = all_conflicts(traj, 0.3)
    assert [(h.i, h.j) for h in hits] == [(0, 1)]  # (1, 2) is 0.4 m apart
    # constant separation: the closest approach is at the segment start
    assert hits[0].t == 2.0 and hits[0].t_enter == 2.0
    assert hits[0].distance == pytest.approx(0.2)
    assert min_separation(traj) == (pytest.approx(0.2), 2.0, 0, 1)
    extra = Conflict("u1", "u2", 1, 2, 2.0, pytest.approx(0.4), 0, 2.0)
    assert all_conflicts(traj, 0.45) == [*all_conflicts(traj, 0.3), extra]
    assert paper_crossing_conflict((0, 0), (5, 0), (0, 0.2), (5, 0.2), 1.0, 1.0) is False


def test_vertical_separation() -> None:
    traj = traj_from(
        [[(0, 0, 1.0), (4, 0, 1.5)], [(4, 0, 1.0), (0, 0, 1.5)]], times=[0.0, 4.0], ramp=RAMP
    )
    assert first_conflict(traj, 0.3) is None
    c = first_conflict(traj, 0.6)
    assert c is not None and c.distance == pytest.approx(0.5) and c.t == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("x0", "t_expected"),
    [
        # u1 flies 4 m along x in [2, 6] s past u0 hovering 0.1 m aside at x = 0; closest at
        # s = -x0 / 4. Ramp 0.25: acceleration 16/3, s = 1/6 at the end of the ramp.
        (-1.0, 2.0 + 4.0 * (0.25 * 0.75 + 0.125)),  # s = 0.25, cruise: tau = 0.3125
        (-0.4, 2.0 + 4.0 * math.sqrt(2 * 0.1 / (16 / 3))),  # s = 0.1, accelerating
        (-3.6, 2.0 + 4.0 * (1 - math.sqrt(2 * 0.1 / (16 / 3)))),  # s = 0.9, braking
    ],
)
def test_stationary_uav_passed(x0: float, t_expected: float) -> None:
    traj = traj_from(
        [[(0, 0, 1), (x0, 0.1, 1)], [(0, 0, 1), (x0 + 4.0, 0.1, 1)]], times=[2.0, 6.0], ramp=RAMP
    )
    c = first_conflict(traj, 0.3)
    assert c is not None
    assert c.distance == pytest.approx(0.1)
    assert c.t == pytest.approx(t_expected, abs=1e-12)
    assert gap(traj, c.t, 0, 1) == pytest.approx(0.1, abs=1e-12)
    assert gap(traj, c.t_enter, 0, 1) == pytest.approx(0.3, abs=1e-12)


def test_zero_length_segments() -> None:
    hover = [(0, 0, 1), (0.25, 0, 1), (2, 0, 1)]
    traj = traj_from([hover, hover, hover], times=[0.0, 1.0, 3.0])
    hits = all_conflicts(traj, 0.3)
    assert [(h.i, h.j, h.segment, h.t) for h in hits] == [(0, 1, 0, 0.0), (0, 1, 1, 1.0)]
    assert all(h.distance == pytest.approx(0.25) for h in hits)
    assert all_conflicts(traj, 0.25) == []
    assert min_separation(traj) == (pytest.approx(0.25), 0.0, 0, 1)


def test_non_members_are_ignored() -> None:
    wp = [[(-2, 0, 1), (2, 0, 1), (0, 5, 1)], [(2, 0, 1), (-2, 0, 1), (0, 5, 1)]]
    assert first_conflict(traj_from(wp, [0.0, 4.0]), 0.3) is not None
    off = traj_from(wp, [0.0, 4.0], member=[[True, False, True]])
    assert first_conflict(off, 0.3) is None
    d, _, i, j = min_separation(off)
    assert (i, j) == (0, 2) and d == pytest.approx(5.0)
    alone = traj_from(wp, [0.0, 4.0], member=[[True, False, False]])
    d, t, i, j = min_separation(alone)
    assert d == math.inf and math.isnan(t) and (i, j) == (-1, -1)


def test_first_conflict_is_the_earliest() -> None:
    # segment 0: u2 and u3 pass 0.2 m apart at t = 1 (s = 0.5 of [0, 2]);
    # segment 1: u0 and u1 meet head-on at t = 3; u2/u3 separate (hit in 0 only)
    wp = [
        [(-2, 10, 1), (2, 10, 1), (-1, 0, 1), (1, 0.2, 1)],
        [(-2, 10, 1), (2, 10, 1), (1, 0, 1), (-1, 0.2, 1)],
        [(2, 10, 1), (-2, 10, 1), (1, -3, 1), (-1, 3, 1)],
    ]
    traj = traj_from(wp, times=[0.0, 2.0, 4.0])
    c = first_conflict(traj, 0.3)
    assert c == Conflict("u2", "u3", 2, 3, pytest.approx(1.0), pytest.approx(0.2), 0,
                         pytest.approx(1.0 - math.sqrt(0.3**2 - 0.2**2) / 2.0))  # fmt: skip
    hits = all_conflicts(traj, 0.3)
    assert [(h.i, h.j, h.segment) for h in hits] == [(2, 3, 0), (0, 1, 1)]
    assert hits[1].t == pytest.approx(3.0) and hits[1].distance == pytest.approx(0.0, abs=1e-12)
    assert all_conflicts(traj, 0.3, limit=1) == [c]
    with pytest.raises(ValueError, match="limit must be a positive integer"):
        all_conflicts(traj, 0.3, limit=0)
    with pytest.raises(ValueError, match="safety distance"):
        first_conflict(traj, -0.3)


def test_same_segment_ordered_by_entry_time() -> None:
    # u0 hovers; u2 passes it 0.25 m aside early in the segment, u1 passes 0.05 m aside later
    wp = [
        [(0, 0, 1), (-3, -0.05, 1), (-1, 0.25, 1)],
        [(0, 0, 1), (1, -0.05, 1), (3, 0.25, 1)],
    ]
    traj = traj_from(wp, times=[0.0, 4.0])
    hits = all_conflicts(traj, 0.3)
    assert [(h.i, h.j) for h in hits] == [(0, 2), (0, 1)]
    assert hits[0].t == pytest.approx(1.0) and hits[1].t == pytest.approx(3.0)
    assert first_conflict(traj, 0.3) == hits[0]
    d, t, i, j = min_separation(traj)
    assert (i, j) == (0, 1) and d == pytest.approx(0.05) and t == pytest.approx(3.0)


def test_many_segments_across_batches() -> None:
    # 100 UAVs on a 1 m grid hovering for 120 segments; in segment 110 u0 sweeps through u1
    n, k = 100, 120
    grid = np.array([(x, y, 1.0) for x in range(10) for y in range(10)], dtype=float)
    wp = np.repeat(grid[None], k + 1, axis=0)
    wp[111:, 0] = grid[0] + (0.0, 2.0, 0.0)  # u0 moves from (0,0) to (0,2) through u1 at (0,1)
    traj = SwarmTrajectory(
        uav_ids=tuple(f"u{i}" for i in range(n)),
        times=np.arange(k + 1, dtype=float),
        start=wp[:-1].copy(),
        end=wp[1:].copy(),
        ramp=np.zeros(k),
        member=np.ones((k, n), dtype=bool),
    )
    hits = all_conflicts(traj, 0.3)
    # u0 passes u1 (entering at s = 0.35), then ends on top of u2 and stays there
    expected = [(0, 1, 110), (0, 2, 110)] + [(0, 2, m) for m in range(111, k)]
    assert [(h.i, h.j, h.segment) for h in hits] == expected
    assert hits[0].t == pytest.approx(110.5) and hits[0].t_enter == pytest.approx(110.35)
    assert hits[1].t == pytest.approx(111.0) and hits[1].t_enter == pytest.approx(110.85)
    assert all(h.t == h.segment and h.distance == 0.0 for h in hits[2:])
    assert first_conflict(traj, 0.3) == hits[0]
    assert all_conflicts(traj, 0.3, limit=3) == hits[:3]
    d, t, i, j = min_separation(traj)
    assert d == pytest.approx(0.0, abs=1e-12) and (i, j) == (0, 1) and t == pytest.approx(110.5)


def test_swept_pair_then_overlap_counts_per_segment() -> None:
    a = [(0, 0, 1), (0, 1, 1)]
    b = [(0, 1.1, 1), (0, 1, 1)]
    traj = traj_from([a, b, b], times=[0.0, 1.0, 2.0])
    hits = all_conflicts(traj, 0.3)
    # u0 flies through u1 (at s = 1 / 1.1) and stops 0.1 m beyond it, then hovers there
    assert [(h.segment, round(h.distance, 9)) for h in hits] == [(0, 0.0), (1, 0.1)]
    assert hits[0].t == pytest.approx(1 / 1.1) and hits[1].t == 1.0


# --- the paper's test, compared ----------------------------------------------------------------


def test_paper_test_misses_a_near_miss() -> None:
    # right-angle crossing, equal speeds 1 m/s; u1 reaches the crossing 0.2 s after u0.
    # Relative position (t - 2, 2.2 - t): closest at t = 2.1, miss 0.2 * cos(45 deg) = 0.1414 m.
    a, b, c, d = (-2.0, 0.0), (2.0, 0.0), (0.0, -2.2), (0.0, 1.8)
    assert not paper_crossing_conflict(a, b, c, d, 1.0, 1.0)
    assert not paper_crossing_conflict(a, b, c, d, 1.0, 1.0, tol=0.1)
    traj = traj_from([[(*a, 1.0), (*c, 1.0)], [(*b, 1.0), (*d, 1.0)]], times=[0.0, 4.0])
    hit = first_conflict(traj, 0.3)
    assert hit is not None
    assert hit.t == pytest.approx(2.1) and hit.distance == pytest.approx(0.2 / math.sqrt(2))
    # and when the paper's equality holds, it does flag it
    assert paper_crossing_conflict(a, b, (0.0, -2.0), (0.0, 2.0), 1.0, 1.0)
    with pytest.raises(ValueError, match="speeds must be positive"):
        paper_crossing_conflict(a, b, c, d, 0.0, 1.0)


def test_paper_test_needs_the_crossing_on_both_paths() -> None:
    # the lines cross at the origin but the second path stops 1 m short of it
    assert not paper_crossing_conflict((-2, 0), (2, 0), (0, -3), (0, -1), 1.0, 1.0)


# --- property: exact check against dense sampling of the trajectory ---------------------------


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 6),
    k=st.integers(1, 4),
    ramp=st.sampled_from([0.0, 0.1, 0.25, 0.5]),
)
def test_exact_minimum_bounds_sampled_minimum(seed: int, n: int, k: int, ramp: float) -> None:
    rng = np.random.default_rng(seed)
    wp = rng.uniform(-2.0, 2.0, size=(k + 1, n, 3))
    durations = rng.uniform(0.5, 3.0, size=k)
    times = np.concatenate([[0.0], np.cumsum(durations)])
    traj = traj_from(wp.tolist(), times.tolist(), ramp=ramp)
    ts = np.concatenate([np.linspace(times[m], times[m + 1], 2001) for m in range(k)])
    pos, _ = traj.sample_many(ts)
    iu, ju = np.triu_indices(n, k=1)
    sampled = np.linalg.norm(pos[:, iu] - pos[:, ju], axis=-1)  # (T, P)
    d, t, i, j = min_separation(traj)
    assert d <= sampled.min() + 1e-12
    # sampling resolution bound: relative speed <= peak speed 2 * (4 * sqrt(3)) / min duration
    dt_max = max(durations) / 2000
    v_rel_max = 2 * 4 * math.sqrt(3) / (1 - ramp) / min(durations)
    assert sampled.min() - d <= v_rel_max * dt_max + 1e-12
    assert gap(traj, t, i, j) == pytest.approx(d, abs=1e-9)
    # every pair the samples see closer than safety is reported, and nothing much farther
    safety = float(np.quantile(sampled.min(axis=0), 0.5)) + 1e-6
    flagged = {(h.i, h.j) for h in all_conflicts(traj, safety)}
    seen = {(int(iu[p]), int(ju[p])) for p in np.flatnonzero(sampled.min(axis=0) < safety)}
    assert seen <= flagged
    for h in all_conflicts(traj, safety):
        assert h.distance < safety
        assert gap(traj, h.t, h.i, h.j) == pytest.approx(h.distance, abs=1e-9)
        assert gap(traj, h.t_enter, h.i, h.j) <= safety + 1e-9


def test_separation_of_exactly_the_safety_distance_is_no_conflict() -> None:
    # slots 0.3 m apart on a line: 0.85 - 0.55 rounds to 0.29999999999999993
    hover = [(1.0, 0.55, 1.0), (1.0, 0.85, 1.0)]
    assert 0.85 - 0.55 < 0.3
    traj = traj_from([hover, hover], times=[0.0, 2.0])
    assert all_conflicts(traj, 0.3) == []
    starts = np.array(hover)
    assert transition_conflicts(starts, starts, 0.3) == []
    assert count_transition_conflicts(starts, starts, 0.3) == 0
    # a micrometre closer is a conflict
    closer = [(1.0, 0.55, 1.0), (1.0, 0.849999, 1.0)]
    assert len(all_conflicts(traj_from([closer, closer], times=[0.0, 2.0]), 0.3)) == 1
    assert count_transition_conflicts(np.array(closer), np.array(closer), 0.3) == 1
