"""The UAV registry: which vehicles exist, which link owns each, and their latest state.

``Fleet`` is the ``TelemetrySink`` of every link. It keeps one numpy array per field for all
UAVs, indexed by a stable order it owns (the order in which vehicles were first seen, or
registered with ``add``), so that the control loop reads the whole swarm in one ``snapshot()``.
A link connects with ``fleet.sink_for(link)``: that view tags every sample with its link, so
the fleet knows where to send each vehicle's commands. Commands for many vehicles are grouped
per link (``by_link``), one call per link per tick.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.links.base import Link, LinkError
from gcs.model.status import AIRBORNE_CODES, STATUSES, status_code
from gcs.model.types import Telemetry, VehicleStatus

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class FleetSnapshot:
    """Copies of the fleet's arrays at one instant; row i is ``ids[i]``.

    ``stamp`` is the clock time of each UAV's latest telemetry (-inf before the first sample);
    ``pos``/``vel`` are NaN before it. ``status`` holds indices into ``STATUSES``.
    """

    t: float
    ids: tuple[str, ...]
    pos: FloatArray  # (n, 3)
    vel: FloatArray  # (n, 3)
    yaw: FloatArray  # (n,)
    battery: FloatArray  # (n,)
    stamp: FloatArray  # (n,)
    status: NDArray[np.int8]  # (n,)
    present: BoolArray  # (n,)

    @property
    def n(self) -> int:
        return len(self.ids)

    def status_of(self, i: int) -> VehicleStatus:
        return STATUSES[int(self.status[i])]

    def airborne(self) -> BoolArray:
        return np.isin(self.status, AIRBORNE_CODES)


class _LinkSink:
    """The ``TelemetrySink`` a link is given: forwards into the fleet, tagged with the link."""

    __slots__ = ("_fleet", "_link")

    def __init__(self, fleet: Fleet, link: Link) -> None:
        self._fleet = fleet
        self._link = link

    def on_telemetry(self, sample: Telemetry) -> None:
        self._fleet.on_telemetry(sample, self._link)

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        self._fleet.on_presence(uav, present, reason, self._link)

    def on_telemetry_arrays(
        self,
        uavs: Sequence[str],
        t: float,
        pos: FloatArray,
        vel: FloatArray,
        yaw: FloatArray,
        battery: FloatArray,
        status: NDArray[np.int8],
    ) -> None:
        self._fleet.on_telemetry_arrays(uavs, t, pos, vel, yaw, battery, status, self._link)


class Fleet:
    """Registry and latest state of every UAV, across all links."""

    def __init__(self, capacity: int = 16) -> None:
        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        self._link: list[Link | None] = []
        self._links: list[Link] = []
        cap = max(capacity, 1)
        self._pos = np.full((cap, 3), np.nan)
        self._vel = np.full((cap, 3), np.nan)
        self._yaw = np.zeros(cap)
        self._battery = np.full(cap, np.nan)
        self._stamp = np.full(cap, -np.inf)
        self._status = np.full(cap, status_code(VehicleStatus.LOST), dtype=np.int8)
        self._present = np.zeros(cap, dtype=bool)
        self.version = 0  # bumped whenever a vehicle is added or removed, or changes link
        self.changes: list[tuple[str, bool, str]] = []  # (uav, present, reason), drained by users
        self.crashed: set[Link] = set()  # links that raised while streaming: skipped
        self.on_crash: Callable[[Link, Exception], None] | None = None
        self._owner_version = -1
        self._owner = np.zeros(0, dtype=np.intp)
        self._id_array = np.zeros(0, dtype=object)

    # -- registry ---------------------------------------------------------------------------

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(self._ids)

    @property
    def n(self) -> int:
        return len(self._ids)

    @property
    def links(self) -> tuple[Link, ...]:
        return tuple(self._links)

    def __contains__(self, uav: object) -> bool:
        return uav in self._index

    def index(self, uav: str) -> int:
        try:
            return self._index[uav]
        except KeyError:
            raise KeyError(f"unknown UAV {uav!r}; the fleet has {self._ids}") from None

    def indices(self, uavs: Iterable[str]) -> IntArray:
        """Fleet rows of ``uavs``; -1 for a UAV the fleet has never seen."""
        return np.array([self._index.get(u, -1) for u in uavs], dtype=np.intp)

    def link_of(self, uav: str) -> Link | None:
        return self._link[self.index(uav)]

    def sink_for(self, link: Link) -> _LinkSink:
        if link not in self._links:
            self._links.append(link)
        return _LinkSink(self, link)

    def add(self, uav: str, link: Link | None = None) -> int:
        """Register ``uav`` (idempotent) and return its row; a known UAV may change link."""
        i = self._index.get(uav)
        if i is not None:
            if link is not None and self._link[i] is not link:
                self._link[i] = link
                self.version += 1
            return i
        if not uav:
            raise ValueError("a UAV id must be a non-empty string")
        i = len(self._ids)
        if i >= len(self._stamp):
            self._grow(2 * len(self._stamp))
        self._ids.append(uav)
        self._index[uav] = i
        self._link.append(link)
        if link is not None and link not in self._links:
            self._links.append(link)
        self.version += 1
        return i

    def remove(self, uav: str) -> None:
        """Forget ``uav``; rows after it move up by one (``version`` changes)."""
        i = self.index(uav)
        del self._ids[i]
        del self._link[i]
        self._index = {u: k for k, u in enumerate(self._ids)}
        for name in ("_pos", "_vel", "_yaw", "_battery", "_stamp", "_status", "_present"):
            arr = getattr(self, name)
            arr[i:-1] = arr[i + 1 :].copy()
        n = len(self._ids)
        self._pos[n:] = np.nan
        self._vel[n:] = np.nan
        self._battery[n:] = np.nan
        self._stamp[n:] = -np.inf
        self._status[n:] = status_code(VehicleStatus.LOST)
        self._present[n:] = False
        self.version += 1

    def _grow(self, cap: int) -> None:
        def grow(arr: np.ndarray, fill: float) -> np.ndarray:
            out = np.full((cap, *arr.shape[1:]), fill, dtype=arr.dtype)
            out[: len(arr)] = arr
            return out

        self._pos = grow(self._pos, np.nan)
        self._vel = grow(self._vel, np.nan)
        self._yaw = grow(self._yaw, 0.0)
        self._battery = grow(self._battery, np.nan)
        self._stamp = grow(self._stamp, -np.inf)
        self._status = grow(self._status, status_code(VehicleStatus.LOST))
        self._present = grow(self._present, False)

    # -- TelemetrySink ----------------------------------------------------------------------

    def on_telemetry(self, sample: Telemetry, link: Link | None = None) -> None:
        i = self._index.get(sample.uav)
        if i is None or (link is not None and self._link[i] is not link):
            i = self.add(sample.uav, link)
        self._pos[i] = sample.pos
        self._vel[i] = sample.vel
        self._yaw[i] = sample.yaw
        self._battery[i] = sample.battery
        self._stamp[i] = sample.t
        self._status[i] = status_code(sample.status)
        if not self._present[i]:
            self._present[i] = True
            self.changes.append((sample.uav, True, "telemetry"))

    def on_telemetry_arrays(
        self,
        uavs: Sequence[str],
        t: float,
        pos: FloatArray,
        vel: FloatArray,
        yaw: FloatArray,
        battery: FloatArray,
        status: NDArray[np.int8],
        link: Link | None = None,
    ) -> None:
        """Many samples taken at one time ``t`` (a simulator's batch); same effect as one
        ``on_telemetry`` per UAV. ``status`` holds indices into ``STATUSES``."""
        rows = self.indices(uavs)
        if np.any(rows < 0):
            for u, r in zip(uavs, rows, strict=True):
                if r < 0:
                    self.add(u, link)
            rows = self.indices(uavs)
        absent = ~self._present[rows]
        if np.any(absent):
            self.changes.extend((uavs[int(k)], True, "telemetry") for k in np.flatnonzero(absent))
        self._pos[rows] = pos
        self._vel[rows] = vel
        self._yaw[rows] = yaw
        self._battery[rows] = battery
        self._stamp[rows] = t
        self._status[rows] = status
        self._present[rows] = True

    def on_presence(
        self, uav: str, present: bool, reason: str = "", link: Link | None = None
    ) -> None:
        i = self._index.get(uav)
        if i is None:
            if not present:
                return
            i = self.add(uav, link)
        elif link is not None and present:
            self.add(uav, link)
        if bool(self._present[i]) != present:
            self._present[i] = present
            if not present:
                self._status[i] = status_code(VehicleStatus.LOST)
            self.changes.append((uav, present, reason))
            log.info(
                "%s %s%s", uav, "appeared" if present else "gone", f" ({reason})" * bool(reason)
            )

    # -- reading ----------------------------------------------------------------------------

    def snapshot(self, t: float = float("nan")) -> FleetSnapshot:
        n = len(self._ids)
        return FleetSnapshot(
            t=t,
            ids=tuple(self._ids),
            pos=self._pos[:n].copy(),
            vel=self._vel[:n].copy(),
            yaw=self._yaw[:n].copy(),
            battery=self._battery[:n].copy(),
            stamp=self._stamp[:n].copy(),
            status=self._status[:n].copy(),
            present=self._present[:n].copy(),
        )

    def has_telemetry(self, uavs: Iterable[str]) -> bool:
        rows = self.indices(uavs)
        return bool(np.all(rows >= 0) and np.all(np.isfinite(self._stamp[rows])))

    def drain_changes(self) -> list[tuple[str, bool, str]]:
        out, self.changes = self.changes, []
        return out

    # -- commands ---------------------------------------------------------------------------

    def by_link(self, uavs: Iterable[str]) -> dict[Link, list[str]]:
        """Group ``uavs`` by owning link (order kept); UAVs without a link are left out."""
        groups: dict[Link, list[str]] = {}
        for u in uavs:
            i = self._index.get(u)
            link = self._link[i] if i is not None else None
            if link is None:
                log.warning("no link owns UAV %r; command dropped", u)
                continue
            groups.setdefault(link, []).append(u)
        return groups

    async def arm(self, uavs: Iterable[str]) -> None:
        """Arm ``uavs``, every link at once. When a link fails, every vehicle is disarmed again
        (they stand on their pads: nothing flies half a swarm) and the first failure is raised
        as a LinkError naming the link and its vehicles."""
        groups = list(self.by_link(uavs).items())
        results = await asyncio.gather(
            *(link.arm(group) for link, group in groups), return_exceptions=True
        )
        failed = [
            (link, group, res)
            for (link, group), res in zip(groups, results, strict=True)
            if isinstance(res, BaseException)
        ]
        if failed:
            await asyncio.gather(
                *(link.disarm(group) for link, group in groups), return_exceptions=True
            )
            link, group, res = failed[0]
            raise LinkError(f"{link.uri}: arming {', '.join(group)} failed: {res}") from res

    def _owners(self) -> tuple[IntArray, NDArray[np.object_]]:
        """Per row: index of the owning link in ``links`` (-1: none), and the ids as an array;
        cached until the registry changes."""
        if self._owner_version != self.version or len(self._owner) != len(self._ids):
            self._owner = np.array(
                [self._links.index(lk) if lk is not None else -1 for lk in self._link],
                dtype=np.intp,
            )
            self._id_array = np.array(self._ids, dtype=object)
            self._owner_version = self.version
        return self._owner, self._id_array

    def rows_by_link(self, rows: IntArray) -> list[tuple[Link, IntArray]]:
        """Group fleet ``rows`` by owning link: ``[(link, rows of that link), ...]``."""
        rows = np.asarray(rows, dtype=np.intp)
        if len(rows) == 0:
            return []
        owner, _ = self._owners()
        own = owner[rows]
        if len(self._links) == 1:
            return [(self._links[0], rows[own == 0])] if np.any(own == 0) else []
        out: list[tuple[Link, IntArray]] = []
        for k, link in enumerate(self._links):
            sel = rows[own == k]
            if len(sel):
                out.append((link, sel))
        return out

    def send_setpoints(
        self, rows: IntArray, pos: FloatArray, vel: FloatArray, yaw: FloatArray | None = None
    ) -> None:
        """Send one setpoint per fleet row (``pos``/``vel`` aligned with ``rows``), one call per
        link (``Link.send_setpoint_arrays``). A link that raises is marked crashed and skipped
        from then on (``on_crash`` is told), so the other links keep their setpoints."""
        rows = np.asarray(rows, dtype=np.intp)
        yaw_arr = np.zeros(len(rows)) if yaw is None else np.asarray(yaw, dtype=float)
        groups = self.rows_by_link(rows)
        _, id_array = self._owners()
        for link, sel in groups:
            if len(sel) == len(rows):
                p, v, y = pos, vel, yaw_arr
            else:
                mask = np.isin(rows, sel)
                p, v, y = pos[mask], vel[mask], yaw_arr[mask]
            if link in self.crashed:
                continue
            try:
                link.send_setpoint_arrays(id_array[sel].tolist(), p, v, y)
            except Exception as exc:  # one adapter's failure must not starve the other links
                self.crashed.add(link)
                log.exception("link %s crashed while streaming setpoints", link.uri)
                if self.on_crash is not None:
                    self.on_crash(link, exc)
