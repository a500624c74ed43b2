"""One mission flown by the station over its connected fleet.

``MissionRun`` plans the mission from the vehicles' live positions (in a worker thread, so the
bus and the other fleets keep running), opens its flight log, and flies it with the runtime's
``ControlLoop`` (``gcs.flight.make_loop``: monitors, Tra-Coll, re-planner). While it runs the
station can:

- ``land()``      land every UAV now (the loop's own land-all; the log records the landing);
- ``abort()``     hold in place: the loop stops, every airborne UAV gets ``link.stop`` (hover)
                  from the station afterwards;
- ``estop()``     stop the loop at once (the station cuts the motors);
- ``remove(uav)`` take one UAV out of the swarm: it is reported to the loop as removed (reason
                  ``operator``), so the loop lands it and the others hold or re-form as the
                  mission's ``monitor.on_removal`` says;
- ``add(uav)``    let a UAV of the plan that is not yet in the swarm join now.

Outcomes (``state`` once it ended): ``done`` (plan flown, every check passed), ``failed``,
``landed`` (ended by a land command or the station's shutdown), ``aborted``, ``estopped``.
Events go to ``on_event`` with the mission time; phase ends are announced as ``phase_end``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.control import ControlLoop
from gcs.fleet import Fleet
from gcs.flight import (
    FlightError,
    FlightReport,
    checked_plan,
    live_starts,
    log_header,
    make_loop,
    make_report,
    wait_for_fleet,
)
from gcs.recorder import Recorder
from gcs.types import Event

log = logging.getLogger(__name__)

MissionEvent = Callable[["MissionRun", Event], None]
BATTERY_RESERVE = 0.15  # state of charge that must remain (the health monitor's failsafe level)


class MissionRefused(ValueError):
    """The mission cannot start; the message is the sentence for the reply."""


class OperatorRemovals:
    """Wraps the loop's removal detector: UAVs taken out by the operator are reported as
    removed on the next tick, exactly as if the detector had seen them leave."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.pending: list[tuple[str, str]] = []

    def force(self, uav: str, reason: str) -> None:
        self.pending.append((uav, reason))

    def update(self, t: float, pos: Any, stamp: Any, ref: Any, active: Any) -> list[Event]:
        events = list(self.inner.update(t, pos, stamp, ref, active)) if self.inner else []
        seen = {e.uav for e in events if e.kind == "removal"}
        while self.pending:
            uav, reason = self.pending.pop(0)
            if uav not in seen:
                seen.add(uav)
                events.append(Event(t, "removal", uav, {"reason": reason}))
        return events


class MissionRun:
    """Plans and flies one mission; see the module docstring."""

    def __init__(
        self,
        spec: Any,
        name: str,
        fleet: Fleet,
        clock: Clock,
        *,
        rate: float,
        log_path: Path,
        header: dict[str, Any] | None = None,
        on_event: MissionEvent | None = None,
        wait_timeout: float = 5.0,
    ) -> None:
        self.spec = spec
        self.name = name
        self.fleet = fleet
        self.clock = clock
        self.rate = rate
        self.log_path = log_path
        self.header = dict(header or {})
        self.on_event = on_event
        self.wait_timeout = wait_timeout
        self.state = "planning"
        self.phase: str | None = None
        self.plan: Any = None
        self.loop: ControlLoop | None = None
        self.report: FlightReport | None = None
        self.error: str | None = None
        self.removed: list[str] = []
        self.task: asyncio.Task[FlightReport | None] | None = None
        self._recorder: Recorder | None = None
        self._removals: OperatorRemovals | None = None
        self._loop_task: asyncio.Task[Any] | None = None
        self._ending: str | None = None  # the outcome asked for by a command
        self._phase_kind: str | None = None

    # -- lifecycle --------------------------------------------------------------------------

    async def prepare(self) -> None:
        """Plan from the live positions and open the log; MissionRefused with the reason."""
        spec = self.spec
        try:
            await wait_for_fleet(self.fleet, spec.ids, self.clock, self.wait_timeout)
            live = live_starts(spec, self.fleet)
            plan = await asyncio.to_thread(checked_plan, spec, live)
        except FlightError as exc:
            raise MissionRefused(str(exc)) from None
        self._check_batteries(plan)
        self.plan = plan
        header = log_header(spec, plan, self.rate, self.name, self.header)
        try:
            self._recorder = Recorder(self.log_path, header, wallclock=True)
        except OSError as exc:
            raise MissionRefused(f"cannot write the flight log {self.log_path}: {exc}") from None

    def _check_batteries(self, plan: Any) -> None:
        """Refuse when a UAV's battery cannot fly its part of the plan and keep the reserve."""
        snap = self.fleet.snapshot()
        endurance = float(self.spec.limits.endurance)
        for uav in self.spec.ids:
            if uav not in snap.ids:
                continue
            charge = float(snap.battery[snap.ids.index(uav)])
            times = plan.stage_times.get(uav, {})
            need = (sum(times.values()) if times else float(plan.makespan)) / endurance
            if np.isfinite(charge) and charge - need < BATTERY_RESERVE:
                raise MissionRefused(
                    f"UAV {uav!r} has {charge:.0%} battery: the mission needs about {need:.0%}"
                    f" and {BATTERY_RESERVE:.0%} must remain"
                )

    def discard(self) -> None:
        """Forget a prepared mission that will not fly (its empty log is removed)."""
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
            self.log_path.unlink(missing_ok=True)
        self.state = "discarded"

    def start(self) -> asyncio.Task[FlightReport | None]:
        if self.plan is None:
            raise RuntimeError("prepare() the mission first")
        loop = make_loop(
            self.spec,
            self.plan,
            self.fleet,
            self.clock,
            rate=self.rate,
            recorder=self._recorder,
            on_event=self._event,
        )
        self._removals = OperatorRemovals(loop.removal)
        loop.removal = self._removals
        self.loop = loop
        self.state = "running"
        self.task = asyncio.get_running_loop().create_task(self._run(loop), name=self.name)
        return self.task

    async def _run(self, loop: ControlLoop) -> FlightReport | None:
        spec = self.spec
        loop.note(
            Event(
                0.0,
                "mission_start",
                detail={"mission": self.name, "type": spec.type, "uavs": list(self.plan.uav_ids)},
            )
        )
        self._loop_task = asyncio.get_running_loop().create_task(loop.run())
        faults: asyncio.Task[None] | None = None
        if spec.faults:
            faults = asyncio.get_running_loop().create_task(self._faults(loop))
        try:
            await asyncio.wait([self._loop_task])
        except asyncio.CancelledError:  # the station goes down hard: land what flies
            self._loop_task.cancel()
            with contextlib.suppress(BaseException):
                await self._loop_task
            with contextlib.suppress(Exception):
                await asyncio.shield(loop.land_now("cancelled"))
            self._end(loop, "landed")
            raise
        finally:
            if faults is not None:
                faults.cancel()
        task = self._loop_task
        if task.cancelled():
            result = loop.result()
            outcome = self._ending or "aborted"
        elif task.exception() is not None:
            exc = task.exception()
            log.error("mission %s: control loop failed: %r", self.name, exc)
            self.error = f"control loop failed: {exc!r}"
            result = loop.result()
            outcome = "failed"
        else:
            result = task.result()
            outcome = self._ending or "done"
        report = make_report(spec, result, self.log_path)
        if outcome == "done" and not report.success:
            outcome = "failed"
        self.report = report
        self._end(loop, outcome)
        return report

    async def _faults(self, loop: ControlLoop) -> None:
        """The mission's simulator faults, on the station's sim:// links."""
        from gcs.flight import apply_faults

        await loop.started.wait()
        try:
            await apply_faults(self.spec, loop, self.fleet, self.clock)
        except Exception as exc:
            log.error("mission %s: fault injection failed: %s", self.name, exc)

    def _end(self, loop: ControlLoop, outcome: str) -> None:
        self.state = outcome
        if self.phase is not None:
            self._announce_phase_end(loop.t)
        report = self.report
        detail: dict[str, Any] = {"mission": self.name, "state": outcome}
        if report is not None:
            detail.update(success=report.success, reasons=report.reasons)
        if self.error:
            detail["error"] = self.error
        loop.note(Event(loop.t, "mission_end", detail=detail))
        if self._recorder is not None:
            self._recorder.close()

    # -- commands ---------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self.state == "running"

    def land(self, reason: str = "land command") -> None:
        if self.loop is not None and self.running:
            self._ending = "landed"
            self.loop.request_land(reason)

    def abort(self) -> None:
        """Stop flying the plan; the station then holds every airborne UAV where it is."""
        self._stop("aborted")

    def estop(self) -> None:
        self._stop("estopped")

    def _stop(self, outcome: str) -> None:
        self._ending = outcome
        if self._loop_task is not None and not self._loop_task.done():
            self._loop_task.cancel()  # no tick runs after this: the loop waits on its clock

    def swarm(self) -> list[str]:
        """UAVs flying in the swarm now (plan members, not removed)."""
        if self.loop is None:
            return []
        members = np.asarray(self.loop.plan.members_at(self.loop.t), dtype=bool)
        ids = self.loop.ids
        return [u for u, m in zip(ids, members, strict=True) if m and u not in self.removed]

    def remove(self, uav: str, reason: str = "operator") -> str | None:
        """Take ``uav`` out of the swarm; the refusal sentence, or None when done."""
        if self.loop is None or not self.running:
            return f"mission {self.name!r} is not flying (it is {self.state})"
        if uav not in self.loop.ids:
            return f"UAV {uav!r} is not in mission {self.name!r}"
        if uav in self.removed:
            return f"UAV {uav!r} was already removed from mission {self.name!r}"
        if uav not in self.swarm():
            return f"UAV {uav!r} does not fly in the swarm now"
        assert self._removals is not None
        self._removals.force(uav, reason)
        return None

    def add(self, uav: str) -> str | None:
        """Let a UAV of the plan join the swarm now; the refusal sentence, or None."""
        if self.loop is None or not self.running:
            return f"mission {self.name!r} is not flying (it is {self.state})"
        if uav not in self.loop.ids:
            return (
                f"UAV {uav!r} is not part of mission {self.name!r}: its plan is for "
                f"{', '.join(self.loop.ids)} only"
            )
        if uav in self.removed:
            return f"UAV {uav!r} was removed from mission {self.name!r} and cannot rejoin it"
        if uav in self.swarm():
            return f"UAV {uav!r} already flies in the swarm"
        if uav not in self.fleet or not self.fleet.has_telemetry([uav]):
            return f"UAV {uav!r} is not connected"
        # The loop takes a UAV of its plan in when it appears on a link (gcs.control).
        self.fleet.changes.append((uav, True, "operator add"))
        return None

    def active(self, ids: tuple[str, ...]) -> np.ndarray:
        """(len(ids),) bool: flying in the swarm's plan now."""
        swarm = set(self.swarm()) if self.running else set()
        return np.array([u in swarm for u in ids], dtype=bool)

    # -- events and progress ----------------------------------------------------------------

    def _announce_phase_end(self, t: float) -> None:
        if self.on_event is not None and self.phase is not None:
            self.on_event(
                self, Event(t, "phase_end", detail={"name": self.phase, "kind": self._phase_kind})
            )

    def _event(self, e: Event) -> None:
        if e.kind == "phase_start":
            if self.phase is not None:
                self._announce_phase_end(e.t)
            self.phase = str(e.detail.get("name"))
            self._phase_kind = e.detail.get("kind")
        elif e.kind in ("removal", "link_lost") and e.uav and e.uav not in self.removed:
            self.removed.append(e.uav)
        if self.on_event is not None:
            self.on_event(self, e)

    def progress(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "mission": self.name,
            "type": self.spec.type,
            "state": self.state,
            "phase": self.phase,
            "t": round(self.loop.t, 3) if self.loop is not None else 0.0,
            "makespan": float(self.plan.makespan) if self.plan is not None else None,
            "uavs": list(self.plan.uav_ids) if self.plan is not None else list(self.spec.ids),
            "removed": list(self.removed),
            "log": str(self.log_path),
        }
        r = self.report
        if r is not None:
            doc.update(
                success=r.success,
                reasons=r.reasons,
                flown_time=r.flown_time,
                planned_time=r.planned_time,
                final_planned_time=r.final_planned_time,
                min_separation=r.min_separation,
                max_deviation=r.max_deviation,
                joined=r.joined,
                loop={
                    "ticks": r.ticks,
                    "overruns": r.overruns,
                    "jitter_p50": r.jitter_p50,
                    "jitter_p99": r.jitter_p99,
                },
            )
        if self.error:
            doc["error"] = self.error
        return doc
