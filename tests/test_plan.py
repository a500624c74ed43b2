"""Plans of every mission type on hand-checkable cases (the paper's constant-speed model).

Common setup: three UAVs a, b, c and a line formation (points along y, spacing 1 m) centred at
(1.75, 1.75) at 1 m: slots y = 0.75, 1.75, 2.75 at x = 1.75. The UAVs start on the ground
0.5 m west of their slots, so with v = 1 m/s: take-off 1 m = 1 s, forming 0.5 m = 0.5 s,
landing 1 s. These hand cases climb first and then form (``takeoff_into_formation`` False, what
vehicles that leave the ground on their take-off command fly); the default take-off into
formation has its own cases in tests/test_takeoff_into_formation.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from gcs.missionfile import parse_mission
from gcs.model.mission import MissionSpec
from gcs.planner.missions import plan
from gcs.planner.timeline import Plan

CONST = "limits: {model: constant, v_max: 1.0}\n"
FLEET3 = """\
fleet:
  - {id: a, start: [1.25, 0.75, 0.0]}
  - {id: b, start: [1.25, 1.75, 0.0]}
  - {id: c, start: [1.25, 2.75, 0.0]}
"""
LINE = "formation: {kind: line, spacing: 1.0, center: [1.75, 1.75]}\n"


def climbing(spec: MissionSpec) -> MissionSpec:
    return replace(spec, takeoff_into_formation=False)


def mission(kind: str, body: str, fleet: str = FLEET3, extra: str = "") -> MissionSpec:
    return climbing(parse_mission(f"type: {kind}\n{CONST}{fleet}{LINE}{extra}{body}"))


def durations(p: Plan) -> dict[str, float]:
    return {ph.name: ph.duration for ph in p.phases}


def assert_sum_of_stages(p: Plan) -> None:
    totals = [sum(v.values()) for v in p.stage_times.values()]
    assert p.makespan == pytest.approx(max(totals))
    assert p.makespan == pytest.approx(p.t_end)
    assert sum(ph.duration for ph in p.phases) == pytest.approx(p.t_end - p.t0)


def pos_at(p: Plan, t: float) -> np.ndarray:
    return p.sample(t)[0]


# -- navigation ---------------------------------------------------------------------------------


def test_navigation_makespan_is_the_sum_of_the_stages() -> None:
    spec = mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n")
    p = plan(spec)
    assert [ph.name for ph in p.phases] == [
        "takeoff", "form", "hold_start", "leg_1", "hold_1", "return", "hold_return", "land",
    ]  # fmt: skip
    expected = {
        "takeoff": 1.0, "form": 0.5, "hold_start": 15.0, "leg_1": 0.5, "hold_1": 20.0,
        "return": 0.5, "hold_return": 20.0, "land": 1.0,
    }  # fmt: skip
    assert durations(p) == pytest.approx(expected)
    assert p.makespan == pytest.approx(58.5)
    for uav in "abc":
        assert p.stage_times[uav] == pytest.approx(expected)
    assert_sum_of_stages(p)
    assert p.checks.ok, p.checks.failed()
    assert p.phases[0].kind == "takeoff" and p.phases[-1].kind == "land"
    # each UAV keeps its slot all along (paper: "each UAV remains in the same position")
    assert p.phases[1].assignment == {"a": 0, "b": 1, "c": 2}
    assert p.phases[4].assignment == {"a": 0, "b": 1, "c": 2}
    # at the landmark the line is centred on (2.25, 1.75)
    here = pos_at(p, 30.0)
    assert here[:, 0] == pytest.approx([2.25] * 3)
    assert here[:, 1] == pytest.approx([0.75, 1.75, 2.75])
    assert here[:, 2] == pytest.approx([1.0] * 3)


def test_navigation_with_the_trapezoid_model() -> None:
    text = f"type: navigation\n{FLEET3}{LINE}navigation: {{landmarks: [[2.25, 1.75]]}}\n"
    p = plan(climbing(parse_mission(text)))
    d = durations(p)
    # v_max = a_max = 1: legs shorter than 1 m fly a triangle profile, T = 2 sqrt(d / a)
    assert d["takeoff"] == pytest.approx(2.0)
    assert d["form"] == pytest.approx(2 * math.sqrt(0.5))
    assert d["leg_1"] == pytest.approx(2 * math.sqrt(0.5))
    assert d["land"] == pytest.approx(2.0)
    assert_sum_of_stages(p)
    # the reference starts and ends each leg at rest
    t0 = p.phases[3].t0
    assert np.abs(p.sample(t0 + 1e-9)[1]).max() < 1e-6
    assert np.abs(p.sample(p.phases[3].t1 - 1e-9)[1]).max() < 1e-6


def test_uavs_starting_in_the_air_skip_the_take_off() -> None:
    fleet = FLEET3.replace(", 0.0]}", ", 1.0]}").replace("1.25,", "1.75,")
    p = plan(mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n", fleet))
    assert p.phases[0].name == "takeoff" and p.phases[0].duration == 0.0
    assert p.phases[1].duration == 0.0  # already at the slots
    assert p.makespan == pytest.approx(58.5 - 1.5)
    assert p.phases[0].uavs == ()


def test_a_ground_start_climbs_while_an_airborne_one_holds() -> None:
    fleet = FLEET3.replace("[1.25, 2.75, 0.0]", "[1.75, 2.75, 1.0]")
    p = plan(mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n", fleet))
    assert p.phases[0].uavs == ("a", "b")
    mid = pos_at(p, 0.5)
    assert mid[:, 2] == pytest.approx([0.5, 0.5, 1.0])
    assert mid[2, :2] == pytest.approx([1.75, 2.75])


# -- formation switch ---------------------------------------------------------------------------


def test_formation_switch_hand_case() -> None:
    body = "formation_switch: {sequence: [{kind: line, spacing: 0.5, hold: 10}]}\n"
    p = plan(mission("formation_switch", body))
    expected = {
        "takeoff": 1.0, "form": 0.5, "hold_start": 15.0, "switch_1": 0.5, "hold_1": 10.0,
        "land": 1.0,
    }  # fmt: skip
    assert durations(p) == pytest.approx(expected)
    assert p.makespan == pytest.approx(28.0)
    assert_sum_of_stages(p)
    assert p.phases[3].assignment == {"a": 0, "b": 1, "c": 2}
    assert [a.phase for a in p.assignments] == ["form", "switch_1"]
    assert pos_at(p, 20.0)[:, 1] == pytest.approx([1.25, 1.75, 2.25])


# -- removal ------------------------------------------------------------------------------------


def test_removal_hold_keeps_the_others_slots() -> None:
    p = plan(mission("remove_uav", "remove_uav: {uav: c, after: 5, hold: 10}\n"))
    expected = {
        "takeoff": 1.0, "form": 0.5, "hold_start": 5.0, "remove": 1.0, "hold": 10.0, "land": 1.0,
    }  # fmt: skip
    assert durations(p) == pytest.approx(expected)
    assert p.stage_times["c"] == pytest.approx(
        {"takeoff": 1.0, "form": 0.5, "hold_start": 5.0, "remove": 1.0, "hold": 0.0, "land": 0.0}
    )
    assert sum(p.stage_times["a"].values()) == pytest.approx(18.5)
    assert p.makespan == pytest.approx(18.5)
    assert_sum_of_stages(p)
    remove = p.phases[3]
    assert remove.kind == "land" and remove.uavs == ("c",)
    before = pos_at(p, remove.t0)
    after = pos_at(p, p.phases[4].t1 - 0.01)
    assert after[:2] == pytest.approx(before[:2])  # a and b never move
    assert after[2] == pytest.approx([1.75, 2.75, 0.0])  # c landed where it was
    assert list(p.members_at(remove.t1 + 1.0)) == [True, True, False]
    assert p.phases[4].assignment == {"a": 0, "b": 1}
    assert p.checks.ok


def test_removal_reform_re_forms_for_n_minus_one() -> None:
    body = "remove_uav: {uav: b, after: 5, hold: 10}\nmonitor: {on_removal: reform}\n"
    p = plan(mission("remove_uav", body))
    d = durations(p)
    assert [ph.name for ph in p.phases][3:5] == ["remove", "reform"]
    assert d["reform"] == pytest.approx(0.5)  # a 0.75 -> 1.25, c 2.75 -> 2.25
    assert p.makespan == pytest.approx(19.0)
    assert_sum_of_stages(p)
    end = pos_at(p, p.phases[5].t0 + 1.0)
    assert end[[0, 2], 1] == pytest.approx([1.25, 2.25])
    assert p.assignments[-1].phase == "reform" and set(p.assignments[-1].slots.values()) == {
        "a",
        "c",
    }


def test_removal_when_detected_is_not_in_the_plan() -> None:
    p = plan(mission("remove_uav", "remove_uav: {after: 5, hold: 10}\n"))
    assert [ph.name for ph in p.phases] == ["takeoff", "form", "hold_start", "hold", "land"]
    assert all(p.members_at(10.0))


# -- addition -----------------------------------------------------------------------------------


def test_addition_hand_case() -> None:
    fleet = "fleet:\n  - {id: a, start: [1.25, 1.25, 0]}\n  - {id: c, start: [1.25, 2.25, 0]}\n"
    body = "add_uav: {id: d, start: [0.5, 1.75, 0], after: 5, hold: 10}\n"
    p = plan(mission("add_uav", body, fleet))
    assert p.uav_ids == ("a", "c", "d")
    d = durations(p)
    assert d["join"] == pytest.approx(1.0)
    assert d["reform"] == pytest.approx(1.25)  # d flies (0.5, 1.75) -> (1.75, 1.75)
    assert p.makespan == pytest.approx(1 + 0.5 + 5 + 1 + 1.25 + 10 + 1)
    assert sum(p.stage_times["d"].values()) == pytest.approx(1 + 1.25 + 10 + 1)
    assert_sum_of_stages(p)
    assert list(p.members_at(3.0)) == [True, True, False]
    assert pos_at(p, 3.0)[2] == pytest.approx([0.5, 1.75, 0.0])  # waits on the ground
    join = p.phases[3]
    assert join.kind == "takeoff" and join.uavs == ("d",)
    assert p.phases[4].assignment == {"a": 0, "c": 2, "d": 1}
    assert p.checks.ok


# -- rotation -----------------------------------------------------------------------------------


def rotation_plan(angle: float, mode: str) -> Plan:
    body = (
        "timing: {first_hold: 3}\n"
        f"rotation: {{point: [1.75, 1.75], angle: {angle}, duration: 5, mode: {mode}, hold: 3}}\n"
    )
    return plan(mission("rotation", body))


def test_rotation_hand_case_turns_counter_clockwise() -> None:
    p = rotation_plan(90, "steps")
    d = durations(p)
    assert d["to_point"] == 0.0 and d["rotate"] == pytest.approx(5.0)
    assert p.makespan == pytest.approx(1 + 0.5 + 3 + 0 + 3 + 5 + 3 + 1)
    assert_sum_of_stages(p)
    rot = p.phases[5]
    end = pos_at(p, rot.t1)
    # a at (1.75, 0.75) = centre + (0, -1); +90 degrees CCW -> centre + (1, 0)
    assert end[0] == pytest.approx([2.75, 1.75, 1.0])
    assert end[2] == pytest.approx([0.75, 1.75, 1.0])
    # the paper's 1-degree steps: 90 segments of 5/90 s
    traj = p.trajectory
    inside = (traj.times[:-1] >= rot.t0 - 1e-9) & (traj.times[1:] <= rot.t1 + 1e-9)
    assert inside.sum() == 90
    assert np.diff(traj.times)[inside] == pytest.approx([5 / 90] * 90)


@pytest.mark.parametrize(("angle", "mode"), [(90, "steps"), (-135, "arc"), (200, "steps")])
def test_rotation_keeps_every_pairwise_distance(angle: float, mode: str) -> None:
    p = rotation_plan(angle, mode)
    rot = p.phases[5]
    ts = np.linspace(rot.t0, rot.t1, 1001)
    pos, _ = p.sample_many(ts)
    ref = pdist(pos[0])
    for frame in pos:
        # chords of at most 1 degree shorten distances by at most 1 - cos(0.5 deg) = 4e-5
        assert pdist(frame) == pytest.approx(ref, rel=5e-5)
        assert frame[:, :2].mean(axis=0) == pytest.approx([1.75, 1.75], abs=1e-9)
    end = pos[-1]
    start = pos[0]
    turned = math.atan2(end[0, 1] - 1.75, end[0, 0] - 1.75) - math.atan2(
        start[0, 1] - 1.75, start[0, 0] - 1.75
    )
    assert math.remainder(turned - math.radians(angle), 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_smooth_rotation_starts_and_ends_slowly() -> None:
    # with the trapezoid model (a_max = 1) an arc accelerates; the constant model turns at once
    text = (
        f"type: rotation\n{FLEET3}{LINE}timing: {{first_hold: 3}}\n"
        "rotation: {point: [1.75, 1.75], angle: 90, duration: 5, mode: arc, hold: 3}\n"
    )
    p = plan(climbing(parse_mission(text)))
    rot = p.phases[5]
    v_start = np.linalg.norm(p.sample(rot.t0 + 0.01)[1], axis=1).max()
    v_mid = np.linalg.norm(p.sample((rot.t0 + rot.t1) / 2)[1], axis=1).max()
    assert v_start < 0.2 * v_mid
    assert v_mid <= 1.0


# -- split and merge ----------------------------------------------------------------------------


def test_split_merge_hand_case() -> None:
    fleet = "fleet:\n" + "".join(
        f"  - {{id: u{i}, start: [1.25, {y}, 0]}}\n" for i, y in enumerate([0.25, 1.25, 2.25, 3.25])
    )
    body = (
        "timing: {first_hold: 5}\n"
        "split_merge:\n"
        "  hold: 5\n"
        "  groups:\n"
        "    - {kind: line, n: 2, spacing: 0.5, point: [1.75, 0.75]}\n"
        "    - {kind: line, n: 2, spacing: 0.5, point: [1.75, 2.75]}\n"
    )
    p = plan(mission("split_merge", body, fleet))
    d = durations(p)
    assert d["split"] == pytest.approx(0.25) and d["merge"] == pytest.approx(0.25)
    assert p.makespan == pytest.approx(1 + 0.5 + 5 + 0.25 + 5 + 0.25 + 5 + 1)
    assert_sum_of_stages(p)
    split = pos_at(p, p.phases[4].t0 + 1)
    assert split[:, 1] == pytest.approx([0.5, 1.0, 2.5, 3.0])
    merged = pos_at(p, p.phases[6].t0 + 1)
    assert merged[:, 1] == pytest.approx([0.25, 1.25, 2.25, 3.25])


def test_star_split_groups_are_spatially_coherent() -> None:
    from gcs.missionfile import load_mission

    spec = load_mission("missions/split_merge_star.yaml")
    p = plan(spec)
    assert p.checks.ok, p.checks.failed()
    split = next(ph for ph in p.phases if ph.name == "split")
    g0 = next(a for a in p.assignments if a.phase == "split:0")
    g1 = next(a for a in p.assignments if a.phase == "split:1")
    assert g0.formation == "v(5)" and g1.formation == "pentagon(5)"
    ids = list(p.uav_ids)
    i0 = [ids.index(u) for u in g0.slots.values()]
    i1 = [ids.index(u) for u in g1.slots.values()]
    assert sorted(i0 + i1) == list(range(10))
    before = pos_at(p, split.t0)
    after = pos_at(p, split.t1)
    # the M axis is +x: the five westmost UAVs of the star make the V (west point)
    assert before[i0, 0].max() <= before[i1, 0].min()
    assert after[i0, 0].mean() == pytest.approx(0.85, abs=1e-9)
    assert after[i1, 0].mean() == pytest.approx(2.65, abs=1e-9)
    # each group sits on its own sub-formation: pairwise spacing at least 0.6 inside it
    assert pdist(after[i0]).min() == pytest.approx(0.6)
    assert pdist(after[i1]).min() == pytest.approx(0.6)


# -- trajectory ---------------------------------------------------------------------------------


def test_trajectory_polygon_hand_case_keeps_the_formation_rigid() -> None:
    r = 0.5 / math.sqrt(3)  # triangle of side 0.5 about (1.25, 1.25), at its slots in the air
    fleet = (
        "fleet:\n"
        f"  - {{id: a, start: [1.25, {1.25 + r}, 1.0]}}\n"
        f"  - {{id: b, start: [1.0, {1.25 - r / 2}, 1.0]}}\n"
        f"  - {{id: c, start: [1.5, {1.25 - r / 2}, 1.0]}}\n"
    )
    text = (
        f"type: trajectory\n{CONST}{fleet}"
        "formation: {kind: triangle, spacing: 0.5}\n"
        "timing: {first_hold: 2}\n"
        "trajectory:\n"
        "  path: waypoints\n"
        "  waypoints: [[1.25, 1.25], [2.25, 1.25], [2.25, 2.25], [1.25, 2.25]]\n"
        "  speed: 0.5\n"
        "  hold: 2\n"
    )
    p = plan(climbing(parse_mission(text)))
    d = durations(p)
    assert d["takeoff"] == 0.0 and d["form"] == pytest.approx(0.0, abs=1e-9)
    assert d["follow"] == pytest.approx(8.0)  # 4 m at 0.5 m/s
    assert p.makespan == pytest.approx(2 + 8 + 2 + 1)
    assert_sum_of_stages(p)
    follow = next(ph for ph in p.phases if ph.name == "follow")
    ts = np.linspace(follow.t0, follow.t1, 401)
    pos, vel = p.sample_many(ts)
    ref = pdist(pos[0])
    for frame in pos:
        assert pdist(frame) == pytest.approx(ref, abs=1e-12)
    centre = pos[:, :, :2].mean(axis=1)
    # corner after 2 s, at (2.25, 1.25)
    assert centre[100] == pytest.approx([2.25, 1.25])
    assert centre[-1] == pytest.approx([1.25, 1.25])
    assert np.linalg.norm(vel[1:-1].mean(axis=1)[:, :2], axis=1) == pytest.approx(0.5)


def test_circle_trajectory_follows_the_circle_for_one_lap() -> None:
    from gcs.missionfile import load_mission

    p = plan(load_mission("missions/trajectory_circle.yaml"))
    assert p.checks.ok
    follow = next(ph for ph in p.phases if ph.name == "follow")
    ts = np.linspace(follow.t0, follow.t1, 2000)
    pos, _ = p.sample_many(ts)
    centre = pos[:, :, :2].mean(axis=1)
    radius = np.linalg.norm(centre - [1.75, 1.75], axis=1)
    assert radius == pytest.approx(0.8, abs=0.8 * (1 - math.cos(0.05 / 0.8)))
    assert centre[0] == pytest.approx(centre[-1], abs=1e-9)
    angle = np.unwrap(np.arctan2(centre[:, 1] - 1.75, centre[:, 0] - 1.75))
    assert angle[-1] - angle[0] == pytest.approx(2 * math.pi, abs=1e-6)  # one lap, CCW
    ref = pdist(pos[0])
    assert max(np.abs(pdist(f) - ref).max() for f in pos) < 1e-9


# -- the Plan object ----------------------------------------------------------------------------
