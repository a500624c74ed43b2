"""Formation options in mission files: grid rows/cols, layers, layer_spacing and points from a
CSV file; the slots the plan flies are checked against coordinates worked out by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.missionfile import MissionError, load_mission, parse_mission
from gcs.planner.missions import plan

# six pads on the floor of the default 3.5 x 3.5 m arena
FLEET6 = """
fleet:
  - {id: u1, start: [0.5, 0.5]}
  - {id: u2, start: [1.5, 0.5]}
  - {id: u3, start: [2.5, 0.5]}
  - {id: u4, start: [0.5, 1.5]}
  - {id: u5, start: [1.5, 1.5]}
  - {id: u6, start: [2.5, 1.5]}
"""
NAV = """
type: navigation
navigation: {landmarks: [[2.0, 2.0]], return: false, hold: 2}
"""
FORMATION_LINE = 9  # the line of `formation:` in the texts built by `text`


def text(formation: str, fleet: str = FLEET6, task: str = NAV) -> str:
    return fleet + f"formation: {formation}\n" + task


def held_slots(source: str, where: str = "m.yaml") -> set[tuple[float, float, float]]:
    """Positions (rounded to mm) of every UAV in the middle of the first hold."""
    p = plan(parse_mission(source, where))
    assert p.checks.ok, [c.detail for c in p.checks.failed()]
    hold = next(ph for ph in p.phases if ph.kind == "hold")
    pos, _ = p.sample((hold.t0 + hold.t1) / 2)
    return {tuple(round(float(v), 3) for v in row) for row in pos}  # type: ignore[misc]


def refusal(source: str, where: str = "m.yaml") -> str:
    with pytest.raises(MissionError) as info:
        parse_mission(source, where)
    return str(info.value)


def test_text_puts_the_formation_on_its_line() -> None:
    assert text("{kind: grid}").splitlines()[FORMATION_LINE - 1].startswith("formation:")


# -- grid rows and cols ------------------------------------------------------------------------


def test_grid_of_two_rows_and_three_columns() -> None:
    # 2 x 3 at spacing 1 about (2, 2): x = 1, 2, 3; y = 2.5, 1.5
    slots = held_slots(text("{kind: grid, rows: 2, cols: 3, spacing: 1.0, center: [2, 2]}"))
    assert slots == {(x, y, 1.0) for x in (1.0, 2.0, 3.0) for y in (1.5, 2.5)}


def test_grid_rows_alone_give_the_columns() -> None:
    # 3 rows of 6 UAVs: 2 columns, x = 1.5, 2.5; y = 1, 2, 3
    slots = held_slots(text("{kind: grid, rows: 3, spacing: 1.0, center: [2, 2]}"))
    assert slots == {(x, y, 1.0) for x in (1.5, 2.5) for y in (1.0, 2.0, 3.0)}


def test_grid_cols_alone_give_the_rows() -> None:
    slots = held_slots(text("{kind: grid, cols: 2, spacing: 1.0, center: [2, 2]}"))
    assert slots == {(x, y, 1.0) for x in (1.5, 2.5) for y in (1.0, 2.0, 3.0)}


def test_grid_options_are_kept_on_the_spec() -> None:
    spec = parse_mission(text("{kind: grid, rows: 2, cols: 3, center: [2, 2]}"), "m.yaml")
    assert spec.formation.kw == {"rows": 2, "cols": 3}


def test_grid_too_large_for_the_fleet_is_refused_at_rows() -> None:
    msg = refusal(text("{kind: grid, rows: 4, cols: 4, spacing: 0.5, center: [2, 2]}"))
    assert f"m.yaml line {FORMATION_LINE}: formation.rows" in msg
    assert "6 UAV(s)" in msg


@pytest.mark.parametrize(
    ("value", "problem"),
    [("0", "at least 1"), ("2.5", "whole number"), ("x", "whole number"), ("true", "whole")],
)
def test_bad_rows_are_refused(value: str, problem: str) -> None:
    msg = refusal(text(f"{{kind: grid, rows: {value}, center: [2, 2]}}"))
    assert "formation.rows" in msg and problem in msg


def test_bad_cols_are_refused() -> None:
    msg = refusal(text("{kind: grid, cols: -1, center: [2, 2]}"))
    assert "formation.cols" in msg and "at least 1" in msg


def test_rows_on_a_kind_without_rows_are_refused() -> None:
    msg = refusal(text("{kind: filled_hexagon, rows: 2}"))
    assert "formation.rows is not an option of the filled_hexagon formation" in msg
    assert "layers" in msg  # its options are listed


# -- layers ------------------------------------------------------------------------------------


def test_one_layer_with_a_layer_spacing_flies_flat() -> None:
    slots = held_slots(
        text("{kind: grid, rows: 2, cols: 3, layers: 1, layer_spacing: 1.5, center: [2, 2]}")
    )
    assert {z for _, _, z in slots} == {1.0}


def test_several_layers_are_refused_for_take_off_and_landing() -> None:
    msg = refusal(text("{kind: grid, rows: 1, cols: 3, layers: 2, center: [2, 2]}"))
    assert f"line {FORMATION_LINE}: formation.layers 2 is not flown yet" in msg
    assert "land on one spot" in msg


@pytest.mark.parametrize(("value", "problem"), [("0", "at least 1"), ("1.5", "whole number")])
def test_bad_layers_are_refused(value: str, problem: str) -> None:
    msg = refusal(text(f"{{kind: rings, layers: {value}}}"))
    assert "formation.layers" in msg and problem in msg


@pytest.mark.parametrize(
    ("value", "problem"), [("0", "positive"), ("-1", "positive"), ("a", "number"), ("0.5", "below")]
)
def test_bad_layer_spacing_is_refused(value: str, problem: str) -> None:
    msg = refusal(text(f"{{kind: rings, spacing: 1.0, layer_spacing: {value}}}"))
    assert "formation.layer_spacing" in msg and problem in msg


def test_layers_on_a_shape_of_the_paper_are_refused() -> None:
    msg = refusal(text("{kind: pentagon, layers: 1}"))
    assert "formation.layers is not an option of the pentagon formation (its options: none)" in msg


# -- points from a file ------------------------------------------------------------------------

SHAPE = """# a kite, metres from the centre
x,y
0.0, 1.0   # nose
-0.8, 0.0
0.8, 0.0

0.0, -0.6
-0.8, -1.2
0.8, -1.2
"""


def write(tmp: Path, body: str, formation: str, csv: str | bytes = SHAPE) -> Path:
    (tmp / "shapes").mkdir(exist_ok=True)
    f = tmp / "shapes" / "kite.csv"
    f.write_bytes(csv if isinstance(csv, bytes) else csv.encode())
    m = tmp / "m.yaml"
    m.write_text(text(formation, task=body))
    return m


def test_points_file_relative_to_the_mission(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir("/")  # the path is the mission file's, not the working directory's
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv, center: [2, 2]}")
    spec = load_mission(m)
    # closest pair: (0, -0.6) to (+-0.8, -1.2) and (+-0.8, 0): sqrt(0.64 + 0.36) = 1.0 vs
    # (0, 1) to (+-0.8, 0): sqrt(1.64); so the default spacing is 1.0
    assert spec.formation.spacing == pytest.approx(1.0)
    slots = held_slots(m.read_text(), str(m))
    want = {(2.0, 3.0), (1.2, 2.0), (2.8, 2.0), (2.0, 1.4), (1.2, 0.8), (2.8, 0.8)}
    assert slots == {(x, y, 1.0) for x, y in want}


def test_points_with_heights_fly_at_them(tmp_path: Path) -> None:
    csv = "0,1,0.5\n-1,0,0\n1,0,0\n0,-1,0.5\n-1,-1.5,0\n1,-1.5,0\n"
    # the top slot is 1.5 m up and 1.5 m from the nearest pad: 3.2 s into formation
    task = NAV + "timing: {takeoff: 4}\n"
    m = write(tmp_path, task, "{kind: points, file: shapes/kite.csv, center: [2, 2]}", csv)
    slots = held_slots(m.read_text(), str(m))
    assert (2.0, 3.0, 1.5) in slots and (2.0, 1.0, 1.5) in slots and (1.0, 2.0, 1.0) in slots


def test_points_spacing_is_a_minimum_the_file_must_respect(tmp_path: Path) -> None:
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv, spacing: 1.1}")
    msg = refusal(m.read_text(), str(m))
    assert f"line {FORMATION_LINE}: formation.file" in msg
    assert "kite.csv" in msg and "closer than the spacing 1.1 m" in msg


@pytest.mark.parametrize(
    ("csv", "problem"),
    [
        ("x,y\n0,0\n1,abc\n", "kite.csv, line 3: y = 'abc' is not a number"),
        ("0,0\n1,0,0,0\n", "kite.csv, line 2: 4 value(s)"),
        ("x,y\n0,0\n", "kite.csv: 1 slot(s)"),
        ("0,0\n1,nan\n", "line 2: y = 'nan' is not finite"),
    ],
)
def test_bad_points_files_are_refused_naming_the_line(
    tmp_path: Path, csv: str, problem: str
) -> None:
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv}", csv)
    msg = refusal(m.read_text(), str(m))
    assert f"line {FORMATION_LINE}: formation.file" in msg and problem in msg


def test_points_that_do_not_match_the_fleet_are_refused(tmp_path: Path) -> None:
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv}", "0,0\n1,0\n2,0\n")
    msg = refusal(m.read_text(), str(m))
    assert "formation.kind" in msg and "6 UAV(s)" in msg


def test_points_stacked_above_one_another_are_refused(tmp_path: Path) -> None:
    csv = "0,0,0\n0,0,1\n1,0,0\n2,0,0\n1,1,0\n2,1,0\n"
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv, center: [2, 2]}", csv)
    msg = refusal(m.read_text(), str(m))
    assert "formation.file puts slots 1 and 2 0.00 m apart seen from above" in msg


def test_points_above_the_arena_are_refused(tmp_path: Path) -> None:
    csv = "0,0,0\n1,0,1.5\n0,1,0\n1,1,0\n2,0,0\n2,1,0\n"
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv, center: [2, 2]}", csv)
    msg = refusal(m.read_text(), str(m))
    assert "formation.altitude 2.5 m is not a flying height" in msg


def test_missing_and_binary_points_files_are_refused(tmp_path: Path) -> None:
    m = write(tmp_path, NAV, "{kind: points, file: shapes/none.csv}")
    assert "formation.file shapes/none.csv cannot be read" in refusal(m.read_text(), str(m))
    m = write(tmp_path, NAV, "{kind: points, file: shapes/kite.csv}", b"0,0\n\xff,1\n")
    assert "is not a UTF-8 text file" in refusal(m.read_text(), str(m))


def test_points_need_a_file_and_only_points_take_one(tmp_path: Path) -> None:
    assert "formation.file is required for kind points" in refusal(text("{kind: points}"))
    msg = refusal(text("{kind: grid, file: kite.csv}"))
    assert "formation.file is not an option of the grid formation" in msg


def test_points_cannot_re_form_for_one_less(tmp_path: Path) -> None:
    body = "type: remove_uav\nremove_uav: {uav: u1}\nmonitor: {on_removal: reform}\n"
    m = write(tmp_path, body, "{kind: points, file: shapes/kite.csv, center: [2, 2]}")
    msg = refusal(m.read_text(), str(m))
    assert "formation.kind points cannot take the remaining 5 UAV(s)" in msg


def test_points_hold_a_removal_with_a_vacant_slot(tmp_path: Path) -> None:
    body = "type: remove_uav\nremove_uav: {uav: u1, after: 2, hold: 2}\n"
    m = write(tmp_path, body, "{kind: points, file: shapes/kite.csv, center: [2, 2]}")
    p = plan(load_mission(m))
    assert p.checks.ok, [c.detail for c in p.checks.failed()]


def test_a_switch_step_of_the_same_kind_keeps_its_options() -> None:
    body = """
type: formation_switch
formation_switch:
  sequence:
    - {kind: filled_hexagon, spacing: 0.6}
    - {kind: grid, spacing: 1.0}
"""
    spec = parse_mission(text("{kind: grid, rows: 2, cols: 3, center: [2, 2]}", task=body))
    back = spec.task.sequence[1].formation  # type: ignore[union-attr]
    assert back.kw == {"rows": 2, "cols": 3}
    assert spec.task.sequence[0].formation.options == ()  # type: ignore[union-attr]


def test_the_hundred_uav_missions_use_the_new_keys() -> None:
    root = Path(__file__).resolve().parent.parent / "missions"
    spec = load_mission(root / "scale_formation_switch_100.yaml")
    assert spec.n == 100 and spec.formation.kw == {"rows": 10, "cols": 10}
    assert np.isclose(spec.formation.spacing, 1.0)
