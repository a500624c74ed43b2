"""The swarm's state on the bus: one swarm message per sample, per-UAV messages within a budget.

Two topics carry the same samples (docs/bus.md):

- ``swarm``: every sample, every UAV, in one columnar message (``{"t", "ids", "pos", "vel",
  "battery", "status", "active"}``, row k of each column is UAV ``ids[k]``). Its cost hardly
  grows with the swarm: one publish of a few dozen kB for 1000 UAVs.
- ``uav/<id>/state``: the one-UAV document, at most ``budget`` messages per second in all. A
  message costs the station ~0.3 ms of CPU, so 1000 UAVs at 10 Hz cannot all be sent per UAV
  (they starved the broker connection's keep-alive); when n x rate exceeds the budget, each
  sample carries the next ``budget / rate`` UAVs in turn, and every UAV's topic is refreshed at
  ``budget / n`` Hz instead of ``rate``.

Pure: the bus (``gcs.station.bus``) publishes what this builds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The swarm's state at station time ``t`` (rows in the order of ``ids``)."""

    t: float
    ids: tuple[str, ...]
    pos: np.ndarray
    vel: np.ndarray
    battery: np.ndarray
    status: tuple[str, ...]
    active: np.ndarray


def finite(value: Any) -> float | None:
    """A float rounded to 0.1 mm, or None (JSON null) when it is not finite."""
    v = float(value)
    return round(v, 4) if math.isfinite(v) else None


def rounded(values: Any) -> Any:
    """Floats (any shape) rounded to 0.1 mm as lists, NaN and infinities as None: the one
    rounding of both topics, so a swarm row and its UAV's message say the same."""
    arr = np.asarray(np.round(np.asarray(values, dtype=float), 4))
    finite_ = np.isfinite(arr)
    if finite_.all():
        return arr.tolist()
    out = arr.astype(object)
    out[~finite_] = None
    return out.tolist()


def swarm_doc(snap: Snapshot) -> dict[str, Any]:
    """The ``swarm`` message of a sample."""
    return {
        "t": round(snap.t, 4),
        "ids": list(snap.ids),
        "pos": rounded(snap.pos),
        "vel": rounded(snap.vel),
        "battery": rounded(snap.battery),
        "status": list(snap.status),
        "active": [bool(a) for a in snap.active],
    }


def uav_doc(snap: Snapshot, k: int) -> dict[str, Any]:
    """The ``uav/<id>/state`` message of row k of a sample."""
    return {
        "t": round(snap.t, 4),
        "id": snap.ids[k],
        "pos": rounded(snap.pos[k]),
        "vel": rounded(snap.vel[k]),
        "battery": rounded(snap.battery[k]),
        "status": snap.status[k],
        "active": bool(snap.active[k]),
    }


class RoundRobin:
    """Which rows of each sample get a per-UAV message: all of them while n x rate is within
    the budget, else the next ``budget / rate`` rows in turn. A fractional share is carried
    from sample to sample (2.5 a sample: 2, 3, 2, 3, ...), so the rows sent per second are the
    budget itself, also when it is below one a sample."""

    def __init__(self, budget: int, rate: float) -> None:
        self.per_sample = budget / rate  # 0: no per-UAV messages at all
        self._next = 0
        self._credit = 0.0

    def rows(self, n: int) -> list[int]:
        if n <= self.per_sample:
            return list(range(n))
        self._credit += self.per_sample
        count = int(self._credit)
        self._credit -= count
        start = self._next % n
        self._next = start + count
        return [(start + j) % n for j in range(count)]
