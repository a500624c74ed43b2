"""What a mission asks for, checked against the arena, the formations and the kinematics.

Runs after ``gcs.missionfile.parse`` (every field has its type) and before any plan. It also fixes
the formation centres left open by the file: the centroid of the fleet's starts, moved just
enough for the formation to fit in the arena (the paper's "center of gravity").
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from gcs.missionfile.formation_keys import stacked_pair
from gcs.missionfile.schema import Context, MissionError
from gcs.model.mission import (
    AddUav,
    FormationSpec,
    FormationSwitch,
    MissionSpec,
    Navigation,
    RemoveUav,
    Rotation,
    SplitGroup,
    SplitMerge,
    SwitchStep,
    TrajectoryTask,
)
from gcs.model.status import GROUND_Z
from gcs.planner.assignment import SA_OPTIONS
from gcs.planner.collision import too_close
from gcs.planner.formations import footprint, formation_info, reference_points, z_extent
from gcs.planner.paths import arc_peak_speed, cumulative_length
from gcs.planner.sa import SAParams

MAX_PIECES = 100_000  # straight pieces of one path or rotation (each is a trajectory segment)
LIMITS = {
    "leg": "leg limit (timing.leg)",
    "takeoff": "take-off limit (timing.takeoff, from the pads to the formed swarm)",
}


def _num(x: float) -> str:
    """A length or time for a message: two decimals, or three digits when it is huge."""
    return f"{x:.2f}" if abs(x) < 1e6 else f"{x:.3g}"


def _fmt(p: tuple[float, ...] | np.ndarray) -> str:
    return "(" + ", ".join(_num(float(x)) for x in p) + ")"


class _Checker:
    def __init__(self, spec: MissionSpec, ctx: Context) -> None:
        self.spec = spec
        self.ctx = ctx
        self.arena = spec.arena
        self.kin = spec.kinematics

    def fail(self, path: str, problem: str) -> MissionError:
        return self.ctx.error(path, problem)

    # -- formations ----------------------------------------------------------------------------
    def count(self, path: str, f: FormationSpec, n: int, what: str) -> None:
        info = formation_info(f.kind)
        if not info.accepts(n, **f.kw):
            given = [k for k in ("rows", "cols") if k in f.kw]  # the key that limits n
            path = f"{path.rsplit('.', 1)[0]}.{given[0]}" if given else path
            why = f"allowed: {info.allowed}"
            if given:  # the formation says why: "4 rows of 4 ..."
                try:
                    z_extent(f.kind, n, f.spacing, **f.kw)
                except ValueError as exc:
                    why = str(exc).partition("(")[2].partition(")")[0] or why
            raise self.fail(path, f"{f.describe()} cannot take {what} {n} UAV(s) ({why})")

    def spacing(self, path: str, f: FormationSpec, n: int) -> None:
        """Neighbouring slots closer than the safety distance could never be held apart."""
        safety = self.spec.limits.safety
        if n > 1 and f.spacing < safety:
            raise self.fail(
                path,
                f"{f.spacing:g} m puts neighbouring UAVs of the {f.kind} closer than the safety "
                f"distance {safety:g} m (limits.safety)",
            )

    def altitude(self, path: str, z: float) -> None:
        a = self.arena
        if not (a.zmin + GROUND_Z < z <= a.zmax):
            raise self.fail(
                path, f"{z:g} m is not a flying height inside the arena (z {a.zmin:g}..{a.zmax:g})"
            )

    def heights(self, path: str, f: FormationSpec, n: int) -> None:
        """Every slot at a flying height; none above another (take-off and landing are
        vertical)."""
        lo, hi = z_extent(f.kind, n, f.spacing, **f.kw) if f.options else (0.0, 0.0)
        for dz in {0.0, lo, hi}:
            self.altitude(path, f.altitude + dz)
        pair = stacked_pair(f, n, self.spec.limits.safety) if hi > lo else None
        if pair is not None:
            i, j, d = pair
            raise self.fail(
                path.rsplit(".", 1)[0] + (".file" if "points" in f.kw else ".layers"),
                f"puts slots {i + 1} and {j + 1} {d:.2f} m apart seen from above, closer than "
                f"the safety distance {self.spec.limits.safety:g} m: take-off and landing are "
                "vertical, so they would share one spot",
            )

    def fit(self, path: str, f: FormationSpec, n: int, center: tuple[float, float]) -> None:
        hx, hy = footprint(f.kind, n, f.spacing, f.yaw, **f.kw)
        a = self.arena
        cx, cy = center
        if not a.holds_box((cx - hx, cx + hx), (cy - hy, cy + hy)):
            raise self.fail(
                path,
                f"puts the {f.kind} of {n} (spacing {f.spacing:g} m, {2 * hx:.2f} x {2 * hy:.2f} m)"
                f" at {_fmt(center)}, which does not fit in the arena ({a.describe()})",
            )

    def circle_fit(self, path: str, f: FormationSpec, n: int, center: tuple[float, float]) -> None:
        r = formation_info(f.kind).radius(f.spacing, n, **f.kw)
        a = self.arena
        cx, cy = center
        if not a.holds_box((cx - r, cx + r), (cy - r, cy + r)):
            raise self.fail(
                path,
                f"turns the {f.kind} (radius {r:.2f} m) about {_fmt(center)}, where it does not fit"
                f" in the arena ({a.describe()})",
            )

    def resolve(
        self, path: str, f: FormationSpec, n: int, default: tuple[float, float]
    ) -> FormationSpec:
        """The formation with its centre set (the default moved inside), checked to fit."""
        if f.center is not None:
            self.fit(f"{path}.center", f, n, f.center)
            return f
        hx, hy = footprint(f.kind, n, f.spacing, f.yaw, **f.kw)
        a = self.arena
        if 2 * hx > a.xmax - a.xmin or 2 * hy > a.ymax - a.ymin:
            raise self.fail(
                f"{path}.spacing",
                f"{f.spacing:g} m makes the {f.kind} of {n} {2 * hx:.2f} x {2 * hy:.2f} m, larger "
                f"than the arena ({a.xmax - a.xmin:g} x {a.ymax - a.ymin:g} m)",
            )
        cx = min(max(default[0], a.xmin + hx), a.xmax - hx)
        cy = min(max(default[1], a.ymin + hy), a.ymax - hy)
        return replace(f, center=(cx, cy))

    # -- kinematics ----------------------------------------------------------------------------
    def leg(self, path: str, dist: float, where: str, lead: str = "", key: str = "leg") -> None:
        """Refuse a straight leg of ``dist`` metres that the limit ``timing.<key>`` (the leg
        limit, or the take-off's) does not allow."""
        limit = float(getattr(self.spec.timing, key))
        what = LIMITS[key]
        if self.kin.duration(dist) > limit + 1e-9:
            raise self.fail(
                path,
                f"{lead}is {_num(dist)} m {where}, more than the {_num(self.kin.reach(limit))} m "
                f"that {self.kin.text} allow within the {limit:g} s {what}",
            )


def validate(spec: MissionSpec, ctx: Context) -> MissionSpec:
    """Refuse what cannot be planned (MissionError); return the spec with centres resolved."""
    c = _Checker(spec, ctx)
    _fleet(c)
    _solver(c)
    n = spec.n
    c.count("formation.kind", spec.formation, n, "the fleet's")
    c.spacing("formation.spacing", spec.formation, n)
    c.heights("formation.altitude", spec.formation, n)
    starts = spec.starts[:n]
    centroid = (float(starts[:, 0].mean()), float(starts[:, 1].mean()))
    task = spec.task
    if isinstance(task, TrajectoryTask):
        formation, task = _trajectory(c, task, centroid)
    else:
        formation = c.resolve("formation", spec.formation, n, centroid)
    spec = replace(spec, formation=formation, task=task)
    c.spec = spec
    _climb_and_land(c)
    _forming(c, formation)
    if isinstance(task, Navigation):
        _navigation(c, task, formation)
    elif isinstance(task, FormationSwitch):
        spec = replace(spec, task=_switch(c, task, formation))
    elif isinstance(task, RemoveUav):
        spec = replace(spec, task=_remove(c, task, formation))
    elif isinstance(task, AddUav):
        spec = replace(spec, task=_add(c, task, formation))
    elif isinstance(task, Rotation):
        _rotation(c, task, formation)
    elif isinstance(task, SplitMerge):
        spec = replace(spec, task=_split_merge(c, task, formation))
    _faults(c)
    return spec


def _fleet(c: _Checker) -> None:
    spec = c.spec
    starts = spec.starts[: spec.n]
    for i, u in enumerate(spec.fleet):
        if not spec.arena.contains(u.start):
            raise c.fail(
                f"fleet[{i}].start",
                f"{_fmt(u.start)} of {u.id} is outside the arena ({spec.arena.describe()})",
            )
    if len(starts) > 1:
        d = np.linalg.norm(starts[:, None, :] - starts[None, :, :], axis=2)
        d[np.tril_indices(len(starts))] = np.inf
        flat = np.unravel_index(int(np.argmin(d)), d.shape)
        i, j = int(flat[0]), int(flat[1])
        if too_close(d[i, j], spec.limits.safety):
            raise c.fail(
                f"fleet[{j}].start",
                f"of {spec.fleet[j].id} is {d[i, j]:.2f} m from {spec.fleet[i].id} (fleet[{i}]), "
                f"closer than the safety distance {spec.limits.safety:g} m (limits.safety)",
            )


def _solver(c: _Checker) -> None:
    s = c.spec.solver
    if s.name in ("fca-sa", "auto"):
        for key in s.options:
            if key not in SA_OPTIONS:
                raise c.fail(
                    f"solver.options.{key}",
                    f"is not an option of {s.name} (options: {', '.join(SA_OPTIONS)})",
                )
        try:
            SAParams(**s.options)
        except ValueError as exc:  # "<option> must be ...": point at that option
            name, _, problem = str(exc).partition(" ")
            if name in s.options:
                raise c.fail(f"solver.options.{name}", problem) from None
            raise c.fail("solver.options", str(exc)) from None
    elif s.options:
        key = next(iter(s.options))
        raise c.fail(f"solver.options.{key}", f"is given, but solver {s.name} takes no options")


def _climb_and_land(c: _Checker) -> None:
    spec = c.spec
    alt = spec.formation.altitude
    climbs = [alt - z for z in spec.starts[:, 2] if spec.on_ground(float(z))]
    t = spec.timing
    if climbs:
        need = float(c.kin.duration(max(climbs)))
        if need > t.takeoff + 1e-9:
            raise c.fail(
                "timing.takeoff",
                f"{t.takeoff:g} s is shorter than the {_num(need)} s that {c.kin.text} need "
                f"to climb {_num(max(climbs))} m to the formation altitude",
            )
    f = spec.formation
    top = z_extent(f.kind, spec.n, f.spacing, **f.kw)[1] if f.options else 0.0
    drop = alt + top - spec.arena.zmin
    need = float(c.kin.duration(drop))
    if need > t.landing + 1e-9:
        raise c.fail(
            "timing.landing",
            f"{t.landing:g} s is shorter than the {_num(need)} s that {c.kin.text} need to "
            f"descend {_num(drop)} m",
        )


def _forming(c: _Checker, f: FormationSpec) -> None:
    """Every UAV can reach some slot in time (a bound no assignment beats): from its pad within
    the take-off limit when it takes off into formation, else from above its pad within the
    leg limit."""
    spec = c.spec
    slots = reference_points(
        f.kind, spec.n, f.spacing, f.center or (0, 0), f.altitude, f.yaw, **f.kw
    )
    direct = spec.takeoff_into_formation
    for i, u in enumerate(spec.fleet):
        p = np.array(u.start)
        if spec.on_ground(float(p[2])) and not direct:
            p[2] = f.altitude
        d = float(np.min(np.linalg.norm(slots - p, axis=1)))
        where = f"from the nearest slot of the {f.kind}"
        c.leg(f"fleet[{i}].start", d, where, f"of {u.id} ", "takeoff" if direct else "leg")


def _navigation(c: _Checker, task: Navigation, f: FormationSpec) -> None:
    n = c.spec.n
    prev = np.array([*f.placed, f.altitude])
    for k, (x, y, z) in enumerate(task.landmarks):
        path = f"navigation.landmarks[{k}]"
        alt = f.altitude if z is None else z
        c.heights(path, replace(f, altitude=alt), n)
        c.fit(path, f, n, (x, y))
        here = np.array([x, y, alt])
        c.leg(path, float(np.linalg.norm(here - prev)), "from the previous point")
        prev = here
    if task.return_home:
        home = np.array([*f.placed, f.altitude])
        c.leg("navigation.return", float(np.linalg.norm(home - prev)), "from the start point")


def _switch(c: _Checker, task: FormationSwitch, f: FormationSpec) -> FormationSwitch:
    n = c.spec.n
    out: list[SwitchStep] = []
    prev = f
    for k, st in enumerate(task.sequence):
        path = f"formation_switch.sequence[{k}]"
        c.count(f"{path}.kind", st.formation, n, "the fleet's")
        c.spacing(f"{path}.spacing", st.formation, n)
        c.heights(f"{path}.altitude", st.formation, n)
        g = c.resolve(path, st.formation, n, prev.placed)
        out.append(SwitchStep(g, st.hold))
        prev = g
    return FormationSwitch(tuple(out))


def _remove(c: _Checker, task: RemoveUav, f: FormationSpec) -> RemoveUav:
    spec = c.spec
    if task.uav is not None and task.uav not in spec.ids:
        raise c.fail("remove_uav.uav", f"{task.uav!r} is not in the fleet ({', '.join(spec.ids)})")
    if spec.n < 2:
        raise c.fail("fleet", "needs at least two UAVs for a removal mission")
    if spec.monitor.on_removal != "reform":
        return task
    g = task.formation or replace(f, center=None)
    path = "remove_uav.formation" if task.formation else "formation.kind"
    c.count(f"{path}.kind" if task.formation else path, g, spec.n - 1, "the remaining")
    c.spacing("remove_uav.formation.spacing", g, spec.n - 1)
    g = c.resolve("remove_uav.formation", g, spec.n - 1, f.placed)
    return replace(task, formation=g)


def _add(c: _Checker, task: AddUav, f: FormationSpec) -> AddUav:
    spec = c.spec
    if task.id in spec.ids:
        raise c.fail("add_uav.id", f"{task.id!r} is already in the fleet")
    if not spec.arena.contains(task.start):
        raise c.fail(
            "add_uav.start", f"{_fmt(task.start)} is outside the arena ({spec.arena.describe()})"
        )
    starts = spec.starts[: spec.n]
    d = np.linalg.norm(starts - np.array(task.start), axis=1)
    j = int(np.argmin(d))
    if too_close(d[j], spec.limits.safety):
        raise c.fail(
            "add_uav.start",
            f"is {d[j]:.2f} m from {spec.fleet[j].id}, closer than the safety distance "
            f"{spec.limits.safety:g} m",
        )
    g = task.formation or replace(f, center=None)
    path = "add_uav.formation.kind" if task.formation else "formation.kind"
    c.count(path, g, spec.n + 1, "the grown swarm's")
    c.spacing("add_uav.formation.spacing", g, spec.n + 1)
    g = c.resolve("add_uav.formation", g, spec.n + 1, f.placed)
    climb = g.altitude - task.start[2]
    if spec.on_ground(task.start[2]) and c.kin.duration(climb) > spec.timing.takeoff + 1e-9:
        raise c.fail(
            "timing.takeoff",
            f"{spec.timing.takeoff:g} s is too short for {task.id} to climb {climb:.2f} m",
        )
    return replace(task, formation=g)


def _rotation(c: _Checker, task: Rotation, f: FormationSpec) -> None:
    n = c.spec.n
    degrees = abs(math.degrees(task.angle))
    if degrees > MAX_PIECES / 2:  # 1-degree steps, up to twice as many for a smooth arc
        raise c.fail(
            "rotation.angle",
            f"{math.degrees(task.angle):g} degrees is more than the {MAX_PIECES // 2} degrees a "
            f"rotation can turn",
        )
    # the turn is flown as straight chords of at most one degree: every pair's distance dips by
    # up to a factor cos(0.5 deg) mid-chord, neighbours included
    closest = f.spacing * math.cos(math.radians(0.5))
    if n > 1 and too_close(closest, c.spec.limits.safety):
        raise c.fail(
            "formation.spacing",
            f"{f.spacing:g} m is too tight to rotate: the one-degree chords of the turn bring "
            f"neighbours to {closest:.5f} m, closer than the safety distance "
            f"{c.spec.limits.safety:g} m (limits.safety)",
        )
    c.circle_fit("rotation.point", f, n, task.point)
    d = math.dist(task.point, f.placed)
    c.leg("rotation.point", d, "from the formation's first centre")
    r = formation_info(f.kind).radius(f.spacing, n, **f.kw)
    smooth = task.mode == "arc" and c.kin.model != "constant"
    if smooth and 4 * abs(task.angle) * r > c.kin.a_max * task.duration**2 + 1e-12:
        raise c.fail(
            "rotation.duration",
            f"{task.duration:g} s is too short to turn {math.degrees(task.angle):g} degrees "
            f"smoothly at radius {r:.2f} m within a_max {c.kin.a_max:g} m/s^2",
        )
    v = arc_peak_speed(task.angle, task.duration, r, c.kin, task.mode)
    if v > c.kin.v_max + 1e-9:
        raise c.fail(
            "rotation.duration",
            f"{task.duration:g} s makes the outer UAVs fly {v:.2f} m/s to turn "
            f"{math.degrees(task.angle):g} degrees at radius {r:.2f} m, over v_max "
            f"{c.kin.v_max:g} m/s",
        )


def _split_merge(c: _Checker, task: SplitMerge, f: FormationSpec) -> SplitMerge:
    spec = c.spec
    sizes = [g.n for g in task.groups]
    if sum(sizes) != spec.n:
        raise c.fail(
            "split_merge.groups",
            f"sizes {sizes[0]} + {sizes[1]} do not add up to the fleet's {spec.n} UAVs",
        )
    groups: list[SplitGroup] = []
    pts = []
    for k, g in enumerate(task.groups):
        path = f"split_merge.groups[{k}]"
        c.count(f"{path}.kind", g.formation, g.n, "its group's")
        c.spacing(f"{path}.spacing", g.formation, g.n)
        c.heights(f"{path}.altitude", g.formation, g.n)
        c.fit(f"{path}.point", g.formation, g.n, g.formation.placed)
        gf = g.formation
        pts.append(
            reference_points(gf.kind, g.n, gf.spacing, gf.placed, gf.altitude, gf.yaw, **gf.kw)
        )
        groups.append(g)
    gap = float(np.min(np.linalg.norm(pts[0][:, None, :] - pts[1][None, :, :], axis=2)))
    if too_close(gap, spec.limits.safety):
        raise c.fail(
            "split_merge.groups[1].point",
            f"puts the two groups {gap:.2f} m apart, closer than the safety distance "
            f"{spec.limits.safety:g} m",
        )
    m = task.merged
    path = "split_merge.merged"
    c.count(f"{path}.kind", m, spec.n, "the fleet's")
    c.spacing(f"{path}.spacing", m, spec.n)
    merged = c.resolve(path, m, spec.n, f.placed)
    return replace(task, groups=(groups[0], groups[1]), merged=merged)


def _trajectory(
    c: _Checker, task: TrajectoryTask, centroid: tuple[float, float]
) -> tuple[FormationSpec, TrajectoryTask]:
    from gcs.planner.missions import path_points

    spec = c.spec
    f = spec.formation
    if task.speed > c.kin.v_max + 1e-9:
        raise c.fail("trajectory.speed", f"{task.speed:g} m/s is over v_max {c.kin.v_max:g} m/s")
    center = task.center or f.center or spec.arena.center
    task = replace(task, center=center)
    pts = path_points(replace(task, laps=1), center)  # every lap covers the same ground
    lap = float(cumulative_length(pts)[-1])
    if lap <= 0.0:
        raise c.fail("trajectory.waypoints", "are all the same point: the path has no length")
    # the profile's pieces are at most `chord` long and shorter in the ramps (at most twice)
    if lap * task.laps > MAX_PIECES / 2 * task.chord:
        field = "trajectory.laps" if lap <= MAX_PIECES / 2 * task.chord else "trajectory.chord"
        raise c.fail(
            field,
            f"{task.laps} lap(s) of {lap:.2f} m in chords of {task.chord:g} m make more than "
            f"{MAX_PIECES} straight pieces: use longer chords or fewer laps",
        )
    hx, hy = footprint(f.kind, spec.n, f.spacing, f.yaw, **f.kw)
    a = spec.arena
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    if not a.holds_box((lo[0] - hx, hi[0] + hx), (lo[1] - hy, hi[1] + hy)):
        field = {"circle": "trajectory.radius", "figure8": "trajectory.size"}.get(
            task.path, "trajectory.waypoints"
        )
        raise c.fail(
            field,
            f"makes the {f.kind} sweep x {lo[0] - hx:.2f}..{hi[0] + hx:.2f}, y "
            f"{lo[1] - hy:.2f}..{hi[1] + hy:.2f}, outside the arena ({a.describe()})",
        )
    return replace(f, center=(float(pts[0, 0]), float(pts[0, 1]))), task


def _faults(c: _Checker) -> None:
    spec = c.spec
    ids = spec.uav_ids
    for k, fault in enumerate(spec.faults):
        path = f"faults[{k}]"
        if fault.kind == "add":
            if fault.uav in spec.ids:
                raise c.fail(f"{path}.uav", f"{fault.uav!r} is already in the fleet")
            if not spec.arena.contains(fault.pos):
                raise c.fail(f"{path}.pos", f"{_fmt(fault.pos or ())} is outside the arena")
        elif fault.uav not in ids:
            raise c.fail(f"{path}.uav", f"{fault.uav!r} is not in the mission ({', '.join(ids)})")
        if fault.kind == "carry_away" and not spec.arena.contains(fault.to):
            raise c.fail(f"{path}.to", f"{_fmt(fault.to or ())} is outside the arena")
