"""What the runtime needs of its collaborators, as Protocols: the plan, the re-planner, the
monitors, the corrector and the recorder.

The runtime never imports the planner: a plan is anything shaped like
``gcs.planner.timeline.Plan`` and re-planning is a callable injected by whoever builds the loop
(``gcs.runtime.runner``'s ``Planner``). The monitors are pure: arrays in, events out.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.model.types import Event, Vec3

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class PhaseLike(Protocol):
    """One row of a plan's phase table."""

    @property
    def name(self) -> str: ...
    @property
    def kind(self) -> str: ...
    @property
    def t0(self) -> float: ...
    @property
    def t1(self) -> float: ...
    @property
    def limit(self) -> float | None: ...
    @property
    def uavs(self) -> tuple[str, ...] | None: ...
    @property
    def into_formation(self) -> bool: ...  # a take-off from the pads straight into the slots


class TrajectoryLike(Protocol):
    """The plan's piecewise-linear swarm trajectory: K segments of n UAVs."""

    @property
    def times(self) -> FloatArray: ...  # (K + 1,)
    @property
    def end(self) -> FloatArray: ...  # (K, n, 3)
    @property
    def member(self) -> BoolArray: ...  # (K, n)


class ChecksLike(Protocol):
    @property
    def ok(self) -> bool: ...

    def failed(self) -> Sequence[Any]: ...


class PlanLike(Protocol):
    """What the runtime needs of ``gcs.planner.timeline.Plan``."""

    @property
    def uav_ids(self) -> tuple[str, ...]: ...
    @property
    def makespan(self) -> float: ...
    @property
    def phases(self) -> Sequence[PhaseLike]: ...
    @property
    def trajectory(self) -> TrajectoryLike: ...
    @property
    def stage_times(self) -> Mapping[str, Mapping[str, float]]: ...
    @property
    def checks(self) -> ChecksLike: ...

    def sample(self, t: float) -> tuple[FloatArray, FloatArray]: ...

    def members_at(self, t: float) -> BoolArray: ...

    def phase_at(self, t: float) -> PhaseLike: ...

    def to_json(self) -> dict[str, Any]: ...


# replan(plan, plan time, live positions of the members, members) -> a plan with the same
# uav_ids whose trajectory leaves the live positions at that plan time. Runs in a worker thread.
Replan = Callable[[PlanLike, float, Mapping[str, Vec3], Sequence[str]], PlanLike]


class RemovalMonitor(Protocol):
    def update(
        self,
        t: float,
        pos: ArrayLike,
        stamp: ArrayLike,
        ref: ArrayLike,
        active: ArrayLike,
        *,
        excused: ArrayLike | None = None,
    ) -> list[Event]: ...


class HealthWatch(Protocol):
    def update(
        self, t: float, battery: ArrayLike, present: ArrayLike, active: ArrayLike
    ) -> list[Event]: ...


class Corrector(Protocol):
    def correct(
        self,
        t: float,
        ref_pos: ArrayLike,
        ref_vel: ArrayLike,
        pos: ArrayLike,
        active: ArrayLike,
        *,
        vel: ArrayLike | None = None,
        stamp: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray, list[Event]]: ...


class TickRecorder(Protocol):
    def tick(
        self,
        t: float,
        ids: Sequence[str],
        ref_pos: ArrayLike,
        pos: ArrayLike,
        cmd_pos: ArrayLike,
        active: ArrayLike,
    ) -> None: ...

    def event(self, event: Event) -> None: ...
