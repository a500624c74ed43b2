"""Seeded disturbance targets shared by the disturbance tests and bench/matrix.py."""

from __future__ import annotations

from typing import Any

import numpy as np


def near_pair(plan: Any, rng: np.random.Generator) -> tuple[float, int, np.ndarray, np.ndarray]:
    """A time 1-2 s into the plan's first hold of 3 s or more, a UAV (index) drawn from
    ``rng``, the unit vector from it to its nearest neighbour, and the planned positions (n, 3)
    at that time."""
    hold = next(p for p in plan.phases if p.kind == "hold" and p.t1 - p.t0 >= 3.0)
    at = round(float(hold.t0) + 1.0 + float(rng.uniform(0.0, 1.0)), 2)
    pos, _ = plan.sample(at)
    k = int(rng.integers(len(pos)))
    d = np.linalg.norm(pos - pos[k], axis=1)
    d[k] = np.inf
    j = int(np.argmin(d))
    return at, k, (pos[j] - pos[k]) / d[j], pos
