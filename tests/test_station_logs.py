"""The station keeps its newest flight logs, never touches anything else in log_dir, and writes
them thinned and compressed when told."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.runtime.recorder import flight_log_path, load_log
from gcs.station.config import ConfigError, parse_config
from gcs.station.logs import prune_logs, station_logs
from gcs.station.remote import Command
from tests.support.missions import SOAK_MISSION, soak_config
from tests.support.station import Events, running_station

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


async def test_the_station_writes_thinned_compressed_logs_when_told(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    cfg = dataclasses.replace(soak_config(logs), log_every=5, log_gzip=True)
    async with running_station(cfg, SimClock()) as station:
        events = Events(station)
        reply = await station.commands.handle_command(
            Command(id="1", cmd="start", args={"document": SOAK_MISSION})
        )
        assert reply.ok, reply
        end = await events.wait("mission_end", timeout=60.0)
        assert end.detail["state"] == "done"
        await station.idle.wait()
    [path] = station_logs(logs)
    assert path.name.endswith(".jsonl.gz")
    assert path.read_bytes()[:2] == b"\x1f\x8b"  # gzip
    flight = load_log(path)
    assert flight.complete and len(flight.times) > 10
    steps = np.diff(flight.times)
    assert np.allclose(steps, 5 / cfg.control_rate)  # every 5th tick of the 50 Hz loop


@pytest.mark.parametrize(
    ("station", "message"),
    [
        ({"log_every": 0}, "station.log_every must be a whole number of ticks >= 1, got 0"),
        ({"log_every": 2.5}, "station.log_every must be a whole number of ticks >= 1"),
        ({"log_gzip": "yes"}, "station.log_gzip must be true or false, got 'yes'"),
    ],
)
def test_bad_log_options_are_refused(station: dict[str, object], message: str) -> None:
    doc = {"station": station, "fleet": [{"uri": "sim://?n=2"}]}
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        parse_config(doc)


def test_a_second_compressed_log_in_the_same_second_gets_its_own_name(tmp_path: Path) -> None:
    for suffix in (".jsonl", ".jsonl.gz"):
        for _ in range(20):  # both names within one UTC second (retry across a boundary)
            first = flight_log_path(tmp_path, "m", unique=True, suffix=suffix)
            first.write_bytes(b"")
            second = flight_log_path(tmp_path, "m", unique=True, suffix=suffix)
            if first.name[:15] == second.name[:15]:
                break
            for p in tmp_path.iterdir():
                p.unlink()
        assert first.name.endswith(f"-m{suffix}") and second.name.endswith(f"-m-2{suffix}")
        for p in tmp_path.iterdir():
            p.unlink()
