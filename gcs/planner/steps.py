"""Mission steps and how the swarm flies each of them.

A mission is compiled into a program: a list of steps (take off, form a formation, hold,
translate, rotate, follow a path, remove a UAV, let one join, land), each becoming one phase of
the plan. ``Executor`` runs steps on a ``TimelineBuilder`` while it tracks the formation: the
slot positions (``Shape``) and which member holds which slot. Slots without a member (a UAV left
and the others hold their slots) stay in the shape as vacancies and move with it.

Every formation change goes through ``gcs.planner.assignment.assign`` with the mission's
solver; a split assigns each group separately to its own sub-formation.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from gcs.model.mission import FormationSpec, MissionSpec, SplitGroup
from gcs.planner.assignment import AssignmentResult, assign
from gcs.planner.formations import formation_info, reference_points
from gcs.planner.paths import rotate_about, rotation_profile, timed_path
from gcs.planner.split import split_groups
from gcs.planner.timeline import AssignmentRecord, TimelineBuilder

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Step:
    name: str


@dataclass(frozen=True)
class TakeOff(Step):
    """Vertical climb of the members on the ground; ``resume``: of every member below the
    altitude (a take-off interrupted by a re-plan). ``into``: take off into this formation
    instead, every member from where it is straight to its slot (one synchronised 3-D leg
    within ``timing.takeoff``; the slots assigned by the mission's solver)."""

    resume: bool = False
    into: FormationSpec | None = None


@dataclass(frozen=True)
class Form(Step):
    """A formation change. ``target`` None: the current kind re-formed for the members;
    ``keep``: members fly back to the slots they hold (no new assignment)."""

    target: FormationSpec | None = None
    groups: tuple[SplitGroup, ...] | None = None
    axis: float | None = None
    keep: bool = False


@dataclass(frozen=True)
class Hold(Step):
    duration: float = 0.0


@dataclass(frozen=True)
class Translate(Step):
    """Move the formation rigidly so that its centre is at ``center`` (x, y); optional new
    altitude."""

    center: tuple[float, float] = (0.0, 0.0)
    altitude: float | None = None


@dataclass(frozen=True)
class Rotate(Step):
    angle: float = 0.0  # radians, CCW positive
    duration: float = 1.0
    mode: str = "steps"


@dataclass(frozen=True)
class Follow(Step):
    points: tuple[tuple[float, float], ...] = ()  # centre polyline (x, y)
    speed: float = 0.5
    chord: float = 0.05
    keep_vertices: bool = False


@dataclass(frozen=True)
class Remove(Step):
    uav: str = ""


@dataclass(frozen=True)
class Join(Step):
    uav: str = ""


@dataclass(frozen=True)
class Land(Step):
    pass


@dataclass
class Shape:
    """Slots of the current formation and who holds them."""

    label: str
    spec: FormationSpec  # kind, spacing, altitude, yaw (center = current centre)
    slots: FloatArray  # (m, 3)
    center: FloatArray  # (3,) x, y, altitude
    holder: dict[int, int] = field(default_factory=dict)  # UAV index -> slot index

    def copy(self) -> Shape:
        return Shape(
            self.label, self.spec, self.slots.copy(), self.center.copy(), dict(self.holder)
        )

    def moved(self, slots: FloatArray, center: FloatArray) -> Shape:
        return Shape(self.label, self.spec, slots, center, dict(self.holder))

    def vacant(self) -> list[int]:
        taken = set(self.holder.values())
        return [k for k in range(len(self.slots)) if k not in taken]


@dataclass
class Executor:
    spec: MissionSpec
    builder: TimelineBuilder
    shape: Shape | None = None
    seed_offset: int = 0
    assignments: list[AssignmentRecord] = field(default_factory=list)
    step_of_phase: list[int] = field(default_factory=list)
    shapes: list[Shape | None] = field(default_factory=list)  # shape at each phase start
    profiles: dict[int, tuple[FloatArray, FloatArray]] = field(default_factory=dict)

    # -- helpers -----------------------------------------------------------------------------
    @property
    def ids(self) -> tuple[str, ...]:
        return self.builder.ids

    def members(self) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.builder.member)]

    def mapping(self) -> dict[str, int] | None:
        if self.shape is None:
            return None
        return {self.ids[i]: k for i, k in sorted(self.shape.holder.items())}

    def label(self) -> str | None:
        return self.shape.label if self.shape else None

    def goals(self) -> FloatArray:
        goals = self.builder.pos.copy()
        if self.shape is not None:
            for i, k in self.shape.holder.items():
                goals[i] = self.shape.slots[k]
        return goals

    # -- running -------------------------------------------------------------------------------
    def run(self, program: Sequence[Step]) -> None:
        for index, step in enumerate(program):
            self.step(step, index)

    def step(self, st: Step, index: int) -> None:
        self.step_of_phase.append(index)
        self.shapes.append(self.shape.copy() if self.shape else None)
        t = self.spec.timing
        b = self.builder
        if isinstance(st, TakeOff) and st.into is not None:
            self._takeoff_into(st, st.into, index)
        elif isinstance(st, TakeOff):
            alt = self._altitude()
            low = [i for i in self.members() if b.pos[i, 2] < alt - 1e-6] if st.resume else None
            b.takeoff(alt, t.takeoff, st.name, uavs=low, ground=self.spec.arena.zmin)
        elif isinstance(st, Form):
            self._form(st, index)
        elif isinstance(st, Hold):
            b.hold(st.duration, st.name, formation=self.label(), assignment=self.mapping())
        elif isinstance(st, Translate):
            self._translate(st)
        elif isinstance(st, Rotate):
            self._rotate(st)
        elif isinstance(st, Follow):
            self._follow(st)
        elif isinstance(st, Remove):
            self._remove(st)
        elif isinstance(st, Join):
            i = b.index(st.uav)
            b.takeoff(self._altitude(), t.takeoff, st.name, uavs=[i], ground=self.spec.arena.zmin)
        elif isinstance(st, Land):
            b.land(
                t.landing,
                st.name,
                ground=self.spec.arena.zmin,
                formation=self.label(),
                assignment=self.mapping(),
            )
        else:  # pragma: no cover - programs are built in this package
            raise TypeError(f"unknown step {st!r}")

    def _altitude(self) -> float:
        if self.shape is not None:
            return float(self.shape.center[2])
        return self.spec.formation.altitude

    # -- formation changes ---------------------------------------------------------------------
    def _takeoff_into(self, st: TakeOff, target: FormationSpec, index: int) -> None:
        limit = self.spec.timing.takeoff
        members = self.members()
        shape, records = self._assign_one(st.name, target, members, index, limit)
        self.shape = shape
        self.assignments.extend(records)
        self.builder.move(
            self.goals(),
            st.name,
            limit,
            kind="takeoff",
            formation=shape.label,
            assignment=self.mapping(),
            uavs=members,
        )

    def _form(self, st: Form, index: int) -> None:
        b = self.builder
        limit = self.spec.timing.leg
        if st.keep and self.shape is not None:
            b.move(self.goals(), st.name, limit, formation=self.label(), assignment=self.mapping())
            return
        members = self.members()
        if st.groups:
            shape, records = self._split(st, members, index)
        else:
            target = st.target or (self.shape.spec if self.shape else self.spec.formation)
            shape, records = self._assign_one(st.name, target, members, index)
        self.shape = shape
        self.assignments.extend(records)
        b.move(self.goals(), st.name, limit, formation=shape.label, assignment=self.mapping())

    def _center_of(self, target: FormationSpec) -> tuple[float, float]:
        if target.center is not None:
            return target.center
        if self.shape is not None:
            return float(self.shape.center[0]), float(self.shape.center[1])
        return self.spec.arena.center

    def _slots(self, target: FormationSpec, count: int) -> tuple[FloatArray, int]:
        """Reference points for ``count`` entities: (points (m, 3), m); m > count leaves
        vacancies when the kind cannot take ``count``."""
        info = formation_info(target.kind)
        kw = target.kw
        m = count
        if not info.accepts(count, **kw):
            # the kind's own n (for points: the file's slots; a grid: rows x cols) if larger
            whole = len(reference_points(target.kind, None, target.spacing, altitude=0.0, **kw))
            if whole > count and info.accepts(whole, **kw):
                m = whole
            else:
                raise ValueError(
                    f"formation {target.kind} cannot take {count} UAVs ({info.allowed})"
                )
        pts = reference_points(
            target.kind,
            m,
            target.spacing,
            self._center_of(target),
            target.altitude,
            target.yaw,
            **kw,
        )
        return pts, m

    def _entity_starts(self, members: Sequence[int], m: int) -> FloatArray:
        """Start points of the members, padded with the vacant slots (then the centre) to m."""
        starts = [self.builder.pos[i] for i in members]
        if self.shape is not None:
            for k in self.shape.vacant():
                if len(starts) >= m:
                    break
                starts.append(self.shape.slots[k])
        while len(starts) < m:
            centre = self.shape.center if self.shape is not None else self.builder.pos.mean(axis=0)
            starts.append(np.asarray(centre, dtype=float))
        return np.array(starts, dtype=float)

    def _solve(
        self, starts: FloatArray, slots: FloatArray, index: int, limit: float | None = None
    ) -> AssignmentResult:
        """The mission solver's assignment; ``limit``: the phase's time limit (timing.leg)."""
        s = self.spec
        try:
            return assign(
                starts,
                slots,
                s.solver.name,
                kinematics=s.kinematics,
                safety=s.limits.safety,
                seed=s.solver.seed + index + self.seed_offset,
                time_limit=s.timing.leg if limit is None else limit,
                arena=s.arena,
                **dict(s.solver.options),
            )
        except TypeError as exc:  # options the solver does not take
            raise ValueError(f"solver options: {exc}") from None

    def _assign_one(
        self,
        name: str,
        target: FormationSpec,
        members: Sequence[int],
        index: int,
        limit: float | None = None,
    ) -> tuple[Shape, list[AssignmentRecord]]:
        slots, m = self._slots(target, len(members))
        starts = self._entity_starts(members, m)
        res = self._solve(starts, slots, index, limit)
        holder = {i: int(res.perm[r]) for r, i in enumerate(members)}
        center = np.array([*self._center_of(target), target.altitude])
        spec = replace(target, center=None)
        shape = Shape(target.kind, spec, slots, center, holder)
        return shape, [self._record(name, target.kind, holder, res)]

    def _split(
        self, st: Form, members: Sequence[int], index: int
    ) -> tuple[Shape, list[AssignmentRecord]]:
        assert st.groups is not None
        sizes = [g.n for g in st.groups]
        total = sum(sizes)
        starts = self._entity_starts(members, max(total, len(members)))
        if len(starts) != total:
            raise ValueError(f"cannot split {len(members)} UAVs into groups of {sizes}")
        targets = [g.formation.center or (0.0, 0.0) for g in st.groups]
        groups = split_groups(starts, sizes, targets, st.axis)
        all_slots: list[FloatArray] = []
        holder: dict[int, int] = {}
        records: list[AssignmentRecord] = []
        offset = 0
        for gi, (group, idx) in enumerate(zip(st.groups, groups, strict=True)):
            slots = reference_points(
                group.formation.kind,
                group.n,
                group.formation.spacing,
                targets[gi],
                group.formation.altitude,
                group.formation.yaw,
                **group.formation.kw,
            )
            res = self._solve(starts[idx], slots, index * 10 + gi)
            sub: dict[int, int] = {}
            for r, e in enumerate(idx):
                if e < len(members):
                    sub[members[e]] = offset + int(res.perm[r])
            holder.update(sub)
            label = f"{group.formation.kind}({group.n})"
            records.append(self._record(f"{st.name}:{gi}", label, sub, res))
            all_slots.append(slots)
            offset += group.n
        slots_all = np.vstack(all_slots)
        label = "+".join(f"{g.formation.kind}({g.n})" for g in st.groups)
        center = np.array([*slots_all[:, :2].mean(axis=0), float(slots_all[:, 2].mean())])
        base = replace(st.groups[0].formation, center=None)
        return Shape(label, base, slots_all, center, holder), records

    def _record(
        self, phase: str, label: str, holder: dict[int, int], res: AssignmentResult
    ) -> AssignmentRecord:
        return AssignmentRecord(
            phase=phase,
            formation=label,
            slots={k: self.ids[i] for i, k in holder.items()},
            solver=res.solver,
            objective=float(res.objective),
            iterations=int(res.iterations),
            elapsed=float(res.elapsed),
            conflicts=int(res.conflicts),
        )

    # -- rigid motions -------------------------------------------------------------------------
    def _need_shape(self, st: Step) -> Shape:
        if self.shape is None:
            raise ValueError(f"step {st.name} needs a formation first")
        return self.shape

    def _translate(self, st: Translate) -> None:
        shape = self._need_shape(st)
        z = shape.center[2] if st.altitude is None else st.altitude
        new_center = np.array([st.center[0], st.center[1], z])
        self.shape = shape.moved(shape.slots + (new_center - shape.center), new_center)
        self.builder.move(
            self.goals(),
            st.name,
            self.spec.timing.leg,
            formation=self.label(),
            assignment=self.mapping(),
        )

    def _rotate(self, st: Rotate) -> None:
        shape = self._need_shape(st)
        radius = float(np.max(np.hypot(*(shape.slots[:, :2] - shape.center[:2]).T)))
        times, angles = rotation_profile(
            st.angle, st.duration, radius, self.spec.kinematics, st.mode
        )
        start = self.goals()
        self.builder.pos = self._snap(start)
        positions = np.stack([rotate_about(start, tuple(shape.center), a) for a in angles])
        self.profiles[len(self.step_of_phase) - 1] = (times, angles)
        self.builder.chords(
            times, positions, st.name, "rotation", st.duration, self.label(), self.mapping()
        )
        self.shape = shape.moved(
            rotate_about(shape.slots, tuple(shape.center), st.angle), shape.center
        )

    def _follow(self, st: Follow) -> None:
        shape = self._need_shape(st)
        pts = np.asarray(st.points, dtype=float)
        times, centres = timed_path(
            pts, st.speed, self.spec.kinematics, st.chord, keep_vertices=st.keep_vertices
        )
        offset = centres - centres[0]
        start = self.goals()
        self.builder.pos = self._snap(start)
        positions = (
            start[None, :, :]
            + np.concatenate([offset, np.zeros((len(offset), 1))], axis=1)[:, None, :]
        )
        self.profiles[len(self.step_of_phase) - 1] = (times, centres)
        self.builder.chords(times, positions, st.name, "path", None, self.label(), self.mapping())
        shift = np.array([*(centres[-1] - centres[0]), 0.0])
        self.shape = shape.moved(shape.slots + shift, shape.center + shift)

    def _snap(self, goals: FloatArray) -> FloatArray:
        """Members are at their slots before a rigid motion (to rounding): use the slots."""
        pos = self.builder.pos.copy()
        m = self.builder.member
        pos[m] = goals[m]
        return pos

    def _remove(self, st: Remove) -> None:
        b = self.builder
        i = b.index(st.uav)
        b.land(self.spec.timing.landing, st.name, uavs=[i], ground=self.spec.arena.zmin, leave=True)
        if self.shape is not None:
            self.shape.holder.pop(i, None)
