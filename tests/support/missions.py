"""Small mission documents and station configs shared by tests and benchmarks."""

from __future__ import annotations

import asyncio
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs.station.config import StationConfig, parse_config


def fleet_yaml(ids: Sequence[str], starts: Sequence[Sequence[float]]) -> str:
    """The ``fleet:`` entries of a mission file, one per UAV on its pad (z = 0)."""
    return "\n".join(
        f"  - {{id: {u}, start: [{p[0]}, {p[1]}, 0.0]}}" for u, p in zip(ids, starts, strict=True)
    )


# Four UAVs on the corners of a 1.7 m square; a square formation, one landmark.
SQUARE_IDS = ["u1", "u2", "u3", "u4"]
SQUARE_STARTS = [[0.9, 0.9], [2.6, 0.9], [0.9, 2.6], [2.6, 2.6]]


def square_doc(first_hold: float, hold: float | None = None) -> str:
    """The square mission: ``first_hold`` once formed, ``hold`` (default: the same) after the
    landmark."""
    return f"""\
type: navigation
name: square
fleet:
{fleet_yaml(SQUARE_IDS, SQUARE_STARTS)}
formation: {{kind: square, spacing: 1.0, center: [1.75, 1.75]}}
timing: {{first_hold: {first_hold}, hold: {first_hold if hold is None else hold}}}
monitor: {{telemetry_timeout: 3.0}}
navigation:
  landmarks: [[2.0, 2.0]]
  return: false
"""


# The soak: five UAVs that fly 35 s on a battery; each mission takes about a third of it.
SOAK_IDS = ["s1", "s2", "s3", "s4", "s5"]
SOAK_STARTS = [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [0.5, 2.5], [2.5, 2.5]]
SOAK_ENDURANCE = 35.0
SOAK_MISSION = f"""\
type: navigation
name: soak
fleet:
{fleet_yaml(SOAK_IDS, SOAK_STARTS)}
formation: {{kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}}
timing: {{first_hold: 3, hold: 2}}
limits: {{endurance: {SOAK_ENDURANCE}}}
navigation:
  landmarks: [[2.0, 2.0]]
  return: false
"""


def soak_config(
    log_dir: Path, swap_after: str | None = None, keep_logs: int | None = None
) -> StationConfig:
    """A station without bus or console over the soak fleet (``swap_after``: the sim's option;
    None: its default; ``keep_logs``: the station's, None: its default)."""
    uri = f"sim://?endurance={SOAK_ENDURANCE:g}"
    if swap_after is not None:
        uri += f"&swap_after={swap_after}"
    doc: dict[str, Any] = {
        "station": {"name": "soak", "log_dir": str(log_dir)},
        "fleet": [{"uri": uri, "ids": SOAK_IDS, "starts": SOAK_STARTS}],
    }
    if keep_logs is not None:
        doc["station"]["keep_logs"] = keep_logs
    return parse_config(doc)


def resources() -> tuple[int, int, int]:
    """asyncio tasks, open file descriptors, threads of this process."""
    return len(asyncio.all_tasks()), len(os.listdir("/proc/self/fd")), threading.active_count()
