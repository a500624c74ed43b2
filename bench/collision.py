"""Collision-check benchmark: vectorised CPA against a per-pair Python loop, and the paper's test.

Run: .venv/bin/python bench/collision.py
Prints (1) time per call for all pairs of n UAVs over one synchronised transition, against a
scalar Python loop measured in the same run, and for a 50-segment trajectory; (2) how many close
pairs the paper's crossing-time test (Eq. 14) finds among those the exact check finds, on random
assignments of random starts to a formation grid.
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from collections.abc import Callable

import numpy as np

from gcs.planner.collision import (
    all_conflicts,
    count_transition_conflicts,
    first_conflict,
    paper_crossing_conflict,
    transition_conflicts,
)
from gcs.planner.trajectory import SwarmTrajectory

SAFETY = 0.3


def timed(fn: Callable[[], object], min_time: float = 0.2) -> float:
    """Median seconds per call over 5 batches lasting about ``min_time`` in all (1 if slow)."""
    t = time.perf_counter()
    fn()
    first = time.perf_counter() - t
    if first > min_time:
        return first
    per_batch = max(1, int(min_time / 5 / max(first, 1e-9)))
    samples = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(per_batch):
            fn()
        samples.append((time.perf_counter() - t) / per_batch)
    return float(np.median(samples))


def loop_count(starts: np.ndarray, goals: np.ndarray, safety: float) -> int:
    """Baseline: the same CPA, one pair at a time in Python."""
    n, hits = len(starts), 0
    delta = goals - starts
    for i in range(n):
        for j in range(i + 1, n):
            w = starts[i] - starts[j]
            u = delta[i] - delta[j]
            uu = float(u @ u)
            s = min(max(-float(w @ u) / uu, 0.0), 1.0) if uu > 0 else 0.0
            if float(np.linalg.norm(w + s * u)) < safety:
                hits += 1
    return hits


def instance(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    side = math.ceil(math.sqrt(n))
    grid = np.array([(0.5 * (k % side), 0.5 * (k // side), 1.0) for k in range(n)])
    starts = np.column_stack([rng.uniform(0, 0.6 * side, n), rng.uniform(0, 0.6 * side, n),
                              np.ones(n)])  # fmt: skip
    goals = grid[rng.permutation(n)] + (0.3 * side, 0.3 * side, 0.0)
    return starts, goals


def trajectory(starts: np.ndarray, goals: np.ndarray, k: int) -> SwarmTrajectory:
    n = len(starts)
    pts = [starts if m % 2 == 0 else goals for m in range(k + 1)]
    wp = np.array(pts)
    return SwarmTrajectory(
        uav_ids=tuple(f"u{i}" for i in range(n)),
        times=np.arange(k + 1, dtype=float) * 5.0,
        start=wp[:-1].copy(),
        end=wp[1:].copy(),
        ramp=np.full(k, 0.25),
        member=np.ones((k, n), dtype=bool),
    )


def speed_row(n: int, rng: np.random.Generator) -> str:
    starts, goals = instance(n, rng)
    count = count_transition_conflicts(starts, goals, SAFETY)
    assert count == len(transition_conflicts(starts, goals, SAFETY))
    t_count = timed(lambda: count_transition_conflicts(starts, goals, SAFETY))
    if n <= 100:
        assert loop_count(starts, goals, SAFETY) == count
        t_loop = timed(lambda: loop_count(starts, goals, SAFETY), min_time=0.5)
        loop_s, ratio = f"{t_loop * 1e3:8.2f}ms", f"{t_loop / t_count:6.0f}x"
    else:
        loop_s, ratio = f"{'-':>10}", f"{'-':>7}"
    one = trajectory(starts, goals, 1)
    t_all = timed(lambda: all_conflicts(one, SAFETY))
    many = trajectory(starts, goals, 50)
    t_first = timed(lambda: first_conflict(many, 1e-6))  # (almost surely) none: scans all
    return (
        f"{n:>5} {n * (n - 1) // 2:>7} {t_count * 1e3:8.3f}ms {loop_s} {ratio} "
        f"{count:>10} {t_all * 1e3:8.3f}ms {t_first * 1e3:11.2f}ms"
    )


def speed_table() -> None:
    rng = np.random.default_rng(1)
    print(f"{'n':>5} {'pairs':>7} {'count':>10} {'loop':>10} {'ratio':>7} "
          f"{'conflicts':>10} {'all 1 seg':>10} {'first 50 seg':>13}")  # fmt: skip
    for n in (10, 50, 100, 300, 1000):
        print(speed_row(n, rng))


def paper_table() -> None:
    rng = np.random.default_rng(2)
    print(f"\n{'n':>5} {'instances':>10} {'exact close pairs':>18} {'paper finds':>12} "
          f"{'paper false alarms':>19}")  # fmt: skip
    for n in (10, 20, 50):
        exact_total = paper_hits = paper_false = 0
        for _ in range(30):
            starts, goals = instance(n, rng)
            legs = np.linalg.norm(goals - starts, axis=1)
            duration = float(legs.max())  # synchronised: longest leg at 1 m/s
            speeds = np.maximum(legs / duration, 1e-9)
            close = {(i, j) for i, j, _, _ in transition_conflicts(starts, goals, SAFETY)}
            exact_total += len(close)
            for i in range(n):
                for j in range(i + 1, n):
                    flagged = paper_crossing_conflict(
                        starts[i], goals[i], starts[j], goals[j], speeds[i], speeds[j], tol=0.05
                    )
                    if flagged and (i, j) in close:
                        paper_hits += 1
                    elif flagged:
                        paper_false += 1
        print(f"{n:>5} {30:>10} {exact_total:>18} {paper_hits:>12} {paper_false:>19}")
    print(f"paper test with a 0.05 s tolerance on the crossing times; close = CPA < {SAFETY} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="accepted; the run is short anyway")
    parser.parse_args()
    print(
        f"collision checks on {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )
    print(
        "count = count_transition_conflicts (all pairs, one transition); loop = same CPA in a "
        "Python loop; all 1 seg = all_conflicts on a 1-segment trajectory; first 50 seg = "
        "first_conflict scanning 50 segments\n"
    )
    speed_table()
    paper_table()


if __name__ == "__main__":
    main()
