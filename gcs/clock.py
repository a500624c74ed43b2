"""Clocks: real time, and simulated time for fast, deterministic flights.

Every time-dependent part of the runtime takes a ``Clock``. ``SimClock`` runs virtual time: with
``speed=None`` ("max") time jumps to the earliest pending deadline as soon as every task is
waiting on the clock, so a 60 s mission runs in a fraction of a second; with ``speed=N`` it runs at
N times real time (needed when real sockets are involved).
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...

    async def sleep(self, dt: float) -> None: ...


class RealClock:
    """Monotonic wall-clock time, starting at 0 when created."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    async def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            await asyncio.sleep(delay)
        else:
            await asyncio.sleep(0)

    async def sleep(self, dt: float) -> None:
        await self.sleep_until(self.now() + dt)


class ScaledClock(RealClock):
    """Real time multiplied by ``speed`` (2.0 = twice as fast as real time)."""

    def __init__(self, speed: float) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be positive, got {speed!r}")
        super().__init__()
        self.speed = speed

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    async def sleep_until(self, t: float) -> None:
        delay = (t - self.now()) / self.speed
        await asyncio.sleep(max(delay, 0.0))


class SimClock:
    """Virtual time that advances only when every waiter is asleep on this clock.

    Waiters are woken strictly in deadline order (ties in the order they started waiting), which
    makes simulated flights deterministic. Time never moves while other asyncio work is ready: the
    advancer yields to the event loop ``settle`` times before each jump.
    """

    def __init__(self, start: float = 0.0, settle: int = 3) -> None:
        self._now = start
        self._heap: list[tuple[float, int, asyncio.Future[None]]] = []
        self._seq = itertools.count()
        self._settle = settle
        self._advancer: asyncio.Task[None] | None = None

    def now(self) -> float:
        return self._now

    async def sleep(self, dt: float) -> None:
        await self.sleep_until(self._now + dt)

    async def sleep_until(self, t: float) -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        heapq.heappush(self._heap, (max(t, self._now), next(self._seq), fut))
        if self._advancer is None or self._advancer.done():
            self._advancer = loop.create_task(self._advance())
        await fut

    async def _advance(self) -> None:
        while self._heap:
            for _ in range(self._settle):
                await asyncio.sleep(0)
            if not self._heap:
                break
            t, _, fut = heapq.heappop(self._heap)
            if fut.cancelled():
                continue
            self._now = max(self._now, t)
            fut.set_result(None)


def make_clock(speed: str | float | None) -> Clock:
    """``"max"``/None -> SimClock, ``"realtime"``/1 -> RealClock, a number -> ScaledClock."""
    if speed is None or speed == "max":
        return SimClock()
    if speed == "realtime":
        return RealClock()
    value = float(speed)
    if value == 1.0:
        return RealClock()
    return ScaledClock(value)
