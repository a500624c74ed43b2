"""The ready missions in missions/: every file loads, plans feasibly and covers every type."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.missionfile import MissionError, load_mission, parse_mission
from gcs.model.mission import MISSION_TYPES
from gcs.planner.formations import KINDS, reference_points
from gcs.planner.missions import plan
from gcs.planner.timeline import PHASE_KINDS

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
FILES = sorted(MISSIONS.glob("*.yaml"))


def test_there_is_a_navigation_file_for_every_formation() -> None:
    for kind in KINDS:
        spec = load_mission(MISSIONS / f"navigation_{kind}.yaml")
        assert spec.type == "navigation" and spec.formation.kind == kind


def test_every_mission_type_has_a_file() -> None:
    types = {load_mission(f).type for f in FILES}
    assert types == set(MISSION_TYPES)
    for name in (
        "formation_switch", "remove_uav_hold", "remove_uav_reform", "add_uav", "rotation",
        "split_merge_star", "trajectory_circle", "trajectory_figure8", "table6",
    ):  # fmt: skip
        assert (MISSIONS / f"{name}.yaml").exists(), name


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_ready_mission_plans_feasibly(path: Path) -> None:
    spec = load_mission(path)
    p = plan(spec)
    assert p.checks.ok, [c.detail for c in p.checks.failed()]
    assert p.phases[0].name == "takeoff" and p.phases[-1].name == "land"
    assert {ph.kind for ph in p.phases} <= set(PHASE_KINDS)
    totals = [sum(v.values()) for v in p.stage_times.values()]
    assert p.makespan == pytest.approx(max(totals))
    assert p.makespan == pytest.approx(p.t_end)
    # everyone ends on the floor
    end, _ = p.sample(p.t_end)
    assert np.allclose(end[:, 2], spec.arena.zmin)


def test_table6_reproduces_the_paper_scenario() -> None:
    spec = load_mission(MISSIONS / "table6.yaml")
    assert spec.starts[:, :2].tolist() == [
        [0.5, 0.5],
        [1.0, 1.0],
        [1.5, 1.5],
        [2.0, 2.0],
        [2.5, 2.5],
    ]
    assert spec.formation.kind == "pentagon" and spec.formation.spacing == 0.8
    assert spec.limits.model == "constant" and spec.limits.v_max == 5.0
    p = plan(spec)
    # at 5 m/s straight from the pads into the pentagon (the paper's take-off times differ per
    # UAV with its distance), landing 1 m in 0.2 s; the holds dominate (20 s each)
    d = {ph.name: ph.duration for ph in p.phases}
    take = p.phases[0]
    assert take.name == "takeoff" and take.assignment is not None
    slots = reference_points("pentagon", 5, 0.8, spec.formation.placed, 1.0, 0.0)
    goal = np.array([slots[take.assignment[u]] for u in spec.ids])
    longest = float(np.max(np.linalg.norm(goal - spec.starts, axis=1)))
    assert d["takeoff"] == pytest.approx(longest / 5.0) and d["land"] == pytest.approx(0.2)
    assert d["hold_start"] == pytest.approx(20.0) and d["hold_1"] == pytest.approx(20.0)


def test_the_star_file_fits_the_arena_only_at_its_small_spacing() -> None:
    text = (MISSIONS / "split_merge_star.yaml").read_text()
    p = plan(parse_mission(text))
    hold = next(ph for ph in p.phases if ph.name == "hold_start")
    pos, _ = p.sample((hold.t0 + hold.t1) / 2)
    # star of spacing 0.6 about (1.75, 1.75): tips at 0.6 (1 / (2 tan 36) + sqrt(3) / 2) = 0.9325 m
    r = np.hypot(pos[:, 0] - 1.75, pos[:, 1] - 1.75)
    assert r.max() == pytest.approx(0.6 * 1.5542163640200255, abs=1e-9)
    # at 1 m the V (half width 1 m) around (0.85, 1.75) would cross x = 0
    with pytest.raises(MissionError, match=r"split_merge\.groups\[0\]\.point puts the v of 5"):
        parse_mission(text.replace("spacing: 0.6", "spacing: 1.0"))
