"""Scale benchmark: 10 / 100 / 300 / 1000 UAVs planned and flown over sim:// in simulated time.

Run: .venv/bin/python bench/scale.py [--quick] [--sizes 10,100]
For each n, one formation-switch mission (a grid on its pads, a filled hexagon, the grid again;
spacing 1 m, 50 Hz) is built and:

- planned with each solver (`auto`, `lexicographic`, `bottleneck`, `hungarian`; `fca-sa` up to
  n = 100, one plan): wall time of `plan()` (assignment, trajectories, checks),
  median of the repeats, and whether the plan passes its checks (`bottleneck` and `hungarian`
  ignore collisions: their plans may have close pairs);
- flown once over sim:// in simulated time with a flight log of every tick: wall time per tick
  (loop, simulator and log together), overruns in simulated time, the flight's result;
- the log's size per simulated second: plain and gzip (`--log-gzip`), every tick and every 5th
  (`--log-every 5`). The variants re-write the flown log's lines the way the recorder writes
  them (one write and flush per line, the same gzip stream) instead of flying four times.

`--prune-ab` instead plans `auto` at each n with the pruned separation checks and with the
all-pairs checks alternately (``gcs.planner.collision.PRUNE_MIN_N``), `--repeats` times each, and
prints both medians, their ratio, the checks' share (the plan's `separation` check alone) and
whether both plans and their check texts are identical; nothing is flown.

`--links` (on by default, off with `--no-links`) then measures, per n, what reaches the vehicles
and the consoles, in real time:

- MAVLink: a formation switch of n simulated vehicles in one ``python -m sim mavlink`` process
  flown by ``gcs.runtime.runner.fly`` over ``udpin:`` (bench/mavlink.py ``--flight``): setpoints
  delivered (received by the simulator / sent by the link), per vehicle per second, CPU of both
  processes, overruns, NAV_LAND acknowledged; up to 255 vehicles, the system ids of one MAVLink
  network (more need more links);
- Crazyflie: real cflib against the CRTP simulator, all n on one simulated 2M Crazyradio
  (bench/crazyflie.py ``--radio``), 50 Hz loop, the link keeping the radio's budget, while n is
  within what one radio carries (18); above it, the radios it would take;
- MQTT: the station flying n ``sim://`` UAVs with state at 10 Hz through mosquitto to a
  subscriber in its own process (bench/bus.py): UAV states delivered per second on the swarm
  topic, latency p50 / p99, the station's and the broker's CPU;
- ``sim://``: in-process, every setpoint reaches the simulated vehicle (no loss configured).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.clock import SimClock  # noqa: E402
from gcs.missionfile import parse_mission  # noqa: E402
from gcs.model.mission import MissionSpec  # noqa: E402
from gcs.planner import collision  # noqa: E402
from gcs.planner.formations import reference_points  # noqa: E402
from gcs.planner.missions import plan  # noqa: E402
from gcs.runtime.logfile import open_log_writer  # noqa: E402
from gcs.runtime.runner import fly  # noqa: E402

RATE = 50.0
SOLVERS = ("auto", "lexicographic", "bottleneck", "hungarian", "fca-sa")
SA_MAX_N = 100  # fca-sa above it: minutes per plan


def mission(n: int) -> MissionSpec:
    """n UAVs on pads laid out as the grid they form, switching to a filled hexagon and back."""
    half = math.ceil(math.sqrt(n)) / 2 + 3.0
    side = 2 * half
    pads = reference_points("grid", n, 1.0, (half, half), 0.0)
    doc: dict[str, Any] = {
        "type": "formation_switch",
        "name": f"scale {n}",
        "arena": {"x": [0, side], "y": [0, side], "z": [0, 6]},
        "limits": {"v_max": 1.0, "a_max": 1.0, "safety": 0.3, "endurance": 1000},
        "fleet": [
            {"id": f"u{k + 1:04d}", "start": [float(x), float(y), 0.0]}
            for k, (x, y, _) in enumerate(pads)
        ],
        "formation": {"kind": "grid", "spacing": 1.0, "altitude": 2.0, "center": [half, half]},
        "timing": {"takeoff": 4, "first_hold": 2, "hold": 2, "leg": 20, "landing": 4},
        "formation_switch": {
            "sequence": [{"kind": "filled_hexagon"}, {"kind": "grid"}],
        },
        "solver": {"name": "auto", "seed": 0},
    }
    return parse_mission(doc, source=f"scale_{n}.yaml")


def plan_times(
    spec: MissionSpec, solvers: list[str], repeats: int
) -> dict[str, tuple[float, bool] | None]:
    """Per solver: (median seconds of ``plan``, whether the plan passes its checks)."""
    out: dict[str, tuple[float, bool] | None] = {}
    for name in solvers:
        if name == "fca-sa" and spec.n > SA_MAX_N:
            out[name] = None
            continue
        s = spec.solver
        one = MissionSpec(**{**spec.__dict__, "solver": type(s)(name=name, seed=0)})
        times = []
        for _ in range(1 if name == "fca-sa" else repeats):
            t = time.perf_counter()
            p = plan(one)
            times.append(time.perf_counter() - t)
        out[name] = (statistics.median(times), p.checks.ok)
    return out


def rewrite(lines: list[str], path: Path, every: int) -> int:
    """Write the log's lines as the recorder would with ``every`` and return the bytes."""
    kept = 0
    with open_log_writer(path) as f:
        for line in lines:
            if '"type":"tick"' in line[:20]:
                kept += 1
                if (kept - 1) % every:
                    continue
            f.write(line + "\n")
            f.flush()
    return path.stat().st_size


def flight(spec: MissionSpec, tmp: Path) -> dict[str, Any]:
    t = time.perf_counter()
    report = asyncio.run(fly(spec, None, SimClock(), tmp, None, rate=RATE))
    wall = time.perf_counter() - t
    log = tmp / f"scale_{spec.n}.jsonl"
    lines = log.read_text(encoding="utf-8").splitlines()
    seconds = report.ticks / RATE
    sizes = {}
    for every in (1, 5):
        for gz in (False, True):
            target = tmp / f"v{every}.jsonl{'.gz' if gz else ''}"
            sizes[(every, gz)] = rewrite(lines, target, every) / seconds
    return {
        "ok": report.success,
        "reasons": report.reasons,
        "ticks": report.ticks,
        "overruns": report.overruns,
        "flown": report.flown_time,
        "wall": wall,
        "tick_ms": wall / max(report.ticks, 1) * 1e3,
        "bytes_per_s": sizes,
    }


def cell(result: tuple[float, bool] | None) -> str:
    if result is None:
        return "-"
    seconds, ok = result
    return f"{seconds * 1e3:,.0f} ms" + ("" if ok else " (fails checks)")


def kb(x: float) -> str:
    return f"{x / 1e3:,.0f} kB/s" if x < 1e6 else f"{x / 1e6:.1f} MB/s"


def prune_ab(sizes: list[int], repeats: int) -> None:
    """Plan auto with pruned and all-pairs checks, alternating, in this one process."""
    print("| n | plan, all-pairs checks | plan, pruned checks | ratio | separation check "
          "all-pairs / pruned | ratio | same plan and checks |")  # fmt: skip
    print("|---" * 7 + "|")
    pruned = collision.PRUNE_MIN_N
    for n in sizes:
        spec = mission(n)
        walls: dict[bool, list[float]] = {False: [], True: []}
        checks: dict[bool, list[float]] = {False: [], True: []}
        out: dict[bool, Any] = {}
        for _ in range(repeats):
            for on in (False, True):
                collision.PRUNE_MIN_N = pruned if on else sys.maxsize
                t = time.perf_counter()
                p = plan(spec)
                walls[on].append(time.perf_counter() - t)
                t = time.perf_counter()
                collision.all_conflicts(p.trajectory, spec.limits.safety, limit=100)
                collision.min_separation(p.trajectory)
                checks[on].append(time.perf_counter() - t)
                out[on] = p
        collision.PRUNE_MIN_N = pruned
        same = bool(
            np.array_equal(out[False].trajectory.end, out[True].trajectory.end)
            and out[False].checks == out[True].checks
        )
        w = {on: statistics.median(v) for on, v in walls.items()}
        c = {on: statistics.median(v) for on, v in checks.items()}
        print(
            f"| {n} | {w[False]:.3f} s | {w[True]:.3f} s | {w[False] / w[True]:.2f}x | "
            f"{c[False]:.3f} / {c[True]:.3f} s | {c[False] / c[True]:.1f}x | {same} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n = 10, 100, 300; two solvers")
    ap.add_argument("--sizes", default=None, help="comma-separated n (default 10,100,300,1000)")
    ap.add_argument("--json", action="store_true", help="also print the numbers as JSON")
    ap.add_argument("--prune-ab", action="store_true", help="pruned vs all-pairs checks only")
    ap.add_argument("--repeats", type=int, default=3, help="plans per variant with --prune-ab")
    ap.add_argument("--no-links", dest="links", action="store_false", help="plan and sim only")
    ap.add_argument("--link-sizes", default=None, help="n for the links table (default: --sizes)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the bench stations' insecure-bus warnings
    sizes = (
        [int(s) for s in args.sizes.split(",")]
        if args.sizes
        else ([10, 100, 300] if args.quick else [10, 100, 300, 1000])
    )
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    if args.prune_ab:
        prune_ab(sizes, args.repeats)
        return
    solvers = ["auto", "lexicographic"] if args.quick else list(SOLVERS)
    repeats = 1 if args.quick else 3
    print("| n | plan " + " | plan ".join(solvers) + " | flown (sim s) | wall | per tick "
          "| overruns | log plain 1 / 5 | log gzip 1 / 5 |")  # fmt: skip
    print("|---" * (len(solvers) + 7) + "|")
    results = []
    for n in sizes:
        spec = mission(n)
        planned = plan_times(spec, solvers, repeats)
        with tempfile.TemporaryDirectory() as d:
            fl = flight(spec, Path(d))
        b = fl["bytes_per_s"]
        cells = [cell(planned[s]) for s in solvers]
        verdict = "" if fl["ok"] else f" FAILED: {fl['reasons']}"
        print(
            f"| {n} | " + " | ".join(cells) + f" | {fl['flown']:.1f} | {fl['wall']:.1f} s | "
            f"{fl['tick_ms']:.2f} ms | {fl['overruns']} | {kb(b[(1, False)])} / "
            f"{kb(b[(5, False)])} | {kb(b[(1, True)])} / {kb(b[(5, True)])} |{verdict}",
            flush=True,
        )
        row = {k: v for k, v in fl.items() if k != "bytes_per_s"}
        row["log"] = {f"every{e}{'_gz' if g else ''}": v for (e, g), v in b.items()}
        results.append({"n": n, "plan": planned, **row})
    if args.links:
        link_sizes = (
            [int(x) for x in args.link_sizes.split(",")]
            if args.link_sizes
            else ([10, 100] if args.quick else sizes)
        )
        from _scale_links import links_table  # bench/_scale_links.py (real time)

        results.append({"links": links_table(link_sizes, quick=args.quick)})
    if args.json:
        print(json.dumps(results, indent=2, default=str))


if __name__ == "__main__":
    main()
