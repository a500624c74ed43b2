"""The state feed's pure parts: the per-UAV budget in turn and the swarm document."""

from __future__ import annotations

import json

import numpy as np

from gcs.station.statefeed import RoundRobin, Snapshot, swarm_doc, uav_doc


def test_within_the_budget_every_uav_every_sample() -> None:
    feed = RoundRobin(budget=1000, rate=10.0)
    assert feed.rows(100) == list(range(100))
    assert feed.rows(3) == [0, 1, 2]


def test_over_the_budget_uavs_take_turns() -> None:
    feed = RoundRobin(budget=1000, rate=10.0)  # 100 per sample
    seen = [feed.rows(250) for _ in range(5)]
    assert [len(r) for r in seen] == [100] * 5
    flat = [k for rows in seen for k in rows]
    assert flat[:250] == list(range(250)) and flat[250:] == list(range(250))[:250]  # wraps
    counts = np.bincount(flat, minlength=250)
    assert counts.min() == 2 and counts.max() == 2


def test_a_fractional_share_is_carried_so_the_budget_holds() -> None:
    feed = RoundRobin(budget=5, rate=10.0)  # half a message a sample
    assert [feed.rows(4) for _ in range(6)] == [[], [0], [], [1], [], [2]]
    feed = RoundRobin(budget=250, rate=100.0)  # 2.5 a sample: 250 a second, not 200 or 300
    sent = [feed.rows(1000) for _ in range(100)]
    assert sum(len(r) for r in sent) == 250
    assert {len(r) for r in sent} == {2, 3}
    flat = [k for rows in sent for k in rows]
    assert flat == list(range(250))  # in turn, none skipped


def test_no_budget_no_per_uav_messages() -> None:
    assert RoundRobin(budget=0, rate=10.0).rows(10) == []
    assert RoundRobin(budget=0, rate=10.0).rows(0) == []


def test_the_swarm_document_is_valid_json_row_for_row() -> None:
    pos = np.array([[1.23456, 2.0, 3.0], [np.nan, 0.0, np.inf]])
    snap = Snapshot(
        0.123456, ("a", "b"), pos, np.zeros((2, 3)), np.array([0.5, np.nan]),
        ("flying", "lost"), np.array([True, False]),
    )  # fmt: skip
    doc = json.loads(json.dumps(swarm_doc(snap), allow_nan=False))
    assert doc["t"] == 0.1235 and doc["ids"] == ["a", "b"]
    assert doc["pos"] == [[1.2346, 2.0, 3.0], [None, 0.0, None]]
    assert doc["battery"] == [0.5, None] and doc["active"] == [True, False]
    for k in range(2):
        one = uav_doc(snap, k)
        assert [one[key] for key in ("pos", "battery", "status", "active")] == [
            doc[key][k] for key in ("pos", "battery", "status", "active")
        ]
