"""The one mission runner, for ``gcs fly`` and the station: prepare -> start -> wait -> report.

``MissionRunner.prepare()`` waits until every vehicle of the mission reports, plans from the live
positions off the event loop (``Clock.offload``), refuses a mission the batteries cannot fly
with the reserve left, and opens the flight log. ``start()`` flies the plan with a
``ControlLoop`` (monitors, Tra-Coll, re-planner) and applies the mission's faults on links that
inject them; ``wait()`` returns the ``FlightReport``. While it flies, the operator API:

- ``land(reason)``   land every UAV of the swarm (outcome ``landed``);
- ``hold(reason)``   freeze the plan where it is; Tra-Coll and the monitors keep working;
- ``abort()``        hold, then end the mission: the caller holds the airborne UAVs (``aborted``);
- ``estop()``        cut the motors of every UAV the mission launched (``estopped``);
- ``remove(uav)``    take one UAV out of the swarm (it lands; the rest hold or re-form);
- ``admit(uav)``     let a UAV of the plan that does not fly yet join now.

Cancelling the task (Ctrl-C in ``gcs fly``, the station going down hard) lands every UAV before
the cancellation goes on (outcome ``landed``). Outcomes: ``done`` (plan flown and passed),
``failed``, ``landed``, ``aborted``, ``estopped``. ``fly()`` is the whole flight over link URIs.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.links.base import LinkError
from gcs.model.events import EventKind
from gcs.model.mission import MissionSpec
from gcs.model.types import Event
from gcs.planner import missions as default_planner
from gcs.runtime.assembly import (
    MissionRefused,
    Planner,
    checked_plan,
    live_starts,
    log_header,
    make_loop,
    wait_for_fleet,
    with_seed,
)
from gcs.runtime.contracts import PlanLike
from gcs.runtime.faults import apply_faults
from gcs.runtime.fleet import Fleet
from gcs.runtime.linkset import LinkSet, LinkSetupError, mission_links
from gcs.runtime.loop import ControlLoop, LoopResult
from gcs.runtime.monitors.health import LOW_BATTERY
from gcs.runtime.recorder import Recorder, flight_log_path
from gcs.runtime.report import FlightReport, make_report

log = logging.getLogger(__name__)

MissionEvent = Callable[["MissionRunner", Event], None]
DEFAULT_LINK = "sim://"


class MissionRunner:
    """Plans and flies one mission; see the module docstring."""

    def __init__(
        self,
        spec: MissionSpec,
        fleet: Fleet,
        clock: Clock,
        *,
        planner: Planner = default_planner,
        name: str | None = None,
        rate: float = 50.0,
        log_dir: Path | None = None,
        keep_logs: bool = False,
        header: dict[str, Any] | None = None,
        on_event: MissionEvent | None = None,
        wait_timeout: float = 5.0,
        wallclock: bool = False,
        seed: int | None = None,
        log_every: int = 1,
        log_gzip: bool = False,
    ) -> None:
        self.spec = with_seed(spec, seed)
        self.name = name or self.spec.name or Path(self.spec.source).stem or "mission"
        self.fleet = fleet
        self.clock = clock
        self.planner = planner
        self.rate = rate
        stem = Path(self.spec.source).stem or "mission"
        self.log_path: Path | None = (
            flight_log_path(
                log_dir,
                stem if not keep_logs else self.name,
                unique=keep_logs,
                suffix=".jsonl.gz" if log_gzip else ".jsonl",
            )
            if log_dir is not None
            else None
        )
        if log_every < 1:
            raise ValueError(f"log_every must be a positive number of ticks, got {log_every}")
        self.log_every = int(log_every)
        self.header = dict(header or {})
        self.on_event = on_event
        self.wait_timeout = wait_timeout
        self.wallclock = wallclock
        self.state = "planning"
        self.phase: str | None = None
        self.plan: PlanLike | None = None
        self.loop: ControlLoop | None = None
        self.report: FlightReport | None = None
        self.error: str | None = None
        self.removed: list[str] = []
        self.task: asyncio.Task[FlightReport] | None = None
        self._recorder: Recorder | None = None
        self._ending: str | None = None  # the outcome asked for by the operator
        self._phase_kind: str | None = None

    # -- lifecycle --------------------------------------------------------------------------

    async def prepare(self) -> None:
        """Plan from the live positions and open the log; MissionRefused with the reason."""
        await wait_for_fleet(self.fleet, self.spec.ids, self.clock, self.wait_timeout)
        links = self.fleet.by_link(self.spec.ids)
        if self.spec.takeoff_into_formation and not all(
            link.takes_off_by_setpoints for link in links
        ):  # some vehicles leave the ground only on their take-off command: climb, then form
            self.spec = replace(self.spec, takeoff_into_formation=False)
        spec = self.spec
        live = live_starts(spec, self.fleet)
        plan = await self.clock.offload(checked_plan, self.planner, spec, live)
        self._check_limits(plan)
        self._check_batteries(plan)
        self.plan = plan
        if self.log_path is not None:
            header = log_header(spec, plan, self.rate, self.name, self.header)
            try:
                self._recorder = Recorder(
                    self.log_path, header, wallclock=self.wallclock, every=self.log_every
                )
            except OSError as exc:
                raise MissionRefused(
                    f"cannot write the flight log {self.log_path}: {exc.strerror or exc}"
                ) from None
        self.state = "ready"

    def _check_limits(self, plan: PlanLike) -> None:
        """Refuse a plan that asks more of a link's vehicles than they can fly (speed,
        acceleration, height above the take-off point), as ``Link.vehicle_limits`` declares."""
        lim = self.spec.limits
        ts = np.linspace(0.0, float(plan.makespan), max(int(plan.makespan * 10), 2))
        z_top = max(float(np.nanmax(plan.sample(float(t))[0][:, 2])) for t in ts)
        z_top -= float(self.spec.arena.zmin)
        for link, uavs in self.fleet.by_link(self.spec.ids).items():
            have = link.vehicle_limits()
            if have is None:
                continue
            asks = (
                ("speed", lim.v_max, have.v_max, "m/s"),
                (
                    "acceleration",
                    lim.a_max if lim.model != "constant" else None,
                    have.a_max,
                    "m/s^2",
                ),
                ("height", z_top, have.z_max, "m"),
            )
            for what, need, can, unit in asks:
                if need is not None and can is not None and need > can + 1e-9:
                    raise MissionRefused(
                        f"the plan asks for a {what} of {need:g} {unit} but the vehicles of"
                        f" {link.uri} ({', '.join(uavs)}) can fly at most {can:g} {unit}"
                    )

    def _check_batteries(self, plan: PlanLike) -> None:
        """Refuse when a UAV's battery cannot fly its part of the plan and keep the reserve."""
        snap = self.fleet.snapshot()
        endurance = float(self.spec.limits.endurance)
        for uav in self.spec.ids:
            if uav not in snap.ids:
                continue
            charge = float(snap.battery[snap.ids.index(uav)])
            times = plan.stage_times.get(uav, {})
            need = (sum(times.values()) if times else float(plan.makespan)) / endurance
            if np.isfinite(charge) and charge - need < LOW_BATTERY:
                raise MissionRefused(
                    f"UAV {uav!r} has {charge:.0%} battery: the mission needs about {need:.0%}"
                    f" and {LOW_BATTERY:.0%} must remain"
                )

    def discard(self) -> None:
        """Forget a prepared mission that will not fly (its empty log is removed)."""
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
            if self.log_path is not None:
                self.log_path.unlink(missing_ok=True)
        self.state = "discarded"

    def start(self, *, inject_faults: bool = True) -> asyncio.Task[FlightReport]:
        """Fly the prepared plan in a task (its result is the report)."""
        if self.plan is None:
            raise RuntimeError("prepare() the mission first")
        self.loop = make_loop(
            self.spec,
            self.plan,
            self.fleet,
            self.clock,
            self.planner,
            rate=self.rate,
            recorder=self._recorder,
            on_event=self._event,
        )
        self.state = "running"
        run = self._run(self.loop, inject_faults)
        self.task = asyncio.get_running_loop().create_task(run, name=f"mission {self.name}")
        return self.task

    async def wait(self) -> FlightReport:
        """The report, once the mission has ended."""
        if self.task is None:
            raise RuntimeError("start() the mission first")
        return await self.task

    async def _run(self, loop: ControlLoop, inject_faults: bool) -> FlightReport:
        spec = self.spec
        assert self.plan is not None
        uavs = list(self.plan.uav_ids)
        start = {"mission": self.name, "type": spec.type, "uavs": uavs}
        loop.note(Event(0.0, EventKind.MISSION_START, detail=start))
        faults: asyncio.Task[None] | None = None
        if inject_faults and spec.faults:
            faults = asyncio.get_running_loop().create_task(
                apply_faults(spec.faults, loop, self.fleet, self.clock)
            )
        try:
            result: LoopResult = await loop.run()
            outcome = {"estop": "estopped", "stop": "aborted"}.get(loop.stopped or "", "")
            outcome = outcome or self._ending or "done"
        except asyncio.CancelledError:  # Ctrl-C, or the station goes down hard: land
            with contextlib.suppress(Exception):
                await asyncio.shield(loop.land_now("cancelled"))
            self._end(loop, "landed")
            raise
        except LinkError as exc:
            log.error("mission %s: %s", self.name, exc)
            self.error = str(exc)
            if not loop.started.is_set():  # arming failed: the flight never started
                self._end(loop, "failed")
                raise MissionRefused(str(exc)) from None
            result, outcome = loop.result(), "failed"
        except Exception as exc:
            log.exception("mission %s: control loop failed", self.name)
            self.error = f"control loop failed: {exc!r}"
            result, outcome = loop.result(), "failed"
        finally:
            if faults is not None:
                faults.cancel()
        report = make_report(spec, result, self.log_path, error=self.error)
        if outcome == "done" and not report.success:
            outcome = "failed"
        self.report = report
        self._end(loop, outcome)
        return report

    def _end(self, loop: ControlLoop, outcome: str) -> None:
        self.state = outcome
        if self.phase is not None:
            self._announce_phase_end(loop.t)
        detail: dict[str, Any] = {"mission": self.name, "state": outcome}
        if self.report is not None:
            detail.update(success=self.report.success, reasons=self.report.reasons)
        if self.error:
            detail["error"] = self.error
        loop.note(Event(loop.t, EventKind.MISSION_END, detail=detail))
        if self._recorder is not None:
            self._recorder.close()
            if self.report is not None and self._recorder.degraded:
                self.report.log_degraded = self._recorder.degraded

    # -- the operator API -------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self.state == "running"

    def land(self, reason: str = "land command") -> None:
        if self.loop is not None and self.running:
            self._ending = "landed"
            self.loop.land(reason)

    def hold(self, reason: str = "hold command") -> None:
        if self.loop is not None and self.running:
            self.loop.hold(reason)

    def abort(self, reason: str = "abort command") -> None:
        """Hold, then end the mission; the caller holds the airborne UAVs where they are."""
        if self.loop is not None and self.running:
            self.loop.hold(reason)
            self.loop.stop(reason)

    def estop(self, reason: str = "emergency stop") -> None:
        if self.loop is not None and self.running:
            self.loop.emergency_stop(reason)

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
        self.loop.remove(uav, reason)
        return None

    def admit(self, uav: str) -> str | None:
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
        self.loop.admit(uav)
        return None

    def active(self, ids: Sequence[str]) -> np.ndarray:
        """(len(ids),) bool: flying in the swarm's plan now."""
        swarm = set(self.swarm()) if self.running else set()
        return np.array([u in swarm for u in ids], dtype=bool)

    def note(self, e: Event) -> None:
        """An event from outside the mission (a link, the station), at clock time ``e.t``."""
        loop = self.loop
        if loop is not None and loop.started.is_set():
            loop.note(Event(e.t - loop.t0, e.kind, e.uav, e.detail))

    # -- events and progress ----------------------------------------------------------------

    def _announce_phase_end(self, t: float) -> None:
        if self.on_event is not None and self.phase is not None:
            detail = {"name": self.phase, "kind": self._phase_kind}
            self.on_event(self, Event(t, EventKind.PHASE_END, detail=detail))

    def _event(self, e: Event) -> None:
        if e.kind == EventKind.PHASE_START:
            if self.phase is not None:
                self._announce_phase_end(e.t)
            self.phase = str(e.detail.get("name"))
            self._phase_kind = e.detail.get("kind")
        elif (
            e.kind in (EventKind.REMOVAL, EventKind.LINK_LOST)
            and e.uav
            and e.uav not in self.removed
        ):
            self.removed.append(str(e.uav))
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
            "log": str(self.log_path) if self.log_path is not None else None,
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


async def fly(
    spec: MissionSpec,
    link_uris: Sequence[str] | None,
    clock: Clock,
    log_dir: str | Path | None = None,
    seed: int | None = None,
    *,
    rate: float = 50.0,
    planner: Planner = default_planner,
    on_event: Callable[[Event], None] | None = None,
    on_start: Callable[[MissionRunner], None] | None = None,
    log_every: int = 1,
    log_gzip: bool = False,
) -> FlightReport:
    """Fly ``spec`` end to end over ``link_uris`` (default ``sim://``): the links connect
    (each failure reported as the station reports it), the runner prepares and flies, the
    links close. MissionRefused when the flight cannot start."""
    uris = list(link_uris) if link_uris else [DEFAULT_LINK]
    sim_seed = spec.solver.seed if seed is None else seed
    try:
        specs = mission_links(spec, uris, seed=sim_seed, telemetry_hz=max(rate, 20.0))
    except LinkSetupError as exc:
        raise MissionRefused(str(exc)) from None
    runner: MissionRunner | None = None

    def link_event(e: Event) -> None:
        if runner is not None:
            runner.note(e)

    async with LinkSet(specs, clock, on_event=link_event) as links:
        errors = await links.connect_all()
        if errors:
            raise MissionRefused(errors[0])
        runner = MissionRunner(
            spec,
            links.fleet,
            clock,
            planner=planner,
            rate=rate,
            log_dir=Path(log_dir) if log_dir is not None else None,
            on_event=(lambda _r, e: on_event(e)) if on_event is not None else None,
            wait_timeout=max(s.options.connect_timeout for s in specs),
            seed=seed,
            log_every=log_every,
            log_gzip=log_gzip,
        )
        await runner.prepare()
        runner.start()
        if on_start is not None:
            on_start(runner)
        return await runner.wait()
