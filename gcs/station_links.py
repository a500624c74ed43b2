"""The station's fleets: one link per configured fleet, connected and watched independently.

Every ``[[fleet]]`` of the config becomes one link adapter (chosen by URI scheme). Fleets connect
concurrently, each bounded by its ``connect_timeout``; a fleet that fails is logged, reported in
the station status with its error, and retried in the background with backoff, while the others
fly. All vehicles share one ``GuardedFleet`` registry (the control loop's view of the swarm):

- an adapter that raises while streaming setpoints is marked ``crashed`` and skipped, so the
  other links keep getting their setpoints in the same tick;
- a watchdog declares a vehicle gone when its telemetry is older than its fleet's
  ``lost_after`` (an adapter whose own task died stops reporting without saying so), so the
  removal detector and the status see it.

Fleet states: ``connecting`` ``connected`` ``silent`` (connected, no telemetry from any of its
vehicles) ``failed`` (could not connect; retried) ``crashed`` (the adapter raised; not retried
while the station runs a mission with it).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.clock import Clock
from gcs.config import FleetConfig, StationConfig
from gcs.fleet import Fleet
from gcs.links.base import Link, LinkOptions
from gcs.links.registry import open_link
from gcs.types import Event

log = logging.getLogger(__name__)

EventSink = Callable[[Event], None]


class GuardedFleet(Fleet):
    """A ``Fleet`` that isolates links from each other when streaming setpoints."""

    def __init__(self, on_crash: Callable[[Link, Exception], None] | None = None) -> None:
        super().__init__()
        self.on_crash = on_crash
        self.crashed: set[Link] = set()

    def send_setpoints(
        self,
        rows: NDArray[np.intp],
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        yaw: NDArray[np.float64] | None = None,
    ) -> None:
        rows = np.asarray(rows, dtype=np.intp)
        groups = self.rows_by_link(rows)
        for link, sel in groups:
            if link in self.crashed:
                continue
            if len(groups) == 1:
                p, v, y = pos, vel, yaw
            else:
                mask = np.isin(rows, sel)
                p, v, y = pos[mask], vel[mask], None if yaw is None else yaw[mask]
            try:
                super().send_setpoints(sel, p, v, y)
            except Exception as exc:
                self.crashed.add(link)
                log.exception("link %s crashed while streaming setpoints", link.uri)
                if self.on_crash is not None:
                    self.on_crash(link, exc)


@dataclass
class FleetHandle:
    """One configured fleet: its link and what the station knows about it."""

    index: int
    cfg: FleetConfig
    link: Link | None = None
    state: str = "connecting"
    error: str | None = None
    ids: tuple[str, ...] = ()
    attempts: int = 0
    since: float = 0.0  # clock time of the last state change
    _retry_at: float = field(default=0.0, repr=False)

    def status(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"uri": self.cfg.uri, "state": self.state, "uavs": list(self.ids)}
        if self.error:
            doc["error"] = self.error
        return doc


class StationLinks:
    """Builds, connects, watches and closes the links of every configured fleet."""

    def __init__(self, cfg: StationConfig, clock: Clock, on_event: EventSink) -> None:
        self.cfg = cfg
        self.clock = clock
        self.on_event = on_event
        self.fleet = GuardedFleet(on_crash=self._crashed)
        self.handles = [FleetHandle(i, f) for i, f in enumerate(cfg.fleets)]
        self.version = 0  # bumped on every state change (the status is re-published)

    # -- queries ----------------------------------------------------------------------------

    def station_ids(self) -> tuple[str, ...]:
        """Every UAV the station knows: configured ids, then ids discovered on links."""
        out = list(self.cfg.uav_ids)
        for h in self.handles:
            out += [u for u in h.ids if u not in out]
        return tuple(out)

    def handle_of(self, uav: str) -> FleetHandle | None:
        for h in self.handles:
            if uav in h.ids or uav in h.cfg.ids:
                return h
        return None

    def connected(self, uav: str) -> bool:
        """The UAV is on a working link and reports telemetry."""
        return uav in self.connected_ids()

    def connected_ids(self) -> list[str]:
        """Station UAVs on a working link that report telemetry, in station order."""
        snap = self.fleet.snapshot()
        live = {
            u
            for u, present, stamp in zip(snap.ids, snap.present, snap.stamp, strict=True)
            if present and np.isfinite(stamp)
        }
        working = {u for h in self.handles if h.state in ("connected", "silent") for u in h.ids}
        return [u for u in self.station_ids() if u in live and u in working]

    def status(self) -> list[dict[str, Any]]:
        return [h.status() for h in self.handles]

    # -- connecting -------------------------------------------------------------------------

    def _set(self, h: FleetHandle, state: str, error: str | None = None) -> None:
        if h.state == state and h.error == error:
            return
        h.state, h.error = state, error
        h.since = self.clock.now()
        self.version += 1

    def _options(self, h: FleetHandle) -> LinkOptions:
        f = h.cfg
        return LinkOptions(
            ids=list(f.ids) or None,
            starts=list(f.starts) if f.starts is not None else None,
            telemetry_hz=f.telemetry_hz,
            lost_after=f.lost_after,
            connect_timeout=f.connect_timeout,
            seed=self.cfg.seed + h.index,
            extra=dict(f.options),
        )

    async def connect(self, h: FleetHandle) -> bool:
        """Connect one fleet; any failure is logged and recorded, never raised."""
        h.attempts += 1
        self._set(h, "connecting", h.error)
        try:
            link = open_link(h.cfg.uri, self.clock, self._options(h))
        except (ValueError, ImportError) as exc:
            self._fail(h, f"{h.cfg.uri}: {exc}")
            return False
        try:
            async with asyncio.timeout(h.cfg.connect_timeout):
                await link.connect(self.fleet.sink_for(link))
        except TimeoutError:
            await self._drop(link)
            self._fail(h, f"{h.cfg.uri}: no answer within {h.cfg.connect_timeout:g} s")
            return False
        except asyncio.CancelledError:  # the station stops while this fleet connects
            await self._drop(link)
            raise
        except Exception as exc:  # an adapter's failure must not reach the other fleets
            await self._drop(link)
            self._fail(h, f"{h.cfg.uri}: {exc}")
            return False
        ids = tuple(link.vehicles())
        clash = [
            (u, other) for other in self.handles if other is not h for u in ids if u in other.ids
        ]
        if clash:
            uav, other = clash[0]
            await self._drop(link)
            self._fail(h, f"{h.cfg.uri}: UAV id {uav!r} is already flown by {other.cfg.uri}")
            return False
        h.link, h.ids = link, ids
        self.fleet.crashed.discard(link)
        self._set(h, "connected")
        log.info("fleet %s connected: %s", h.cfg.uri, ", ".join(ids) or "no vehicles")
        self.on_event(
            Event(self.clock.now(), "fleet_connected", detail={"uri": h.cfg.uri, "uavs": list(ids)})
        )
        return True

    def _fail(self, h: FleetHandle, error: str) -> None:
        log.error("fleet %s failed: %s", h.cfg.uri, error)
        self._set(h, "failed", error)
        self.on_event(
            Event(self.clock.now(), "fleet_failed", detail={"uri": h.cfg.uri, "error": error})
        )

    async def _drop(self, link: Link) -> None:
        """Close a link that failed, and mark the vehicles it had announced as gone."""
        with contextlib.suppress(Exception):
            await asyncio.wait_for(link.close(), 5.0)
        for uav in self.fleet.ids:
            if self.fleet.link_of(uav) is link:
                self.fleet.on_presence(uav, False, "fleet failed", link)

    async def connect_all(self) -> None:
        async with asyncio.TaskGroup() as tg:
            for h in self.handles:
                tg.create_task(self.connect(h))

    async def retry_failed(self, first: float = 2.0, longest: float = 30.0) -> None:
        """Reconnect failed fleets forever, each with its own doubling backoff (wall time)."""
        delay = {h.index: first for h in self.handles}
        loop = asyncio.get_running_loop()
        while True:
            now = loop.time()
            for h in self.handles:
                if h.state != "failed":
                    delay[h.index] = first
                    h._retry_at = 0.0
                    continue
                if h._retry_at == 0.0:
                    h._retry_at = now + delay[h.index]
                elif now >= h._retry_at:
                    log.info("retrying fleet %s (attempt %d)", h.cfg.uri, h.attempts + 1)
                    if not await self.connect(h):
                        delay[h.index] = min(delay[h.index] * 2, longest)
                        h._retry_at = loop.time() + delay[h.index]
            await asyncio.sleep(0.5)

    # -- watching ---------------------------------------------------------------------------

    def _crashed(self, link: Link, exc: Exception) -> None:
        for h in self.handles:
            if h.link is link:
                self._set(h, "crashed", f"{link.uri}: adapter error: {exc}")
                self.on_event(
                    Event(
                        self.clock.now(),
                        "fleet_crashed",
                        detail={"uri": link.uri, "error": str(exc), "uavs": list(h.ids)},
                    )
                )

    def watch(self) -> None:
        """Declare vehicles gone whose telemetry stopped; update the fleet states."""
        now = self.clock.now()
        snap = self.fleet.snapshot()
        index = {u: i for i, u in enumerate(snap.ids)}
        for h in self.handles:
            if h.link is None or h.state in ("failed", "connecting"):
                continue
            rows = [index[u] for u in h.ids if u in index]
            if not rows:
                continue
            age = now - snap.stamp[rows]
            stale = age > h.cfg.lost_after
            for r in np.asarray(rows)[stale & snap.present[rows]]:
                self.fleet.on_presence(snap.ids[r], False, "telemetry stopped", h.link)
            if h.state == "crashed":
                continue
            self._set(h, "silent" if bool(np.all(stale)) else "connected")

    async def stop_airborne(self, uavs: list[str]) -> None:
        """Hold position (``link.stop``) for these UAVs, one call per link; errors logged."""
        await self._each(uavs, "stop", lambda link, group: link.stop(group))

    async def land(self, uavs: list[str], duration: float) -> None:
        await self._each(uavs, "land", lambda link, group: link.land(group, duration))

    async def emergency_stop(self, uavs: list[str]) -> list[str]:
        """Cut motors; returns the UAVs whose link refused (or failed)."""
        return await self._each(uavs, "estop", lambda link, group: link.emergency_stop(group))

    async def _each(
        self, uavs: list[str], what: str, call: Callable[[Link, list[str]], Any]
    ) -> list[str]:
        failed: list[str] = []

        async def one(link: Link, group: list[str]) -> None:
            try:
                await asyncio.wait_for(call(link, group), 10.0)
            except Exception as exc:
                failed.extend(group)
                log.error("%s of %s on %s failed: %s", what, group, link.uri, exc)
                self.on_event(
                    Event(
                        self.clock.now(),
                        "command_failed",
                        detail={"command": f"{what} {group}", "error": str(exc) or repr(exc)},
                    )
                )

        groups = self.fleet.by_link(uavs)
        await asyncio.gather(*(one(link, group) for link, group in groups.items()))
        return failed

    async def close_all(self) -> None:
        for h in self.handles:
            if h.link is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(h.link.close(), 5.0)
