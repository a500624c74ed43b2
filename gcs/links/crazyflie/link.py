"""Crazyflie fleets through cflib: ``radio://``, ``usb://`` and ``udp://`` (CrazySim, ``sim``).

One ``CrazyflieLink`` drives every Crazyflie named by its URI (see
:mod:`gcs.links.crazyflie.uri` for ranges, lists and ``?options``). All vehicles connect in
parallel, each with a timeout and a TOC cache under the user's cache directory; after connecting
the link sends notify-setpoint-stop, enables the high-level commander and starts one state log
block (two if the TOC has no compressed state). Take-off, landing, go-to and hold use the
high-level commander; the control loop streams full-state (or position) setpoints. Before any
high-level command to a vehicle that was streaming, notify-setpoint-stop hands control back to
the high-level commander (the firmware ignores it otherwise).

Vehicles on one Crazyradio (or one simulated radio, ``?radio=``) share its packet budget
(:mod:`gcs.links.crazyflie.radio`): each gets an even share, its setpoints are thinned and its
log rate capped to it, and connect logs the share and the radio's ceiling. Threads and units:
see the package docstring (``gcs.links.crazyflie``).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.links.base import Link, LinkError, LinkOptions, TelemetrySink
from gcs.links.crazyflie.guard import GarbageReport
from gcs.links.crazyflie.radio import SetpointBucket, announce, driver_uri, plan
from gcs.links.crazyflie.session import (
    CrazyflieSession,
    SessionError,
    close_later,
    default_cache_dir,
    ignore,
    retrieve,
)
from gcs.links.crazyflie.state import (
    BIT_ARMED,
    BIT_FLYING,
    BIT_HL_ACTIVE,
    LinkCounters,
    VehicleState,
    await_bits,
    setpoint_packet,
)
from gcs.links.crazyflie.uri import OPTIONS, normalize_options, parse_crazyflie_uri, validate_uri
from gcs.links.crazyflie.worker import CommandWorker, run_in_thread
from gcs.model.types import Setpoint, Vec3

log = logging.getLogger(__name__)

NOTIFY_REMAIN_MS = 100  # how long the last streamed setpoint stays valid after a hand-over
HOLD_DURATION = 1.0  # s of the relative go_to(0, 0, 0) that holds a vehicle where it is
HL_HORIZON = 0.5  # s between high-level go_to waypoints in mode=hl
BACKOFF = (0.5, 1.0, 2.0, 4.0, 8.0)  # s between reconnect attempts (then the last, repeated)


def _send_on(session: CrazyflieSession | None, fn: Callable[[Any], None]) -> bool:
    """Run ``fn(cf)`` on ``session`` (on the command thread); False without a session."""
    return session is not None and session.send(fn)


class CrazyflieLink(LinkCounters, Link):
    """Crazyflies over cflib; see the module docstring."""

    @classmethod
    def declared_count(cls, uri: str) -> int | None:
        """A Crazyflie URI names its vehicles: a list or range of addresses or ports."""
        return len(parse_crazyflie_uri(uri)[0])

    schemes = ("radio", "usb", "udp")
    validate_uri = staticmethod(validate_uri)  # the URI and options, before connecting

    def __init__(self, uri: str, clock: Clock, options: LinkOptions | None = None) -> None:
        super().__init__(uri, clock, options)
        opts = self.options
        self.cf_uris, query = parse_crazyflie_uri(uri)
        extra = {k: v for k, v in opts.extra.items() if k in OPTIONS}
        settings = {**normalize_options(extra, uri), **query}
        self.rate: float = settings.get("rate", opts.telemetry_hz)
        if not 0.4 <= self.rate <= 100.0:
            raise ValueError(f"{uri}: telemetry rate must be 0.4..100 Hz, got {self.rate:g}")
        self.mode: str = settings.get("mode", "stream")
        # the firmware follows low-level setpoints from the pads once armed; the high-level
        # commander's go_to does not lift a landed Crazyflie
        self.takes_off_by_setpoints = self.mode != "hl"
        self.setpoint_kind: str = settings.get("setpoint", "full")
        self.lost_after: float = settings.get("lost", opts.lost_after)
        self.connect_timeout: float = settings.get("timeout", opts.connect_timeout)
        self.auto_reconnect: bool = settings.get("reconnect", True)
        self.partial: bool = settings.get("partial", False)
        self.cache_dir: str | None = settings.get("cache", default_cache_dir())
        if opts.ids is not None:
            ids = list(opts.ids)
            if len(ids) != len(self.cf_uris):
                raise ValueError(
                    f"{uri} names {len(self.cf_uris)} Crazyflies but {len(ids)} ids were given"
                )
            if len(set(ids)) != len(ids):
                raise ValueError(f"{uri}: vehicle ids must be unique, got {ids}")
        else:
            ids = [f"cf{k + 1}" for k in range(len(self.cf_uris))]
        self._vehicles = {u: VehicleState(u, cu) for u, cu in zip(ids, self.cf_uris, strict=True)}
        shares = plan(self.cf_uris, self.rate, settings.get("budget"), settings.get("radio"))
        for v, share in zip(self._vehicles.values(), shares, strict=True):
            v.share = share
            v.bucket = None if share is None else SetpointBucket(share.per_vehicle)
        self._sink: TelemetrySink | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._worker: CommandWorker | None = None
        self._watchdog: asyncio.Task[None] | None = None
        self._closing = False
        self.ignored_setpoints = 0
        self.coalesced_setpoints = 0

    # ---------------------------------------------------------------- helpers
    @property
    def period_ms(self) -> int:
        """Log period in ms; cflib sends it in 10 ms units."""
        return max(10, min(2540, round(100.0 / self.rate) * 10))

    def _timeout(self) -> float:
        """Per-vehicle connect deadline, a little inside the caller's connect timeout."""
        t = self.connect_timeout
        return max(t - 1.0, 0.75 * t)

    def _get(self, uav: str) -> VehicleState:
        v = self._vehicles.get(uav)
        if v is None:
            raise LinkError(
                f"{self.uri}: no Crazyflie with id {uav!r} (known: {list(self._vehicles)})"
            )
        return v

    def vehicles(self) -> list[str]:
        return [u for u, v in self._vehicles.items() if v.present]

    # ---------------------------------------------------------------- connect
    async def connect(self, sink: TelemetrySink) -> None:
        if self._loop is not None:
            raise LinkError(f"{self.uri}: already connected")
        self._loop = asyncio.get_running_loop()
        self._sink = sink
        self._worker = CommandWorker(f"crazyflie-commands-{id(self):x}")
        vehicles = list(self._vehicles.values())
        announce(self.uri, [v.share for v in vehicles], self.rate, self.lost_after)
        try:
            results = await asyncio.gather(
                *(self._open(v) for v in vehicles), return_exceptions=True
            )
        except BaseException:
            await self.close()
            raise
        failed = [(v, r) for v, r in zip(vehicles, results, strict=True) if r is not None]
        for _, r in failed:
            if not isinstance(r, LinkError):
                await self.close()
                raise r
        if failed and (not self.partial or len(failed) == len(vehicles)):
            await self.close()
            detail = "; ".join(str(r) for _, r in failed)
            raise LinkError(
                f"could not connect {len(failed)} of {len(vehicles)} Crazyflies: {detail}"
            )
        for v in vehicles:
            if v.present:
                sink.on_presence(v.id, True, f"connected to {v.uri}")
        for v, r in failed:
            sink.on_presence(v.id, False, str(r))
            self._start_reconnect(v)
        self._watchdog = asyncio.create_task(self._watch(), name=f"crazyflie-watchdog {self.uri}")

    async def _open(self, v: VehicleState) -> LinkError | None:
        """Open v's session; None on success, else the LinkError (closing the session)."""
        cf_uri = driver_uri(v.uri, v.share)
        session = CrazyflieSession(cf_uri, self.cache_dir, on_log=ignore, on_lost=ignore)
        session.on_log = self._bridge(self._on_log, v, session)
        session.on_lost = self._bridge(self._on_lost, v, session)
        session.ping = v.share is None  # on a shared radio the ping costs 10 packets/s
        timeout = self._timeout()
        period = self.period_ms if v.share is None else v.share.period_ms
        fut = run_in_thread(session.open, timeout, period, name=f"crazyflie-connect {v.uri}")
        fut.add_done_callback(retrieve)
        try:
            await asyncio.wait_for(asyncio.shield(fut), timeout + 2.0)
        except BaseException as exc:
            close_later(session)
            if isinstance(exc, SessionError):
                return LinkError(f"{v.uri} ({v.id}): {exc}")
            if isinstance(exc, TimeoutError):
                return LinkError(f"{v.uri} ({v.id}): no answer within {timeout:g} s")
            if isinstance(exc, Exception):
                return LinkError(f"{v.uri} ({v.id}): {type(exc).__name__}: {exc}")
            raise  # cancelled
        v.session = session
        v.present = True
        v.last_log = self.clock.now()
        v.streaming = False
        return None

    def _bridge(self, fn: Callable[..., None], *head: Any) -> Callable[..., None]:
        """A callback for cflib's threads that runs ``fn(*head, *args)`` on the event loop."""
        loop = self._loop
        assert loop is not None

        def callback(*args: Any) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed while cflib still runs
                loop.call_soon_threadsafe(fn, *(*head, *args))

        return callback

    # ------------------------------------------------------------- telemetry
    def _on_log(self, v: VehicleState, session: CrazyflieSession, block: str, _ts: int,
                data: dict[str, float]) -> None:  # fmt: skip
        if session is not v.session or self._closing:
            return  # a closed or replaced session
        v.values.update(data)
        v.last_log = self.clock.now()
        if not v.present:
            v.present = True
            if self._sink is not None:
                self._sink.on_presence(v.id, True, "telemetry resumed")
        if block != "state0":
            return
        v.samples += 1
        if self._sink is not None:
            self._sink.on_telemetry(v.telemetry(v.last_log))

    # ------------------------------------------------------------ link loss
    def _on_lost(self, v: VehicleState, session: CrazyflieSession, reason: str) -> None:
        if session is v.session and not self._closing:
            self._lost(v, reason)

    def _lost(self, v: VehicleState, reason: str) -> None:
        if not v.present:
            return
        v.present = False
        log.warning("%s (%s): %s", v.id, v.uri, reason)
        if self._sink is not None:
            self._sink.on_presence(v.id, False, reason)
        self._start_reconnect(v)

    def _start_reconnect(self, v: VehicleState) -> None:
        if self._closing or not self.auto_reconnect:
            return
        if v.reconnect is None or v.reconnect.done():
            v.reconnect = asyncio.create_task(self._reconnect(v), name=f"reconnect {v.id}")

    async def _reconnect(self, v: VehicleState) -> None:
        old, v.session = v.session, None
        if old is not None:
            v.dropped += old.guard.dropped
            await run_in_thread(old.close, name=f"crazyflie-close {v.uri}")
        attempt = 0
        while not self._closing:
            await asyncio.sleep(BACKOFF[min(attempt, len(BACKOFF) - 1)])
            attempt += 1
            if self._closing:
                return
            error = await self._open(v)
            if error is None:
                log.info("%s (%s): reconnected after %d attempt(s)", v.id, v.uri, attempt)
                v.phase = "idle"
                if self._sink is not None:
                    self._sink.on_presence(v.id, True, f"reconnected to {v.uri}")
                return
            log.info("%s: reconnect attempt %d failed: %s", v.id, attempt, error)

    async def _watch(self) -> None:
        """Report vehicles whose log data stopped for ``lost_after`` seconds; log the malformed
        packets dropped (once per GARBAGE_LOG_INTERVAL, not per packet)."""
        period = min(0.1, self.lost_after / 4.0)
        report = GarbageReport(log)
        while not self._closing:
            await self.clock.sleep(period)
            now = self.clock.now()
            for v in self._vehicles.values():
                if v.present and now - v.last_log > self.lost_after:
                    self._lost(v, f"no log data for {now - v.last_log:.1f} s")
            report.poll(self.garbage(), self.garbage_reasons())

    # ------------------------------------------------------------- commands
    async def _each(
        self, ids: Sequence[str], what: str, make: Callable[[VehicleState], Callable[[Any], None]]
    ) -> None:
        """Run ``make(v)(cf)`` on the command thread for every id; LinkError names failures."""
        worker = self._worker
        if worker is None:
            raise LinkError(f"{self.uri}: not connected")
        vehicles = [self._get(u) for u in ids]
        futures = []
        for v in vehicles:
            fn = make(v)
            session = v.session
            futures.append(
                asyncio.wrap_future(worker.submit(functools.partial(_send_on, session, fn)))
            )
        results = await asyncio.gather(*futures, return_exceptions=True)
        bad = [
            f"{v.id} ({'link down' if r is False else r})"
            for v, r in zip(vehicles, results, strict=True)
            if r is not True
        ]
        if bad:
            raise LinkError(f"{what} not sent to {', '.join(bad)}")

    def _hand_over(self, v: VehicleState) -> Callable[[Any], None]:
        """notify-setpoint-stop when v was streaming, so that HL commands take effect."""
        streaming, v.streaming = v.streaming, False
        if self._worker is not None:
            self._worker.drop_streams({v.id})

        def send(cf: Any) -> None:
            if streaming:
                cf.commander.send_notify_setpoint_stop(NOTIFY_REMAIN_MS)

        return send

    async def arm(self, ids: Sequence[str]) -> None:
        await self._each(ids, "arm", lambda v: lambda cf: cf.supervisor.send_arming_request(True))
        await self._await_bits(
            ids, lambda b: bool(b & ((1 << BIT_ARMED) | (1 << BIT_FLYING))), "did not arm"
        )
        for uav in ids:  # armed on the ground: streamed setpoints may lift it now
            v = self._vehicles.get(uav)
            if v is not None and v.phase in ("idle", "landed"):
                v.phase = "armed"

    async def disarm(self, ids: Sequence[str]) -> None:
        await self._each(
            ids, "disarm", lambda v: lambda cf: cf.supervisor.send_arming_request(False)
        )
        for uav in ids:
            if (v := self._vehicles.get(uav)) is not None and v.phase == "armed":
                v.phase = "idle"

    async def takeoff(self, ids: Sequence[str], altitude: float, duration: float) -> None:
        if not (math.isfinite(altitude) and altitude > 0):
            raise LinkError(f"take-off altitude must be positive, got {altitude!r}")
        duration = max(float(duration), 0.1)

        def make(v: VehicleState) -> Callable[[Any], None]:
            hand = self._hand_over(v)
            v.phase, v.altitude = "takeoff", float(altitude)
            v.phase_until = self.clock.now() + duration

            def send(cf: Any) -> None:
                hand(cf)
                cf.high_level_commander.takeoff(float(altitude), duration, yaw=None)

            return send

        await self._each(ids, "take-off", make)
        await self._await_bits(
            ids,
            lambda b: bool(b & ((1 << BIT_HL_ACTIVE) | (1 << BIT_FLYING))),
            "did not start the take-off (is the high-level commander preempted or disabled?)",
        )

    async def land(self, ids: Sequence[str], duration: float) -> None:
        duration = max(float(duration), 0.1)

        def make(v: VehicleState) -> Callable[[Any], None]:
            hand = self._hand_over(v)
            v.phase = "landing"

            def send(cf: Any) -> None:
                hand(cf)
                cf.high_level_commander.land(0.0, duration, yaw=None)

            return send

        await self._each(ids, "land", make)

    async def go_to(self, targets: Mapping[str, Vec3], duration: float) -> None:
        duration = max(float(duration), 0.1)

        def make(v: VehicleState) -> Callable[[Any], None]:
            hand = self._hand_over(v)
            x, y, z = (float(c) for c in targets[v.id])
            yaw = v.yaw
            if v.phase == "takeoff":
                v.phase = "flying"

            def send(cf: Any) -> None:
                hand(cf)
                cf.high_level_commander.go_to(x, y, z, yaw, duration)

            return send

        await self._each(list(targets), "go_to", make)

    async def stop(self, ids: Sequence[str]) -> None:
        """Hold where they are: a relative high-level go_to of zero (HL stop cuts the motors)."""

        def make(v: VehicleState) -> Callable[[Any], None]:
            hand = self._hand_over(v)

            def send(cf: Any) -> None:
                hand(cf)
                cf.high_level_commander.go_to(0.0, 0.0, 0.0, 0.0, HOLD_DURATION, relative=True)

            return send

        await self._each(ids, "hold", make)

    async def emergency_stop(self, ids: Sequence[str]) -> None:
        def make(v: VehicleState) -> Callable[[Any], None]:
            self._hand_over(v)
            v.phase = "emergency"

            def send(cf: Any) -> None:
                cf.commander.send_stop_setpoint()
                cf.supervisor.send_emergency_stop()

            return send

        await self._each(ids, "emergency stop", make)

    async def _await_bits(self, ids: Sequence[str], ok: Callable[[int], bool], what: str) -> None:
        """Wait until fresh supervisor bits of every vehicle satisfy ``ok`` (if they are logged)."""
        hz = min([self.rate, *(v.share.log_hz() for v in self._vehicles.values() if v.share)])
        await await_bits(self.clock, self.uri, [self._get(u) for u in ids], ok, what, hz)

    # ------------------------------------------------------------ streaming
    def send_setpoints(self, setpoints: Sequence[Setpoint]) -> None:
        for sp in setpoints:
            self._stream(sp.uav, sp.pos, sp.vel, sp.yaw)

    def send_setpoint_arrays(
        self, ids: Sequence[str], pos: np.ndarray, vel: np.ndarray, yaw: np.ndarray
    ) -> None:
        """Array form used by the fleet (same behaviour as ``send_setpoints``)."""
        for uav, p, v, y in zip(ids, pos.tolist(), vel.tolist(), yaw.tolist(), strict=True):
            self._stream(uav, p, v, y)

    def _stream(self, uav: str, pos: Sequence[float], vel: Sequence[float], yaw: float) -> None:
        v = self._vehicles.get(uav)
        worker, session = self._worker, None if v is None else v.session
        if v is None or worker is None or session is None or not v.present:
            self.ignored_setpoints += 1
            return
        if v.phase not in ("takeoff", "flying", "armed"):
            self.ignored_setpoints += 1  # on the ground unarmed, landing or stopped: not lifted
            return
        if v.phase != "armed":  # an armed one is flying once its supervisor says so
            v.phase = "flying"
        if self.mode == "hl":
            self._waypoint(v, pos, vel, yaw)
            return
        if v.bucket is not None and not v.bucket.take(self.clock.now()):
            v.thinned += 1  # over its share of the radio: the next setpoint supersedes it
            return
        v.streaming = True
        packet = setpoint_packet(self.setpoint_kind, pos, vel, yaw)
        worker.stream(uav, lambda: session.send_setpoints([packet]))

    def _waypoint(
        self, v: VehicleState, pos: Sequence[float], vel: Sequence[float], yaw: float
    ) -> None:
        """HL mode: every HL_HORIZON s, a go_to to where the reference will be by then."""
        now = self.clock.now()
        if now - v.last_waypoint < HL_HORIZON:
            self.coalesced_setpoints += 1
            return
        v.last_waypoint = now
        x, y, z = (float(p) + float(d) * HL_HORIZON for p, d in zip(pos, vel, strict=True))
        session, worker = v.session, self._worker
        assert session is not None and worker is not None

        def go(cf: Any) -> None:
            cf.high_level_commander.go_to(x, y, z, float(yaw), HL_HORIZON)

        worker.stream(v.id, lambda: session.send_setpoints([go]))

    # ----------------------------------------------------------------- close
    async def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        tasks = [t for t in (self._watchdog, *(v.reconnect for v in self._vehicles.values()))
                 if t is not None and not t.done()]  # fmt: skip
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if self._worker is not None:
            await run_in_thread(self._worker.close, name="crazyflie-commands-close")
        sessions = [v.session for v in self._vehicles.values() if v.session is not None]
        for v in self._vehicles.values():
            v.session, v.present = None, False
        if sessions:
            closing = [run_in_thread(s.close, name=f"crazyflie-close {s.uri}") for s in sessions]
            await asyncio.wait(closing, timeout=5.0)
