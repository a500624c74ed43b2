"""Soak: the station flies N missions back to back in simulated time; memory and handles flat.

Run: .venv/bin/python bench/soak.py [--quick] [--missions N]

The station (``gcs.station.daemon.serve``, in-process, no bus, no web console) runs on a
``SimClock``, so simulated time goes as fast as the CPU allows. Its one ``sim://`` fleet has 5
vehicles that fly 35 s on a battery (``endurance=35``) and the default battery swap (a person
puts a fresh pack in after 20 s on the ground). Each mission (take-off, pentagon, hold 3 s, one
landmark, hold 2 s, land; about 11 s, a third of a battery) is started through the station's
command path (``Station.commands.handle_command`` with a ``start`` Command) once the station is
idle and has noticed the swap of every UAV (``battery_swapped``): without swaps the third start
would be refused. Recorded: missions done, the resident memory of the station and of its
planning process, asyncio tasks, open file descriptors and threads at mission 10 (the warm
baseline) and at every tenth of the run, and the wall time per mission (start to next start,
including 20 s of simulated time on the ground).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.clock import SimClock  # noqa: E402
from gcs.station.remote import Command  # noqa: E402
from gcs.station.service import Station  # noqa: E402
from tests.support.missions import (  # noqa: E402
    SOAK_IDS,
    SOAK_MISSION,
    resources,
    soak_config,
)
from tests.support.station import Events, running_station  # noqa: E402


def rss_kib(pid: int | str = "self") -> int:
    """Resident memory of a process in KiB (VmRSS; 0 when it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def sample(station: Station, k: int, wall: list[float]) -> dict[str, Any]:
    planner = station.planning.pid
    recent = wall[-10:]
    tasks, fds, threads = resources()
    return {
        "mission": k,
        "rss_mib": rss_kib() / 1024,
        "planner_mib": rss_kib(planner) / 1024 if planner is not None else 0.0,
        "tasks": tasks,
        "fds": fds,
        "threads": threads,
        "events": len(station.events),
        "wall_ms": 1000.0 * sum(recent) / max(len(recent), 1),
    }


async def soak(n: int, log_dir: Path) -> tuple[int, int, list[dict[str, Any]], float, float]:
    cfg = soak_config(log_dir)
    marks = {10, n, *(max(1, round(n * f / 10)) for f in range(1, 10))}
    rows: list[dict[str, Any]] = []
    wall: list[float] = []
    done = refused = 0
    async with running_station(cfg, SimClock(), timeout=60.0) as station:
        events = Events(station)
        t_start = time.perf_counter()
        for k in range(1, n + 1):
            t0 = time.perf_counter()
            await station.idle.wait()
            after = len(events.seen)
            cmd = Command(id=f"soak-{k}", cmd="start", args={"document": SOAK_MISSION})
            reply = await station.commands.handle_command(cmd)
            if not reply.ok:
                refused += 1
                print(f"mission {k} refused: {reply.reason}", flush=True)
                await station.clock.sleep(5.0)
                continue
            end = await events.wait("mission_end", after=after, timeout=120.0)
            done += end.detail.get("state") == "done"
            await station.idle.wait()
            swapped = len(events.seen)
            for uav in SOAK_IDS:  # the batteries are swapped on the ground before the next one
                await events.wait("battery_swapped", uav, timeout=120.0, after=swapped)
            for old in Path(log_dir).glob("*.jsonl"):  # one flight log per mission piles up on
                old.unlink()  # disk (the station does not rotate them): not measured here
            events.seen.clear()
            wall.append(time.perf_counter() - t0)
            if k in marks:
                rows.append(sample(station, k, wall))
                print(f"  mission {k}/{n}: {rows[-1]}", flush=True)
        sim_t = station.clock.now()
        total = time.perf_counter() - t_start
    return done, refused, rows, sim_t, total


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 missions")
    parser.add_argument("--missions", type=int, default=None, help="default 1000 (20 --quick)")
    args = parser.parse_args()
    n = args.missions or (20 if args.quick else 1000)
    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        done, refused, rows, sim_t, total = asyncio.run(soak(n, Path(tmp)))
    print(f"\nsoak: {done}/{n} missions done, {refused} refused; {sim_t:.0f} s simulated")
    print(f"in {total:.0f} s wall ({1000 * total / n:.0f} ms per mission)\n")
    head = ["mission", "rss_mib", "planner_mib", "tasks", "fds", "threads", "events", "wall_ms"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        cells = [f"{r[h]:.1f}" if isinstance(r[h], float) else str(r[h]) for h in head]
        print("| " + " | ".join(cells) + " |")
    base = next((r for r in rows if r["mission"] == 10), rows[0] if rows else None)
    if base is not None and rows:
        last = rows[-1]
        print(
            f"\nfrom mission {base['mission']} to {last['mission']}: RSS "
            f"{last['rss_mib'] - base['rss_mib']:+.1f} MiB, planner "
            f"{last['planner_mib'] - base['planner_mib']:+.1f} MiB, tasks "
            f"{last['tasks'] - base['tasks']:+d}, fds {last['fds'] - base['fds']:+d}, threads "
            f"{last['threads'] - base['threads']:+d}"
        )
    if done != n:
        sys.exit(1)


if __name__ == "__main__":
    main()
