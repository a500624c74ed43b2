"""Plans: the phase table over a SwarmTrajectory, and the builder that lays phases end to end.

A ``Plan`` is a ``SwarmTrajectory`` (synchronised straight segments, see
``gcs.planner.trajectory``) cut into named ``Phase``s. ``TimelineBuilder`` appends phases one
after the other from the swarm's current positions:

- ``takeoff``: vertical climb of the UAVs on the ground to the altitude, all in one shared time
  law (those already in the air hold);
- ``move``: a synchronised straight transition of every member to its goal, lasting
  ``Kinematics.duration`` of the longest leg with the law ramp ``Kinematics.ramp`` of that leg;
- ``hold``: a zero-length motion segment of the hold time;
- ``chords``: a chain of constant-velocity segments through given positions (rotations, paths);
- ``land``: vertical descent to the floor.

Zero-length motions become phases with ``t0 == t1`` and no segment. Non-members (on the ground
before they join, or after they left) hold where they are.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.model.kinematics import Kinematics
from gcs.planner.trajectory import SwarmTrajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

PHASE_KINDS = ("takeoff", "transition", "hold", "rotation", "path", "land")
MIN_SEGMENT = 1e-6  # s: motions shorter than this are dropped


@dataclass(frozen=True)
class Phase:
    """One row of the phase table.

    ``assignment`` maps UAV id -> slot index of ``formation`` (the slots of the reference
    points, as in paper Table 7). ``uavs``: for take-off and land phases, the UAVs that climb or
    descend (the others hold); None = every member.
    """

    name: str
    kind: str
    t0: float
    t1: float
    limit: float | None = None
    formation: str | None = None
    assignment: dict[str, int] | None = None
    uavs: tuple[str, ...] | None = None

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    @property
    def into_formation(self) -> bool:
        """A take-off into formation: its UAVs fly from the pads straight to their slots."""
        return self.kind == "takeoff" and self.formation is not None

    @property
    def within_limit(self) -> bool:
        return self.limit is None or self.duration <= self.limit + 1e-9

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "t0": self.t0,
            "t1": self.t1,
            "duration": self.duration,
            "limit": self.limit,
            "formation": self.formation,
            "assignment": self.assignment,
            "uavs": list(self.uavs) if self.uavs is not None else None,
        }


def phase_index(phases: Sequence[Phase], t: float) -> int:
    """Index of the phase running at t: the last one with a duration that started at or before
    t (0 before the first)."""
    idx = 0
    for i, ph in enumerate(phases):
        if ph.t1 > ph.t0 and ph.t0 <= t:
            idx = i
    return idx


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "ok": self.ok, "detail": self.detail}


@dataclass(frozen=True)
class PlanChecks:
    items: tuple[Check, ...] = ()

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.items)

    def __getitem__(self, name: str) -> Check:
        for c in self.items:
            if c.name == name:
                return c
        raise KeyError(name)

    def failed(self) -> list[Check]:
        return [c for c in self.items if not c.ok]

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "items": [c.to_json() for c in self.items]}


@dataclass(frozen=True)
class AssignmentRecord:
    """One formation change: who took which slot, and what the solver reported."""

    phase: str
    formation: str
    slots: dict[int, str]  # slot -> UAV id (paper Table 7: [reference point] - [UAV])
    solver: str
    objective: float
    iterations: int
    elapsed: float
    conflicts: int

    def to_json(self) -> dict[str, Any]:
        return {
            "phase": self.phase,
            "formation": self.formation,
            "slots": {str(k): v for k, v in sorted(self.slots.items())},
            "solver": self.solver,
            "objective": self.objective,
            "iterations": self.iterations,
            "elapsed": self.elapsed,
            "conflicts": self.conflicts,
        }


@dataclass
class Plan:
    """A mission compiled into timed trajectories, its phase table and its checks."""

    trajectory: SwarmTrajectory
    phases: list[Phase]
    makespan: float
    stage_times: dict[str, dict[str, float]]
    checks: PlanChecks
    mission: str = ""
    mission_type: str = ""
    assignments: list[AssignmentRecord] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def uav_ids(self) -> tuple[str, ...]:
        return self.trajectory.uav_ids

    @property
    def t0(self) -> float:
        return self.trajectory.t0

    @property
    def t_end(self) -> float:
        return self.trajectory.t_end

    def sample(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Reference positions and velocities (n, 3) of every UAV at time t."""
        return self.trajectory.sample(t)

    def sample_many(self, ts: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self.trajectory.sample_many(ts)

    def members_at(self, t: float) -> BoolArray:
        return self.trajectory.members_at(t)

    def phase_index(self, t: float) -> int:
        """Index of the phase running at t (see ``phase_index``)."""
        return phase_index(self.phases, t)

    def phase_at(self, t: float) -> Phase:
        return self.phases[self.phase_index(t)]

    def to_json(self) -> dict[str, Any]:
        ids = self.uav_ids
        totals = {u: sum(self.stage_times[u].values()) for u in ids}
        starts = self.trajectory.start[0]
        return {
            "mission": self.mission,
            "type": self.mission_type,
            "makespan": self.makespan,
            "t0": self.t0,
            "t_end": self.t_end,
            "feasible": self.checks.ok,
            "phases": [p.to_json() for p in self.phases],
            "assignments": [a.to_json() for a in self.assignments],
            "checks": self.checks.to_json(),
            "uavs": [
                {
                    "id": u,
                    "start": [float(x) for x in starts[i]],
                    "total": totals[u],
                    "stage_times": self.stage_times[u],
                }
                for i, u in enumerate(ids)
            ],
        }


@dataclass
class _Segment:
    start: FloatArray
    end: FloatArray
    duration: float
    ramp: float
    member: BoolArray


class TimelineBuilder:
    """Lays phases end to end from the current positions (see the module docstring)."""

    def __init__(
        self,
        uav_ids: Sequence[str],
        starts: FloatArray,
        kinematics: Kinematics,
        member: Sequence[bool] | NDArray[np.bool_] | None = None,
        t0: float = 0.0,
    ) -> None:
        self.ids = tuple(uav_ids)
        self.pos = np.array(starts, dtype=float).reshape(len(self.ids), 3)
        self.kin = kinematics
        self.member = (
            np.ones(len(self.ids), dtype=bool) if member is None else np.array(member, dtype=bool)
        )
        self.t0 = float(t0)
        self.t = float(t0)
        self.phases: list[Phase] = []
        self._segments: list[_Segment] = []
        self._phase_of_segment: list[int] = []

    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, uav: str) -> int:
        return self.ids.index(uav)

    def _push(self, end: FloatArray, duration: float, ramp: float) -> None:
        self._segments.append(
            _Segment(self.pos.copy(), end.copy(), duration, ramp, self.member.copy())
        )
        self._phase_of_segment.append(len(self.phases))
        self.pos = end.copy()
        self.t += duration

    def _phase(self, name: str, kind: str, t0: float, limit: float | None, **extra: Any) -> Phase:
        taken = {p.name for p in self.phases}
        unique, k = name, 2
        while unique in taken:  # phase names key the stage times: keep them unique
            unique, k = f"{name}_{k}", k + 1
        phase = Phase(name=unique, kind=kind, t0=t0, t1=self.t, limit=limit, **extra)
        self.phases.append(phase)
        return phase

    def _ids_of(self, idx: Sequence[int] | NDArray[np.intp]) -> tuple[str, ...]:
        return tuple(self.ids[int(i)] for i in idx)

    def takeoff(
        self,
        altitude: float | Sequence[float],
        limit: float | None,
        name: str = "takeoff",
        uavs: Sequence[int] | None = None,
        ground: float = 0.0,
        ground_tolerance: float = 0.05,
    ) -> Phase:
        """Vertical climb to ``altitude`` of ``uavs`` (default: members on the ground).

        The climbing UAVs become members; everyone else holds.
        """
        if uavs is None:
            uavs = [
                i
                for i in range(self.n)
                if self.member[i] and self.pos[i, 2] <= ground + ground_tolerance
            ]
        idx = np.array(sorted(uavs), dtype=int)
        t0 = self.t
        end = self.pos.copy()
        if idx.size:
            self.member[idx] = True
            end[idx, 2] = np.broadcast_to(np.asarray(altitude, dtype=float), (self.n,))[idx]
            climb = float(np.max(np.abs(end[idx, 2] - self.pos[idx, 2])))
            self._motion(end, climb)
        return self._phase(name, "takeoff", t0, limit, uavs=self._ids_of(idx))

    def _motion(self, end: FloatArray, longest: float) -> None:
        duration = float(self.kin.duration(longest))
        if duration > MIN_SEGMENT:
            self._push(end, duration, float(self.kin.ramp(longest)))
        else:
            self.pos = end.copy()

    def move(
        self,
        goals: FloatArray,
        name: str,
        limit: float | None,
        kind: str = "transition",
        formation: str | None = None,
        assignment: Mapping[str, int] | None = None,
        uavs: Sequence[int] | None = None,
    ) -> Phase:
        """Synchronised straight transition of every member to ``goals`` (n, 3); ``uavs``: the
        phase's ``uavs`` (a take-off into formation names the UAVs it launches)."""
        t0 = self.t
        end = self.pos.copy()
        m = self.member
        end[m] = np.asarray(goals, dtype=float)[m]
        legs = np.linalg.norm(end - self.pos, axis=1)
        self._motion(end, float(legs.max()) if legs.size else 0.0)
        extra = {} if uavs is None else {"uavs": self._ids_of(sorted(uavs))}
        return self._phase(
            name, kind, t0, limit, formation=formation, assignment=_dict(assignment), **extra
        )

    def hold(
        self,
        duration: float,
        name: str,
        limit: float | None = None,
        formation: str | None = None,
        assignment: Mapping[str, int] | None = None,
    ) -> Phase:
        t0 = self.t
        if duration > MIN_SEGMENT:
            self._push(self.pos, float(duration), 0.0)
        return self._phase(
            name, "hold", t0, limit, formation=formation, assignment=_dict(assignment)
        )

    def chords(
        self,
        times: FloatArray,
        positions: FloatArray,
        name: str,
        kind: str,
        limit: float | None = None,
        formation: str | None = None,
        assignment: Mapping[str, int] | None = None,
    ) -> Phase:
        """Constant-velocity segments through ``positions`` (m+1, n, 3) at relative ``times``.

        ``positions[0]`` must be where the members are; non-members hold.
        """
        t0 = self.t
        times = np.asarray(times, dtype=float)
        pts = np.asarray(positions, dtype=float)
        m = self.member
        for k in range(1, len(times)):
            dt = float(times[k] - times[k - 1])
            end = self.pos.copy()
            end[m] = pts[k][m]
            if dt > MIN_SEGMENT:
                self._push(end, dt, 0.0)
            else:
                self.pos = end
        return self._phase(name, kind, t0, limit, formation=formation, assignment=_dict(assignment))

    def land(
        self,
        limit: float | None,
        name: str = "land",
        uavs: Sequence[int] | None = None,
        ground: float = 0.0,
        leave: bool = False,
        formation: str | None = None,
        assignment: Mapping[str, int] | None = None,
    ) -> Phase:
        """Vertical descent to ``ground`` of ``uavs`` (default every member); the others hold.

        ``leave``: the landed UAVs stop being members (a removal).
        """
        if uavs is None:
            uavs = [i for i in range(self.n) if self.member[i]]
        idx = np.array(sorted(uavs), dtype=int)
        t0 = self.t
        end = self.pos.copy()
        if idx.size:
            end[idx, 2] = ground
            drop = float(np.max(np.abs(self.pos[idx, 2] - ground)))
            self._motion(end, drop)
            if leave:
                self.member[idx] = False
        return self._phase(
            name,
            "land",
            t0,
            limit,
            uavs=self._ids_of(idx),
            formation=formation,
            assignment=_dict(assignment),
        )

    def trajectory(self) -> SwarmTrajectory:
        """The segments laid so far (a one-segment hold if nothing moved)."""
        segs = self._segments
        if not segs:
            segs = [
                _Segment(self.pos.copy(), self.pos.copy(), MIN_SEGMENT, 0.0, self.member.copy())
            ]
        times = self.t0 + np.concatenate([[0.0], np.cumsum([s.duration for s in segs])])
        return SwarmTrajectory(
            uav_ids=self.ids,
            times=times,
            start=np.stack([s.start for s in segs]),
            end=np.stack([s.end for s in segs]),
            ramp=np.array([s.ramp for s in segs]),
            member=np.stack([s.member for s in segs]),
        )

    def stage_times(self) -> dict[str, dict[str, float]]:
        """Per UAV and phase: the time the UAV spends in the phase as a swarm member."""
        out = {u: {p.name: 0.0 for p in self.phases} for u in self.ids}
        for seg, k in zip(self._segments, self._phase_of_segment, strict=True):
            name = self.phases[k].name
            for i in np.flatnonzero(seg.member):
                out[self.ids[i]][name] += seg.duration
        return out


def _dict(assignment: Mapping[str, int] | None) -> dict[str, int] | None:
    return None if assignment is None else {k: int(v) for k, v in assignment.items()}
