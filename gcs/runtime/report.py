"""The flight report: planned vs flown, separation, deviation, time windows, events, verdict.

``make_report(spec, loop_result)`` judges a flight: it fails when a phase's time window was
missed, two flying UAVs came closer than the safety distance, a failsafe fired, the landing of
every UAV was not confirmed, or a link command failed. ``FlightReport.summary()`` gives the
report as text lines, ``to_json()`` as plain JSON data.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.model.events import NOTABLE, EventKind
from gcs.model.types import Event
from gcs.runtime.loop import LoopResult
from gcs.runtime.metrics import PhaseRecord
from gcs.runtime.recorder import to_jsonable


@dataclass
class FlightReport:
    """Planned vs flown: times, separation, deviation, events, and whether the mission passed."""

    mission: str
    mission_type: str
    uavs: tuple[str, ...]
    planned_time: float  # makespan of the plan flown from the start
    final_planned_time: float  # makespan after run-time re-plans
    flown_time: float | None  # mission time the last UAV landed (None: never confirmed)
    safety: float
    min_separation: float
    min_separation_at: tuple[float, str, str] | None
    sm: float
    max_deviation: float
    max_deviation_at: tuple[float, str] | None
    deviation_by_uav: dict[str, float]
    phases: list[PhaseRecord]
    events: list[Event]
    removed: list[str]
    joined: list[str]
    failsafe: str | None
    success: bool
    reasons: list[str]
    ticks: int
    overruns: int
    jitter_p50: float
    jitter_p99: float
    log_path: Path | None = None
    log_degraded: str | None = None  # why the flight log stopped early (disk full ...)
    extra: dict[str, Any] = field(default_factory=dict)
    # separation for pairs with a possibly stale position (a silent UAV's last sample)
    min_separation_stale: float = float("inf")
    min_separation_stale_at: tuple[float, str, str] | None = None
    max_deviation_removed: float = 0.0  # over the UAVs removed during the flight
    max_deviation_removed_at: tuple[float, str] | None = None
    beyond_sm: dict[str, tuple[float, float]] = field(default_factory=dict)
    deviation_allowance: float | None = None

    def takeoff_into_formation(self) -> float | None:
        """Seconds from the start of the first take-off to the first formation reached, as the
        paper's jury counts take-off (section 4.1): the take-off's own goal when it took off
        into formation, else the ``form`` phase's (climb, then form)."""
        take = next((p for p in self.phases if p.kind == "takeoff"), None)
        form = next((p for p in self.phases if p.name == "form"), None)
        if take is not None and form is None:
            form = take  # took off into formation: one window, judged
        if take is None or form is None or form.reached is None:
            return None
        return form.reached - take.t0

    def events_of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["events"] = [dataclasses.asdict(e) for e in self.events]
        out["phases"] = [{**dataclasses.asdict(p), "flown": p.flown} for p in self.phases]
        doc: dict[str, Any] = to_jsonable(out, "report")
        return doc

    def summary(self) -> list[str]:
        """The report as lines of text (for ``gcs fly``)."""
        flown = "not confirmed" if self.flown_time is None else f"{self.flown_time:.2f} s"
        lines = [
            f"mission {self.mission} ({self.mission_type}, {len(self.uavs)} UAVs): "
            + ("PASSED" if self.success else "FAILED"),
            f"  mission time   planned {self.planned_time:.2f} s"
            + (
                f" (re-planned {self.final_planned_time:.2f} s)"
                if abs(self.final_planned_time - self.planned_time) > 1e-6
                else ""
            )
            + f", flown {flown}",
        ]
        if self.min_separation_at is not None:
            t, a, b = self.min_separation_at
            lines.append(
                f"  min separation {self.min_separation:.3f} m ({a}-{b} at t = {t:.2f} s),"
                f" safety {self.safety:g} m"
            )
        if self.min_separation_stale_at is not None:
            t, a, b = self.min_separation_stale_at
            lines.append(
                f"  min separation {self.min_separation_stale:.3f} m ({a}-{b} at t = {t:.2f} s)"
                " with a possibly stale position (not measured)"
            )
        if self.max_deviation_at is not None:
            t, u = self.max_deviation_at
            lines.append(
                f"  max deviation  {self.max_deviation:.3f} m ({u} at t = {t:.2f} s),"
                f" sm {self.sm:g} m, UAVs that stayed in the swarm"
            )
        if self.max_deviation_removed_at is not None:
            t, u = self.max_deviation_removed_at
            lines.append(
                f"  max deviation  {self.max_deviation_removed:.3f} m ({u} at t = {t:.2f} s)"
                f" of the {len(set(self.removed))} UAVs removed"
            )
        lines.append(
            f"  control loop   {self.ticks} ticks, {self.overruns} overruns, jitter p50"
            f" {self.jitter_p50 * 1e3:.2f} ms p99 {self.jitter_p99 * 1e3:.2f} ms"
        )
        for p in self.phases:
            if p.limit is None and p.met is None:
                continue
            flown_p = "-" if p.flown is None else f"{p.flown:.2f} s"
            verdict = {True: "ok", False: "MISSED", None: "-"}[p.met]
            lines.append(
                f"  window {p.name:<18} limit {p.limit if p.limit is not None else '-'}"
                f" s, reached after {flown_p}: {verdict}"
            )
        jury = self.takeoff_into_formation()
        if jury is not None:
            climbed = any(p.name == "form" for p in self.phases)
            how = (
                "not judged: these vehicles climb on their take-off command, then form; judged"
                " as the windows takeoff and form"
                if climbed
                else "judged as the window takeoff"
            )
            lines.append(f"  jury take-off  pads to formed swarm {jury:.2f} s ({how})")
        for e in self.events:
            if e.kind in NOTABLE:
                what = e.detail.get("reason") or e.detail.get("kind") or ""
                lines.append(f"  t = {e.t:7.2f} s  {e.kind:<14} {e.uav or ''} {what}".rstrip())
        for r in self.reasons:
            lines.append(f"  failure: {r}")
        if self.log_path is not None:
            lines.append(f"  flight log     {self.log_path}")
        if self.log_degraded:
            lines.append(f"  log degraded   {self.log_degraded}")
        return lines


def make_report(
    spec: Any, r: LoopResult, log_path: Path | None = None, error: str | None = None
) -> FlightReport:
    safety = float(spec.limits.safety)
    reasons: list[str] = []
    for p in r.phases:
        if p.met is False:
            reasons.append(f"time window of phase {p.name} missed (limit {p.limit:g} s)")
    if r.min_separation < safety and r.min_separation_at is not None:
        t, a, b = r.min_separation_at
        reasons.append(
            f"collision risk: {a} and {b} came {r.min_separation:.3f} m apart at t = {t:.2f} s"
            f" (safety {safety:g} m)"
        )
    allowance = getattr(spec.monitor, "deviation_allowance", None)
    removed = set(r.ever_removed or r.removed)
    beyond = {u: v for u, v in (r.beyond_sm or {}).items() if u not in removed}
    if allowance is not None:
        late = {u: v for u, v in beyond.items() if v[0] > allowance}
        if late:
            u, (dur, t0) = max(late.items(), key=lambda kv: kv[1][0])
            reasons.append(
                f"formation not kept: {len(late)} UAV(s) stayed beyond sm"
                f" ({float(spec.monitor.sm):g} m) longer than {allowance:g} s, {u} for"
                f" {dur:.2f} s from t = {t0:.2f} s"
            )
    uavs = tuple(r.plan.uav_ids) if r.plan is not None else tuple(spec.uav_ids)
    if uavs and removed >= set(uavs):
        reasons.append(f"the swarm was lost: all {len(uavs)} UAVs were removed")
    if r.failsafe is not None:
        reasons.append(f"failsafe: {r.failsafe}")
    if not r.completed:
        reasons.append("the landing of every UAV was not confirmed")
    for e in r.events:
        if e.kind == EventKind.COMMAND_FAILED:
            reasons.append(f"command failed: {e.detail.get('command')}: {e.detail.get('error')}")
        elif e.kind == EventKind.FLEET_CRASHED:
            reasons.append(f"link crashed: {e.detail.get('error')}")
        elif e.kind in (EventKind.STOP, EventKind.ESTOP):
            reasons.append(f"the mission was ended early ({e.kind}: {e.detail.get('reason')})")
    if error:
        reasons.append(error)
    stats = r.stats
    dev_removed, dev_removed_at = r.max_deviation_removed
    return FlightReport(
        mission=spec.name or Path(spec.source).stem,
        mission_type=spec.type,
        uavs=uavs,
        planned_time=r.planned_makespan,
        final_planned_time=r.final_makespan,
        flown_time=r.touchdown,
        safety=safety,
        min_separation=r.min_separation,
        min_separation_at=r.min_separation_at,
        sm=float(spec.monitor.sm),
        max_deviation=r.max_deviation,
        max_deviation_at=r.max_deviation_at,
        deviation_by_uav=r.deviation_by_uav,
        phases=r.phases,
        events=r.events,
        removed=r.removed,
        joined=r.joined,
        failsafe=r.failsafe,
        success=not reasons,
        reasons=reasons,
        ticks=stats.ticks,
        overruns=stats.overruns,
        jitter_p50=stats.percentile(50),
        jitter_p99=stats.percentile(99),
        log_path=log_path,
        min_separation_stale=r.min_separation_stale,
        min_separation_stale_at=r.min_separation_stale_at,
        max_deviation_removed=dev_removed,
        max_deviation_removed_at=dev_removed_at,
        beyond_sm=beyond,
        deviation_allowance=allowance,
    )
