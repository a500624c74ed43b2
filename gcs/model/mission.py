"""The mission spec: the seven mission types as frozen, validated values (no I/O).

``gcs.missionfile`` builds a ``MissionSpec`` from a YAML file and refuses anything that cannot be
planned; everything below the file layer (planner, runtime, station) works on these values.

Units inside a ``MissionSpec`` are SI with angles in radians; files give angles in degrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.model.faults import Fault
from gcs.model.kinematics import Kinematics, Model
from gcs.model.status import GROUND_Z
from gcs.model.types import Vec3

__all__ = [
    "MISSION_TYPES",
    "SOLVERS",
    "AddUav",
    "Arena",
    "FormationSpec",
    "FormationSwitch",
    "Limits",
    "MissionSpec",
    "Monitor",
    "Navigation",
    "RemoveUav",
    "Rotation",
    "SolverSpec",
    "SplitGroup",
    "SplitMerge",
    "SwitchStep",
    "Timing",
    "TrajectoryTask",
    "UavStart",
]

MISSION_TYPES: tuple[str, ...] = (
    "navigation",
    "formation_switch",
    "remove_uav",
    "add_uav",
    "rotation",
    "split_merge",
    "trajectory",
)

# The assignment solvers a mission may name (gcs.planner.assignment implements each).
SOLVERS: tuple[str, ...] = ("auto", "fca-sa", "bottleneck", "hungarian", "lexicographic")


@dataclass(frozen=True)
class Arena:
    """The flight volume (default: the competition's 3.5 x 3.5 x 2 m, origin at a corner)."""

    xmin: float = 0.0
    xmax: float = 3.5
    ymin: float = 0.0
    ymax: float = 3.5
    zmin: float = 0.0
    zmax: float = 2.0

    @property
    def lower(self) -> NDArray[np.float64]:
        return np.array([self.xmin, self.ymin, self.zmin])

    @property
    def upper(self) -> NDArray[np.float64]:
        return np.array([self.xmax, self.ymax, self.zmax])

    @property
    def center(self) -> tuple[float, float]:
        return (self.xmin + self.xmax) / 2.0, (self.ymin + self.ymax) / 2.0

    def contains(self, points: Any, tol: float = 1e-9) -> Any:
        """Whether each point (..., 3) is inside; a bool for one point, an array otherwise."""
        p = np.asarray(points, dtype=float)
        inside = np.all((p >= self.lower - tol) & (p <= self.upper + tol), axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    def holds_box(self, x: tuple[float, float], y: tuple[float, float], tol: float = 1e-9) -> bool:
        """Whether the rectangle x[0]..x[1], y[0]..y[1] lies inside the arena's floor plan."""
        return (
            x[0] >= self.xmin - tol
            and x[1] <= self.xmax + tol
            and y[0] >= self.ymin - tol
            and y[1] <= self.ymax + tol
        )

    def describe(self) -> str:
        return (
            f"x {self.xmin:g}..{self.xmax:g}, y {self.ymin:g}..{self.ymax:g}, "
            f"z {self.zmin:g}..{self.zmax:g}"
        )


@dataclass(frozen=True)
class Limits:
    """Vehicle limits: the kinematic model, the safety distance and the flight endurance."""

    model: str = "trapezoid"
    v_max: float = 1.0
    a_max: float = 1.0
    safety: float = 0.3
    endurance: float = 420.0

    @property
    def kinematics(self) -> Kinematics:
        model: Model = "constant" if self.model == "constant" else "trapezoid"
        return Kinematics(model=model, v_max=self.v_max, a_max=self.a_max)


@dataclass(frozen=True)
class UavStart:
    id: str
    start: Vec3


@dataclass(frozen=True)
class FormationSpec:
    """A formation placed in the arena; ``center`` None = chosen by validation."""

    kind: str
    spacing: float = 1.0
    altitude: float = 1.0
    center: tuple[float, float] | None = None
    yaw: float = 0.0  # radians (degrees in the file)
    # the kind's options (``formation_info(kind).options``) as sorted (name, value) pairs, e.g.
    # (("cols", 10), ("rows", 10)); ``points`` is a tuple of (x, y, z) offsets
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def kw(self) -> dict[str, Any]:
        """The options as keyword arguments of ``gcs.planner.formations`` functions."""
        return dict(self.options)

    def describe(self) -> str:
        """The kind with its shape options, for messages: ``grid (rows 10, cols 10)``."""
        shown = [
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in self.options
            if k != "points"
        ]
        return f"{self.kind} ({', '.join(shown)})" if shown else self.kind

    @property
    def placed(self) -> tuple[float, float]:
        """The centre once validation has placed the formation (ValueError before)."""
        if self.center is None:
            raise ValueError(f"the {self.kind} formation has no centre yet")
        return self.center


@dataclass(frozen=True)
class Timing:
    """The jury's time limits and holds (paper 4.1)."""

    takeoff: float = 3.0  # limit of the vertical climb
    first_hold: float = 15.0  # hold after the swarm formed
    hold: float = 20.0  # hold at each landmark / after each change
    leg: float = 3.0  # limit of every transition
    landing: float = 5.0  # limit of the landing (default per mission type: LANDING_LIMITS)


# The jury's landing limit per mission type where the paper gives one (4.1 navigation: "the
# landing phase will take 5 seconds"; 4.2 formation switch: "descend within 3 seconds"); the
# other types name none and keep the navigation's 5 s.
LANDING_LIMITS: Mapping[str, float] = {"navigation": 5.0, "formation_switch": 3.0}


@dataclass(frozen=True)
class Monitor:
    """Run-time monitoring (paper Table 2 removal detector, Tra-Coll)."""

    cp: float = 0.5  # jump between consecutive x or y samples that marks a removal (m)
    sm: float = 0.3  # deviation from the reference that triggers a correction (m)
    telemetry_timeout: float = 1.0  # s without telemetry -> removed
    deviation_time: float = 2.0  # s of deviation beyond sm -> removed
    on_removal: str = "hold"  # "hold" (the rest keep their slots) or "reform" (n - 1)
    cp_window: float = 0.5  # s over which the coordinate change cp is measured
    corrector: str = "predictive"  # "predictive" (CBF filter), "push" (pairs pushed), "off"
    deviation_allowance: float = 3.0  # s an active UAV may stay beyond sm before the flight fails


@dataclass(frozen=True)
class SolverSpec:
    name: str = "auto"
    seed: int = 0
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Navigation:
    landmarks: tuple[tuple[float, float, float | None], ...]  # centre x, y (and altitude)
    return_home: bool = True
    hold: float | None = None  # hold at each landmark (default timing.hold)


@dataclass(frozen=True)
class SwitchStep:
    formation: FormationSpec
    hold: float


@dataclass(frozen=True)
class FormationSwitch:
    sequence: tuple[SwitchStep, ...]


@dataclass(frozen=True)
class RemoveUav:
    uav: str | None  # None: removed "when detected" at run time (not in the plan)
    after: float  # s of formation hold before the UAV leaves
    hold: float  # s the rest hold afterwards
    formation: FormationSpec | None = None  # formation for n - 1 when monitor.on_removal=reform


@dataclass(frozen=True)
class AddUav:
    id: str
    start: Vec3
    after: float  # s of formation hold before it takes off and joins
    hold: float
    formation: FormationSpec | None = None  # formation for n + 1 (default: the same kind)


@dataclass(frozen=True)
class Rotation:
    point: tuple[float, float]  # intermediate point (formation centre) where the swarm turns
    angle: float  # radians, counter-clockwise positive
    duration: float
    mode: str = "steps"  # "steps" (1-degree steps, paper Table 5) | "arc" (smooth arc)
    hold: float = 3.0


@dataclass(frozen=True)
class SplitGroup:
    formation: FormationSpec  # center = the group's intermediate point
    n: int


@dataclass(frozen=True)
class SplitMerge:
    groups: tuple[SplitGroup, SplitGroup]
    merged: FormationSpec
    axis: float | None = None  # the M axis (radians); None: from group 0's point to group 1's
    hold: float = 5.0


@dataclass(frozen=True)
class TrajectoryTask:
    path: str  # "circle" | "figure8" | "waypoints"
    speed: float
    center: tuple[float, float] | None = None
    radius: float = 0.5
    size: tuple[float, float] = (0.8, 0.5)  # figure-eight half extents (x, y)
    waypoints: tuple[tuple[float, float], ...] = ()
    laps: int = 1
    clockwise: bool = False
    hold: float = 5.0
    chord: float = 0.05  # length of the straight pieces that approximate curves (m)


Task = Navigation | FormationSwitch | RemoveUav | AddUav | Rotation | SplitMerge | TrajectoryTask


@dataclass(frozen=True)
class MissionSpec:
    type: str
    arena: Arena
    limits: Limits
    fleet: tuple[UavStart, ...]
    formation: FormationSpec
    timing: Timing
    task: Task
    solver: SolverSpec = SolverSpec()
    monitor: Monitor = Monitor()
    faults: tuple[Fault, ...] = ()
    name: str = ""
    description: str = ""
    source: str = "<inline>"
    # How the swarm leaves the pads (not a file key: what the fleet's vehicles can do decides).
    # True: each UAV flies from its pad straight into its slot, one 3-D leg streamed from the
    # ground, judged from the pads to the formed swarm against timing.takeoff (the jury's
    # take-off, paper 4.1). False: a vertical climb by the autopilot's take-off command
    # (timing.takeoff), then forming (timing.leg), for vehicles that need that command.
    takeoff_into_formation: bool = True

    @property
    def ids(self) -> tuple[str, ...]:
        """Ids of the initial fleet, in file order."""
        return tuple(u.id for u in self.fleet)

    @property
    def joiner(self) -> AddUav | None:
        """The UAV an ``add_uav`` mission takes in (None for the other types)."""
        return self.task if isinstance(self.task, AddUav) else None

    @property
    def uav_ids(self) -> tuple[str, ...]:
        """Ids of every UAV of the plan: the fleet, then a joining UAV."""
        if isinstance(self.task, AddUav):
            return (*self.ids, self.task.id)
        return self.ids

    @property
    def starts(self) -> NDArray[np.float64]:
        """(n, 3) start positions of ``uav_ids``."""
        pts = [u.start for u in self.fleet]
        if isinstance(self.task, AddUav):
            pts.append(self.task.start)
        return np.array(pts, dtype=float).reshape(-1, 3)

    @property
    def n(self) -> int:
        return len(self.fleet)

    @property
    def seed(self) -> int:
        return self.solver.seed

    @property
    def kinematics(self) -> Kinematics:
        return self.limits.kinematics

    def on_ground(self, z: float) -> bool:
        return z - self.arena.zmin < GROUND_Z
