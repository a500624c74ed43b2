"""Mission files: defaults, and one test per refusal (the sentence names the field and line)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from gcs.missionfile import MissionError, load_mission, parse_mission
from gcs.model.mission import Arena, Navigation, Rotation

FLEET5 = """\
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
"""

NAV = (
    "type: navigation\n"
    + FLEET5
    + """\
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
navigation:
  landmarks: [[2.3, 2.3], [1.2, 2.3]]
"""
)


def line_of(text: str, token: str) -> int:
    """1-based line of the first line containing token (computed from the text, not the code)."""
    for i, line in enumerate(text.splitlines(), start=1):
        if token in line:
            return i
    raise AssertionError(f"{token!r} not in text")


def refuse(text: str) -> MissionError:
    with pytest.raises(MissionError) as info:
        parse_mission(textwrap.dedent(text), source="m.yaml")
    return info.value


def assert_names(err: MissionError, field: str, line: int | None = None) -> None:
    msg = str(err)
    assert field in msg, msg
    assert err.path is not None and err.path.startswith(field.split(" ")[0]), msg
    if line is not None:
        assert f"m.yaml line {line}:" in msg, msg
    assert msg.count("\n") == 0 and msg.endswith(".")


# -- accepted files and defaults ---------------------------------------------------------------


def test_defaults_are_the_competition_and_paper_values() -> None:
    spec = parse_mission(NAV)
    assert spec.arena == Arena(0.0, 3.5, 0.0, 3.5, 0.0, 2.0)
    assert (spec.timing.takeoff, spec.timing.first_hold, spec.timing.hold) == (3.0, 15.0, 20.0)
    assert (spec.timing.leg, spec.timing.landing) == (3.0, 5.0)
    assert spec.formation.altitude == 1.0
    assert spec.limits.safety == 0.3
    assert spec.solver.name == "auto" and spec.seed == 0
    assert spec.monitor.on_removal == "hold"
    assert spec.ids == ("cf1", "cf2", "cf3", "cf4", "cf5")
    assert spec.starts.shape == (5, 3)
    assert isinstance(spec.task, Navigation) and spec.task.return_home
    assert spec.task.landmarks[0] == (2.3, 2.3, None)


def test_spacing_defaults_to_one_metre() -> None:
    spec = parse_mission(NAV.replace("spacing: 1.0, ", ""))
    assert spec.formation.spacing == 1.0


def test_default_centre_is_the_starts_centroid_moved_inside_the_arena() -> None:
    text = NAV.replace(", center: [1.75, 1.75]", "")
    spec = parse_mission(text)
    cx = (0.9 + 1.75 + 2.6 + 0.8 + 2.7) / 5
    cy = (0.9 + 0.8 + 0.9 + 1.75 + 1.75) / 5  # 1.22: the pentagon (half height 0.85) fits
    assert spec.formation.center == pytest.approx((cx, cy))
    low = "fleet:\n" + "".join(
        f"  - {{id: u{i}, start: [{0.5 + 0.6 * i}, 0.2, 0]}}\n" for i in range(5)
    )
    spec = parse_mission(text.replace(FLEET5, low))
    # centroid y = 0.2 would put the pentagon below y = 0: moved up to its half height
    half_y = 1.0 / (2 * math.sin(math.pi / 5))  # circumradius: the bottom vertex
    assert spec.formation.center[1] == pytest.approx(half_y)


def test_arena_contains_is_vectorised() -> None:
    a = Arena()
    assert a.contains((1.0, 1.0, 1.0)) is True
    assert a.contains((3.6, 1.0, 1.0)) is False
    assert list(a.contains([[0, 0, 0], [0, 0, 2.1]])) == [True, False]


def test_angles_in_files_are_degrees() -> None:
    text = (
        "type: rotation\n"
        + FLEET5
        + "formation: {kind: pentagon, center: [1.75, 1.75], yaw: 90}\n"
        + "rotation: {point: [1.75, 1.75], angle: -45, duration: 5}\n"
    )
    spec = parse_mission(text)
    assert spec.formation.yaw == pytest.approx(math.pi / 2)
    assert isinstance(spec.task, Rotation) and spec.task.angle == pytest.approx(-math.pi / 4)


def test_load_mission_reads_a_file(tmp_path: Path) -> None:
    p = tmp_path / "nav.yaml"
    p.write_text(NAV)
    assert load_mission(p).source == str(p)
    with pytest.raises(MissionError, match="cannot be read"):
        load_mission(tmp_path / "missing.yaml")


def test_mission_error_is_a_value_error() -> None:
    assert issubclass(MissionError, ValueError)


def test_a_mapping_is_accepted_without_lines() -> None:
    spec = parse_mission(
        {
            "type": "navigation",
            "fleet": [{"id": "a", "start": [1, 1, 0]}, {"id": "b", "start": [2, 1, 0]}],
            "formation": {"kind": "line", "center": [1.5, 1.75]},
            "navigation": {"landmarks": [[1.5, 2.0]]},
        }
    )
    assert spec.n == 2
    with pytest.raises(MissionError) as info:
        parse_mission({"type": "navigation", "fleet": [{"id": "a", "start": "x"}]})
    assert "fleet[0].start" in str(info.value) and info.value.line is None
    assert " line " not in str(info.value)


# -- syntax and types ---------------------------------------------------------------------------


def test_invalid_yaml_names_the_line() -> None:
    text = NAV + "timing: {takeoff: 3\n"
    err = refuse(text)
    assert "is not valid YAML" in str(err) and err.line is not None


def test_empty_file() -> None:
    assert "is empty" in str(refuse(""))


def test_unknown_top_level_key() -> None:
    text = NAV + "colour: red\n"
    assert_names(refuse(text), "colour", line_of(text, "colour"))
    assert "not a known key" in str(refuse(text))


def test_unknown_nested_key_names_the_dotted_path() -> None:
    text = NAV.replace("{id: cf2, start:", "{id: cf2, strat:")
    err = refuse(text)
    assert_names(err, "fleet[1]", line_of(text, "strat"))


def test_unknown_key_in_formation() -> None:
    text = NAV.replace("spacing: 1.0", "spacng: 1.0")
    assert_names(refuse(text), "formation.spacng", line_of(text, "spacng"))


def test_duplicate_yaml_key() -> None:
    text = NAV + "name: a\nname: b\n"
    err = refuse(text)
    assert_names(err, "name", line_of(text, "name: b"))
    assert "given twice" in str(err)


def test_wrong_type_number() -> None:
    text = NAV.replace("spacing: 1.0", "spacing: wide")
    err = refuse(text)
    assert_names(err, "formation.spacing", line_of(text, "wide"))
    assert "must be a number" in str(err)


def test_wrong_type_boolean_is_not_a_number() -> None:
    text = NAV + "timing: {leg: true}\n"
    assert_names(refuse(text), "timing.leg", line_of(text, "leg: true"))


def test_wrong_vector_length() -> None:
    text = NAV.replace("[0.9, 0.9, 0.0]", "[0.9, 0.9, 0.0, 1.0]")
    assert_names(refuse(text), "fleet[0].start", line_of(text, "0.9, 0.9, 0.0, 1.0"))


def test_negative_hold() -> None:
    text = NAV + "timing: {hold: -1}\n"
    assert "timing.hold must be at least 0" in str(refuse(text))


def test_id_must_be_text() -> None:
    text = NAV.replace("{id: cf3,", "{id: 3,")
    assert_names(refuse(text), "fleet[2].id", line_of(text, "{id: 3,"))


def test_unknown_mission_type() -> None:
    text = NAV.replace("type: navigation", "type: patrol")
    err = refuse(text)
    assert_names(err, "type", 1)
    assert "navigation, formation_switch" in str(err)


def test_section_of_another_mission_type() -> None:
    text = NAV + "rotation: {point: [1, 1], angle: 90, duration: 5}\n"
    err = refuse(text)
    assert_names(err, "rotation", line_of(text, "rotation:"))
    assert "not a rotation" not in str(err) and "this one is a navigation" in str(err)


def test_unknown_formation_kind() -> None:
    text = NAV.replace("kind: pentagon", "kind: hexagon")
    err = refuse(text)
    assert_names(err, "formation.kind", line_of(text, "hexagon"))


def test_unknown_solver() -> None:
    text = NAV + "solver: {name: genetic}\n"
    err = refuse(text)
    assert_names(err, "solver.name", line_of(text, "genetic"))
    assert "fca-sa" in str(err)


def test_unknown_solver_option() -> None:
    text = NAV + "solver: {name: fca-sa, options: {temperature: 5}}\n"
    assert_names(refuse(text), "solver.options.temperature", line_of(text, "temperature"))


def test_options_for_a_solver_without_options() -> None:
    text = NAV + "solver: {name: bottleneck, options: {iters: 5}}\n"
    err = refuse(text)
    assert_names(err, "solver.options.iters", line_of(text, "iters"))
    assert "takes no options" in str(err)


def test_unknown_on_removal() -> None:
    text = NAV + "monitor: {on_removal: panic}\n"
    assert_names(refuse(text), "monitor.on_removal", line_of(text, "panic"))


# -- fleet ---------------------------------------------------------------------------------------


def test_duplicate_ids() -> None:
    text = NAV.replace("{id: cf3,", "{id: cf1,")
    err = refuse(text)
    assert_names(err, "fleet[2].id", line_of(text, "{id: cf1, start: [2.6"))
    assert "already used by fleet[0]" in str(err)


def test_start_outside_the_arena() -> None:
    text = NAV.replace("[1.75, 0.8, 0.0]", "[3.75, 0.8, 0.0]")
    err = refuse(text)
    assert_names(err, "fleet[1].start", line_of(text, "3.75"))
    assert "outside the arena" in str(err)


def test_starts_closer_than_the_safety_distance() -> None:
    text = NAV.replace("[2.6, 0.9, 0.0]", "[1.0, 0.9, 0.0]")
    err = refuse(text)
    assert_names(err, "fleet[2].start", line_of(text, "[1.0, 0.9"))
    assert "closer than the safety distance 0.3 m" in str(err)


def test_too_few_uavs_for_the_formation() -> None:
    text = NAV.replace("kind: pentagon", "kind: star")
    err = refuse(text)
    assert_names(err, "formation.kind", line_of(text, "kind: star"))
    assert "star cannot take the fleet's 5" in str(err) and "n = 10 only" in str(err)


def test_too_many_uavs_for_the_formation() -> None:
    text = NAV.replace("kind: pentagon", "kind: rhombus4")
    err = refuse(text)
    assert_names(err, "formation.kind")
    assert "rhombus4 cannot take the fleet's 5" in str(err)


def test_a_formation_that_cannot_take_two() -> None:
    two = "fleet:\n  - {id: a, start: [1, 1, 0]}\n  - {id: b, start: [2, 1, 0]}\n"
    text = NAV.replace(FLEET5, two).replace("pentagon", "triangle")
    assert "triangle cannot take the fleet's 2" in str(refuse(text))


# -- arena fit -----------------------------------------------------------------------------------


def test_formation_does_not_fit_at_its_centre() -> None:
    text = NAV.replace("center: [1.75, 1.75]", "center: [0.4, 1.75]")
    err = refuse(text)
    assert_names(err, "formation.center", line_of(text, "[0.4, 1.75]"))
    assert "does not fit in the arena" in str(err)


def test_formation_larger_than_the_arena() -> None:
    text = NAV.replace("spacing: 1.0, center: [1.75, 1.75]", "spacing: 2.5")
    err = refuse(text)
    assert_names(err, "formation.spacing")
    assert "larger than the arena" in str(err)


def test_landmark_where_the_formation_does_not_fit() -> None:
    text = NAV.replace("[1.2, 2.3]]", "[1.2, 3.2]]")
    err = refuse(text)
    assert_names(err, "navigation.landmarks[1]", line_of(text, "[1.2, 3.2]"))


def test_altitude_above_the_arena() -> None:
    text = NAV.replace("spacing: 1.0,", "spacing: 1.0, altitude: 2.5,")
    assert_names(refuse(text), "formation.altitude")


def test_trajectory_that_leaves_the_arena() -> None:
    text = (
        "type: trajectory\n"
        + FLEET5
        + "formation: {kind: pentagon}\n"
        + "trajectory: {path: circle, center: [1.75, 1.75], radius: 1.2, speed: 0.3}\n"
    )
    err = refuse(text)
    assert_names(err, "trajectory.radius", line_of(text, "radius"))


def test_rotation_point_where_the_turn_does_not_fit() -> None:
    text = (
        "type: rotation\n"
        + FLEET5
        + "formation: {kind: pentagon, center: [1.75, 1.75]}\n"
        + "rotation: {point: [0.6, 1.75], angle: 90, duration: 5}\n"
    )
    assert_names(refuse(text), "rotation.point")


def test_leg_longer_than_the_leg_limit_allows() -> None:
    text = NAV.replace("[[2.3, 2.3], [1.2, 2.3]]", "[[2.6, 2.6], [0.9, 0.9]]")
    err = refuse(text)
    assert_names(err, "navigation.landmarks[1]")
    # trapezoid, v_max = a_max = 1: 1 s ramps, so 3 s reach 1 * (3 - 1) = 2 m
    assert "2.00 m" in str(err) and "3 s leg limit" in str(err)


def test_take_off_limit_shorter_than_the_climb() -> None:
    text = NAV + "timing: {takeoff: 1.5}\n"
    err = refuse(text)
    assert_names(err, "timing.takeoff", line_of(text, "takeoff"))
    assert "2.00 s" in str(err)  # 1 m with a = 1: 2 * sqrt(1 / 1)


def test_landing_limit_shorter_than_the_descent() -> None:
    text = NAV + "timing: {landing: 1.0}\n"
    assert_names(refuse(text), "timing.landing")


SWITCH = (
    "type: formation_switch\n"
    + FLEET5
    + """\
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
formation_switch:
  sequence:
    - {kind: square, hold: 5}
"""
)


def test_landing_limit_defaults_to_the_mission_types_jury_value() -> None:
    # paper 4.1: the navigation's landing "will take 5 seconds"; 4.2: the formation switch
    # "should descend within 3 seconds"; the other types name none and keep 5 s
    assert parse_mission(NAV).timing.landing == 5.0
    assert parse_mission(SWITCH).timing.landing == 3.0
    assert parse_mission(SWITCH + "timing: {landing: 4.5}\n").timing.landing == 4.5


def test_a_descent_the_formation_switchs_3_s_cannot_hold_is_refused() -> None:
    # 1.8 m at v_max 0.5, a_max 1: 0.5 s ramps and 1.8 / 0.5 + 0.5 = 4.1 s; a navigation's
    # 5 s take it, a formation switch's 3 s do not
    slow = "limits: {v_max: 0.5}\n"
    nav = NAV.replace("center: [1.75, 1.75]", "center: [1.75, 1.75], altitude: 1.8")
    sw = SWITCH.replace("center: [1.75, 1.75]", "center: [1.75, 1.75], altitude: 1.8")
    assert parse_mission(nav + slow + "timing: {takeoff: 5, leg: 9}\n").timing.landing == 5.0
    err = refuse(sw + slow + "timing: {takeoff: 5, leg: 9}\n")
    assert_names(err, "timing.landing")
    assert "3 s is shorter than the 4.10 s" in str(err), err


def test_start_too_far_from_every_slot() -> None:
    # 2 s allow the 1 m climb (a = 1: 2 * sqrt(1 / 1)) and no more: every pad's slot is farther
    text = NAV + "timing: {takeoff: 2.0}\n"
    err = refuse(text)
    assert_names(err, "fleet[0].start")
    assert "nearest slot" in str(err) and "within the 2 s take-off limit" in str(err)


def test_rotation_faster_than_v_max() -> None:
    text = (
        "type: rotation\n"
        + FLEET5
        + "formation: {kind: pentagon, center: [1.75, 1.75]}\n"
        + "rotation: {point: [1.75, 1.75], angle: 360, duration: 2}\n"
    )
    err = refuse(text)
    assert_names(err, "rotation.duration", line_of(text, "duration"))


def test_smooth_rotation_needs_time_to_accelerate() -> None:
    text = (
        "type: rotation\n"
        + FLEET5
        + "limits: {v_max: 10}\n"
        + "formation: {kind: pentagon, center: [1.75, 1.75]}\n"
        + "rotation: {point: [1.75, 1.75], angle: 360, duration: 1.5, mode: arc}\n"
    )
    err = refuse(text)
    assert_names(err, "rotation.duration")
    assert "a_max" in str(err)


def test_trajectory_speed_over_v_max() -> None:
    text = (
        "type: trajectory\n"
        + FLEET5
        + "formation: {kind: pentagon}\n"
        + "trajectory: {path: circle, center: [1.75, 1.75], radius: 0.3, speed: 1.5}\n"
    )
    assert_names(refuse(text), "trajectory.speed")


# -- type-specific -------------------------------------------------------------------------------
