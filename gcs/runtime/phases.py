"""Phase hooks and link commands of the control loop (a mixin of ``ControlLoop``).

At the start of each phase of the plan: record it and open its time window; a take-off phase
arms (after the first) and takes off the UAVs it climbs, a land phase lands its UAVs (all flying
UAVs at the last one). Link commands run as tasks, so that a slow acknowledgement never stalls
a tick; a failed command becomes an event and lands the swarm.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.model.types import Event
from gcs.runtime.contracts import PhaseLike
from gcs.runtime.loop_core import LoopCore
from gcs.runtime.metrics import PhaseRecord

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class PhaseHooks:
    """Phase starts and the commands they send; used only as a base of ``ControlLoop``."""

    # declared by ControlLoop; named here with their full types for the type checker
    _phase_key: tuple[str, float] | None
    _phase: PhaseLike | None
    _failsafe: str | None
    _land_all_at: float | None
    _land_requested: str | None

    def _phases(self: LoopCore, tm: float) -> None:
        phase = self.plan.phase_at(tm)
        key = (phase.name, float(phase.t0))
        if key == self._phase_key:
            return
        self._phase_key = key
        self._phase = phase
        self._emit(
            Event(
                self.t,
                "phase_start",
                detail={
                    "name": phase.name,
                    "kind": phase.kind,
                    "t0": float(phase.t0),
                    "t1": float(phase.t1),
                    "limit": phase.limit,
                },
            )
        )
        record = PhaseRecord(phase.name, phase.kind, float(phase.t0), float(phase.t1), phase.limit)
        goal, _ = self.plan.sample(float(phase.t1))
        into = phase.into_formation
        vertical = phase.kind in ("takeoff", "land") and not into
        movers = self._phase_uavs(phase, tm) if vertical else None
        self.windows.open(record, goal, movers, vertical)
        if self._land_all_at is not None:
            return
        if into:
            self._takeoff_into(tm, phase)
        elif phase.kind == "takeoff":
            self._takeoff_phase(tm, phase)
        elif phase.kind == "land":
            self._land_phase(tm, phase)

    def _phase_uavs(self: LoopCore, phase: Any, tm: float) -> BoolArray:
        """Which UAVs a take-off or land phase moves (``Phase.uavs``; None = every member)."""
        uavs = getattr(phase, "uavs", None)
        if uavs is None:
            return np.asarray(self.plan.members_at(max(tm, float(phase.t0))), dtype=bool).copy()
        return np.isin(np.array(self.ids), list(uavs))

    def _takeoff_phase(self: LoopCore, tm: float, phase: Any) -> None:
        st = self._st
        end = float(phase.t1)
        movers = self._phase_uavs(phase, tm)
        member = np.asarray(self.plan.members_at(end), dtype=bool)
        known = self._rows >= 0
        # Members already in the air hold by themselves and stream once the climb is over.
        airborne = member & ~movers & known & ~st.launched & ~st.passive
        st.launched[airborne] = True
        st.stream_from[airborne] = end
        todo = movers & known & ~st.launched & ~st.passive
        if not todo.any():
            return
        goal, _ = self.plan.sample(end)
        first = not st.launched.any()
        if not first:
            for i in np.flatnonzero(todo):
                self._joined.append(self.ids[i])
                self._emit(Event(self.t, "joined", self.ids[i], {"scheduled": True}))
        st.launched[todo] = True
        st.stream_from[todo] = end
        self._takeoff(np.flatnonzero(todo), goal[:, 2], max(end - tm, 0.0), arm=not first)

    def _takeoff_into(self: LoopCore, tm: float, phase: Any) -> None:
        """A take-off into formation: stream the plan to its UAVs from the pads (no take-off
        command: the setpoints lift them, straight towards their slots). The first take-off's
        UAVs were armed before the first tick; later ones are armed here."""
        st = self._st
        movers = self._phase_uavs(phase, tm)
        todo = movers & (self._rows >= 0) & ~st.launched & ~st.passive
        if not todo.any():
            return
        first = not st.launched.any()
        st.launched[todo] = True
        st.stream_from[todo] = float(phase.t0)
        if first:
            return
        group = [self.ids[i] for i in np.flatnonzero(todo)]
        for link, uavs in self.fleet.by_link(group).items():
            self._command(link.arm(uavs), f"arm {uavs}")

    def _takeoff(
        self: LoopCore,
        idx: NDArray[np.intp],
        altitude: FloatArray,
        duration: float,
        arm: bool = False,
    ) -> None:
        """One take-off call per link and altitude (to the centimetre); ``arm`` first."""
        alts = np.round(altitude[idx], 2)
        for alt in np.unique(alts):
            group = [self.ids[i] for i in idx[alts == alt]]
            for link, uavs in self.fleet.by_link(group).items():
                self._command(
                    self._arm_takeoff(link, uavs, float(alt), duration, arm), f"takeoff {uavs}"
                )

    @staticmethod
    async def _arm_takeoff(
        link: Any, uavs: list[str], alt: float, duration: float, arm: bool
    ) -> None:
        if arm:
            await link.arm(uavs)
        await link.takeoff(uavs, alt, duration)

    def _is_final(self: LoopCore, phase: Any) -> bool:
        return phase is not None and phase is self.plan.phases[-1]

    def _land_phase(self: LoopCore, tm: float, phase: Any) -> None:
        st = self._st
        todo = self._phase_uavs(phase, tm) & st.launched & ~st.passive & ~st.landing
        if self._is_final(phase):
            todo = st.launched & ~st.passive & ~st.landing
        st.landing[todo] = True
        duration = max(float(phase.t1) - tm, 0.1)
        self._land([self.ids[i] for i in np.flatnonzero(todo)], duration)

    def _land(
        self: LoopCore, uavs: Sequence[str], duration: float, *, critical: bool = True
    ) -> None:
        for link, group in self.fleet.by_link(uavs).items():
            self._command(link.land(group, duration), f"land {group}", critical=critical)

    def _land_time(self: LoopCore) -> float:
        if self.land_duration is not None:
            return self.land_duration
        for phase in reversed(list(self.plan.phases)):
            if phase.kind == "land":
                return max(float(phase.t1) - float(phase.t0), 0.5)
        return 5.0

    def _land_all(self: LoopCore, tm: float, reason: str) -> None:
        st = self._st
        self._land_all_at = tm
        self._emit(Event(tm, "land_all", detail={"reason": reason}))
        todo = st.launched & ~st.passive & ~st.landing
        st.landing[:] = True
        self._land([self.ids[i] for i in np.flatnonzero(todo)], self._land_time())
        self.windows.interrupt()

    def _command(
        self: LoopCore, coro: Coroutine[Any, Any, None], what: str, *, critical: bool = True
    ) -> None:
        """Run a link command in the background; a failed critical one lands the swarm.

        Commands to a UAV already out of the swarm (a removed or lost one) are not critical:
        their failure is an event, not a failsafe.
        """

        async def run() -> None:
            try:
                await coro
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self._command_errors.append(f"{what}: {exc}")
                self._emit(
                    Event(self.t, "command_failed", detail={"command": what, "error": str(exc)})
                )
                if critical and self._land_all_at is None:
                    self._failsafe = self._failsafe or "command_failed"
                    self._land_requested = "command failed"

        task = asyncio.get_running_loop().create_task(run())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _drain_tasks(self: LoopCore) -> None:
        if self._tasks:
            await asyncio.gather(*list(self._tasks), return_exceptions=True)
