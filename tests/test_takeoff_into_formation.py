"""Take-off into formation: each UAV flies from its pad straight into its slot, and the jury's
window (pads to formed swarm, within ``timing.takeoff``) is the one judged.

The expected legs are computed here from the mission's own numbers (pads, the reference points
of the formation, the phase's assignment, the trapezoid law), not taken from the planner.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.links.loopback import LoopbackLink
from gcs.missionfile import MissionError, parse_mission
from gcs.model.mission import MissionSpec
from gcs.planner.formations import reference_points
from gcs.planner.missions import plan, replan
from gcs.runtime.report import FlightReport
from gcs.runtime.runner import fly

PADS = [(0.9, 0.9), (1.75, 0.8), (2.6, 0.9), (0.8, 1.75), (2.7, 1.75)]
NAV = (
    "type: navigation\nfleet:\n"
    + "".join(f"  - {{id: cf{k + 1}, start: [{x}, {y}, 0.0]}}\n" for k, (x, y) in enumerate(PADS))
    + """\
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
timing: {first_hold: 2, hold: 2}
navigation: {landmarks: [[2.3, 2.3]]}
"""
)


def trapezoid_time(d: float, v: float = 1.0, a: float = 1.0) -> float:
    return d / v + v / a if d >= v * v / a else 2.0 * math.sqrt(d / a)


def spec_of(text: str = NAV) -> MissionSpec:
    return parse_mission(text, source="m.yaml")


def test_the_take_off_flies_each_pad_straight_to_its_slot() -> None:
    p = plan(spec_of())
    names = [ph.name for ph in p.phases]
    assert names[:3] == ["takeoff", "hold_start", "leg_1"] and "form" not in names
    take = p.phases[0]
    assert take.kind == "takeoff" and take.into_formation and take.formation == "pentagon"
    assert take.limit == 3.0 and take.uavs == ("cf1", "cf2", "cf3", "cf4", "cf5")
    assert take.assignment is not None and sorted(take.assignment.values()) == [0, 1, 2, 3, 4]
    slots = reference_points("pentagon", 5, 1.0, (1.75, 1.75), 1.0, 0.0)
    pads = np.array([[x, y, 0.0] for x, y in PADS])
    goal = np.array([slots[take.assignment[f"cf{k + 1}"]] for k in range(5)])
    assert p.sample(take.t1)[0] == pytest.approx(goal)
    legs = np.linalg.norm(goal - pads, axis=1)
    assert take.duration == pytest.approx(trapezoid_time(float(legs.max())))
    assert take.duration <= 3.0  # the jury's window, met by the plan
    # halfway in time every UAV is halfway along its straight leg (one shared law)
    mid = p.sample(take.t0 + take.duration / 2)[0]
    assert mid == pytest.approx((pads + goal) / 2, abs=1e-9)
    assert p.checks.ok  # no pair closer than the safety distance on the way up


def test_climbing_first_keeps_the_climb_and_the_form_phase() -> None:
    p = plan(replace(spec_of(), takeoff_into_formation=False))
    assert [ph.name for ph in p.phases[:3]] == ["takeoff", "form", "hold_start"]
    take, form = p.phases[0], p.phases[1]
    assert not take.into_formation and take.formation is None
    assert take.duration == pytest.approx(trapezoid_time(1.0))  # 1 m straight up
    start = p.sample(take.t1)[0]
    assert start[:, :2] == pytest.approx(np.array(PADS)) and start[:, 2] == pytest.approx(1.0)
    assert form.limit == 3.0 and form.kind == "transition"
    # into formation is quicker: the climb and the forming share one leg
    assert plan(spec_of()).phases[0].t1 < form.t1


def test_a_pad_the_take_off_limit_cannot_bring_to_a_slot_is_refused_before_planning() -> None:
    # 2.5 s reach 1.5 m (1 s ramps at v_max = a_max = 1); cf5's nearest slot is 1.8 m away
    far = NAV.replace("[2.7, 1.75, 0.0]", "[3.4, 3.4, 0.0]").replace(
        "timing: {first_hold: 2,", "timing: {takeoff: 2.5, first_hold: 2,"
    )
    with pytest.raises(MissionError) as err:
        spec_of(far)
    msg = str(err.value)
    assert "m.yaml line 7: fleet[4].start of cf5" in msg, msg
    assert "more than the 1.50 m that v_max 1 m/s and a_max 1 m/s^2 allow within the 2.5 s" in msg
    assert "take-off limit (timing.takeoff, from the pads to the formed swarm)" in msg
    # the same pad with a take-off limit that allows it
    longer = far.replace("takeoff: 2.5", "takeoff: 4.0")
    assert plan(spec_of(longer)).phases[0].duration <= 4.0


def test_a_take_off_interrupted_by_a_replan_re_forms_from_the_live_positions() -> None:
    spec = spec_of()
    p = plan(spec)
    t = p.phases[0].duration / 2
    pos = p.sample(t)[0]
    live = {f"cf{k + 1}": tuple(pos[k]) for k in range(5)}
    live["cf3"] = (pos[2][0] + 0.2, pos[2][1], pos[2][2])  # pushed off its leg
    members = ["cf1", "cf2", "cf3", "cf4", "cf5"]
    q = replan(spec, p, t, live, members)
    assert q.phases[0].name == "reform" and q.phases[1].name == "hold_start"
    # back to the slots the take-off was flying to, from where they are
    assert q.sample(q.phases[0].t1)[0] == pytest.approx(p.sample(p.phases[0].t1)[0])
    assert q.sample(t)[0][2] == pytest.approx(np.array(live["cf3"]))
    assert q.checks.ok


async def test_the_jury_window_is_judged_over_a_link_that_takes_off_by_setpoints() -> None:
    report = await fly(spec_of(), None, SimClock())
    assert report.success, report.reasons
    take = next(p for p in report.phases if p.name == "takeoff")
    assert take.met is True and take.limit == 3.0
    jury = report.takeoff_into_formation()
    assert jury is not None and jury <= 3.0
    assert not any(p.name == "form" for p in report.phases)
    line = next(s for s in report.summary() if "jury take-off" in s)
    assert "judged as the window takeoff" in line, line
    assert report.min_separation >= report.safety


async def test_vehicles_that_need_their_take_off_command_climb_then_form(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(LoopbackLink, "takes_off_by_setpoints", False)
    report = await fly(spec_of(), None, SimClock())
    assert report.success, report.reasons
    assert [p.name for p in report.phases[:2]] == ["takeoff", "form"]
    jury = report.takeoff_into_formation()
    assert jury is not None and jury > next(p for p in report.phases if p.name == "form").t0
    line = next(s for s in report.summary() if "jury take-off" in s)
    assert "not judged" in line, line


async def test_a_swarm_that_is_not_formed_within_the_take_off_limit_fails() -> None:
    # cf5 is slowed to 0.3 m/s from the start: its 1.6 m leg takes far beyond 3 s
    slow = NAV + "faults:\n  - {at: 0.0, uav: cf5, kind: slow, speed: 0.3}\n"
    report: FlightReport = await fly(spec_of(slow), None, SimClock())
    take = next(p for p in report.phases if p.name == "takeoff")
    assert take.met is False
    assert not report.success
    assert any("time window of phase takeoff missed" in r for r in report.reasons)
