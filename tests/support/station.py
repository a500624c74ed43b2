"""Running a station in-process for tests, with simulated fleets of both kinds."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import AsyncIterator, Sequence
from typing import Any

from gcs.clock import Clock
from gcs.config import StationConfig
from gcs.daemon import serve
from gcs.station import Station
from sim.mavlink import MavlinkSim, SimConfig


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextlib.asynccontextmanager
async def running_station(
    cfg: StationConfig, clock: Clock, timeout: float = 30.0
) -> AsyncIterator[Station]:
    """``serve(cfg)`` in a task; yields the Station once its fleets are connected and its bus
    (if any) is subscribed; on exit stops it and checks that it shut down cleanly (status 0)."""
    stop = asyncio.Event()
    ready = asyncio.Event()
    box: list[Station] = []
    task = asyncio.create_task(
        serve(cfg, clock=clock, stop=stop, station_ready=ready, on_station=box.append)
    )
    waiter = asyncio.create_task(ready.wait())
    await asyncio.wait([waiter, task], timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
    if task.done():
        task.result()  # raises what went wrong
    if not ready.is_set():
        task.cancel()
        raise AssertionError(f"the station did not get ready within {timeout} s")
    try:
        bus = box[0].bus
        if bus is not None:
            await asyncio.wait_for(bus.connected.wait(), timeout)
        yield box[0]
    finally:
        stop.set()
        status = await asyncio.wait_for(task, 60.0)
        assert status == 0


@contextlib.asynccontextmanager
async def mavlink_vehicles(
    port: int, starts: Sequence[Sequence[float]], speed: float, **kw: Any
) -> AsyncIterator[MavlinkSim]:
    """Simulated PX4 vehicles (system ids 1..n) sending to the station's UDP ``port``."""
    sim = MavlinkSim(
        SimConfig(
            count=len(starts), gcs_port=port, api_port_base=0, speed=speed, starts=starts, **kw
        )
    )
    await sim.start()
    try:
        yield sim
    finally:
        await sim.stop()


async def until(predicate: Any, timeout: float, what: str, step: float = 0.02) -> None:
    """Poll ``predicate()`` (wall time) until it holds; AssertionError naming ``what``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        await asyncio.sleep(step)
