"""The fixed-rate control loop: the one place that wires fleet, plan, monitors, links and log.

Every tick (default 50 Hz, drift-free deadlines ``t0 + k * period`` on a ``Clock``):

    snapshot -> monitors (removal, health) -> re-plan if events need it -> sample the plan
    -> Tra-Coll -> one ``send_setpoints`` call per link -> record

Mission time ``t`` is clock time minus the loop's start; plans, events and the log use it.
Phase hooks (the runtime contract): a UAV is armed before the first tick, gets
``link.takeoff`` at the start of the "takeoff" phase, streams setpoints once the take-off phase
ends, and gets ``link.land`` at the start of the "land" phase. Link commands run as tasks so a
slow acknowledgement never stalls the tick; a failed command is an event and lands the swarm.

Removals and joins (the others hold or re-form, a joiner climbs and the swarm re-plans):
``gcs.runtime.changes``; phase hooks and link commands: ``gcs.runtime.phases``. A health
failsafe (low battery) or a failed link command lands every UAV.

Re-plans never run inside a tick: the re-planner runs off the event loop
(``Clock.offload``, a worker thread) while the swarm holds its references where they were; the
new plan is adopted on the first tick after it is ready. Plan time ``tp`` then lags mission time
by the wait, so the new plan starts where the swarm held: continuous in position and velocity.

The operator API (``hold``, ``land``, ``emergency_stop``, ``remove``, ``admit``, ``stop``) is
called from the loop's event loop and takes effect at the next tick.

Per-tick work is vectorised over UAVs (numpy arrays in plan order); only events loop in Python.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.clock import Clock, Ticker, TickStats
from gcs.model.status import on_ground
from gcs.model.types import Event
from gcs.runtime.changes import SwarmChanges
from gcs.runtime.contracts import (
    Corrector,
    HealthWatch,
    PhaseLike,
    PlanLike,
    RemovalMonitor,
    Replan,
    TickRecorder,
)
from gcs.runtime.fleet import Fleet
from gcs.runtime.loop_core import Pending, SwarmState
from gcs.runtime.metrics import FlightMetrics, PhaseRecord, PhaseWindows
from gcs.runtime.phases import PhaseHooks

log = logging.getLogger(__name__)

# Drift is not judged while the swarm holds for a re-plan, for SETTLE s after one (references
# stopped, then jumped), or while a UAV is silent for SILENT s (the others clear its region).
SETTLE = 1.0
SILENT = 0.5

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class LoopResult:
    """What the loop observed; ``gcs.runtime.flight`` turns it into a report."""

    completed: bool  # every flying UAV landed
    t_end: float  # mission time of the last tick
    touchdown: float | None  # mission time the last UAV landed
    planned_makespan: float  # of the first plan
    final_makespan: float  # of the plan flown at the end (after re-plans)
    min_separation: float
    min_separation_at: tuple[float, str, str] | None
    max_deviation: float  # over UAVs never removed, while streaming setpoints
    max_deviation_at: tuple[float, str] | None
    deviation_by_uav: dict[str, float]
    phases: list[PhaseRecord]
    events: list[Event]
    failsafe: str | None
    removed: list[str]
    joined: list[str]
    stats: TickStats
    plan: PlanLike | None = None
    min_separation_stale: float = float("inf")  # pairs with a possibly stale position
    min_separation_stale_at: tuple[float, str, str] | None = None
    beyond_sm: dict[str, tuple[float, float]] | None = None  # uav -> (longest s, from t)
    ever_removed: list[str] | None = None
    max_deviation_removed: tuple[float, tuple[float, str] | None] = (0.0, None)


class ControlLoop(PhaseHooks, SwarmChanges):
    """Flies ``plan`` with the vehicles of ``fleet`` (see the module docstring)."""

    def __init__(
        self,
        fleet: Fleet,
        clock: Clock,
        plan: PlanLike,
        *,
        rate: float = 50.0,
        removal: RemovalMonitor | None = None,
        tracoll: Corrector | None = None,
        health: HealthWatch | None = None,
        recorder: TickRecorder | None = None,
        replan: Replan | None = None,
        on_removal: str = "hold",
        window_tol: float = 0.3,
        land_grace: float = 5.0,
        land_duration: float | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> None:
        if on_removal not in ("hold", "reform"):
            raise ValueError(f"on_removal must be 'hold' or 'reform', got {on_removal!r}")
        if on_removal == "reform" and replan is None:
            raise ValueError("on_removal 'reform' needs a replan function")
        self.fleet = fleet
        self.clock = clock
        self.plan = plan
        self.ids: tuple[str, ...] = tuple(plan.uav_ids)
        self.n = len(self.ids)
        self.ticker = Ticker(clock, rate)
        self.removal = removal
        self.tracoll = tracoll
        self.health = health
        self.recorder = recorder
        self.replan = replan
        self.on_removal = on_removal
        self.window_tol = float(window_tol)
        self.land_grace = float(land_grace)
        self.land_duration = land_duration
        self.on_event = on_event
        self.events: list[Event] = []
        self.t0: float = 0.0
        self.t = 0.0
        self._st = SwarmState(self.n)
        self._rows = np.full(self.n, -1, dtype=np.intp)
        self._fleet_version = -1
        self._phase_key: tuple[str, float] | None = None
        self._phase: PhaseLike | None = None
        self._prev_member: BoolArray | None = None
        self.metrics = FlightMetrics(self.ids, sm=window_tol)
        self.windows = PhaseWindows(self.ids, window_tol, self.ticker.period)
        self._failsafe: str | None = None
        self._land_all_at: float | None = None
        self._land_requested: str | None = None
        self._hold_requested: str | None = None
        self._estop_requested: str | None = None
        self._stop_requested: str | None = None
        self.stopped: str | None = None  # why the loop ended early (stop, emergency stop)
        self._operator_removals: list[tuple[str, str]] = []
        self._admissions: list[str] = []
        self._held_at: float | None = None
        self._lag = 0.0  # plan time = mission time - lag (the waits for re-plans)
        self._replanned_at = -np.inf  # mission time the last re-plan was adopted
        self._pending: Pending | None = None
        self._touchdown: float | None = None
        self._completed = False
        self._removed: list[str] = []
        self._joined: list[str] = []
        self._planned_makespan = float(plan.makespan)
        self._tasks: set[asyncio.Task[None]] = set()
        self._command_errors: list[str] = []
        self.started = asyncio.Event()  # set once t0 is known and the first tick is due

    # -- public -----------------------------------------------------------------------------

    @property
    def stats(self) -> TickStats:
        return self.ticker.stats

    @property
    def held(self) -> bool:
        return self._held_at is not None

    @property
    def replanning(self) -> bool:
        """A re-plan is being computed (the swarm holds until it is adopted)."""
        return self._pending is not None

    # -- the operator API: takes effect at the next tick ------------------------------------

    def hold(self, reason: str = "hold") -> None:
        """Hold: the plan stops (references frozen where they are, no phase hooks, no re-plans
        or joins); Tra-Coll and the monitors keep working. Ended by ``land`` or ``stop``."""
        self._hold_requested = reason

    def land(self, reason: str = "land") -> None:
        """Land every UAV of the swarm; the loop ends once they are down."""
        self._land_requested = reason

    def emergency_stop(self, reason: str = "emergency stop") -> None:
        """Cut the motors of every UAV the loop launched; the loop ends at the next tick."""
        self._estop_requested = reason

    def stop(self, reason: str = "stop") -> None:
        """End the loop at the next tick, vehicles left as they are (the caller holds them)."""
        self._stop_requested = reason

    def remove(self, uav: str, reason: str = "operator") -> None:
        """Take ``uav`` out of the swarm as if the removal detector had seen it leave: it is
        landed and the others hold or re-form. ValueError for a UAV not in the plan."""
        if uav not in self.ids:
            raise ValueError(f"UAV {uav!r} is not in the plan ({', '.join(self.ids)})")
        self._operator_removals.append((uav, reason))

    def admit(self, uav: str) -> None:
        """Let ``uav`` of the plan join the swarm now, as if it had just appeared on its link.
        ValueError for a UAV not in the plan."""
        if uav not in self.ids:
            raise ValueError(f"UAV {uav!r} is not in the plan ({', '.join(self.ids)})")
        self._admissions.append(uav)

    async def run(self, t0: float | None = None) -> LoopResult:
        """Arm, then tick until every flying UAV has landed (or the landing grace ran out)."""
        self._map_rows()
        first = np.asarray(self.plan.members_at(self.plan.phases[0].t0), dtype=bool)
        ids = [u for u, r, m in zip(self.ids, self._rows, first, strict=True) if r >= 0 and m]
        await self.fleet.arm(ids)
        self.fleet.drain_changes()
        self.t0 = self.clock.now() if t0 is None else t0
        self.started.set()
        try:
            await self.ticker.run(self._tick, self.t0)
        finally:
            await self._drain_tasks()
        return self.result()

    async def land_now(self, reason: str = "land") -> None:
        """Command every flying UAV to land and wait for the links to accept (for shutdown)."""
        self._emit(Event(self.t, "land_all", detail={"reason": reason}))
        targets = [
            u
            for u, up, pas in zip(self.ids, self._st.launched, self._st.passive, strict=True)
            if up and not pas
        ]
        self._st.landing[:] = True
        duration = self._land_time()
        for link, group in self.fleet.by_link(targets).items():
            try:
                await link.land(group, duration)
            except Exception as exc:  # a failing link must not stop the others landing
                log.error("land on %s failed: %s", link.uri, exc)
        await self._drain_tasks()

    def note(self, event: Event) -> None:
        """Record an event from outside the loop (an injected fault, an operator command)."""
        self._emit(event)

    def result(self) -> LoopResult:
        m = self.metrics
        max_dev, max_dev_at = m.max_deviation(self._st.ever_removed)
        return LoopResult(
            completed=self._completed,
            t_end=self.t,
            touchdown=self._touchdown,
            planned_makespan=self._planned_makespan,
            final_makespan=float(self.plan.makespan),
            min_separation=m.min_separation,
            min_separation_at=m.min_separation_at,
            max_deviation=max_dev,
            max_deviation_at=max_dev_at,
            deviation_by_uav={u: float(d) for u, d in zip(self.ids, m.deviation, strict=True)},
            phases=list(self.windows.records),
            events=list(self.events),
            failsafe=self._failsafe,
            removed=list(self._removed),
            joined=list(self._joined),
            stats=self.stats,
            plan=self.plan,
            min_separation_stale=m.min_separation_stale,
            min_separation_stale_at=m.min_separation_stale_at,
            beyond_sm={
                u: (float(b), float(t0))
                for u, b, t0 in zip(self.ids, m.beyond, m.beyond_t, strict=True)
                if b > 0
            },
            ever_removed=[u for u, r in zip(self.ids, self._st.ever_removed, strict=True) if r],
            max_deviation_removed=m.max_deviation(~self._st.ever_removed),
        )

    # -- the tick ---------------------------------------------------------------------------

    def _tick(self, now: float) -> bool:
        tm = now - self.t0
        self.t = tm
        st = self._st
        if self.fleet.version != self._fleet_version:
            self._map_rows()
        rows = self._rows
        known = rows >= 0
        snap = self.fleet.snapshot(now)
        safe = np.where(known, rows, 0)
        pos = np.where(known[:, None], snap.pos[safe], np.nan)
        stamp = np.where(known, snap.stamp[safe] - self.t0, -np.inf)
        present = known & snap.present[safe]
        battery = np.where(known, snap.battery[safe], np.nan)
        status = np.where(known, snap.status[safe], -1)

        if self._estop_requested is not None or self._stop_requested is not None:
            return self._end_early(tm)
        if self._pending is not None and self._pending.task.done():
            self._adopt(tm)
        tp = self._plan_time(tm)
        for uav, appeared, _reason in self.fleet.drain_changes():
            if appeared:
                self._on_appeared(uav, tp, pos)
        while self._admissions:
            self._on_appeared(self._admissions.pop(0), tp, pos)
        if self._land_requested is not None and self._land_all_at is None:
            reason, self._land_requested = self._land_requested, None
            self._land_all(tm, reason)
        if self._hold_requested is not None and self._held_at is None:
            self._emit(Event(tm, "hold", detail={"reason": self._hold_requested}))
            self._held_at = tp
            self.windows.interrupt()
        tp = self._plan_time(tm)

        if self._held_at is None and self._pending is None and self._land_all_at is None:
            self._due_joins(tp, pos)
        self._phases(tp)
        member = self._membership(tp, present, pos)
        ref_pos, ref_vel = self._reference(tp)

        events: list[Event] = []
        if self.removal is not None:
            # watched from take-off to touchdown (a jump, drift or silence is a removal)
            climbing = self._phase is not None and self._phase.kind == "takeoff"
            watch = self._in_swarm(member) & present & ((tp >= st.stream_from) | climbing)
            excused = getattr(self.tracoll, "filtered", None)  # gave way at the last tick
            if excused is None or len(excused) != self.n:
                excused = None
            silent = watch & (tm - stamp > SILENT)  # obstacles the others give way to
            if self._pending is not None or tm - self._replanned_at < SETTLE or silent.any():
                excused = np.ones(self.n, dtype=bool)  # off their references, not carried
            events += self.removal.update(tm, pos, stamp, ref_pos, watch, excused=excused)
        if self.health is not None:
            events += self.health.update(tm, battery, present, self._in_swarm(member))
        seen = {e.uav for e in events if e.kind in ("removal", "link_lost")}
        while self._operator_removals:
            uav, reason = self._operator_removals.pop(0)
            if uav not in seen:
                seen.add(uav)
                events.append(Event(tm, "removal", uav, {"reason": reason}))
        if events and self._handle(events, tm, tp, pos, present):
            tp = self._plan_time(tm)
            member = self._membership(tp, present, pos)
            ref_pos, ref_vel = self._reference(tp)
        stream = self._streaming(tp, member, present)

        cmd_pos = np.full((self.n, 3), np.nan)
        if stream.any():
            if self.tracoll is not None:
                vel = np.where(known[:, None], snap.vel[safe], np.nan)
                cp, cv, sep_events = self.tracoll.correct(
                    tm, ref_pos, ref_vel, pos, stream, vel=vel, stamp=stamp
                )
                for e in sep_events:
                    self._emit(e)
            else:
                cp, cv = ref_pos, ref_vel
            cmd_pos[stream] = cp[stream]
            self.fleet.send_setpoints(rows[stream], cp[stream], cv[stream])

        flying = self._in_swarm(member) & present
        self.metrics.update(tm, pos, ref_pos, flying, stream, stamp)
        judged = flying & ~st.leaving & ~np.isfinite(st.join_at)  # not a joiner still climbing
        for e in self.windows.update(tp, pos, judged):
            self._emit(e)
        if self.recorder is not None:
            self.recorder.tick(tm, self.ids, ref_pos, pos, cmd_pos, flying)
        return self._done(tm, tp, pos, status, flying)

    def _plan_time(self, tm: float) -> float:
        """Plan time now: frozen while held or waiting for a re-plan, else lagging by the
        waits for earlier re-plans."""
        if self._held_at is not None:
            return self._held_at
        if self._pending is not None:
            return self._pending.tp
        return tm - self._lag

    def _end_early(self, tm: float) -> bool:
        """An emergency stop or a stop: the loop ends now (the re-plan, if any, is dropped)."""
        if self._pending is not None:
            self._pending.task.cancel()
            self._pending = None
        reason = self._estop_requested or self._stop_requested
        if self._estop_requested is not None:
            st = self._st
            cut = [self.ids[i] for i in np.flatnonzero(st.launched & ~st.passive)]
            st.passive[:] = True
            self._emit(Event(tm, "estop", detail={"reason": reason, "uavs": cut}))
            for link, group in self.fleet.by_link(cut).items():
                self._command(link.emergency_stop(group), f"estop {group}", critical=False)
            self.stopped = "estop"
        else:
            self._emit(Event(tm, "stop", detail={"reason": reason}))
            self.stopped = "stop"
        self.windows.interrupt()
        return True

    def _in_swarm(self, member: BoolArray) -> BoolArray:
        st = self._st
        return (member | st.leaving) & st.launched & ~st.passive

    def _streaming(self, tp: float, member: BoolArray, present: BoolArray) -> BoolArray:
        st = self._st
        return self._in_swarm(member) & present & ~st.landing & (tp >= st.stream_from)

    def _reference(self, tp: float) -> tuple[FloatArray, FloatArray]:
        ref_pos, ref_vel = self.plan.sample(tp)
        if self._held_at is not None or self._pending is not None:
            ref_vel = np.zeros_like(ref_vel)
        leaving = self._st.leaving
        if leaving.any():
            ref_pos = ref_pos.copy()
            ref_vel = ref_vel.copy()
            ref_pos[leaving] = self._st.hold_pos[leaving]
            ref_vel[leaving] = 0.0
        return ref_pos, ref_vel

    def _membership(self, tm: float, present: BoolArray, pos: FloatArray) -> BoolArray:
        """Plan membership now; reacts to the plan dropping or adding a UAV."""
        st = self._st
        member = np.asarray(self.plan.members_at(tm), dtype=bool)
        prev = self._prev_member if self._prev_member is not None else member
        self._prev_member = member
        if self._land_all_at is not None:
            return member
        # Dropped by the plan (a scheduled removal): hold its last reference until the removal
        # detector sees it leave (or the swarm lands).
        left = prev & ~member & st.launched & ~st.passive & ~st.leaving & ~st.landing
        if left.any():
            ref_prev, _ = self.plan.sample(max(tm - self.ticker.period, 0.0))
            st.leaving[left] = True
            st.hold_pos[left] = ref_prev[left]
        # Added by the plan (a scheduled join) and on its link: take it off now.
        arrive = member & ~st.launched & ~st.passive & present
        if self._phase is not None and self._phase.kind in ("takeoff", "land"):
            arrive[:] = False
        for i in np.flatnonzero(arrive):
            self._joined.append(self.ids[i])
            self._emit(Event(self.t, "joined", self.ids[i], {"scheduled": True}))
            self._launch_joiner(int(i), tm, pos[i])
        return member

    def _map_rows(self) -> None:
        self._rows = self.fleet.indices(self.ids)
        self._fleet_version = self.fleet.version

    # -- events -----------------------------------------------------------------------------

    def _emit(self, event: Event) -> None:
        self.events.append(event)
        if self.recorder is not None:
            self.recorder.event(event)
        if self.on_event is not None:
            self.on_event(event)

    def _done(
        self, tm: float, tp: float, pos: FloatArray, status: NDArray[Any], flying: BoolArray
    ) -> bool:
        st = self._st
        landing_started = self._land_all_at is not None or self._is_final(self._phase)
        if not landing_started:
            return False
        waiting = flying & st.landing & ~on_ground(pos[:, 2], status)
        if self._land_all_at is not None:
            end_plan = self._land_all_at + self._land_time()
        else:
            end_plan = self.plan.makespan + (tm - tp)  # the plan's end in mission time
        if not waiting.any() and (tp >= self.plan.makespan or self._land_all_at is not None):
            self._touchdown = tm
            self._completed = True
            self._emit(Event(tm, "landed", detail={"uavs": int(flying.sum())}))
            return True
        if tm >= end_plan + self.land_grace:
            self._emit(
                Event(
                    tm,
                    "landing_timeout",
                    detail={"airborne": [self.ids[i] for i in np.flatnonzero(waiting)]},
                )
            )
            return True
        return False
