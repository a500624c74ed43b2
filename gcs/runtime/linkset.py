"""The one link manager: every link of a flight or a station, connected and watched apart.

A ``LinkSet`` is built from ``LinkSpec``s (a URI and its ``LinkOptions``): the station makes one
per configured fleet, ``gcs fly`` one per ``--link`` (``mission_links`` splits the mission's
vehicles over them). Links connect concurrently, each bounded by its ``connect_timeout``; a link
that fails is logged, reported in ``status()`` with its error and a ``fleet_failed`` event, and,
when its spec says ``retry``, reconnected in the background with backoff while the others fly.
Every vehicle lands in one ``Fleet``, whose setpoint fan-out isolates links from each other (a
link that raises is marked ``crashed`` and skipped; the others get their setpoints in the same
tick). ``watch()`` declares a vehicle gone when its telemetry is older than its link's
``lost_after`` (an adapter whose own task died stops reporting without saying so).

Link states: ``connecting`` ``connected`` ``silent`` (connected, no telemetry from any of its
vehicles) ``failed`` (could not connect) ``crashed`` (the adapter raised while streaming).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.links.base import Link, LinkOptions
from gcs.links.registry import link_class, open_link
from gcs.model.events import EventKind
from gcs.model.mission import MissionSpec
from gcs.model.types import Event, Vec3
from gcs.runtime.fleet import Fleet

log = logging.getLogger(__name__)

EventSink = Callable[[Event], None]


class LinkSetupError(ValueError):
    """The links asked for cannot carry the mission: one sentence naming the URI."""


@dataclass(frozen=True)
class LinkSpec:
    """One link to open: its URI, options, and whether to reconnect it when it fails."""

    uri: str
    options: LinkOptions = field(default_factory=LinkOptions)
    retry: bool = False


@dataclass
class LinkHandle:
    """One link of the set and what is known about it."""

    index: int
    spec: LinkSpec
    link: Link | None = None
    state: str = "connecting"
    error: str | None = None
    ids: tuple[str, ...] = ()
    attempts: int = 0
    since: float = 0.0  # clock time of the last state change
    _retry_at: float = field(default=0.0, repr=False)

    @property
    def uri(self) -> str:
        return self.spec.uri

    def status(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"uri": self.uri, "state": self.state, "uavs": list(self.ids)}
        if self.error:
            doc["error"] = self.error
        return doc


def mission_links(
    spec: MissionSpec,
    uris: Sequence[str],
    *,
    seed: int = 0,
    telemetry_hz: float = 50.0,
    connect_timeout: float = 10.0,
) -> list[LinkSpec]:
    """One ``LinkSpec`` per URI, the mission's vehicles split over them in file order.

    A URI that declares its count (``sim://?n=3``, a Crazyflie range) takes that many ids; one
    URI without a count takes the rest. Simulated links get the mission's start positions. The
    joining UAV of an ``add_uav`` mission is placed on a simulated link from the start, unless a
    fault ``add`` makes it appear later. ``LinkSetupError`` when the URIs cannot carry the fleet.
    """
    if not uris:
        raise LinkSetupError("no link URI given")
    ids = list(spec.ids)
    starts: dict[str, Vec3] = {u.id: u.start for u in spec.fleet}
    added = {f.uav for f in spec.faults if f.kind == "add"}
    joiner = spec.joiner
    if joiner is not None and joiner.id not in added:
        ids.append(joiner.id)
        starts[joiner.id] = joiner.start
    try:
        classes = [link_class(u) for u in uris]
        counts = [cls.declared_count(u) for cls, u in zip(classes, uris, strict=True)]
    except (ValueError, ImportError) as exc:
        raise LinkSetupError(str(exc)) from None
    open_slots = [i for i, c in enumerate(counts) if c is None]
    if len(open_slots) > 1:
        raise LinkSetupError(
            "with several links, all but one must say how many vehicles they carry "
            f"(e.g. sim://?n=3); got {list(uris)}"
        )
    fixed = sum(c for c in counts if c is not None)
    if fixed > len(ids) or (not open_slots and fixed != len(ids)):
        raise LinkSetupError(f"the links carry {fixed} vehicles but the mission has {len(ids)}")
    out: list[LinkSpec] = []
    k = 0
    for uri, cls, count in zip(uris, classes, counts, strict=True):
        take = count if count is not None else len(ids) - fixed
        mine = ids[k : k + take]
        k += take
        options = LinkOptions(
            ids=mine,
            starts=[starts[u] for u in mine] if cls.simulated else None,
            telemetry_hz=telemetry_hz,
            # the mission's removal detector judges silence first; the link's verdict follows
            lost_after=max(1.0, 2.0 * spec.monitor.telemetry_timeout),
            connect_timeout=connect_timeout,
            seed=seed,
        )
        out.append(LinkSpec(uri, options))
    return out


class LinkSet:
    """Builds, connects, watches and closes a set of links (see the module docstring)."""

    def __init__(
        self,
        specs: Sequence[LinkSpec],
        clock: Clock,
        on_event: EventSink | None = None,
        fleet: Fleet | None = None,
    ) -> None:
        self.clock = clock
        self.on_event = on_event
        self.fleet = fleet or Fleet()
        self.fleet.on_crash = self._crashed
        self.handles = [LinkHandle(i, s) for i, s in enumerate(specs)]
        self.version = 0  # bumped on every state change (a status is re-published)

    async def __aenter__(self) -> LinkSet:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close_all()

    # -- queries ----------------------------------------------------------------------------

    def known_ids(self) -> tuple[str, ...]:
        """Every UAV of the set: the ids the specs name, then ids discovered on links."""
        out = dict.fromkeys(u for h in self.handles for u in (h.spec.options.ids or ()))
        for h in self.handles:
            out.update(dict.fromkeys(h.ids))  # a known id keeps its place
        return tuple(out)

    def handle_of(self, uav: str) -> LinkHandle | None:
        for h in self.handles:
            if uav in h.ids or uav in (h.spec.options.ids or ()):
                return h
        return None

    def connected(self, uav: str) -> bool:
        """The UAV is on a working link and reports telemetry."""
        return uav in self.connected_ids()

    def connected_ids(self) -> list[str]:
        """UAVs on a working link that report telemetry, in ``known_ids`` order."""
        snap = self.fleet.snapshot()
        live = {
            u
            for u, present, stamp in zip(snap.ids, snap.present, snap.stamp, strict=True)
            if present and np.isfinite(stamp)
        }
        working = {u for h in self.handles if h.state in ("connected", "silent") for u in h.ids}
        return [u for u in self.known_ids() if u in live and u in working]

    def failed(self) -> list[LinkHandle]:
        return [h for h in self.handles if h.state in ("failed", "crashed")]

    def status(self) -> list[dict[str, Any]]:
        return [h.status() for h in self.handles]

    # -- connecting -------------------------------------------------------------------------

    def _emit(self, kind: EventKind, **detail: Any) -> None:
        if self.on_event is not None:
            self.on_event(Event(self.clock.now(), kind, detail=detail))

    def _set(self, h: LinkHandle, state: str, error: str | None = None) -> None:
        if h.state == state and h.error == error:
            return
        h.state, h.error = state, error
        h.since = self.clock.now()
        self.version += 1

    async def connect(self, h: LinkHandle) -> bool:
        """Connect one link; any failure is logged and recorded, never raised."""
        h.attempts += 1
        self._set(h, "connecting", h.error)
        timeout = h.spec.options.connect_timeout
        try:
            link = open_link(h.uri, self.clock, h.spec.options)
        except (ValueError, ImportError) as exc:
            self._fail(h, f"{h.uri}: {exc}")
            return False
        try:
            async with asyncio.timeout(timeout):
                await link.connect(self.fleet.sink_for(link))
        except TimeoutError:
            await self._drop(link)
            self._fail(h, f"{h.uri}: no answer within {timeout:g} s")
            return False
        except asyncio.CancelledError:  # stopped while this link connects
            await self._drop(link)
            raise
        except Exception as exc:  # an adapter's failure must not reach the other links
            await self._drop(link)
            self._fail(h, str(exc) if h.uri in str(exc) else f"{h.uri}: {exc}")
            return False
        ids = tuple(link.vehicles())
        clash = [(u, o) for o in self.handles if o is not h for u in ids if u in o.ids]
        if clash:
            uav, other = clash[0]
            await self._drop(link)
            self._fail(h, f"{h.uri}: UAV id {uav!r} is already flown by {other.uri}")
            return False
        h.link, h.ids = link, ids
        self.fleet.crashed.discard(link)
        self._set(h, "connected")
        log.info("link %s connected: %s", h.uri, ", ".join(ids) or "no vehicles")
        self._emit(EventKind.FLEET_CONNECTED, uri=h.uri, uavs=list(ids))
        return True

    def _fail(self, h: LinkHandle, error: str) -> None:
        log.error("link %s failed: %s", h.uri, error)
        self._set(h, "failed", error)
        self._emit(EventKind.FLEET_FAILED, uri=h.uri, error=error)

    async def _drop(self, link: Link) -> None:
        """Close a link that failed, and mark the vehicles it had announced as gone."""
        with contextlib.suppress(Exception):
            await asyncio.wait_for(link.close(), 5.0)
        for uav in self.fleet.ids:
            if self.fleet.link_of(uav) is link:
                self.fleet.on_presence(uav, False, "link failed", link)

    async def connect_all(self) -> list[str]:
        """Connect every link concurrently; the errors of those that failed."""
        async with asyncio.TaskGroup() as tg:
            for h in self.handles:
                tg.create_task(self.connect(h))
        return [h.error or f"{h.uri}: failed" for h in self.failed()]

    async def retry_failed(self, first: float = 2.0, longest: float = 30.0) -> None:
        """Reconnect failed links whose spec says ``retry``, forever, each with its own
        doubling backoff (wall time: a radio does not come back faster in simulated time)."""
        delay = {h.index: first for h in self.handles}
        loop = asyncio.get_running_loop()
        while True:
            now = loop.time()
            for h in self.handles:
                if h.state != "failed" or not h.spec.retry:
                    delay[h.index] = first
                    h._retry_at = 0.0
                    continue
                if h._retry_at == 0.0:
                    h._retry_at = now + delay[h.index]
                elif now >= h._retry_at:
                    log.info("retrying link %s (attempt %d)", h.uri, h.attempts + 1)
                    if not await self.connect(h):
                        delay[h.index] = min(delay[h.index] * 2, longest)
                        h._retry_at = loop.time() + delay[h.index]
            await asyncio.sleep(0.5)

    # -- watching ---------------------------------------------------------------------------

    def _crashed(self, link: Link, exc: Exception) -> None:
        for h in self.handles:
            if h.link is link:
                self._set(h, "crashed", f"{link.uri}: adapter error: {exc}")
                self._emit(EventKind.FLEET_CRASHED, uri=link.uri, error=str(exc), uavs=list(h.ids))

    def watch(self) -> None:
        """Declare vehicles gone whose telemetry stopped; update the link states."""
        now = self.clock.now()
        snap = self.fleet.snapshot()
        index = {u: i for i, u in enumerate(snap.ids)}
        for h in self.handles:
            if h.link is None or h.state in ("failed", "connecting"):
                continue
            rows = [index[u] for u in h.ids if u in index]
            if not rows:
                continue
            stale = now - snap.stamp[rows] > h.spec.options.lost_after
            for r in np.asarray(rows)[stale & snap.present[rows]]:
                self.fleet.on_presence(snap.ids[r], False, "telemetry stopped", h.link)
            if h.state == "crashed":
                continue
            self._set(h, "silent" if bool(np.all(stale)) else "connected")

    # -- commands to many links at once -----------------------------------------------------

    async def hold(self, uavs: Sequence[str]) -> list[str]:
        """Hold position (``link.stop``), one call per link; the UAVs whose link failed."""
        return await self._each(uavs, "stop", lambda link, group: link.stop(group))

    async def land(self, uavs: Sequence[str], duration: float) -> list[str]:
        return await self._each(uavs, "land", lambda link, group: link.land(group, duration))

    async def emergency_stop(self, uavs: Sequence[str]) -> list[str]:
        """Cut motors; the UAVs whose link refused (or failed)."""
        return await self._each(uavs, "estop", lambda link, group: link.emergency_stop(group))

    async def _each(
        self,
        uavs: Sequence[str],
        what: str,
        call: Callable[[Link, list[str]], Coroutine[Any, Any, None]],
    ) -> list[str]:
        failed: list[str] = []

        async def one(link: Link, group: list[str]) -> None:
            try:
                await asyncio.wait_for(call(link, group), 10.0)
            except Exception as exc:
                failed.extend(group)
                log.error("%s of %s on %s failed: %s", what, group, link.uri, exc)
                error = str(exc) or repr(exc)
                self._emit(EventKind.COMMAND_FAILED, command=f"{what} {group}", error=error)

        groups = self.fleet.by_link(uavs)
        await asyncio.gather(*(one(link, group) for link, group in groups.items()))
        return failed

    async def close_all(self) -> None:
        for h in self.handles:
            if h.link is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(h.link.close(), 5.0)
