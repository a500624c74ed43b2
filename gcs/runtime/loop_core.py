"""The control loop's state and the surface its two helpers use.

``ControlLoop`` (``gcs.runtime.loop``) is one class built from three parts: the tick itself,
the phase hooks and link commands (``gcs.runtime.phases.PhaseHooks``) and the swarm changes
(``gcs.runtime.changes.SwarmChanges``). The helpers see the loop through ``LoopCore``, the
Protocol below, so that each part is type-checked against what the others declare and no
module imports the loop itself.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.clock import Clock, Ticker
from gcs.links.base import Link
from gcs.model.types import Event
from gcs.runtime.contracts import PhaseLike, PlanLike, Replan
from gcs.runtime.fleet import Fleet
from gcs.runtime.metrics import PhaseWindows

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


@dataclass
class SwarmState:
    """Per-UAV runtime flags, plan order."""

    n: int
    launched: BoolArray = field(init=False)  # take-off commanded (or already in the air)
    stream_from: FloatArray = field(init=False)  # plan time setpoints may start
    passive: BoolArray = field(init=False)  # removed: no more setpoints
    leaving: BoolArray = field(init=False)  # dropped by the plan, holding until it is removed
    hold_pos: FloatArray = field(init=False)
    landing: BoolArray = field(init=False)  # land commanded
    join_at: FloatArray = field(init=False)  # unscheduled joiner: re-plan with it at this time
    ever_removed: BoolArray = field(init=False)

    def __post_init__(self) -> None:
        self.launched = np.zeros(self.n, dtype=bool)
        self.stream_from = np.full(self.n, np.inf)
        self.passive = np.zeros(self.n, dtype=bool)
        self.leaving = np.zeros(self.n, dtype=bool)
        self.hold_pos = np.full((self.n, 3), np.nan)
        self.landing = np.zeros(self.n, dtype=bool)
        self.join_at = np.full(self.n, np.inf)
        self.ever_removed = np.zeros(self.n, dtype=bool)


@dataclass
class Pending:
    """A re-plan being computed off the tick."""

    task: asyncio.Task[PlanLike]
    reason: str  # removal | join (or both, joined by '+')
    uavs: list[str]  # the UAVs that caused it
    joiners: list[int]  # plan indices of joiners that stream once it is adopted
    members: list[str]  # the swarm it plans for
    tp: float  # plan time it starts from (the swarm holds there meanwhile)
    tm: float  # mission time it was asked for


class LoopCore(Protocol):
    """The part of ``ControlLoop`` that its phase hooks and swarm changes use."""

    fleet: Fleet
    clock: Clock
    plan: PlanLike
    ids: tuple[str, ...]
    n: int
    t: float
    ticker: Ticker
    replan: Replan | None
    on_removal: str
    land_duration: float | None
    windows: PhaseWindows
    _st: SwarmState
    _rows: IntArray
    _fleet_version: int
    _phase_key: tuple[str, float] | None
    _phase: PhaseLike | None
    _prev_member: BoolArray | None
    _failsafe: str | None
    _land_all_at: float | None
    _land_requested: str | None
    _held_at: float | None
    _lag: float
    _replanned_at: float
    _pending: Pending | None
    _removed: list[str]
    _joined: list[str]
    _tasks: set[asyncio.Task[None]]
    _command_errors: list[str]

    @property
    def held(self) -> bool: ...

    def _emit(self, event: Event) -> None: ...
    def _map_rows(self) -> None: ...
    def _in_swarm(self, member: BoolArray) -> BoolArray: ...

    # phases (gcs.runtime.phases)
    def _phases(self, tp: float) -> None: ...
    def _phase_uavs(self, phase: PhaseLike, tp: float) -> BoolArray: ...
    def _takeoff_into(self, tp: float, phase: PhaseLike) -> None: ...
    def _takeoff_phase(self, tp: float, phase: PhaseLike) -> None: ...
    def _takeoff(
        self, idx: IntArray, altitude: FloatArray, duration: float, arm: bool = False
    ) -> None: ...
    def _is_final(self, phase: PhaseLike | None) -> bool: ...
    @staticmethod
    async def _arm_takeoff(
        link: Link, uavs: list[str], alt: float, duration: float, arm: bool
    ) -> None: ...
    def _land_phase(self, tp: float, phase: PhaseLike) -> None: ...
    def _land(self, uavs: Sequence[str], duration: float, *, critical: bool = True) -> None: ...
    def _land_time(self) -> float: ...
    def _land_all(self, tm: float, reason: str) -> None: ...
    def _command(
        self, coro: Coroutine[Any, Any, None], what: str, *, critical: bool = True
    ) -> None: ...

    # swarm changes (gcs.runtime.changes)
    def _replan(
        self,
        tm: float,
        tp: float,
        pos: FloatArray,
        reason: str,
        uavs: Sequence[str],
        joiners: Sequence[int] = (),
    ) -> bool: ...
    def _launch_joiner(self, i: int, tp: float, where: FloatArray) -> None: ...
