"""Bus benchmark: state throughput and latency to a subscriber; CPU and loop jitter with the bus.

Run: .venv/bin/python bench/bus.py [--quick] [--sizes 10 100 300 1000]

For each n simulated UAVs (``sim://``; default 10 and 100), the station
(``gcs.station.daemon.serve``, in-process, real time, control loop at 50 Hz) flies a 10 s
mission (take-off, line formation, one move, land) three times: without a bus (the baseline),
and publishing its state at 10 Hz to a local mosquitto with one subscriber, in its own process
as a console is, on the per-UAV topics ``gcs/bench/uav/+/state`` or on the swarm topic
``gcs/bench/swarm``. The subscriber measures the latency of every UAV state: the message's
``t`` (the station clock when its monitor tick took the sample) against the time it arrives, on
the same monotonic clock. "expected" is what the station should send: n x 10 per second, on the
per-UAV topics within ``mqtt.state_budget`` (1000/s). CPU over the mission, as shares of one
core: this process (station and simulator), mosquitto, the subscriber. The flight without a bus
is the baseline of the loop's tick jitter and of this process's CPU ("x no bus").
Needs mosquitto (``/usr/sbin/mosquitto``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _procstat import proc_cpu  # noqa: E402  (bench/_procstat.py)

from gcs.clock import RealClock  # noqa: E402
from gcs.model.types import Event  # noqa: E402
from gcs.station.config import STATE_BUDGET, parse_config  # noqa: E402
from gcs.station.daemon import serve  # noqa: E402
from gcs.station.remote import Command  # noqa: E402
from gcs.station.service import Station  # noqa: E402
from tests.support.broker import Broker  # noqa: E402

STATE_RATE = 10.0
UAV_TOPIC = "uav/+/state"
SWARM_TOPIC = "swarm"
SPACING = 0.5


def mission(n: int, hold: float) -> str:
    fleet = "\n".join(
        f"  - {{id: u{i + 1}, start: [{1 + SPACING * i:.2f}, 1.0, 0.0]}}" for i in range(n)
    )
    cx = 1 + SPACING * (n - 1) / 2
    return f"""\
type: navigation
name: bench{n}
arena: {{x: [0, {2 + SPACING * n:.1f}], y: [0, 4], z: [0, 2]}}
fleet:
{fleet}
formation: {{kind: line, spacing: {SPACING}, center: [{cx:.3f}, 1.0], yaw: 90}}
timing: {{first_hold: {hold}, hold: {hold}}}
navigation:
  landmarks: [[{cx:.3f}, 2.0]]
  return: false
"""


def station_config(n: int, broker: Broker | None, logs: Path) -> Any:
    doc: dict[str, Any] = {
        "station": {
            "name": "bench",
            "log_dir": str(logs),
            "control_rate": 50.0,
            "arena": {"xmin": 0, "xmax": 2 + SPACING * n, "ymin": 0, "ymax": 4, "zmax": 2},
        },
        "fleet": [
            {
                "uri": "sim://",
                "ids": [f"u{i + 1}" for i in range(n)],
                "starts": [[1 + SPACING * i, 1.0] for i in range(n)],
            }
        ],
    }
    if broker is not None:
        doc["mqtt"] = {"url": broker.url, "state_rate": STATE_RATE}
    return parse_config(doc)


async def fly(
    n: int, broker: Broker | None, hold: float, logs: Path, topic: str = UAV_TOPIC
) -> dict[str, Any]:
    """One flight; with a broker, a subscriber in its own process measures what arrives on
    ``topic`` (per-UAV states, or the swarm topic, which carries every UAV in one message)."""
    clock = RealClock()
    origin = time.monotonic() - clock.now()  # the station clock on time.monotonic()
    stop = asyncio.Event()
    ready = asyncio.Event()
    box: list[Station] = []
    task = asyncio.create_task(
        serve(
            station_config(n, broker, logs),
            clock=clock,
            stop=stop,
            station_ready=ready,
            on_station=box.append,
        )
    )
    await asyncio.wait_for(ready.wait(), 30)
    station = box[0]
    window: list[float] = []
    cpu: list[tuple[float, float, float]] = []  # CPU s of this process, broker, subscriber
    sub: subprocess.Popen[str] | None = None
    rows_file = logs.parent / f"sub{n}.json"
    broker_proc = broker.proc if broker is not None else None

    def cpu_now() -> tuple[float, float, float]:
        other = [proc_cpu(p.pid) if p is not None else 0.0 for p in (broker_proc, sub)]
        return time.process_time(), other[0], other[1]

    try:
        if broker is not None:
            assert station.bus is not None
            await asyncio.wait_for(station.bus.connected.wait(), 30)
            sub = subprocess.Popen(
                [sys.executable, str(ROOT / "bench" / "_state_sub.py"), str(broker.port),
                 f"gcs/bench/{topic}", str(rows_file)],
                stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert sub.stdout is not None
            line = await asyncio.to_thread(sub.stdout.readline)
            if line.strip() != "ready":
                raise RuntimeError("the subscriber did not subscribe")
        ended = asyncio.Event()

        def on_event(e: Event) -> None:
            if e.kind == "mission_start":
                window.append(clock.now())
                cpu.append(cpu_now())
            elif e.kind == "mission_end":
                window.append(clock.now())
                cpu.append(cpu_now())
                ended.set()

        station.listeners.append(on_event)
        reply = await station.handle_command(Command("b", "start", {"document": mission(n, hold)}))
        if not reply.ok:
            raise RuntimeError(reply.reason)
        await asyncio.wait_for(ended.wait(), 120)
        report = station.last_mission
        assert report is not None
        run_report = {"success": report.get("success")}
        loop_stats = _jitter(station)
        await asyncio.sleep(1.0)  # what is still on its way arrives (late, and counted so)
    finally:
        rows: list[list[float]] = []
        if sub is not None:
            sub.terminate()
            await asyncio.to_thread(sub.wait, 30)
            with contextlib.suppress(OSError, ValueError):
                rows = json.loads(rows_file.read_text())
        stop.set()
        await asyncio.wait_for(task, 60)
    t0, t1 = window[0], window[-1]
    inside = [(t, got - origin, k) for t, got, k in rows if t0 <= t <= t1]
    lat = np.array([got - t for t, got, _ in inside]) if inside else np.array([np.nan])
    weights = np.array([k for _, _, k in inside]) if inside else np.array([1])
    stats = station.bus.stats_dict() if station.bus is not None else {}
    span = t1 - t0
    return {
        "n": n,
        "bus": broker is not None,
        "topic": topic,
        "duration": span,
        "delivered": int(weights.sum()) if inside else 0,  # UAV states
        "messages": len(inside),
        "rate": float(weights.sum()) / span if inside else 0.0,
        # a swarm message counts once per UAV state it carries
        "lat_p50": float(np.percentile(lat, 50, weights=weights, method="inverted_cdf")),
        "lat_p99": float(np.percentile(lat, 99, weights=weights, method="inverted_cdf")),
        "dropped": stats.get("states_dropped", 0),
        "cpu": (cpu[-1][0] - cpu[0][0]) / span,
        "broker_cpu": (cpu[-1][1] - cpu[0][1]) / span,
        "sub_cpu": (cpu[-1][2] - cpu[0][2]) / span,
        **loop_stats,
        **run_report,
    }


def _jitter(station: Station) -> dict[str, float]:
    """The control loop's tick jitter of the mission just flown (from its report)."""
    assert station.last_mission is not None
    loop = station.last_mission["loop"]
    return {"jit_p50": loop["jitter_p50"], "jit_p99": loop["jitter_p99"], "ticks": loop["ticks"]}


async def measure(
    sizes: Sequence[int], hold: float, topics: Sequence[str] = (UAV_TOPIC, SWARM_TOPIC)
) -> list[dict[str, Any]]:
    """Per n: the flight without a bus, then one with a subscriber on each of ``topics``."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        broker = Broker(work)
        broker.start()
        rows = []
        try:
            for n in sizes:
                rows.append(await fly(n, None, hold, work / "logs"))
                for topic in topics:
                    rows.append(await fly(n, broker, hold, work / "logs", topic))
        finally:
            broker.stop()
    return rows


def expected(r: dict[str, Any]) -> float:
    """UAV states per second the station sends on the row's topic."""
    full = r["n"] * STATE_RATE
    return full if r["topic"] == SWARM_TOPIC else min(full, float(STATE_BUDGET))


def print_table(rows: list[dict[str, Any]]) -> None:
    print(
        f"\nstate at {STATE_RATE:g} Hz, control loop 50 Hz, real time, one subscriber (QoS 0)"
        " in its own process, mosquitto on loopback"
    )
    head = (
        f"{'UAVs':>5} {'topic':>12} {'states/s':>9} {'expected':>9} {'lat p50 ms':>11}"
        f" {'lat p99 ms':>11} {'dropped':>8} {'jitter p99 ms':>14} {'p99 ratio':>10}"
        f" {'CPU':>5} {'x no bus':>8} {'broker':>7} {'subscriber':>10}"
    )
    print(head)
    print("-" * len(head))
    base: dict[int, dict[str, Any]] = {}
    nan = float("nan")
    for r in rows:
        if not r["bus"]:
            base[r["n"]] = r
        b = base[r["n"]]
        ratio = r["jit_p99"] / b["jit_p99"] if b["jit_p99"] > 0 else 1.0
        topic = (
            "(no bus)" if not r["bus"] else "swarm" if r["topic"] == SWARM_TOPIC else "uav/+/state"
        )
        print(
            f"{r['n']:>5} {topic:>12} {r['rate'] if r['bus'] else nan:>9.0f}"
            f" {expected(r) if r['bus'] else nan:>9.0f}"
            f" {r['lat_p50'] * 1e3:>11.1f} {r['lat_p99'] * 1e3:>11.1f} {r['dropped']:>8}"
            f" {r['jit_p99'] * 1e3:>14.2f} {ratio:>10.2f}"
            f" {r['cpu']:>5.0%} {r['cpu'] / max(b['cpu'], 1e-9):>8.2f}"
            f" {r['broker_cpu'] if r['bus'] else nan:>7.0%}"
            f" {r['sub_cpu'] if r['bus'] else nan:>10.0%}"
        )
    failed = [r for r in rows if not r["success"]]
    if failed:
        print(f"warning: {len(failed)} flight(s) did not pass their checks")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 UAVs only, shorter holds")
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100], help="UAVs per flight")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    t = time.perf_counter()
    sizes = [10] if args.quick else args.sizes
    print_table(asyncio.run(measure(sizes, 1.0 if args.quick else 2.0)))
    print(f"({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
