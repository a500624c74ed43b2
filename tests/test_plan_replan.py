"""Plans: sampling, reproducibility, JSON, start overrides, endurance, and run-time re-plans."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs.missionfile import parse_mission
from gcs.model.mission import MissionSpec
from gcs.planner.missions import plan, replan
from gcs.planner.timeline import Plan
from tests.test_plan import FLEET3, LINE, climbing, mission, pos_at, rotation_plan


def nav_plan() -> Plan:
    return plan(mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n"))


def test_sample_is_consistent_with_sample_many_and_phase_at() -> None:
    p = nav_plan()
    ts = np.linspace(-1.0, p.t_end + 1.0, 97)
    pos, vel = p.sample_many(ts)
    for k, t in enumerate(ts):
        q, v = p.sample(float(t))
        assert q == pytest.approx(pos[k])
        assert v == pytest.approx(vel[k])
    assert p.phase_at(0.2).name == "takeoff"
    assert p.phase_at(1.2).name == "form"
    assert p.phase_at(16.7).name == "leg_1"  # 1 + 0.5 + 15 = 16.5 .. 17.0
    assert p.phase_at(17.0).name == "hold_1"
    assert p.phase_at(p.t_end + 5).name == "land"


def test_same_seed_same_plan() -> None:
    # FCA-SA with one proposal per temperature: its result depends on the random stream
    from dataclasses import replace

    from gcs.missionfile import load_mission

    star = load_mission("missions/split_merge_star.yaml")

    def run(seed: int) -> Plan:
        solver = replace(star.solver, name="fca-sa", seed=seed, options={"iters": 1})
        return plan(replace(star, solver=solver))

    a, b = run(3), run(3)
    assert np.array_equal(a.trajectory.start, b.trajectory.start)
    assert np.array_equal(a.trajectory.times, b.trajectory.times)
    assert [x.slots for x in a.assignments] == [x.slots for x in b.assignments]
    # and the seed is what decides: other seeds give other plans
    others = {tuple(sorted(run(seed).assignments[0].slots.items())) for seed in range(6)}
    assert len(others) > 1


def test_to_json_is_a_json_document() -> None:
    doc = json.loads(json.dumps(nav_plan().to_json()))
    for key in ("makespan", "phases", "assignments", "checks", "uavs"):
        assert key in doc
    assert doc["makespan"] == pytest.approx(58.5)
    assert doc["uavs"][0]["id"] == "a" and doc["uavs"][0]["total"] == pytest.approx(58.5)
    assert doc["checks"]["ok"] is True
    assert {c["name"] for c in doc["checks"]["items"]} == {
        "arena",
        "phases",
        "separation",
        "speed",
        "endurance",
    }


def test_a_start_override_that_breaks_the_leg_limit_fails_the_phase_check() -> None:
    body = "navigation: {landmarks: [[2.25, 1.75]]}\ntiming: {leg: 1.0}\n"
    spec = mission("navigation", body)
    p = plan(spec, starts={"a": (0.1, 0.1, 0.0)})  # >= 1.77 m from every slot: > 1 s
    assert not p.checks.ok
    assert not p.checks["phases"].ok and "form" in p.checks["phases"].detail
    assert p.checks["arena"].ok
    with pytest.raises(ValueError, match="not in the mission"):
        plan(spec, starts={"zz": (1.0, 1.0, 0.0)})


def test_a_start_override_under_another_uav_fails_the_separation_check() -> None:
    spec = mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n")
    # b climbs straight into a, which already hovers above b's pad
    p = plan(spec, starts={"a": (1.75, 1.6, 1.0), "b": (1.75, 1.6, 0.0)})
    assert not p.checks.ok and not p.checks["separation"].ok
    assert "a-b" in p.checks["separation"].detail and "(takeoff)" in p.checks["separation"].detail


def test_endurance_check() -> None:
    spec = climbing(
        parse_mission(
            f"type: navigation\nlimits: {{model: constant, endurance: 30}}\n{FLEET3}{LINE}"
            "navigation: {landmarks: [[2.25, 1.75]]}\n"
        )
    )
    p = plan(spec)
    assert not p.checks.ok and not p.checks["endurance"].ok
    assert "58.5 s" in p.checks["endurance"].detail


# -- replanning ---------------------------------------------------------------------------------


def detected_plan(on_removal: str) -> tuple[MissionSpec, Plan]:
    body = f"remove_uav: {{after: 5, hold: 10}}\nmonitor: {{on_removal: {on_removal}}}\n"
    spec = mission("remove_uav", body)
    return spec, plan(spec)


def test_replan_hold_keeps_the_slots_and_the_end_time() -> None:
    spec, p = detected_plan("hold")
    t = 4.0
    pos = pos_at(p, t)
    live = {u: tuple(pos[i]) for i, u in enumerate(p.uav_ids)}
    q = replan(spec, p, t, live, ["a", "b"])
    assert q.uav_ids == p.uav_ids and q.t0 == pytest.approx(t)
    assert q.phases[0].name == "reform" and q.phases[0].duration == pytest.approx(0.0)
    assert q.t_end == pytest.approx(p.t_end)
    assert pos_at(q, 10.0)[:2] == pytest.approx(pos_at(p, 10.0)[:2])
    assert not q.members_at(10.0)[2]
    assert q.checks.ok


def test_replan_hold_brings_a_displaced_uav_back_to_its_slot() -> None:
    spec, p = detected_plan("hold")
    t = 4.0
    pos = pos_at(p, t)
    live = {"a": (pos[0, 0] + 0.2, pos[0, 1], pos[0, 2]), "b": tuple(pos[1])}
    q = replan(spec, p, t, live, ["a", "b"])
    assert q.phases[0].duration == pytest.approx(0.2)  # 0.2 m at 1 m/s
    assert pos_at(q, t + 0.2)[0] == pytest.approx(pos[0])


def test_replan_reform_assigns_the_smaller_formation() -> None:
    spec, p = detected_plan("reform")
    t = 4.0
    pos = pos_at(p, t)
    live = {u: tuple(pos[i]) for i, u in enumerate(p.uav_ids)}
    q = replan(spec, p, t, live, ["a", "c"])
    assert q.phases[0].name == "reform" and q.phases[0].duration == pytest.approx(0.5)
    after = pos_at(q, t + 1.0)
    assert after[[0, 2], 1] == pytest.approx([1.25, 2.25])
    assert q.assignments[0].formation == "line"
    assert q.phases[-1].name == "land"
    assert q.checks.ok


def test_replan_a_join_re_forms_for_n_plus_one() -> None:
    fleet = "fleet:\n  - {id: a, start: [1.25, 1.25, 0]}\n  - {id: c, start: [1.25, 2.25, 0]}\n"
    body = "add_uav: {id: d, start: [0.5, 1.75, 0], after: 5, hold: 10}\n"
    spec = mission("add_uav", body, fleet)
    p = plan(spec)
    t = 3.0  # before the planned join, d shows up airborne at (0.5, 1.75, 1)
    live = {"d": (0.5, 1.75, 1.0)}
    q = replan(spec, p, t, live, ["a", "c", "d"])
    assert "join" not in [ph.name for ph in q.phases]
    assert q.phases[0].name == "reform"
    assert q.phases[0].duration == pytest.approx(1.25)
    assert all(q.members_at(t + 0.1))
    assert q.checks.ok


def test_replan_mid_rotation_finishes_the_turn() -> None:
    p = rotation_plan(90, "steps")
    spec = mission(
        "rotation",
        "timing: {first_hold: 3}\n"
        "rotation: {point: [1.75, 1.75], angle: 90, duration: 5, mode: steps, hold: 3}\n",
    )
    rot = p.phases[5]
    t = rot.t0 + 2.0
    pos = pos_at(p, t)
    q = replan(spec, p, t, {u: tuple(pos[i]) for i, u in enumerate(p.uav_ids)}, ["a", "b", "c"])
    assert q.phases[1].name == "rotate"
    assert q.phases[1].t1 == pytest.approx(rot.t1)
    assert pos_at(q, rot.t1) == pytest.approx(pos_at(p, rot.t1), abs=1e-9)


def test_replan_during_landing_lands() -> None:
    p = nav_plan()
    spec = mission("navigation", "navigation: {landmarks: [[2.25, 1.75]]}\n")
    t = p.phases[-1].t0 + 0.5
    pos = pos_at(p, t)
    q = replan(spec, p, t, {u: tuple(pos[i]) for i, u in enumerate(p.uav_ids)}, ["a", "b", "c"])
    assert [ph.name for ph in q.phases] == ["land"]
    assert pos_at(q, q.t_end)[:, 2] == pytest.approx([0.0] * 3)


def test_replan_refuses_unknown_uavs() -> None:
    spec, p = detected_plan("hold")
    with pytest.raises(ValueError, match="not in the plan"):
        replan(spec, p, 4.0, {}, ["a", "zz"])


def live_of(p: Plan, t: float) -> dict[str, tuple[float, float, float]]:
    pos = pos_at(p, t)
    return {u: (float(x), float(y), float(z)) for u, (x, y, z) in zip(p.uav_ids, pos, strict=True)}


def test_replan_of_a_star_without_one_uav_keeps_a_vacant_slot() -> None:
    from dataclasses import replace

    from gcs.missionfile import load_mission

    spec = load_mission("missions/split_merge_star.yaml")
    spec = replace(spec, monitor=replace(spec.monitor, on_removal="reform"))
    p = plan(spec)
    t = next(ph for ph in p.phases if ph.name == "hold_start").t0 + 1.0  # holding the star
    members = [u for u in p.uav_ids if u != "cf3"]
    q = replan(spec, p, t, live_of(p, t), members)
    assert q.checks.ok, q.checks.failed()
    assert q.assignments[0].formation == "star"  # a star takes 10 only: nine fill ten slots
    assert len(q.assignments[0].slots) == 9 and "cf3" not in q.assignments[0].slots.values()
    # and again, from the re-plan itself, in the split
    split = next(ph for ph in q.phases if ph.name == "split")
    t2 = (split.t0 + split.t1) / 2
    r = replan(spec, q, t2, live_of(q, t2), [u for u in members if u != "cf5"])
    assert r.checks.ok and r.phases[0].name == "reform"
    assert not r.members_at(t2 + 0.5)[list(p.uav_ids).index("cf5")]


def test_replan_during_a_removal_lets_the_uav_finish_landing() -> None:
    p = plan(mission("remove_uav", "remove_uav: {uav: c, after: 5, hold: 10}\n"))
    spec = mission("remove_uav", "remove_uav: {uav: c, after: 5, hold: 10}\n")
    remove = p.phases[3]
    t = remove.t0 + 0.5
    q = replan(spec, p, t, live_of(p, t), ["a", "b", "c"])
    assert [ph.name for ph in q.phases][:2] == ["remove", "reform"]
    assert q.phases[0].duration == pytest.approx(0.5)  # the remaining 0.5 m
    assert pos_at(q, q.phases[0].t1)[2] == pytest.approx([1.75, 2.75, 0.0])
    assert list(q.members_at(q.phases[1].t0 + 1e-6)) == [True, True, False]
