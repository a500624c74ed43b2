"""Assignment benchmark: time, makespan gap and conflicts of every solver, against baselines.

Run: .venv/bin/python bench/assignment.py [--quick] [--sizes 10 30 ...] [--family pads|random]
Instances (seeded). ``pads`` (default): n UAVs on pads of a 0.8 m ground grid (a random n of the
ceil(sqrt(1.5 n))^2 cells), slots 1 m up at 0.6 m spacing, alternately a square grid and a ring
(regular n-gon), turned and shifted at random. ``random``: starts uniform on the ground >= 0.5 m
apart, slots a regular n-gon at 0.5 m (``reference_points``). Safety 0.3 m.

Per n and solver: median time of one ``assign`` call (validation, distances, solver and the exact
conflict count of the result), its ratio to scipy ``linear_sum_assignment`` on the squared
distances and, for FCA-SA, to the previous FCA-SA (one proposal at a time, kept below as
``OldAnneal``) on the same instances in the same run; the makespan gap to the bottleneck optimum
(mean, worst), the share of instances at the optimum and the conflicting pairs per plan. Parts
timed alone: "(CPA count)" the exact conflict count of n UAVs, "(bottleneck core)" the min-max
solver on the distance matrix, "lexicographic/nocheck" the solver without the conflict count.
"auto (repair)" is ``auto`` on instances whose lexicographic plan conflicts (count shown): those
among the instances above and further ones drawn (seeded) until ``--repair-instances`` are found;
"auto/old (repair)" the same with the previous FCA-SA as the repair, "auto/prev (repair)" with
the repair started at the paper's T0 = 1000 (its start before T0 = 200). "fca-sa/prev" is the
batched FCA-SA with the schedule before its short hot levels (``hot=1, warm=inf``: every level
the full proposals, exchanges repaired at any temperature; seed for seed the runs of the
previous version, on the current conflict kernel). Column "x prev": the ratio to the "prev" row
on the same instances.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from gcs.model.kinematics import Kinematics
from gcs.planner.assignment import AssignmentResult, assign
from gcs.planner.bottleneck import augment_one, bottleneck_assignment, lower_bound
from gcs.planner.collision import closest_approach, count_transition_conflicts, too_close
from gcs.planner.formations import formation_info, reference_points
from gcs.planner.sa import SAParams

EXACT = ("bottleneck", "hungarian", "lexicographic", "auto")
# the batched FCA-SA before the short hot levels (the schedule of the previous version)
PREV: dict[str, object] = {"hot": 1.0, "warm": math.inf}
# auto's repair before it started at T0 = 200
AUTO_PREV: dict[str, object] = {"t0": 1000.0}


# --- instances -------------------------------------------------------------------------------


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


def random_instance(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    slots = reference_points("pentagon", n, spacing=0.5, altitude=1.0)
    radius = formation_info("pentagon").radius(0.5, n)
    side = max(2 * radius + 2.0, 1.5 * np.sqrt(n))
    return starts_for(n, side, rng), slots


def pads_instance(n: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    side = math.ceil(math.sqrt(1.5 * n))
    cells = rng.choice(side * side, n, replace=False)
    pads = 0.8 * np.column_stack([cells % side, cells // side]).astype(float)
    pads -= pads.mean(axis=0)
    if k % 2 == 0:  # square grid of slots
        cols = math.ceil(math.sqrt(n))
        xy = 0.6 * np.column_stack([np.arange(n) % cols, np.arange(n) // cols]).astype(float)
        xy -= xy.mean(axis=0)
    else:  # ring
        xy = reference_points("pentagon", n, spacing=0.6, altitude=0.0)[:, :2]
    yaw = rng.uniform(0, 2 * np.pi)
    turn = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    xy = xy @ turn + rng.uniform(-1, 1, 2)
    return np.column_stack([pads, np.zeros(n)]), np.column_stack([xy, np.ones(n)])


# --- the previous FCA-SA, one proposal at a time (baseline) ---------------------------------


class OldAnneal:
    """The FCA-SA this project shipped before the batched one: same schedule, moves and energy,
    every proposal evaluated alone against the current plan (numpy on single moves)."""

    def __init__(self, cost: np.ndarray, starts: np.ndarray, slots: np.ndarray, safety: float):
        self.cost, self.starts, self.slots, self.safety = cost, starts, slots, safety
        self.n = cost.shape[0]
        self.rows = np.arange(self.n)
        self.w0 = starts[:, None, :] - starts[None, :, :]

    def set(self, perm: np.ndarray) -> None:
        self.perm = perm.copy()
        self.times = self.cost[self.rows, self.perm]
        self.makespan = float(self.times.max())
        self.sumsq = float(np.dot(self.times, self.times))
        self.delta = self.slots[self.perm] - self.starts
        _, d = closest_approach(self.w0, self.delta[:, None, :] - self.delta[None, :, :])
        self.hit = too_close(d, self.safety)
        np.fill_diagonal(self.hit, False)
        self.degree = self.hit.sum(axis=1)
        self.conflicts = int(self.degree.sum()) // 2

    def cheap(self, rows: np.ndarray, cols: np.ndarray) -> tuple[float, float, np.ndarray]:
        old, new = self.times[rows], self.cost[rows, cols]
        if old.max() < self.makespan:
            makespan = max(self.makespan, float(new.max()))
        else:
            self.times[rows] = new
            makespan = float(self.times.max())
            self.times[rows] = old
        return makespan, max(self.sumsq - float(old @ old) + float(new @ new), 0.0), new

    def involved(self, rows: np.ndarray) -> int:
        block = self.hit[rows]
        return int(block.sum()) - int(block[:, rows].sum()) // 2

    def conflict_rows(
        self, rows: np.ndarray, cols: np.ndarray, involved: int
    ) -> tuple[int, np.ndarray]:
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
        rows: np.ndarray,
        cols: np.ndarray,
        new: np.ndarray,
        makespan: float,
        sumsq: float,
        conflicts: int,
        hit: np.ndarray,
    ) -> None:
        self.perm[rows] = cols
        self.times[rows] = new
        self.delta[rows] = self.slots[cols] - self.starts[rows]
        self.makespan, self.sumsq, self.conflicts = makespan, sumsq, conflicts
        self.degree += hit.sum(axis=0) - self.hit[rows].sum(axis=0)
        self.hit[rows, :] = hit
        self.hit[:, rows] = hit.T
        self.degree[rows] = hit.sum(axis=1)

    def swap(self, rng: np.random.Generator, focus: float) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        if focus > 0 and rng.random() < focus:
            if self.conflicts > 0 and rng.random() < 0.5:
                rows = np.flatnonzero(self.degree)
                i = int(rows[rng.integers(rows.size)])
                partners = np.flatnonzero(self.hit[i])
                j = int(partners[rng.integers(partners.size)])
                return np.array([i, j]), self.perm[[j, i]]
            rows = np.flatnonzero(self.times >= self.makespan)
            i = int(rows[rng.integers(rows.size)])
        else:
            i = int(rng.integers(n))
        j = int(rng.integers(n - 1))
        j += j >= i
        return np.array([i, j]), self.perm[[j, i]]

    def chain(self) -> tuple[np.ndarray, np.ndarray] | None:
        i = int(np.argmax(self.times))
        allowed = self.cost < self.makespan
        allowed[self.rows, self.perm] = True
        allowed[i, self.perm[i]] = False
        ml = self.perm.copy()
        mr = np.empty_like(ml)
        mr[ml] = self.rows
        mr[ml[i]], ml[i] = -1, -1
        if not augment_one(allowed, ml, mr)[0]:
            return None
        rows = np.flatnonzero(ml != self.perm)
        return rows, ml[rows]

    def run(
        self,
        init: np.ndarray,
        rng: np.random.Generator,
        reference: float,
        iters: int | None = None,
        target: float | None = None,
    ) -> np.ndarray:
        p = SAParams(iters=iters)
        n, scale, soft = self.n, 1000.0 / reference, p.conflict_weight * reference
        self.set(init)

        def energy(makespan: float, sumsq: float, conflicts: int) -> float:
            return scale * (makespan + soft * conflicts + p.tie_weight * math.sqrt(sumsq / n))

        best_perm, best_key = (
            self.perm.copy(),
            (self.makespan + 1000.0 * self.conflicts, self.sumsq),
        )
        e, temperature, stall = energy(self.makespan, self.sumsq, self.conflicts), p.t0, 0
        done = target is not None and best_key[0] <= target
        while temperature > p.tf and not done:
            level_perm, level_e = self.perm.copy(), e
            for _ in range(p.proposals(n)):
                stall += 1
                move = self.chain() if rng.random() < p.chain else self.swap(rng, p.focus)
                slack = -temperature * math.log(1.0 - rng.random())
                if move is not None:
                    rows, cols = move
                    makespan, sumsq, new = self.cheap(rows, cols)
                    inv = self.involved(rows)
                    if energy(makespan, sumsq, self.conflicts - inv) - e <= slack:
                        conflicts, hit = self.conflict_rows(rows, cols, inv)
                        candidate = energy(makespan, sumsq, conflicts)
                        if candidate - e <= slack:
                            self.apply(rows, cols, new, makespan, sumsq, conflicts, hit)
                            e = candidate
                            key = (self.makespan + 1000.0 * self.conflicts, self.sumsq)
                            if key < best_key:
                                best_key, best_perm, stall = key, self.perm.copy(), 0
                                if target is not None and key[0] <= target:
                                    done = True
                                    break
                            if e < level_e:
                                level_perm, level_e = self.perm.copy(), e
                if stall >= p.stall_limit(n):
                    cut = int(rng.integers(1, n))
                    self.set(np.concatenate([self.perm[cut:], self.perm[:cut]]))
                    e = energy(self.makespan, self.sumsq, self.conflicts)
                    level_perm, level_e, stall = self.perm.copy(), e, 0
            if level_e < e:
                self.set(level_perm)
                e = energy(self.makespan, self.sumsq, self.conflicts)
            temperature *= p.cooling
        return best_perm


def old_fca_sa(
    starts: np.ndarray, slots: np.ndarray, safety: float, seed: int
) -> tuple[float, float, int]:
    """(elapsed, makespan, conflicts) of the previous FCA-SA as ``assign(..., "fca-sa")`` ran it."""
    t = time.perf_counter()
    kin = Kinematics()
    dist = cdist(starts, slots)
    cost = np.asarray(kin.duration(dist))
    rng = np.random.default_rng(seed)
    init = rng.permutation(len(starts)).astype(np.intp)
    reference = float(kin.duration(lower_bound(dist)))
    perm = OldAnneal(cost, starts, slots, safety).run(init, rng, reference)
    conflicts = count_transition_conflicts(starts, slots[perm], safety)
    elapsed = time.perf_counter() - t
    return elapsed, float(cost[np.arange(len(perm)), perm].max()), conflicts


def old_auto(
    starts: np.ndarray, slots: np.ndarray, safety: float, seed: int
) -> tuple[float, float, int]:
    """(elapsed, makespan, conflicts) of ``auto`` with the previous FCA-SA as its repair."""
    t = time.perf_counter()
    lex = assign(starts, slots, "lexicographic", safety=safety)
    kin = Kinematics()
    dist = cdist(starts, slots)
    cost = np.asarray(kin.duration(dist))
    reference = float(kin.duration(lower_bound(dist)))
    iters = min(SAParams().proposals(len(starts)), 200)
    rng = np.random.default_rng(seed)
    perm = OldAnneal(cost, starts, slots, safety).run(lex.perm, rng, reference, iters, lex.makespan)
    conflicts = count_transition_conflicts(starts, slots[perm], safety)
    makespan = float(cost[np.arange(len(perm)), perm].max())
    if makespan + 1000.0 * conflicts >= lex.objective:
        makespan, conflicts = lex.makespan, lex.conflicts
    return time.perf_counter() - t, makespan, conflicts


# --- measurement -----------------------------------------------------------------------------


@dataclass
class Row:
    times: list[float] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)
    conflicts: list[int] = field(default_factory=list)

    def add(self, elapsed: float, makespan: float, conflicts: int, optimum: float) -> None:
        self.times.append(elapsed)
        self.gaps.append(makespan / optimum - 1.0)
        self.conflicts.append(conflicts)


def timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def best_of(k: int, fn: Callable[[], AssignmentResult]) -> AssignmentResult:
    return min((fn() for _ in range(k)), key=lambda r: r.elapsed)


def measure(
    n: int,
    k: int,
    starts: np.ndarray,
    slots: np.ndarray,
    args: argparse.Namespace,
    parts: dict[str, list[float]],
) -> dict[str, AssignmentResult]:
    """Every solver on one instance (best of 3 for the exact ones); parts timed alone."""
    safety = args.safety
    sq = cdist(starts, slots, "sqeuclidean")
    parts["scipy LSA"].append(min(timed(lambda: linear_sum_assignment(sq)) for _ in range(3)))
    dist = np.sqrt(sq)
    parts["(bottleneck core)"].append(
        min(timed(lambda: bottleneck_assignment(dist)) for _ in range(3))
    )
    res = {s: best_of(3, lambda s=s: assign(starts, slots, s, safety=safety)) for s in EXACT}
    res["lexicographic/nocheck"] = best_of(
        3, lambda: assign(starts, slots, "lexicographic", safety=0.0)
    )
    if n <= args.sa_max_n:
        res["fca-sa"] = assign(starts, slots, "fca-sa", safety=safety, seed=k)
        res["fca-sa/full"] = assign(
            starts, slots, "fca-sa", safety=safety, seed=k, stop_at_bound=False
        )
        res["fca-sa/mult"] = assign(
            starts, slots, "fca-sa", safety=safety, seed=k, penalty="multiplicative"
        )
        res["fca-sa/prev"] = assign(starts, slots, "fca-sa", safety=safety, seed=k, **PREV)
    goals = slots[res["bottleneck"].perm]
    parts["(CPA count)"].append(
        min(timed(lambda: count_transition_conflicts(starts, goals, safety)) for _ in range(3))
    )
    return res


def run_size(n: int, args: argparse.Namespace, rng: np.random.Generator) -> dict[str, Row]:
    rows: dict[str, Row] = {}
    parts: dict[str, list[float]] = {"scipy LSA": [], "(CPA count)": [], "(bottleneck core)": []}
    count = args.instances if n < 1000 else min(args.instances, args.big_instances)
    safety = args.safety
    for k in range(count):
        if args.family == "pads":
            starts, slots = pads_instance(n, k, rng)
        else:
            starts, slots = random_instance(n, rng)
        res = measure(n, k, starts, slots, args, parts)
        optimum = res["bottleneck"].makespan
        for name, r in res.items():
            rows.setdefault(name, Row()).add(r.elapsed, r.makespan, r.conflicts, optimum)
        if n <= args.old_max_n and k < args.old_instances:
            rows.setdefault("fca-sa/old", Row()).add(*old_fca_sa(starts, slots, safety, k), optimum)
    if n <= args.sa_max_n:
        repair_rows(n, args, rows)
    for name, samples in parts.items():
        rows[name] = Row(times=samples)
    return rows


def repair_rows(n: int, args: argparse.Namespace, rows: dict[str, Row]) -> None:
    """``auto`` (and its baselines) on ``--repair-instances`` instances whose lexicographic plan
    conflicts: the main instances' generator continued in a stream of its own (seeded by n)."""
    rng = np.random.default_rng([args.seed, n])
    found = 0
    for k in range(50 * args.repair_instances):
        if found == args.repair_instances:
            break
        if args.family == "pads":
            starts, slots = pads_instance(n, k, rng)
        else:
            starts, slots = random_instance(n, rng)
        lex = assign(starts, slots, "lexicographic", safety=args.safety)
        if lex.conflicts == 0:
            continue
        found += 1
        optimum = lex.makespan  # the bottleneck optimum
        for name, options in (("auto (repair)", {}), ("auto/prev (repair)", AUTO_PREV)):
            r = assign(starts, slots, "auto", safety=args.safety, **options)  # type: ignore[arg-type]
            rows.setdefault(name, Row()).add(r.elapsed, r.makespan, r.conflicts, optimum)
        if n <= args.old_max_n:
            rows.setdefault("auto/old (repair)", Row()).add(
                *old_auto(starts, slots, args.safety, k), optimum
            )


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


def report(n: int, rows: dict[str, Row]) -> None:
    base = statistics.median(rows["scipy LSA"].times)
    old = rows.get("fca-sa/old")
    prev = {"auto (repair)": "auto/prev (repair)"}
    for name, row in rows.items():
        med = statistics.median(row.times)
        line = f"{n:>5} {name:<22} {med * 1e3:>10.3f} {med / base:>8.3g}"
        ref = prev.get(name, "fca-sa/prev" if name == "fca-sa" else "")
        if ref in rows:  # same instances, same run
            line += f" {med / statistics.median(rows[ref].times):>7.3g}"
        else:
            line += f" {'':>7}"
        if name == "auto (repair)" and "auto/old (repair)" in rows:
            line += f" {med / statistics.median(rows['auto/old (repair)'].times):>7.3g}"
        elif name.startswith("fca-sa") and old is not None:
            # the old solver ran on the first instances only: compare on those
            paired = statistics.median(row.times[: len(old.times)])
            line += f" {paired / statistics.median(old.times):>7.3g}"
        else:
            line += f" {'':>7}"
        if row.gaps:
            gaps = np.array(row.gaps)
            at_opt = 100.0 * np.mean(gaps <= 1e-9)
            line += (
                f" {100 * gaps.mean():>8.2f}% {100 * gaps.max():>7.2f}% {at_opt:>6.0f}%"
                f" {np.mean(row.conflicts):>9.2f} {len(row.gaps):>4}"
            )
        print(line)
    print(flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 30, 100, 1000])
    parser.add_argument("--instances", type=int, default=20, help="instances per size")
    parser.add_argument("--big-instances", type=int, default=5, help="instances at n >= 1000")
    parser.add_argument("--family", choices=("pads", "random"), default="pads")
    parser.add_argument("--sa-max-n", type=int, default=100, help="largest n for FCA-SA")
    parser.add_argument("--old-max-n", type=int, default=100, help="largest n for the old SA")
    parser.add_argument("--old-instances", type=int, default=6, help="instances for the old SA")
    parser.add_argument(
        "--repair-instances", type=int, default=10, help="conflicting instances for auto's repair"
    )
    parser.add_argument("--safety", type=float, default=0.3, help="safety distance, m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="5 instances, SA up to n=30")
    args = parser.parse_args(argv)
    if args.quick:
        args.instances, args.big_instances, args.sa_max_n = 5, 2, 30
        args.repair_instances = 3
        args.old_max_n, args.old_instances = 10, 3
    print(f"machine: {machine()}, load average {os.getloadavg()[0]:.1f}")
    print(
        f"family {args.family!r}, {args.instances} instances per n ({args.big_instances} at "
        f"n >= 1000, old FCA-SA on the first {args.old_instances} up to n = {args.old_max_n}), "
        f"safety {args.safety} m"
    )
    print()
    header = (
        f"{'n':>5} {'solver':<22} {'median ms':>10} {'x scipy':>8} {'x prev':>7} {'x old':>7} "
        f"{'gap mean':>9} "
        f"{'gap max':>8} {'at opt':>7} {'conflicts':>9} {'runs':>4}"
    )
    print(header)
    print("-" * len(header))
    rng = np.random.default_rng(args.seed)
    for n in args.sizes:
        report(n, run_size(n, args, rng))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
