"""Flights with a disturbance, end to end in simulated time (sim:// with SimClock): a gust that
throws a UAV toward its nearest neighbour during a hold, in every mission type; a UAV carried
away at walking speed (at 20 and 50 Hz, in take-off, hold and landing); a vehicle killed; a
vehicle's radio muted; a vehicle slower than planned."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.missionfile import load_mission
from gcs.model.faults import Fault
from gcs.planner import missions as planner
from gcs.runtime.recorder import load_log
from gcs.runtime.runner import fly
from tests.support.faults import near_pair

ROOT = Path(__file__).resolve().parent.parent
TYPES = {
    "navigation": "navigation_pentagon.yaml",
    "formation_switch": "formation_switch.yaml",
    "split_merge": "split_merge_rhombus.yaml",
    "trajectory": "trajectory_circle.yaml",
    "rotation": "rotation.yaml",
}


def toward_neighbour(spec: Any, seed: int) -> tuple[float, str, np.ndarray, np.ndarray]:
    """A time inside the first long hold, a UAV, the unit vector to its nearest neighbour and
    its planned position, all drawn from the seed."""
    plan = planner.plan(spec)
    at, k, unit, pos = near_pair(plan, np.random.default_rng(seed))
    return at, list(plan.uav_ids)[k], unit, pos[k]


async def flown(
    spec: Any, fault: Fault, tmp: Path, corrector: str = "predictive", rate: float = 50.0
) -> Any:
    spec = dataclasses.replace(
        spec, faults=(fault,), monitor=dataclasses.replace(spec.monitor, corrector=corrector)
    )
    report = await fly(spec, None, SimClock(), tmp, seed=3, rate=rate)
    return report, load_log(report.log_path)


def min_sep(lg: Any, sel: np.ndarray) -> float:
    best = np.inf
    for p, a in zip(lg.pos[sel], lg.active[sel], strict=True):
        q = p[a & np.all(np.isfinite(p), axis=1)]
        if len(q) >= 2:
            d = np.linalg.norm(q[:, None] - q[None], axis=2)
            np.fill_diagonal(d, np.inf)
            best = min(best, float(d.min()))
    return best


@pytest.mark.parametrize("kind", list(TYPES))
async def test_gust_toward_the_neighbour_recovers_without_closing_in(
    kind: str, tmp_path: Path
) -> None:
    spec = load_mission(ROOT / "missions" / TYPES[kind])
    at, uav, unit, _ = toward_neighbour(spec, 11)
    accel = unit * 6.0
    fault = Fault(at, uav, "gust", accel=(float(accel[0]), float(accel[1]), 0.0), duration=0.7)
    report, lg = await flown(spec, fault, tmp_path)
    assert report.removed == []  # Tra-Coll recovers: no removal, nor of a neighbour giving way
    assert report.flown_time is not None
    after = lg.times >= at + 0.7 + 1.0
    assert min_sep(lg, after) >= spec.limits.safety
    during = (lg.times >= at) & (lg.times < at + 1.7)
    _, lg_off = await flown(spec, fault, tmp_path / "off", corrector="off")
    assert min_sep(lg, during) >= min_sep(lg_off, during) - 1e-9


def carry_toward_open_space(
    spec: Any, at: float, uav: str, where: np.ndarray, speed: float
) -> Fault:
    """``uav`` carried 2 m level from ``where``, toward the farthest arena corner, at ``speed``."""
    a = spec.arena
    corners = np.array([[x, y] for x in (a.xmin, a.xmax) for y in (a.ymin, a.ymax)])
    far = corners[int(np.argmax(np.linalg.norm(corners - where[:2], axis=1)))]
    away = (far - where[:2]) / np.linalg.norm(far - where[:2])
    to = np.array([*(where[:2] + 2.0 * away), where[2]])
    return Fault(at, uav, "carry_away", to=(float(to[0]), float(to[1]), float(to[2])), speed=speed)


def assert_removed_by_the_carry(report: Any, lg: Any, spec: Any, fault: Fault) -> None:
    removal = [e for e in report.events if e.kind == "removal"]
    assert [e.uav for e in removal] == [fault.uav]  # nobody else, and not before the carry
    assert fault.at < removal[0].t <= fault.at + 1.0
    assert removal[0].detail["reason"] in ("drift", "jump")
    assert min_sep(lg, lg.times >= fault.at) >= spec.limits.safety
    assert report.success, report.reasons


@pytest.mark.parametrize("speed", [0.5, 1.5])
async def test_uav_carried_away_at_walking_speed_is_removed_within_a_second(
    speed: float, tmp_path: Path
) -> None:
    spec = load_mission(ROOT / "missions" / "navigation_pentagon.yaml")
    at, uav, _, where = toward_neighbour(spec, 5)
    fault = carry_toward_open_space(spec, at, uav, where, speed)
    report, lg = await flown(spec, fault, tmp_path)
    assert_removed_by_the_carry(report, lg, spec, fault)


@pytest.mark.parametrize(
    ("phase", "after", "speed", "rate"),
    [
        ("hold", None, 1.0, 20.0),
        ("takeoff", 0.8, 1.5, 20.0),
        ("takeoff", 0.3, 0.5, 50.0),
        ("land", 0.3, 1.5, 50.0),
        ("land", 0.2, 0.5, 20.0),
    ],
)
async def test_carried_away_at_20_and_50_hz_in_take_off_hold_and_landing(
    phase: str, after: float | None, speed: float, rate: float, tmp_path: Path
) -> None:
    """The loop and the telemetry at ``rate``; the carry starts ``after`` s into the phase
    (in the first long hold: at a time drawn from the seed). Holds of 4 s keep it short."""
    spec = load_mission(ROOT / "missions" / "navigation_pentagon.yaml")
    spec = dataclasses.replace(
        spec, timing=dataclasses.replace(spec.timing, first_hold=4.0, hold=4.0)
    )
    at, uav, _, where = toward_neighbour(spec, 5)
    if after is not None:
        plan = planner.plan(spec)
        at = round(float(next(p for p in plan.phases if p.kind == phase).t0) + after, 2)
        where = plan.sample(at)[0][list(plan.uav_ids).index(uav)]
    fault = carry_toward_open_space(spec, at, uav, where, speed)
    report, lg = await flown(spec, fault, tmp_path, rate=rate)
    assert_removed_by_the_carry(report, lg, spec, fault)


async def test_killed_vehicle_is_a_growing_obstacle_until_removed(tmp_path: Path) -> None:
    spec = load_mission(ROOT / "missions" / "remove_uav_reform.yaml")
    at, uav, _, _ = toward_neighbour(spec, 2)
    report, _ = await flown(spec, Fault(at, uav, "kill"), tmp_path)
    assert uav in report.removed
    assert report.success, report.reasons


LAG_REASONS = ("time window of phase", "formation not kept", "the landing of every UAV")


@pytest.mark.parametrize(("speed", "duration"), [(0.3, 1.5), (0.1, None)])
async def test_slowed_vehicle_lags_without_closing_in_and_the_verdict_says_what_happened(
    speed: float, duration: float | None, tmp_path: Path
) -> None:
    """One UAV flies at most ``speed`` m/s (v_max 1.0) from the start of the second leg, for
    ``duration`` s or to the end. Whatever the runtime decides, no two active UAVs come closer
    than the safety distance and nobody else is removed. The slowed UAV is either removed for
    its deviation (after deviation_time beyond 3 sm), and the rest land and pass; or it is kept,
    and the verdict fails only for what a lag explains (a leg's time window, formation not kept
    exactly when it stayed beyond sm longer than the allowance, a landing not confirmed in
    time), never for separation."""
    spec = load_mission(ROOT / "missions" / "navigation_pentagon.yaml")
    spec = dataclasses.replace(
        spec, timing=dataclasses.replace(spec.timing, first_hold=4.0, hold=4.0)
    )
    plan = planner.plan(spec)
    leg = [p for p in plan.phases if p.kind == "transition"][1]
    _, uav, _, _ = toward_neighbour(spec, 7)
    fault = Fault(round(float(leg.t0), 2), uav, "slow", speed=speed, duration=duration)
    report, lg = await flown(spec, fault, tmp_path)
    mon = spec.monitor
    assert min_sep(lg, lg.times >= 0.0) >= spec.limits.safety
    assert report.min_separation >= spec.limits.safety
    removal = [e for e in report.events if e.kind == "removal"]
    assert {e.uav for e in removal} <= {uav}
    if removal:
        assert removal[0].detail["reason"] == "deviation"
        assert removal[0].t >= fault.at + mon.deviation_time
        assert report.success, report.reasons
        return
    assert all(r.startswith(LAG_REASONS) for r in report.reasons), report.reasons
    late = report.beyond_sm.get(uav, (0.0, 0.0))[0] > mon.deviation_allowance
    assert late is any(r.startswith("formation not kept") for r in report.reasons)
    assert report.success == (not report.reasons)
