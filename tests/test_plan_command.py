"""``gcs plan``: the report, the JSON document and the exit status."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.cli.main import main

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def test_report_has_the_phase_assignment_and_stage_tables(capsys: pytest.CaptureFixture) -> None:
    assert main(["plan", str(MISSIONS / "navigation_pentagon.yaml")]) == 0
    out = capsys.readouterr().out
    assert "Phases" in out and "hold_start" in out and "land" in out
    assert "[reference point] - [UAV]" in out and "[0, 1, 2, 3, 4] - [" in out
    assert "Stage times per UAV" in out and "makespan = max over UAVs" in out
    assert "[ok] separation" in out and "Plan is feasible." in out


def test_json_document(capsys: pytest.CaptureFixture) -> None:
    code = main(["plan", str(MISSIONS / "split_merge_star.yaml"), "--json", "--solver",
                 "bottleneck", "--seed", "3"])  # fmt: skip
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("makespan", "phases", "assignments", "checks", "uavs"):
        assert key in doc
    assert doc["solver"] == {"name": "bottleneck", "seed": 3}
    assert all(a["solver"] == "bottleneck" for a in doc["assignments"])
    assert len(doc["uavs"]) == 10
    assert doc["makespan"] == pytest.approx(max(u["total"] for u in doc["uavs"]))
    assert [p["name"] for p in doc["phases"]][:2] == ["takeoff", "hold_start"]
    # exactly the schema documented in docs/missions.md
    assert set(doc) == {
        "mission", "type", "source", "solver", "makespan", "t0", "t_end", "feasible", "phases",
        "assignments", "checks", "uavs",
    }  # fmt: skip
    phase_keys = {"name", "kind", "t0", "t1", "duration", "limit", "formation", "assignment",
                  "uavs"}  # fmt: skip
    assert all(set(p) == phase_keys for p in doc["phases"])
    assert {p["kind"] for p in doc["phases"]} <= {
        "takeoff", "transition", "hold", "rotation", "path", "land",
    }  # fmt: skip
    record_keys = {"phase", "formation", "slots", "solver", "objective", "iterations", "elapsed",
                   "conflicts"}  # fmt: skip
    assert all(set(a) == record_keys for a in doc["assignments"])
    assert set(doc["checks"]) == {"ok", "items"}
    assert all(set(c) == {"name", "ok", "detail"} for c in doc["checks"]["items"])
    assert all(set(u) == {"id", "start", "total", "stage_times"} for u in doc["uavs"])


def test_refused_file_exits_2_with_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bad = tmp_path / "bad.yaml"
    text = (
        (MISSIONS / "navigation_pentagon.yaml").read_text().replace("spacing: 1.0", "spacing: -1")
    )
    bad.write_text(text)
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "formation.spacing must be positive" in err and f"{bad} line" in err


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["plan", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_failing_plan_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    text = (MISSIONS / "navigation_pentagon.yaml").read_text()
    short = tmp_path / "short.yaml"
    short.write_text(text.replace("endurance: 420.0", "endurance: 30.0"))
    assert main(["plan", str(short)]) == 3
    out = capsys.readouterr().out
    assert "[FAIL] endurance" in out and "Plan FAILS its checks." in out


NAV = (MISSIONS / "navigation_pentagon.yaml").read_text()
BROKEN = {
    "unknown-key": (NAV.replace("name: navigation", "colour: red\nname: navigation"), "colour"),
    "wrong-type": (NAV.replace("v_max: 1.0 ", "v_max: fast"), "limits.v_max"),
    "nan": (NAV.replace("spacing: 1.0 ", "spacing: .nan"), "formation.spacing"),
    "duplicate-id": (NAV.replace("id: cf3", "id: cf1"), "fleet[2].id"),
    "too-close": (NAV.replace("[2.6, 0.9, 0.0]", "[0.95, 0.9, 0.0]"), "fleet[2].start"),
    "no-fit": (NAV.replace("spacing: 1.0 ", "spacing: 3.0"), "formation.center"),
    "time-window": (NAV.replace("landing: 5.0 ", "landing: 0.5"), "timing.landing"),
    "empty": ("", "is empty"),
    "alias-cycle": ("type: navigation\nfleet: &a [*a]\n", "fleet[0]"),
    "binary": (b"\x89PNG\r\n\x1a\n\x00\xff", "not a UTF-8 text file"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_files_exit_2_with_one_sentence(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    content, names = BROKEN[case]
    path = tmp_path / f"{case}.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    assert main(["plan", str(path)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert captured.out == "" and err.count("\n") == 0, err
    assert err.startswith(f"gcs plan: {path}") and err.endswith(".") and names in err, err


def test_a_directory_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["plan", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"gcs plan: {tmp_path}: cannot be read (Is a directory)."
