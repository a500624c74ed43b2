"""Assignment benchmark: time, makespan gap and conflicts of every solver, against scipy.

Run: .venv/bin/python bench/assignment.py [--quick] [--sizes 5 10 ...] [--instances 30]
Instances (seeded): n starts drawn uniformly on the ground (z = 0) at least 0.5 m apart in a
square arena sized to n (side max(2 R + 2, 1.5 sqrt(n)) m, R the formation radius), slots from
``reference_points(formation, n, spacing=0.5, altitude=1.0)`` at the arena's center (default a
regular n-gon, "pentagon"). Per n and solver: median time of one ``assign`` call (validation,
distances, solver and the exact conflict count of the result included; "(CPA count)" is that
count alone, "(bottleneck core)" the min-max solver alone on the distance matrix) and its ratio to
scipy ``linear_sum_assignment`` on the squared distances, measured on the same instances in the
same run; the makespan gap to the bottleneck optimum (mean and worst), the share of instances at the
optimum, and conflicting pairs per plan at the safety distance (default 0.3 m). FCA-SA runs with
its default settings up to --sa-max-n, with the collision penalty ("fca-sa") and without it
("fca-sa/pure": the paper's objective, makespan only).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from gcs.planner.assignment import AssignmentResult, assign
from gcs.planner.bottleneck import bottleneck_assignment
from gcs.planner.collision import count_transition_conflicts
from gcs.planner.formations import formation_info, reference_points

EXACT = ("bottleneck", "hungarian", "lexicographic", "auto")


def starts_for(n: int, side: float, rng: np.random.Generator, gap: float = 0.5) -> np.ndarray:
    """n points on the ground, uniform in a square of the given side, pairwise >= gap apart."""
    kept = np.empty((0, 2))
    while len(kept) < n:
        for p in rng.uniform(-side / 2, side / 2, (2 * n, 2)):
            if len(kept) == 0 or np.min(np.sum((kept - p) ** 2, axis=1)) >= gap * gap:
                kept = np.vstack([kept, p])
                if len(kept) == n:
                    break
    return np.column_stack([kept, np.zeros(n)])


def instance(n: int, formation: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    slots = reference_points(formation, n, spacing=0.5, altitude=1.0)
    radius = formation_info(formation).radius(0.5, n)
    side = max(2 * radius + 2.0, 1.5 * np.sqrt(n))
    return starts_for(n, side, rng), slots


@dataclass
class Row:
    times: list[float] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)
    conflicts: list[int] = field(default_factory=list)

    def add(self, r: AssignmentResult, optimum: float) -> None:
        self.times.append(r.elapsed)
        self.gaps.append(r.makespan / optimum - 1.0)
        self.conflicts.append(r.conflicts)


def timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run_size(
    n: int, args: argparse.Namespace, rng: np.random.Generator
) -> tuple[dict[str, Row], list[float], dict[str, list[float]]]:
    rows: dict[str, Row] = {}
    lsa_times: list[float] = []
    cpa_times: list[float] = []
    core_times: list[float] = []
    count = args.instances if n < 1000 else min(args.instances, args.big_instances)
    for k in range(count):
        starts, slots = instance(n, args.formation, rng)
        sq = cdist(starts, slots, "sqeuclidean")
        lsa_times.append(min(timed(lambda sq=sq: linear_sum_assignment(sq)) for _ in range(3)))
        dist = np.sqrt(sq)
        core_times.append(min(timed(lambda d=dist: bottleneck_assignment(d)) for _ in range(3)))
        results: dict[str, AssignmentResult] = {}
        for solver in EXACT:
            results[solver] = min(
                (assign(starts, slots, solver, safety=args.safety, seed=k) for _ in range(3)),
                key=lambda r: r.elapsed,
            )
        if n <= args.sa_max_n:
            results["fca-sa"] = assign(starts, slots, "fca-sa", safety=args.safety, seed=k)
            results["fca-sa/pure"] = assign(starts, slots, "fca-sa", safety=0.0, seed=k)
        optimum = results["bottleneck"].makespan
        goals = slots[results["bottleneck"].perm]
        cpa_times.append(
            min(
                timed(lambda p=starts, g=goals: count_transition_conflicts(p, g, args.safety))
                for _ in range(3)
            )
        )
        for name, r in results.items():
            rows.setdefault(name, Row()).add(r, optimum)
    return rows, lsa_times, {"(CPA count)": cpa_times, "(bottleneck core)": core_times}


def machine() -> str:
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20, 50, 100, 1000])
    parser.add_argument("--instances", type=int, default=30, help="instances per size")
    parser.add_argument("--big-instances", type=int, default=10, help="instances at n >= 1000")
    parser.add_argument("--sa-max-n", type=int, default=100, help="largest n for FCA-SA")
    parser.add_argument("--formation", default="pentagon", help="slot formation kind")
    parser.add_argument("--safety", type=float, default=0.3, help="safety distance, m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="5 instances, FCA-SA up to n=20")
    args = parser.parse_args()
    if args.quick:
        args.instances, args.big_instances, args.sa_max_n = 5, 3, 20
    print(f"machine: {machine()}, load average {os.getloadavg()[0]:.1f}")
    print(
        f"instances: {args.instances} per n ({args.big_instances} at n >= 1000), formation "
        f"{args.formation!r} spacing 0.5 m at 1 m, starts >= 0.5 m apart, safety {args.safety} m"
    )
    print()
    header = (
        f"{'n':>5} {'solver':<17} {'median ms':>10} {'x scipy':>8} {'gap mean':>9} "
        f"{'gap max':>8} {'at opt':>7} {'conflicts':>9}"
    )
    print(header)
    print("-" * len(header))
    rng = np.random.default_rng(args.seed)
    for n in args.sizes:
        rows, lsa, parts = run_size(n, args, rng)
        base = statistics.median(lsa)
        print(f"{n:>5} {'scipy LSA':<17} {base * 1e3:>10.3f} {1.0:>8.3g}")
        for name, samples in parts.items():
            med = statistics.median(samples)
            print(f"{n:>5} {name:<17} {med * 1e3:>10.3f} {med / base:>8.3g}")
        for name, row in rows.items():
            med = statistics.median(row.times)
            gaps = np.array(row.gaps)
            at_opt = 100.0 * np.mean(gaps <= 1e-9)
            print(
                f"{n:>5} {name:<17} {med * 1e3:>10.3f} {med / base:>8.3g} "
                f"{100 * gaps.mean():>8.2f}% {100 * gaps.max():>7.2f}% {at_opt:>6.0f}% "
                f"{np.mean(row.conflicts):>9.2f}"
            )
        print(flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
