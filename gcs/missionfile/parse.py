"""Field-by-field reading of a mission file into a MissionSpec (types, ranges, unknown keys).

Only what a single field can tell is checked here; what depends on several fields together (the
arena, the formations, the kinematics) is ``gcs.missionfile.checks``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from gcs.missionfile.schema import (
    MAX_LAPS,
    Context,
    Section,
    Vec3,
    compose_yaml,
    describe,
    join,
)
from gcs.model.faults import FAULT_KINDS, Fault
from gcs.model.kinematics import MODELS
from gcs.model.mission import (
    LANDING_LIMITS,
    MISSION_TYPES,
    SOLVERS,
    AddUav,
    Arena,
    FormationSpec,
    FormationSwitch,
    Limits,
    MissionSpec,
    Monitor,
    Navigation,
    RemoveUav,
    Rotation,
    SolverSpec,
    SplitGroup,
    SplitMerge,
    SwitchStep,
    Task,
    Timing,
    TrajectoryTask,
    UavStart,
)

MAX_SPEED = 100.0  # m/s: beyond any multirotor (and keeps the kinematics in range)
MAX_ACCEL = 100.0  # m/s^2


def read_mission(data: str | Mapping[str, Any], source: str) -> tuple[MissionSpec, Context]:
    if isinstance(data, str):
        values, lines = compose_yaml(data, source)
        ctx = Context(source, lines)
    else:
        values, ctx = data, Context(source)
    top = Section(ctx, "", values)
    kind = top.raw("type")
    if kind not in MISSION_TYPES:
        raise top.error("type", f"must be one of {', '.join(MISSION_TYPES)}, got {describe(kind)}")
    for key in top.data:
        if key in MISSION_TYPES and key != kind:
            raise top.error(key, f"is the section of a {key} mission, but this one is a {kind}")
    name = top.text("name", "")
    description = top.text("description", "")
    arena = _arena(top.sub("arena"))
    limits = _limits(top.sub("limits"))
    fleet = _fleet(top, arena)
    formation = formation_spec(top.sub("formation", required=True), None, require_kind=True)
    timing = _timing(top.sub("timing"), LANDING_LIMITS.get(kind, Timing.landing))
    task = _task(kind, top.sub(kind, required=kind != "remove_uav"), formation, timing, arena)
    solver = _solver(top)
    monitor = _monitor(top.sub("monitor"))
    faults = _faults(top, arena)
    top.done()
    spec = MissionSpec(
        type=kind,
        arena=arena,
        limits=limits,
        fleet=fleet,
        formation=formation,
        timing=timing,
        task=task,
        solver=solver,
        monitor=monitor,
        faults=faults,
        name=name,
        description=description,
        source=source,
    )
    return spec, ctx


def _range(sec: Section, key: str, default: tuple[float, float]) -> tuple[float, float]:
    lo, hi = sec.vector(key, (2,), list(default))
    if hi <= lo:
        raise sec.error(key, f"must be [min, max] with min < max, got [{lo:g}, {hi:g}]")
    return lo, hi


def _arena(sec: Section) -> Arena:
    d = Arena()
    x = _range(sec, "x", (d.xmin, d.xmax))
    y = _range(sec, "y", (d.ymin, d.ymax))
    z = _range(sec, "z", (d.zmin, d.zmax))
    sec.done()
    return Arena(x[0], x[1], y[0], y[1], z[0], z[1])


def _limits(sec: Section) -> Limits:
    d = Limits()
    out = Limits(
        model=sec.choice("model", MODELS, d.model),
        v_max=sec.number("v_max", d.v_max, positive=True, maximum=MAX_SPEED),
        a_max=sec.number("a_max", d.a_max, positive=True, maximum=MAX_ACCEL),
        safety=sec.number("safety", d.safety, positive=True),
        endurance=sec.number("endurance", d.endurance, positive=True),
    )
    sec.done()
    return out


def _point3(sec: Section, key: str, arena: Arena) -> Vec3:
    """A start position: [x, y, z], or [x, y] on the arena floor."""
    v = sec.vector(key, (2, 3))
    return (v[0], v[1], v[2] if len(v) == 3 else arena.zmin)


def _fleet(top: Section, arena: Arena) -> tuple[UavStart, ...]:
    items = top.items("fleet", min_len=1)
    out: list[UavStart] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(items):
        sec = Section(top.ctx, join("fleet", i), item)
        uid = sec.text("id")
        if not uid.strip():
            raise sec.error("id", "must not be empty")
        if uid in seen:
            raise sec.error("id", f"{uid!r} is already used by fleet[{seen[uid]}]")
        seen[uid] = i
        out.append(UavStart(uid, _point3(sec, "start", arena)))
        sec.done()
    return tuple(out)


def formation_spec(
    sec: Section, base: FormationSpec | None, *, require_kind: bool = False
) -> FormationSpec:
    """A formation section; missing fields come from ``base`` (or the defaults)."""
    from gcs.missionfile.formation_keys import check_options, read_options
    from gcs.planner.formations import ALL_KINDS

    b = base or FormationSpec(kind="")
    if require_kind or not b.kind:
        kind = sec.choice("kind", ALL_KINDS)
    else:
        kind = sec.choice("kind", ALL_KINDS, b.kind)
    options, file_spacing = read_options(sec, kind, b)
    center = sec.vector("center", (2,), None) if sec.has("center") else b.center
    yaw = math.radians(sec.number("yaw", 0.0)) if sec.has("yaw") else b.yaw
    if file_spacing is not None and not sec.has("spacing"):
        sec.raw("spacing", None)
        spacing = file_spacing
    else:
        spacing = sec.number("spacing", b.spacing, positive=True)
    spec = FormationSpec(
        kind=kind,
        spacing=spacing,
        altitude=sec.number("altitude", b.altitude, positive=True),
        center=(center[0], center[1]) if center is not None else None,
        yaw=yaw,
        options=options,
    )
    check_options(sec, spec)
    sec.done()
    return spec


def _timing(sec: Section, landing: float) -> Timing:
    """The ``timing`` section; ``landing``: the mission type's default landing limit."""
    d = Timing(landing=landing)
    out = Timing(
        takeoff=sec.number("takeoff", d.takeoff, positive=True),
        first_hold=sec.number("first_hold", d.first_hold, minimum=0.0),
        hold=sec.number("hold", d.hold, minimum=0.0),
        leg=sec.number("leg", d.leg, positive=True),
        landing=sec.number("landing", d.landing, positive=True),
    )
    sec.done()
    return out


def _task(kind: str, sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    readers = {
        "navigation": _navigation,
        "formation_switch": _formation_switch,
        "remove_uav": _remove_uav,
        "add_uav": _add_uav,
        "rotation": _rotation,
        "split_merge": _split_merge,
        "trajectory": _trajectory,
    }
    task = readers[kind](sec, formation, timing, arena)
    sec.done()
    return task


def _navigation(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    items = sec.items("landmarks", min_len=1)
    marks: list[tuple[float, float, float | None]] = []
    for i, _ in enumerate(items):
        v = _item_vector(sec, "landmarks", i, items[i], (2, 3))
        marks.append((v[0], v[1], v[2] if len(v) == 3 else None))
    return Navigation(
        landmarks=tuple(marks),
        return_home=sec.boolean("return", True),
        hold=sec.number("hold", timing.hold, minimum=0.0),
    )


def _item_vector(
    sec: Section, key: str, i: int, value: Any, sizes: tuple[int, ...]
) -> tuple[float, ...]:
    from gcs.missionfile.schema import check_vector

    return check_vector(sec.ctx, join(sec.at(key), i), value, sizes)


def _formation_switch(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    items = sec.items("sequence", min_len=1)
    steps: list[SwitchStep] = []
    for i, item in enumerate(items):
        sub = Section(sec.ctx, join(sec.at("sequence"), i), item)
        hold = sub.number("hold", timing.hold, minimum=0.0)
        steps.append(SwitchStep(formation_spec(sub, formation, require_kind=True), hold))
    return FormationSwitch(tuple(steps))


def _optional_formation(sec: Section, key: str, base: FormationSpec) -> FormationSpec | None:
    if not sec.has(key):
        sec.raw(key, None)
        return None
    return formation_spec(sec.sub(key), base)


def _remove_uav(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    uav = sec.text("uav", None) if sec.has("uav") else None
    sec.raw("uav", None)
    return RemoveUav(
        uav=uav,
        after=sec.number("after", timing.first_hold, minimum=0.0),
        hold=sec.number("hold", timing.hold, minimum=0.0),
        formation=_optional_formation(sec, "formation", formation),
    )


def _add_uav(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    uid = sec.text("id")
    if not uid.strip():
        raise sec.error("id", "must not be empty")
    return AddUav(
        id=uid,
        start=_point3(sec, "start", arena),
        after=sec.number("after", timing.first_hold, minimum=0.0),
        hold=sec.number("hold", timing.hold, minimum=0.0),
        formation=_optional_formation(sec, "formation", formation),
    )


def _rotation(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    point = sec.vector("point", (2,))
    angle = sec.number("angle")
    if angle == 0:
        raise sec.error("angle", "must not be 0 (degrees, counter-clockwise positive)")
    return Rotation(
        point=(point[0], point[1]),
        angle=math.radians(angle),
        duration=sec.number("duration", positive=True),
        mode=sec.choice("mode", ("steps", "arc"), "steps"),
        hold=sec.number("hold", 3.0, minimum=0.0),
    )


def _split_merge(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    items = sec.items("groups")
    if len(items) != 2:
        raise sec.error("groups", f"must list exactly two groups, got {len(items)}")
    groups: list[SplitGroup] = []
    for i, item in enumerate(items):
        sub = Section(sec.ctx, join(sec.at("groups"), i), item)
        n = sub.integer("n", minimum=1)
        point = sub.vector("point", (2,))
        if sub.has("center"):
            raise sub.error("center", "is given by `point` for a group")
        spec = formation_spec(sub, formation, require_kind=True)
        groups.append(SplitGroup(_with_center(spec, point), n))
    merged = _optional_formation(sec, "merged", formation) or formation
    axis = math.radians(sec.number("axis")) if sec.has("axis") else None
    sec.raw("axis", None)
    return SplitMerge(
        groups=(groups[0], groups[1]),
        merged=merged,
        axis=axis,
        hold=sec.number("hold", timing.hold, minimum=0.0),
    )


def _with_center(spec: FormationSpec, point: tuple[float, ...]) -> FormationSpec:
    return replace(spec, center=(point[0], point[1]))


def _trajectory(sec: Section, formation: FormationSpec, timing: Timing, arena: Arena) -> Task:
    path = sec.choice("path", ("circle", "figure8", "waypoints"))
    center = sec.vector("center", (2,), None) if sec.has("center") else None
    sec.raw("center", None)
    waypoints: tuple[tuple[float, float], ...] = ()
    if path == "waypoints":
        items = sec.items("waypoints", min_len=2)
        pairs = [_item_vector(sec, "waypoints", i, v, (2,)) for i, v in enumerate(items)]
        waypoints = tuple((float(x), float(y)) for x, y, *_ in pairs)
    else:
        sec.raw("waypoints", None)
        if sec.has("waypoints"):
            raise sec.error("waypoints", f"is only used with path: waypoints, not {path}")
    size = sec.vector("size", (2,), [0.8, 0.5])
    if min(size) <= 0:
        raise sec.error("size", f"must be two positive half extents, got {list(size)}")
    return TrajectoryTask(
        path=path,
        speed=sec.number("speed", positive=True),
        center=(center[0], center[1]) if center is not None else None,
        radius=sec.number("radius", 0.5, positive=True),
        size=(size[0], size[1]),
        waypoints=waypoints,
        laps=sec.integer("laps", 1, minimum=1, maximum=MAX_LAPS),
        clockwise=sec.boolean("clockwise", False),
        hold=sec.number("hold", timing.hold, minimum=0.0),
        chord=sec.number("chord", 0.05, positive=True),
    )


def _solver(top: Section) -> SolverSpec:
    raw = top.raw("solver", {})
    if isinstance(raw, str):
        if raw not in SOLVERS:
            raise top.error("solver", f"must be one of {', '.join(SOLVERS)}, got {describe(raw)}")
        return SolverSpec(name=raw)
    sec = Section(top.ctx, "solver", raw)
    options = sec.raw("options", {})
    if not isinstance(options, Mapping):
        raise sec.error("options", f"must be a mapping of solver options, got {describe(options)}")
    out = SolverSpec(
        name=sec.choice("name", SOLVERS, "auto"),
        seed=sec.integer("seed", 0, minimum=0),
        options=dict(options),
    )
    sec.done()
    return out


def _monitor(sec: Section) -> Monitor:
    d = Monitor()
    out = Monitor(
        cp=sec.number("cp", d.cp, positive=True),
        sm=sec.number("sm", d.sm, positive=True),
        telemetry_timeout=sec.number("telemetry_timeout", d.telemetry_timeout, positive=True),
        deviation_time=sec.number("deviation_time", d.deviation_time, positive=True),
        on_removal=sec.choice("on_removal", ("hold", "reform"), d.on_removal),
        cp_window=sec.number("cp_window", d.cp_window, positive=True),
        corrector=sec.choice("corrector", ("predictive", "push", "off"), d.corrector),
        deviation_allowance=sec.number("deviation_allowance", d.deviation_allowance, positive=True),
    )
    sec.done()
    return out


def _faults(top: Section, arena: Arena) -> tuple[Fault, ...]:
    out: list[Fault] = []
    for i, item in enumerate(top.items("faults", [])):
        sec = Section(top.ctx, join("faults", i), item)
        at = sec.number("at", minimum=0.0)
        uav = sec.text("uav")
        kind = sec.choice("kind", FAULT_KINDS)
        if kind == "carry_away":
            to = _point3(sec, "to", arena)
            speed = sec.number("speed", positive=True) if sec.has("speed") else None
            fault = Fault(at, uav, kind, to=to, speed=speed)
        elif kind == "gust":
            ax, ay, az = sec.vector("accel", (3,))
            duration = sec.number("duration", positive=True)
            fault = Fault(at, uav, kind, accel=(ax, ay, az), duration=duration)
        elif kind == "mute":
            fault = Fault(at, uav, kind, duration=sec.number("duration", positive=True))
        elif kind == "slow":
            cap = sec.number("speed", positive=True)
            lasting = sec.number("duration", positive=True) if sec.has("duration") else None
            fault = Fault(at, uav, kind, speed=cap, duration=lasting)
        elif kind == "add":
            fault = Fault(at, uav, kind, pos=_point3(sec, "pos", arena))
        else:
            fault = Fault(at, uav, kind)
        sec.done()
        out.append(fault)
    return tuple(out)
