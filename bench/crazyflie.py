"""Crazyflie link benchmark: real cflib 0.1.34 against simulated Crazyflies on loopback UDP.

Run: .venv/bin/python bench/crazyflie.py [--quick] [--radio]

* connect time of CrazyflieLink for 1 and 10 vehicles, TOC cache cold and warm; the baseline
  is 10 vehicles connected one after another (10 links of one) in the same run;
* LogData per second received per vehicle (10 vehicles) for requested rates of 20, 50, 100 Hz;
* setpoints per second sent to 10 flying vehicles by a fixed-rate loop (50 and 100 Hz), as
  counted at the simulator, and how many were lost (sent by the link - received by the sim);
* close time of the 10-vehicle link;
* vehicles per radio vs delivered setpoint rate: N vehicles on one simulated Crazyradio
  (``--radio-budget``, the link's ``?radio=0``) streaming a 50 Hz loop, with the link keeping
  to the radio's budget and with a link that ignores it (``budget=0``): setpoints/s received
  per vehicle, the share of those sent that arrived, and the log rate.

Everything runs in this process: the simulator on its own thread and event loop, cflib on its
threads, the link on the main event loop. Times are wall clock on this machine.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs.clock import RealClock
from gcs.links.base import LinkError, LinkOptions, SampleSink
from gcs.links.crazyflie.link import CrazyflieLink
from gcs.links.crazyflie.radio import ceiling, parse_budget
from gcs.model.types import Setpoint, Telemetry
from sim.crazyflie import CrazyflieSimServer, default_starts
from sim.world import World


class CountingSink(SampleSink):
    def __init__(self) -> None:
        self.samples: dict[str, int] = {}

    def on_telemetry(self, sample: Telemetry) -> None:
        self.samples[sample.uav] = self.samples.get(sample.uav, 0) + 1

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        if not present:
            print(f"  ! {uav} lost: {reason}")


def server(n: int) -> CrazyflieSimServer:
    return CrazyflieSimServer(World(default_starts(n), seed=0), base_port=0).start()


def link_for(uri: str, cache: Path, rate: float = 20.0) -> CrazyflieLink:
    options = LinkOptions(telemetry_hz=rate, connect_timeout=20.0, extra={"cache": str(cache)})
    return CrazyflieLink(uri, RealClock(), options)


async def connect_time(srv: CrazyflieSimServer, n: int, cache: Path) -> tuple[float, float]:
    uri = f"udp://{srv.host}:{srv.ports[0]}-{srv.ports[n - 1]}"
    link = link_for(uri, cache)
    t0 = time.perf_counter()
    await link.connect(CountingSink())
    elapsed = time.perf_counter() - t0
    t0 = time.perf_counter()
    await link.close()
    return elapsed, time.perf_counter() - t0


async def sequential_connect(srv: CrazyflieSimServer, cache: Path) -> float:
    links = [link_for(uri, cache) for uri in srv.uris]
    t0 = time.perf_counter()
    for link in links:
        await link.connect(CountingSink())
    elapsed = time.perf_counter() - t0
    await asyncio.gather(*(link.close() for link in links))
    return elapsed


async def log_rate(
    srv: CrazyflieSimServer, rate: float, seconds: float, cache: Path
) -> list[float]:
    link = link_for(srv.uri_range, cache, rate)
    sink = CountingSink()
    await link.connect(sink)
    await asyncio.sleep(0.5)
    before = dict(sink.samples)
    t0 = time.perf_counter()
    await asyncio.sleep(seconds)
    dt = time.perf_counter() - t0
    after = dict(sink.samples)
    await link.close()
    return [(after[u] - before.get(u, 0)) / dt for u in sorted(after)]


async def setpoint_rate(
    srv: CrazyflieSimServer, loop_hz: float, seconds: float, cache: Path
) -> tuple[float, int, int, int, int, float]:
    """(setpoints/s received by the simulator, given to the link, sent, lost, coalesced,
    worst tick lateness in ms)."""
    link = link_for(srv.uri_range, cache)
    await link.connect(CountingSink())
    ids = link.vehicles()
    await link.takeoff(ids, 1.0, 1.0)
    await asyncio.sleep(1.2)
    starts = default_starts(len(ids))
    base_sim = srv.counters()["setpoints"]
    base_sent = sum(link.setpoints_sent().values())
    given = 0
    period = 1.0 / loop_hz
    ticks = int(seconds * loop_hz)
    worst = 0.0
    t0 = time.perf_counter()
    for k in range(ticks):
        deadline = t0 + k * period
        delay = deadline - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        worst = max(worst, time.perf_counter() - deadline)
        tick0 = time.perf_counter()
        link.send_setpoints(
            [
                Setpoint(u, (float(p[0]), float(p[1]) + 0.001 * k, 1.0))
                for u, p in zip(ids, starts, strict=True)
            ]
        )
        given += len(ids)
        worst_call = time.perf_counter() - tick0
        worst = max(worst, worst_call)
    elapsed = ticks * period  # the loop's span: ticks at 0, period, ..., (ticks - 1) period
    await asyncio.sleep(0.5)  # let the command thread and the simulator drain
    sent = sum(link.setpoints_sent().values()) - base_sent
    received = srv.counters()["setpoints"] - base_sim
    await link.land(ids, 1.0)
    while srv.call(lambda w: bool(np.any(w.pos[:, 2] > 0.02))):  # landed before the next run
        await asyncio.sleep(0.05)
    coalesced = link.stream_coalesced
    await link.close()
    return received / elapsed, given, sent, sent - received, coalesced, worst * 1000.0


async def radio_delivery(
    n: int, budget: str, link_budget: str, loop_hz: float, seconds: float, cache: Path
) -> tuple[float, float, float, float]:
    """(setpoints/s received per vehicle (mean), lowest, received/sent, log samples/s per
    vehicle) for n vehicles on one simulated radio of ``budget``."""
    srv = CrazyflieSimServer(
        World(default_starts(n), seed=0), base_port=0, radio_budget=parse_budget(budget)
    ).start()
    try:
        query = f"?radio=0&budget={link_budget}&rate={loop_hz:g}&cache={cache}"
        link = CrazyflieLink(
            srv.uri_range + query, RealClock(), LinkOptions(connect_timeout=30.0, lost_after=3.0)
        )
        sink = CountingSink()
        await link.connect(sink)
        try:
            return await radio_stream(srv, link, sink, loop_hz, seconds)
        finally:
            await link.close()
    finally:
        srv.stop()


async def radio_stream(
    srv: CrazyflieSimServer, link: CrazyflieLink, sink: CountingSink, loop_hz: float,
    seconds: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """Take off, stream, land: the measurements of ``radio_delivery``."""
    n = srv.world.n
    ids = link.vehicles()
    await link.takeoff(ids, 1.0, 1.0)
    await asyncio.sleep(1.2)
    starts = default_starts(n)
    sent0, logs0 = link.setpoints_sent(), dict(sink.samples)
    recv0 = [srv.counters(i)["setpoints"] for i in range(n)]
    t0 = time.perf_counter()
    ticks = int(seconds * loop_hz)
    for k in range(ticks):
        delay = t0 + k / loop_hz - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        link.send_setpoints([Setpoint(u, (float(p[0]), float(p[1]), 1.0))
                             for u, p in zip(ids, starts, strict=True)])  # fmt: skip
    span = time.perf_counter() - t0
    logs = [(sink.samples.get(u, 0) - logs0.get(u, 0)) / span for u in ids]
    await link.land(ids, 1.0)
    await asyncio.sleep(1.0)
    sent = sum(link.setpoints_sent()[u] - sent0[u] for u in ids)
    got = np.array([srv.counters(i)["setpoints"] - recv0[i] for i in range(n)]) / span
    ratio = float(got.sum() * span / max(sent, 1))
    return float(np.mean(got)), float(np.min(got)), ratio, float(np.mean(logs))


async def radio_section(quick: bool, cache: Path) -> None:
    loop_hz, seconds = 50.0, 2.0 if quick else 4.0
    print()
    print(f"Vehicles per simulated radio vs setpoints delivered ({loop_hz:.0f} Hz loop):")
    print()
    print("| radio | vehicles | link | setpoints/s per vehicle (mean, lowest) | received/sent "
          "| log/s per vehicle |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    cases = [("250K", n) for n in ((5, 10) if quick else (2, 5, 8, 10, 15))]
    cases += [] if quick else [("2M", ceiling(parse_budget("2M"), loop_hz))]
    for budget, n in cases:
        for link_budget, label in ((budget, "keeps the budget"), ("0", "ignores it")):
            head = (f"| {budget} ({parse_budget(budget):g}/s, carries "
                    f"{ceiling(parse_budget(budget), loop_hz)}) | {n} | {label} |")  # fmt: skip
            try:
                mean, low, ratio, log_hz = await radio_delivery(
                    n, budget, link_budget, loop_hz, seconds, cache / "radio"
                )
            except LinkError as exc:  # e.g. a take-off not confirmed: its log data was lost
                print(f"{head} failed: {str(exc).split(': ', 1)[-1]} | | |")
                continue
            print(f"{head} {mean:.1f}, {low:.1f} | {100 * ratio:.0f} % | {log_hz:.1f} |")


async def main(quick: bool, radio_only: bool = False) -> None:
    seconds = 1.5 if quick else 4.0
    cache = Path(tempfile.mkdtemp(prefix="cf-bench-"))
    if radio_only:
        await radio_section(quick, cache)
        return
    print(f"# Crazyflie link benchmark  (python {platform.python_version()}, {os.cpu_count()} cpus,"
          f" {'quick' if quick else 'full'} run)")  # fmt: skip
    print()
    print("| measurement | value |")
    print("|---|---|")
    one = server(1)
    ten = server(10)
    try:
        cold1, _ = await connect_time(one, 1, cache / "one")
        warm1, _ = await connect_time(one, 1, cache / "one")
        cold10, _ = await connect_time(ten, 10, cache / "ten")
        warm10, close10 = await connect_time(ten, 10, cache / "ten")
        seq10 = await sequential_connect(ten, cache / "ten")
        print(f"| connect 1 vehicle, TOC cache cold | {cold1 * 1000:.0f} ms |")
        print(f"| connect 1 vehicle, TOC cache warm | {warm1 * 1000:.0f} ms |")
        print(f"| connect 10 vehicles in parallel, cold | {cold10 * 1000:.0f} ms |")
        print(f"| connect 10 vehicles in parallel, warm | {warm10 * 1000:.0f} ms |")
        print(f"| baseline: 10 vehicles one after another, warm | {seq10 * 1000:.0f} ms "
              f"(parallel is {seq10 / warm10:.1f}x faster) |")  # fmt: skip
        print(f"| close 10 vehicles | {close10 * 1000:.0f} ms |")
        for rate in (20.0, 50.0, 100.0):
            rates = await log_rate(ten, rate, seconds, cache / "ten")
            print(
                f"| LogData/s per vehicle, 10 vehicles, {rate:.0f} Hz asked | mean "
                f"{np.mean(rates):.1f}, min {np.min(rates):.1f}, max {np.max(rates):.1f} |"
            )
        for hz in (50.0, 100.0):
            got, given, sent, lost, merged, worst = await setpoint_rate(
                ten, hz, seconds, cache / "ten"
            )
            print(f"| setpoints/s received, 10 vehicles, {hz:.0f} Hz loop | {got:.0f} "
                  f"({got / 10:.1f} per vehicle; {given} given, {sent} sent, {lost} lost, "
                  f"{merged} coalesced; worst tick lateness {worst:.1f} ms) |")  # fmt: skip
        print(f"| simulator ticks late (overruns) | {ten.overruns} of {ten.ticks} |")
    finally:
        one.stop()
        ten.stop()
    await radio_section(quick, cache)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter measurements")
    parser.add_argument("--radio", action="store_true", help="only vehicles per radio")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    asyncio.run(main(args.quick, args.radio))
