"""The station keeps its newest flight logs and never touches anything else in log_dir."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gcs.station.config import parse_config
from gcs.station.logs import prune_logs, station_logs

FLIGHTS = [
    "20261201-090000-navigation_square.jsonl",
    "20261201-090000-navigation_square-2.jsonl",
    "20261201-101500-rotation.jsonl.gz",
    "20261202-080000-split_merge_star.jsonl",
    "20261216-235959-navigation_square.jsonl",
]
OTHERS = ["notes.txt", "navigation_square.jsonl", "2026-12-01-mine.jsonl", "20261201.jsonl"]


def make(tmp_path: Path) -> Path:
    d = tmp_path / "logs"
    d.mkdir()
    # written in another order than their names, with mtimes saying the opposite
    for k, name in enumerate(reversed(FLIGHTS + OTHERS)):
        (d / name).write_text(name)
        os.utime(d / name, (1_000_000 + k, 1_000_000 + k))
    (d / "20261203-000000-a-directory.jsonl").mkdir()
    return d


def test_the_newest_by_name_are_kept_and_other_files_left_alone(tmp_path: Path) -> None:
    d = make(tmp_path)
    assert [p.name for p in station_logs(d)] == FLIGHTS
    removed = prune_logs(d, 2)
    assert [p.name for p in removed] == FLIGHTS[:3]
    left = sorted(p.name for p in d.iterdir())
    assert left == sorted([*FLIGHTS[3:], *OTHERS, "20261203-000000-a-directory.jsonl"])
    assert prune_logs(d, 2) == []  # nothing more to do


def test_keep_0_keeps_everything_and_a_missing_directory_is_no_error(tmp_path: Path) -> None:
    d = make(tmp_path)
    assert prune_logs(d, 0) == [] and len(station_logs(d)) == len(FLIGHTS)
    assert prune_logs(tmp_path / "nowhere", 3) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root removes files from read-only directories")
def test_a_log_that_cannot_be_removed_is_skipped_not_raised(tmp_path: Path) -> None:
    d = make(tmp_path)
    d.chmod(0o500)
    try:
        assert prune_logs(d, 1) == []
    finally:
        d.chmod(0o700)
    assert len(station_logs(d)) == len(FLIGHTS)


def test_the_default_keeps_a_thousand(tmp_path: Path) -> None:
    cfg = parse_config({"fleet": [{"uri": "sim://"}]}, tmp_path)
    assert cfg.keep_logs == 1000
    cfg = parse_config({"fleet": [{"uri": "sim://"}], "station": {"keep_logs": 0}}, tmp_path)
    assert cfg.keep_logs == 0
