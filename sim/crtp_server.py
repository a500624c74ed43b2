"""N simulated Crazyflies on consecutive UDP ports, one asyncio loop, one shared World.

Each vehicle has its own UDP port (``base_port + i``), as CrazySim does, and answers the most
recent sender, so that cflib's ``udp://host:port`` driver works unchanged. The World is stepped
at a fixed rate; simulation time runs ``speed`` times faster than real time. The server runs on
its own thread (``start``/``stop``: usable in-process next to cflib's threads and a test's event
loop) or on the caller's loop (``await serve()``: the command line).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any, TypeVar, cast

import numpy as np

from sim.crtp_faults import Fault
from sim.crtp_radio import SimRadio, assign
from sim.crtp_vehicle import SimCrazyflie, VehicleCounters
from sim.world import World

log = logging.getLogger(__name__)
T = TypeVar("T")


def bind_port_range(host: str, base_port: int, n: int, attempts: int = 64) -> list[socket.socket]:
    """Bound UDP sockets on n consecutive ports from base_port (0: any free range)."""

    def try_bind(first: int) -> list[socket.socket] | None:
        socks: list[socket.socket] = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, first + k))
            return socks
        except OSError:
            for s in socks:
                s.close()
            return None

    if base_port:
        socks = try_bind(base_port)
        if socks is None:
            raise OSError(f"UDP ports {base_port}..{base_port + n - 1} on {host} are not all free")
        return socks
    for _ in range(attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, 0))
            first = probe.getsockname()[1]
        if first + n > 65535:
            continue
        socks = try_bind(first)
        if socks is not None:
            return socks
    raise OSError(f"found no {n} consecutive free UDP ports on {host}")


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, server: CrazyflieSimServer, index: int) -> None:
        self.server = server
        self.index = index
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.server._received(self, data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a client went away: keep serving.
        log.debug("vehicle %d: %s", self.index, exc)

    def send(self, datagram: bytes) -> None:
        if self.transport is not None and self.peer is not None:
            self.transport.sendto(datagram, self.peer)


def _factory(ep: _Endpoint) -> Callable[[], _Endpoint]:
    """The protocol factory of an endpoint made beforehand."""
    return lambda: ep


class CrazyflieSimServer:
    """Simulated Crazyflies for the vehicles of ``world`` on ``host:base_port + i``.

    ``base_port=0`` picks a free range (``ports``/``uri_range`` tell which). ``rate`` is the
    World stepping rate in real Hz. ``kill_mode`` is what a killed vehicle's port does:
    ``"close"`` (the socket closes, so the client's next packet gets ICMP port unreachable, as
    when a CrazySim instance dies) or ``"silent"`` (nothing answers, as a radio out of range).
    ``radio_budget`` > 0 puts the vehicles on simulated Crazyradios of that many packets/s
    (``per_radio`` vehicles each, default all on one; see :mod:`sim.crtp_radio`).
    """

    def __init__(
        self,
        world: World,
        host: str = "127.0.0.1",
        base_port: int = 19850,
        speed: float = 1.0,
        *,
        rate: float = 100.0,
        faults: Sequence[Fault] = (),
        kill_mode: str = "close",
        radio_budget: float = 0.0,
        per_radio: int | None = None,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"simulation speed must be a positive number, got {speed!r}")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"stepping rate must be a positive number of Hz, got {rate!r}")
        if kill_mode not in ("close", "silent"):
            raise ValueError(f"kill_mode must be 'close' or 'silent', got {kill_mode!r}")
        for f in faults:
            if f.index >= world.n:
                raise ValueError(f"fault on vehicle {f.index}, but there are only {world.n}")
        self.world = world
        self.host = host
        self.base_port = base_port
        self.speed = float(speed)
        self.rate = float(rate)
        self.kill_mode = kill_mode
        self.vehicles = [SimCrazyflie(world, i) for i in range(world.n)]
        self.radio_of: list[SimRadio | None] = assign(world.n, radio_budget, per_radio)
        self.radios = list({id(r): r for r in self.radio_of if r is not None}.values())
        self.ports: list[int] = []
        self._faults = sorted(faults, key=lambda f: f.at)
        self._muted_until = np.full(world.n, -math.inf)
        self._endpoints: list[_Endpoint] = []
        self._sockets: list[socket.socket] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopped: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.ticks = 0
        self.overruns = 0
        self._air0: tuple[float, float] | None = None

    # ------------------------------------------------------------ addresses
    @property
    def uris(self) -> list[str]:
        return [f"udp://{self.host}:{p}" for p in self.ports]

    @property
    def uri_range(self) -> str:
        """``udp://host:first-last`` for the link adapter."""
        return f"udp://{self.host}:{self.ports[0]}-{self.ports[-1]}"

    # ------------------------------------------------------------- lifecycle
    def bind(self) -> None:
        """Reserve the UDP ports now (done by start/serve if not called)."""
        if not self._sockets:
            self._sockets = bind_port_range(self.host, self.base_port, self.world.n)
            self.ports = [s.getsockname()[1] for s in self._sockets]

    def start(self, timeout: float = 10.0) -> CrazyflieSimServer:
        """Serve on a background thread; returns once the ports are open."""
        if self._thread is not None:
            raise RuntimeError("the simulator is already running")
        self.bind()
        self._thread = threading.Thread(target=self._thread_main, name="crazyflie-sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout) or self._error is not None:
            raise RuntimeError(f"the Crazyflie simulator did not start: {self._error}")
        return self

    def _thread_main(self) -> None:
        try:
            asyncio.run(self.serve())
        except BaseException as exc:  # reported to start() or logged
            self._error = exc
            self._ready.set()
            log.exception("Crazyflie simulator stopped with an error")

    def stop(self, timeout: float = 5.0) -> None:
        """Stop serving and close every port; idempotent."""
        loop, stopped = self._loop, self._stopped
        if loop is not None and stopped is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stopped.set)
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def __enter__(self) -> CrazyflieSimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    async def serve(self) -> None:
        """Serve until ``stop()`` (or cancellation) on the running loop."""
        self.bind()
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._stopped = asyncio.Event()
        try:
            for i, sock in enumerate(self._sockets):
                ep = _Endpoint(self, i)
                await loop.create_datagram_endpoint(_factory(ep), sock=sock)
                self._endpoints.append(ep)
            log.info("%d simulated Crazyflies on %s", self.world.n, self.uri_range)
            self._ready.set()
            ticker = asyncio.create_task(self._run_ticks())
            await self._stopped.wait()
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await ticker
        finally:
            for ep in self._endpoints:
                if ep.transport is not None:
                    ep.transport.close()
            for s in self._sockets:
                s.close()
            self._endpoints.clear()
            self._sockets.clear()

    # ------------------------------------------------------------ the loop
    def _received(self, ep: _Endpoint, data: bytes, addr: tuple[str, int]) -> None:
        i = ep.index
        if not self.world.alive[i] or self._muted_until[i] > self.world.t:
            return
        radio, now = self.radio_of[i], self.world.t
        if radio is not None and not radio.uplink(i, data, self.air_time()):
            return  # lost on the air
        vehicle = self.vehicles[i]
        dropped = vehicle.counters.malformed + vehicle.counters.unknown
        replies = vehicle.handle(data, now)
        if vehicle.counters.malformed + vehicle.counters.unknown == dropped:
            ep.peer = addr  # LogData goes to the most recent sender of a valid packet
        if ep.transport is not None:
            for reply in replies:
                if radio is None or radio.downlink(i, reply, self.air_time()):
                    ep.transport.sendto(reply, addr)

    def air_time(self) -> float:
        """Simulation time from the wall clock (the World's advances in ticks, and not at all
        while this loop is late): the time base of the simulated radios."""
        if self._air0 is None:
            return self.world.t
        t_sim0, start = self._air0
        return t_sim0 + (time.monotonic() - start) * self.speed

    async def _run_ticks(self) -> None:
        period = 1.0 / self.rate
        t_sim0 = self.world.t
        start = time.monotonic()
        self._air0 = (t_sim0, start)
        k = 0
        while True:
            k += 1
            deadline = start + k * period
            delay = deadline - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                self.overruns += 1
                if delay < -period:  # behind: one tick at the current time, not a burst
                    k = int((time.monotonic() - start) / period)
                await asyncio.sleep(0)
            self._tick(t_sim0 + k * period * self.speed)

    def _tick(self, t_target: float) -> None:
        w = self.world
        w.advance_to(t_target)
        now = w.t
        self.ticks += 1
        while self._faults and self._faults[0].at <= now:
            self._apply(self._faults.pop(0))
        measured: list[Any] = []

        def snapshot_of(i: int) -> Callable[[], tuple[Any, Any, float, float, float]]:
            def snap() -> tuple[Any, Any, float, float, float]:
                if not measured:
                    measured.extend(w.measure())
                    measured.append(w.voltage)
                pos, vel, yaw, soc, volt = measured
                return pos[i], vel[i], float(yaw[i]), float(soc[i]), float(volt[i])

            return snap

        for i, vehicle in enumerate(self.vehicles):
            ep = self._endpoints[i] if i < len(self._endpoints) else None
            if not w.alive[i]:
                if ep is not None and ep.transport is not None and self.kill_mode == "close":
                    ep.transport.close()
                    ep.transport = None
                continue
            out = vehicle.tick(now, snapshot_of(i))
            if ep is not None and self._muted_until[i] <= now:
                radio = self.radio_of[i]
                for datagram in out:
                    if radio is None or radio.downlink(i, datagram, self.air_time()):
                        ep.send(datagram)

    def _apply(self, f: Fault) -> None:
        log.info("fault %s on vehicle %d at t=%.2f", f.kind, f.index, self.world.t)
        if f.kind == "kill":
            self.world.kill(f.index)
        elif f.kind == "mute":
            self._muted_until[f.index] = self.world.t + f.duration
        elif f.kind == "carry_away":
            assert f.to is not None  # Fault checks it
            self.world.carry_away(f.index, f.to, f.speed)
        elif f.kind == "gust":
            assert f.accel is not None
            self.world.gust(f.index, f.accel, f.duration)
        elif f.kind == "slow":
            assert f.speed is not None
            self.world.slow(f.index, f.speed, f.duration or None)

    # ------------------------------------------------- thread-safe helpers
    def call(self, fn: Callable[[World], T], timeout: float = 5.0) -> T:
        """Run ``fn(world)`` on the simulator's loop (thread-safe) and return its result."""
        loop = self._loop
        if loop is None or self._thread is None:
            return fn(self.world)
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()

        def run() -> None:
            try:
                fut.set_result(fn(self.world))
            except BaseException as exc:
                fut.set_exception(exc)

        loop.call_soon_threadsafe(run)
        return fut.result(timeout)

    def kill(self, i: int) -> None:
        """Vehicle i dies now (see ``kill_mode`` for what its port does)."""
        self.call(lambda w: w.kill(i))

    def mute(self, i: int, duration: float) -> None:
        """Vehicle i's radio goes silent for ``duration`` simulation seconds."""

        def run(w: World) -> None:
            self._muted_until[i] = w.t + duration

        self.call(run)

    def positions(self) -> np.ndarray:
        """True positions (n, 3), a copy."""
        return self.call(lambda w: np.array(w.pos))

    def radio_report(self) -> list[dict[str, float]]:
        """Budget, vehicles and counters of each simulated radio (empty: no radios)."""
        return self.call(lambda _: [r.report() for r in self.radios])

    def counters(self, i: int | None = None) -> dict[str, int]:
        """Counters of vehicle i, or summed over all vehicles."""

        def read(_: World) -> dict[str, int]:
            chosen = self.vehicles if i is None else [self.vehicles[i]]
            total: dict[str, int] = asdict(VehicleCounters())
            for v in chosen:
                for key, value in asdict(v.counters).items():
                    total[key] += value
                for key, value in asdict(v.commander.counters).items():
                    total[key] = total.get(key, 0) + value
            return total

        return self.call(read)
