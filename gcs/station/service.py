"""The station: fleets, at most one mission at a time, idle-hold, telemetry, remote commands.

``Station`` is the bus's ``CommandHandler``. Modes: ``starting`` (fleets connecting), ``idle``
(no mission: vehicles on the ground stay idle, airborne ones are told to hold position once),
``mission`` (a ``MissionRunner`` flies), ``stopping`` (shutdown: everything lands).

``monitor()`` runs at the bus's state rate on the station clock: it watches the links (stale
telemetry -> gone), holds airborne UAVs between missions, notices battery swaps of UAVs on the
ground (``battery_swapped``, gcs.runtime.monitors.health), and publishes per-UAV state, the
station status (when it changes) and the mission progress (each phase and once a second).
Commands (``gcs.station.remote``) are answered by ``gcs.station.commands``. See docs/bus.md.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.model.status import EMERGENCY_CODE, HOVER_CODES, STATUSES, on_ground
from gcs.model.types import Event
from gcs.runtime.linkset import LinkSet
from gcs.runtime.monitors.health import HealthMonitor
from gcs.runtime.planning import PlanningProcess
from gcs.runtime.runner import MissionRunner
from gcs.station.bus import Bus
from gcs.station.commands import StationCommands
from gcs.station.config import StationConfig
from gcs.station.fleets import link_specs
from gcs.station.logs import prune_logs
from gcs.station.remote import Command, Reply
from gcs.station.systemd import Notifier

log = logging.getLogger(__name__)


class Station:
    """See the module docstring."""

    def __init__(self, cfg: StationConfig, clock: Clock, bus: Bus | None = None) -> None:
        self.cfg = cfg
        self.clock = clock
        self.bus = bus
        self.links = LinkSet(link_specs(cfg), clock, self.event)
        self.planning = PlanningProcess()  # plans never hold the bus's interpreter lock
        self.fleet = self.links.fleet
        self.mode = "starting"
        self.mission: MissionRunner | None = None
        self.last_mission: dict[str, Any] | None = None
        self.missions_flown = 0
        self.events: deque[Event] = deque(maxlen=2000)  # recent events, station time
        self.idle = asyncio.Event()
        self.on_mission_end: Callable[[MissionRunner], None] | None = None
        self.listeners: list[Callable[[Event], None]] = []  # every event, station time
        self.commands = StationCommands(self)
        self.preparing = False
        self.overruled: str | None = None
        self.held: set[str] = set()
        self.landing: set[str] = set()
        self.cut: set[str] = set()  # emergency-stopped, until they are on the ground
        self._lost: set[str] = set()
        self.health = HealthMonitor([])  # station-wide: battery swaps (any link, any mode)
        self._status_doc: dict[str, Any] | None = None
        self._progress_at = float("-inf")
        self._progress_phase: str | None = None
        self._tasks: set[asyncio.Task[Any]] = set()
        self.console: Any = None  # the web console serving this station (gcs.station.web)
        self.notifier = Notifier()  # systemd's, when it started the station (else a no-op)
        self.ticked_at = time.monotonic()  # wall time of the monitor's last tick (watchdog)

    # -- events -----------------------------------------------------------------------------

    def event(self, e: Event) -> None:
        """A station event (``t`` station time)."""
        self._record(e)
        if self.bus is not None:
            self.bus.publish_event(e)

    def _record(self, e: Event) -> None:
        self.events.append(e)
        for listener in self.listeners:
            listener(e)

    def _mission_event(self, run: MissionRunner, e: Event) -> None:
        loop = run.loop
        t0 = loop.t0 if loop is not None and loop.started.is_set() else self.clock.now() - e.t
        station_event = Event(t0 + e.t, e.kind, e.uav, e.detail)
        self._record(station_event)
        if self.bus is not None:
            self.bus.publish_event(station_event, mission=run.name, mission_t=e.t)
        if e.kind in ("phase_start", "mission_end"):
            self._publish_progress(run)

    def _spawn(self, coro: Any) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # -- state ------------------------------------------------------------------------------

    def ready(self) -> None:
        """The fleets are connected (or failed): the station takes commands for missions."""
        if self.mode == "starting":
            self.mode = "idle"
            self.idle.set()
        self.publish_status()

    def airborne(self) -> list[str]:
        snap = self.fleet.snapshot()
        down = on_ground(snap.pos[:, 2], snap.status)
        flying = snap.present & ~down & (snap.status != EMERGENCY_CODE)
        return [u for u, f in zip(snap.ids, flying, strict=True) if f]

    def status_doc(self) -> dict[str, Any]:
        run = self.mission
        doc: dict[str, Any] = {
            "station": self.cfg.name,
            "mode": self.mode,
            "mission": run.name if run is not None else None,
            "mission_state": run.state if run is not None else None,
            "phase": run.phase if run is not None else None,
            "uavs": list(self.links.known_ids()),
            "connected": self.links.connected_ids(),
            "airborne": self.airborne(),
            "fleets": self.links.status(),
            "missions_flown": self.missions_flown,
            "last_mission": (
                {k: self.last_mission.get(k) for k in ("mission", "state", "success", "log")}
                if self.last_mission is not None
                else None
            ),
        }
        return doc

    def publish_status(self) -> None:
        doc = self.status_doc()
        if doc != self._status_doc:
            self._status_doc = doc
            if self.bus is not None:
                self.bus.set_status(**doc)
            if self.notifier.enabled:
                self.notifier.status(self.status_line(doc))

    @staticmethod
    def status_line(doc: dict[str, Any]) -> str:
        """One line of the status for ``systemctl status``."""
        line = f"{doc['mode']}: {len(doc['connected'])}/{len(doc['uavs'])} UAVs connected"
        if doc["mission"] is not None:
            line += f", mission {doc['mission']} {doc['mission_state']} ({doc['phase']})"
        return line + f", {doc['missions_flown']} missions flown"

    def _publish_progress(self, run: MissionRunner) -> None:
        self._progress_at = self.clock.now()
        self._progress_phase = run.phase
        if self.bus is not None:
            self.bus.publish_progress(run.progress())

    # -- the monitor ------------------------------------------------------------------------

    async def monitor(self) -> None:
        """Watch links, hold between missions, publish state/status/progress (see above)."""
        rate = self.cfg.mqtt.state_rate if self.cfg.mqtt is not None else 10.0
        period = 1.0 / rate
        t0 = self.clock.now()
        k = 0
        while True:
            k += 1
            await self.clock.sleep_until(t0 + k * period)
            try:
                self.tick()
            except Exception:  # the monitor must outlive any one bad sample
                log.exception("station monitor tick failed")
            now = self.clock.now()
            if now > t0 + (k + 1) * period:  # fell behind: keep the phase, skip the backlog
                k = int((now - t0) / period)

    def tick(self) -> None:
        self.ticked_at = time.monotonic()
        now = self.clock.now()
        self.links.watch()
        run = self.mission
        if run is None and self.mode in ("idle", "stopping"):
            self._presence_events(now)
            self._idle_hold()
        snap = self.fleet.snapshot()
        self._battery_swaps(now, snap)
        has = np.isfinite(snap.stamp)
        if self.bus is not None and has.any():
            ids = tuple(u for u, h in zip(snap.ids, has, strict=True) if h)
            active = run.active(ids) if run is not None else np.zeros(len(ids), dtype=bool)
            status = [STATUSES[int(c)].value for c in snap.status[has]]
            self.bus.publish_state(
                now, ids, snap.pos[has], snap.vel[has], snap.battery[has], status, active
            )
        if (
            run is not None
            and run.running
            and (run.phase != self._progress_phase or now - self._progress_at >= 1.0)
        ):
            self._publish_progress(run)
        self.publish_status()

    def _battery_swaps(self, now: float, snap: Any) -> None:
        """``battery_swapped`` for UAVs on the ground whose charge jumped up (any link)."""
        health = self.health
        if health.ids != list(snap.ids):
            for uav in snap.ids:
                if uav not in health.ids:
                    health.add_uav(uav)
        rows = [health.ids.index(u) for u in snap.ids] if health.ids != list(snap.ids) else None
        battery = np.where(np.isfinite(snap.stamp) & snap.present, snap.battery, np.nan)
        down = on_ground(snap.pos[:, 2], snap.status)
        if rows is not None:  # the fleet's order differs from the monitor's (never in practice)
            b, g = np.full(health.n, np.nan), np.zeros(health.n, dtype=bool)
            b[rows], g[rows] = battery, down
            battery, down = b, g
        for e in health.swaps(now, battery, down):
            self.event(e)

    def _presence_events(self, now: float) -> None:
        for uav, present, reason in self.fleet.drain_changes():
            if not present and uav not in self._lost:
                self._lost.add(uav)
                self.event(Event(now, "link_lost", uav, {"reason": reason}))
            elif present and uav in self._lost:
                self._lost.discard(uav)
                self.event(Event(now, "link_restored", uav, {"reason": reason}))

    def _idle_hold(self) -> None:
        """Airborne UAVs outside a mission hold position (told once); landed ones are forgotten."""
        snap = self.fleet.snapshot()
        down = on_ground(snap.pos[:, 2], snap.status)
        for u, g in zip(snap.ids, down, strict=True):
            if g:
                self.held.discard(u)
                self.landing.discard(u)
                self.cut.discard(u)
        hold = snap.present & np.isin(snap.status, HOVER_CODES) & ~down
        todo = [
            u
            for u, h in zip(snap.ids, hold, strict=True)
            if h and u not in self.held and u not in self.landing and u not in self.cut
        ]
        if todo:
            self.held.update(todo)
            self.event(Event(self.clock.now(), "hold", detail={"uavs": todo}))
            self._spawn(self.links.hold(todo))

    # -- missions ---------------------------------------------------------------------------

    def _land_duration(self, uavs: list[str]) -> float:
        snap = self.fleet.snapshot()
        z = [snap.pos[snap.ids.index(u), 2] for u in uavs if u in snap.ids]
        top = max([float(v) for v in z if np.isfinite(v)], default=1.0)
        return float(min(max(top / 0.4, 2.0), 10.0))

    def _mission_done(self, run: MissionRunner, task: asyncio.Task[Any]) -> None:
        if not task.cancelled() and task.exception() is not None:
            log.error("mission %s failed: %r", run.name, task.exception())
        self.last_mission = run.progress()
        self.missions_flown += 1
        self.mission = None
        self.fleet.drain_changes()  # the loop's business while it flew
        self.held.clear()
        if run.state != "estopped":  # the loop told the UAVs it removed to land
            self.landing.update(u for u in run.removed if u in self.fleet)
        if self.mode == "mission":
            self.mode = "idle"
        self.idle.set()
        if self.bus is not None:
            self.bus.publish_progress(self.last_mission)
        log.info("mission %s ended: %s", run.name, run.state)
        prune_logs(self.cfg.log_dir, self.cfg.keep_logs)
        if run.state != "estopped" and self.mode != "stopping":
            self._idle_hold()
        self.publish_status()
        if self.on_mission_end is not None:
            self.on_mission_end(run)

    def start_refusal(self) -> str | None:
        """Why no mission may start now (None: one may)."""
        if self.mode == "stopping":
            return "the station is shutting down"
        if self.mode == "starting":
            return "the station is still connecting its fleets"
        if self.mission is not None or self.preparing:
            name = self.mission.name if self.mission is not None else "another"
            return f"a mission is already running ({name}); abort or land it first"
        return None

    def new_run(self, spec: Any, name: str, command_id: str) -> MissionRunner:
        return MissionRunner(
            spec,
            self.fleet,
            self.clock,
            name=name,
            rate=self.cfg.control_rate,
            log_dir=self.cfg.log_dir,
            keep_logs=True,
            log_every=self.cfg.log_every,
            log_gzip=self.cfg.log_gzip,
            header={"station": self.cfg.name, "command": command_id},
            on_event=self._mission_event,
            wallclock=True,
            planner=self.planning,
        )

    def begin(self, run: MissionRunner) -> None:
        """Fly a prepared mission (the station must be idle)."""
        self.mission = run
        self.mode = "mission"
        self.idle.clear()
        task = run.start()
        task.add_done_callback(lambda t: self._mission_done(run, t))
        self._publish_progress(run)
        self.publish_status()

    def land_others(self, exclude: list[str]) -> list[str]:
        """Tell every airborne UAV outside ``exclude`` (and not already landing) to land."""
        others = [u for u in self.airborne() if u not in exclude and u not in self.landing]
        if others:
            self.landing.update(others)
            self.held.difference_update(others)
            self._spawn(self.links.land(others, self._land_duration(others)))
        return others

    async def emergency_stop(self, uavs: list[str]) -> list[str]:
        """Cut the motors of ``uavs`` (never told to hold afterwards); the ones that failed."""
        self.cut.update(uavs)
        self.held.difference_update(uavs)
        return await self.links.emergency_stop(uavs)

    def unknown_uav(self, uav: str) -> str | None:
        """The refusal for an id that is not a station UAV (None when it is one)."""
        ids = self.links.known_ids()
        if uav in ids:
            return None
        return f"unknown UAV {uav!r}; the station has {', '.join(ids) or 'no UAVs'}"

    async def handle_command(self, cmd: Command) -> Reply:
        """The bus's command handler (gcs.station.commands)."""
        return await self.commands.handle_command(cmd)

    # -- shutdown ---------------------------------------------------------------------------

    async def _until(self, done: Callable[[], bool], timeout: float, force: asyncio.Event) -> bool:
        """Wait on the station clock until ``done()`` (True) or the timeout/force (False)."""
        deadline = self.clock.now() + timeout
        while not done():
            if force.is_set() or self.clock.now() >= deadline:
                return False
            await self.clock.sleep(0.05)
        return True

    async def shutdown(self, force: asyncio.Event | None = None) -> None:
        """Land every airborne UAV (the mission's loop lands its swarm), then close the links."""
        force = force or asyncio.Event()
        self.mode = "stopping"
        self.publish_status()
        run = self.mission
        if run is not None and run.task is not None:
            run.land("shutdown")
            budget = run.spec.timing.landing + 15.0
            if not await self._until(run.task.done, budget, force):
                log.warning("mission %s did not land in time; cancelling it", run.name)
                run.task.cancel()
            await asyncio.wait([run.task])
            if not run.task.cancelled() and run.task.exception() is not None:
                log.error("mission %s ended with %r", run.name, run.task.exception())
        others = [u for u in self.airborne() if u not in self.landing]
        if others:
            self.landing.update(others)
            self.event(Event(self.clock.now(), "land_all", detail={"reason": "shutdown"}))
            await self.links.land(others, self._land_duration(others))
        if self.landing:
            landed = await self._until(lambda: not self.airborne(), 20.0, force)
            if not landed:
                log.warning("still airborne at shutdown: %s", ", ".join(self.airborne()))
        self.tick()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.to_thread(self.planning.close)
        await self.links.close_all()
