"""Mission specs compiled into plans: ``plan(spec)`` and the run-time ``replan``.

Each of the seven mission types becomes a program of steps (``gcs.planner.steps``), one phase
per step, named as in paper Table 8. The take-off goes into formation: every UAV flies from its
pad straight to its slot. When the vehicles leave the ground only on their autopilot's take-off
command (``MissionSpec.takeoff_into_formation`` False), "takeoff" is a vertical climb and a
"form" phase follows it.

- navigation: takeoff, hold_start, (leg_k, hold_k)..., return, hold_return, land
- formation_switch: takeoff, hold_start, (switch_k, hold_k)..., land
- remove_uav: takeoff, hold_start, remove (the UAV lands where it is), [reform], hold,
  land. Without a scheduled UAV the removal is left to run time (``replan``).
- add_uav: takeoff, hold_start, join (the new UAV climbs), reform (n + 1), hold, land
- rotation: takeoff, hold_start, to_point, hold_point, rotate, hold_rotated, land
- split_merge: takeoff, hold_start, split (each group to its sub-formation at its
  intermediate point), hold_split, merge, hold_merged, [return, hold_return], land
- trajectory: takeoff (into formation at the path start), hold_start, follow, hold_end, land

``replan(spec, plan, t, live, members)`` is the rest of the mission from time t: the members
fly from their live positions back into the formation ("reform": their own slots when the
mission holds on removal, a new assignment for the new member count when it re-forms or a UAV
joined), then the remaining steps run as planned. The result starts at t.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from gcs.model.mission import (
    AddUav,
    FormationSwitch,
    MissionSpec,
    Navigation,
    RemoveUav,
    Rotation,
    SplitMerge,
    TrajectoryTask,
)
from gcs.model.types import Vec3
from gcs.planner import paths
from gcs.planner.plan_checks import evaluate
from gcs.planner.steps import (
    Executor,
    Follow,
    Form,
    Hold,
    Join,
    Land,
    Remove,
    Rotate,
    Shape,
    Step,
    TakeOff,
    Translate,
)
from gcs.planner.timeline import Plan, TimelineBuilder

__all__ = ["build_program", "path_points", "plan", "replan"]


def path_points(task: TrajectoryTask, center: tuple[float, float]) -> np.ndarray:
    """Centre polyline (m, 2) of a trajectory mission, all laps."""
    if task.path == "circle":
        loop = paths.circle(center, task.radius, task.clockwise)
    elif task.path == "figure8":
        loop = paths.figure8(center, task.size)
    else:
        loop = paths.polygon(task.waypoints)
    return paths.repeat_laps(loop, task.laps)


def build_program(spec: MissionSpec) -> list[Step]:
    """The steps of a validated mission (its formation centres resolved)."""
    f = spec.formation
    t = spec.timing
    task = spec.task
    home = f.center or spec.arena.center
    first = f
    if isinstance(task, TrajectoryTask):  # formed at the path's start
        pts = path_points(task, task.center or home)
        first = replace(f, center=(float(pts[0, 0]), float(pts[0, 1])))
    prog: list[Step] = (
        [TakeOff("takeoff", into=first)]
        if spec.takeoff_into_formation
        else [TakeOff("takeoff"), Form("form", target=first)]
    )
    prog.append(Hold("hold_start", t.first_hold))
    if isinstance(task, Navigation):
        hold = t.hold if task.hold is None else task.hold
        for k, (x, y, z) in enumerate(task.landmarks, start=1):
            prog += [Translate(f"leg_{k}", (x, y), z), Hold(f"hold_{k}", hold)]
        if task.return_home:
            prog += [Translate("return", home, f.altitude), Hold("hold_return", hold)]
    elif isinstance(task, FormationSwitch):
        for k, st in enumerate(task.sequence, start=1):
            prog += [Form(f"switch_{k}", target=st.formation), Hold(f"hold_{k}", st.hold)]
    elif isinstance(task, RemoveUav):
        prog[-1] = Hold("hold_start", task.after)
        if task.uav is not None:
            prog.append(Remove("remove", task.uav))
            if spec.monitor.on_removal == "reform":
                prog.append(Form("reform", target=task.formation))
        prog.append(Hold("hold", task.hold))
    elif isinstance(task, AddUav):
        prog[-1] = Hold("hold_start", task.after)
        prog += [
            Join("join", task.id),
            Form("reform", target=task.formation),
            Hold("hold", task.hold),
        ]
    elif isinstance(task, Rotation):
        prog += [
            Translate("to_point", task.point),
            Hold("hold_point", task.hold),
            Rotate("rotate", task.angle, task.duration, task.mode),
            Hold("hold_rotated", task.hold),
        ]
    elif isinstance(task, SplitMerge):
        prog += [
            Form("split", groups=task.groups, axis=task.axis),
            Hold("hold_split", task.hold),
            Form("merge", target=task.merged),
            Hold("hold_merged", task.hold),
        ]
        merged_at = task.merged.center or home
        if math.dist(merged_at, home) > 1e-9:
            prog += [Translate("return", home, f.altitude), Hold("hold_return", task.hold)]
    elif isinstance(task, TrajectoryTask):
        pts = path_points(task, task.center or home)
        prog += [
            Follow(
                "follow",
                tuple((float(x), float(y)) for x, y in pts),
                task.speed,
                task.chord,
                keep_vertices=task.path == "waypoints",
            ),
            Hold("hold_end", task.hold),
        ]
    prog.append(Land("land"))
    return prog


def _start_positions(spec: MissionSpec, starts: Mapping[str, Vec3] | None) -> np.ndarray:
    pos = spec.starts.copy()
    if starts:
        ids = spec.uav_ids
        for uid, p in starts.items():
            if uid not in ids:
                raise ValueError(f"start given for {uid!r}, which is not in the mission")
            pos[ids.index(uid)] = np.asarray(p, dtype=float)
    return pos


def plan(spec: MissionSpec, starts: Mapping[str, Vec3] | None = None) -> Plan:
    """Compile a validated mission into a checked plan (``starts`` override the file's)."""
    ids = spec.uav_ids
    member = [True] * spec.n + [False] * (len(ids) - spec.n)  # a joining UAV waits
    builder = TimelineBuilder(ids, _start_positions(spec, starts), spec.kinematics, member)
    program = build_program(spec)
    ex = Executor(spec, builder)
    ex.run(program)
    return _finish(spec, ex, program)


def _finish(spec: MissionSpec, ex: Executor, program: Sequence[Step]) -> Plan:
    b = ex.builder
    traj = b.trajectory()
    stage = b.stage_times()
    totals = [sum(v.values()) for v in stage.values()]
    checks = evaluate(
        traj,
        b.phases,
        lower=spec.arena.lower,
        upper=spec.arena.upper,
        safety=spec.limits.safety,
        v_max=spec.limits.v_max,
        endurance=spec.limits.endurance,
        stage_times=stage,
    )
    shapes = [*ex.shapes, ex.shape.copy() if ex.shape else None]
    return Plan(
        trajectory=traj,
        phases=list(b.phases),
        makespan=b.t0 + max(totals) if totals else 0.0,
        stage_times=stage,
        checks=checks,
        mission=spec.name,
        mission_type=spec.type,
        assignments=list(ex.assignments),
        meta={
            "program": list(program),
            "step_of_phase": list(ex.step_of_phase),
            "shapes": shapes,
            "profiles": dict(ex.profiles),
            "solver": spec.solver.name,
            "seed": spec.solver.seed,
        },
    )


def replan(
    spec: MissionSpec,
    plan: Plan,
    t: float,
    live: Mapping[str, Vec3],
    members: Sequence[str],
) -> Plan:
    """The rest of the mission from time t for ``members``, from their live positions.

    Same ``uav_ids`` as ``plan``; everyone else is a non-member holding where it is. The first
    phase is "reform" (or the remaining take-off / landing when t falls in one).
    """
    ids = plan.uav_ids
    unknown = [u for u in [*live, *members] if u not in ids]
    if unknown:
        raise ValueError(f"replan: {', '.join(sorted(set(unknown)))} not in the plan")
    t = min(max(float(t), plan.t0), plan.t_end)
    program: list[Step] = plan.meta.get("program") or build_program(spec)
    step_of_phase: list[int] = plan.meta.get("step_of_phase") or list(range(len(program)))
    shapes: list[Shape | None] = plan.meta.get("shapes") or []
    p = plan.phase_index(t)
    phase = plan.phases[p]
    s = step_of_phase[p]
    current = program[s]

    pos, _ = plan.sample(t)
    for uid, q in live.items():
        pos[ids.index(uid)] = np.asarray(q, dtype=float)
    member = np.array([u in members for u in ids])
    builder = TimelineBuilder(ids, pos, spec.kinematics, member, t0=t)
    ex = Executor(spec, builder, seed_offset=1000 + s)

    shape_before = shapes[p] if p < len(shapes) else None
    shape_after = shapes[p + 1] if p + 1 < len(shapes) else shape_before
    elapsed = t - phase.t0
    rest: list[Step] = []
    new_prog: list[Step]
    if isinstance(current, TakeOff) and current.into is not None:
        # a take-off into formation under way: from the live positions into the slots taken
        ex.shape = shape_after.copy() if shape_after else None
        new_prog = [_reform_step(spec, ex, member), *program[s + 1 :]]
        new_prog = [st for st in new_prog if _still_applies(st, members)]
    elif isinstance(current, TakeOff):
        ex.shape = None
        new_prog = [TakeOff(current.name, resume=True), *program[s + 1 :]]
    elif isinstance(current, Land):
        new_prog = [Land(current.name)]
    else:
        if isinstance(current, Form | Translate):
            ex.shape = shape_after.copy() if shape_after else None
        else:
            ex.shape = shape_before.copy() if shape_before else None
        if isinstance(current, Hold):
            rest = [Hold(current.name, max(current.duration - elapsed, 0.0))]
        elif isinstance(current, Rotate):
            rest = _rotate_rest(ex, plan, p, current, elapsed)
        elif isinstance(current, Follow):
            rest = _follow_rest(ex, plan, p, current, elapsed)
        rest += program[s + 1 :]
        # a removal or a join under way finishes first (from where the UAV is), then re-form
        first: list[Step] = [current] if isinstance(current, Remove | Join) else []
        new_prog = [st for st in first if _still_applies(st, members)]
        if new_prog and isinstance(current, Remove) and ex.shape is not None:
            ex.shape.holder.pop(ids.index(current.uav), None)
        new_prog.append(_reform_step(spec, ex, member, exclude=new_prog))
        new_prog += [st for st in rest if _still_applies(st, members)]
    ex.run(new_prog)
    out = _finish(spec, ex, new_prog)
    out.meta["replanned_at"] = t
    return out


def _reform_step(
    spec: MissionSpec, ex: Executor, member: np.ndarray, exclude: Sequence[Step] = ()
) -> Form:
    """Back into formation: own slots (hold), or a new assignment for the members."""
    shape = ex.shape
    if shape is None:
        return Form("reform", target=spec.formation)
    ids = ex.ids
    leaving = {ids.index(st.uav) for st in exclude if isinstance(st, Remove)}
    idx = {int(i) for i in np.flatnonzero(member)} - leaving
    shape.holder = {i: k for i, k in shape.holder.items() if i in idx}
    joined = any(i not in shape.holder for i in idx)
    if joined or spec.monitor.on_removal == "reform":
        return Form("reform", target=None)
    return Form("reform", keep=True)


def _still_applies(st: Step, members: Sequence[str]) -> bool:
    if isinstance(st, Remove):
        return st.uav in members
    if isinstance(st, Join):
        return st.uav not in members
    return True


def _rotate_rest(ex: Executor, plan: Plan, p: int, st: Rotate, elapsed: float) -> list[Step]:
    times, angles = plan.meta["profiles"][p]
    done = float(np.interp(elapsed, times, angles))
    shape = ex.shape
    if shape is not None:
        ex.shape = shape.moved(paths.rotate_about(shape.slots, shape.center, done), shape.center)
    remaining = st.duration - elapsed
    if abs(st.angle - done) < 1e-9 or remaining <= 1e-6:
        return []
    return [Rotate(st.name, st.angle - done, remaining, st.mode)]


def _follow_rest(ex: Executor, plan: Plan, p: int, st: Follow, elapsed: float) -> list[Step]:
    times, centres = plan.meta["profiles"][p]
    here = np.array([np.interp(elapsed, times, centres[:, d]) for d in range(2)])
    shape = ex.shape
    if shape is not None:
        shift = np.array([*(here - shape.center[:2]), 0.0])
        ex.shape = shape.moved(shape.slots + shift, shape.center + shift)
    pts = np.asarray(st.points)
    cum = paths.cumulative_length(pts)
    # arc length reached: nearest vertex of the dense profile, then the rest of the polyline
    s_here = float(np.interp(elapsed, times, paths.cumulative_length(centres)))
    tail = pts[cum > s_here + 1e-9]
    if len(tail) == 0:
        return []
    rest = np.vstack([here, tail])
    return [Follow(st.name, tuple(map(tuple, rest)), st.speed, st.chord, st.keep_vertices)]
