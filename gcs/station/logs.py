"""The station's flight logs on disk: keep the newest ``station.keep_logs`` of them.

The station names every flight log ``<UTC yyyymmdd-hhmmss>-<mission>[-k].jsonl`` (or
``.jsonl.gz``) in ``station.log_dir`` (``gcs.runtime.recorder.flight_log_path``; ``-k``: the k-th
flight of that mission within one second), so the names give the order the flights began. Only
files of that form are counted and removed: whatever else the directory holds is left alone.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

log = logging.getLogger(__name__)

STATION_LOG = re.compile(r"(\d{8}-\d{6})-(.+?)(?:-(\d+))?\.jsonl(?:\.gz)?")


def _order(path: Path) -> tuple[str, str, int]:
    """Start time, then mission, then the ``-k`` of a second flight in the same second."""
    m = STATION_LOG.fullmatch(path.name)
    assert m is not None
    return m[1], m[2], int(m[3] or 1)


def station_logs(log_dir: Path) -> list[Path]:
    """The station's flight logs in ``log_dir``, oldest first ([] if it does not exist)."""
    try:
        names = [p for p in log_dir.iterdir() if STATION_LOG.fullmatch(p.name) and p.is_file()]
    except OSError:
        return []
    return sorted(names, key=_order)


def prune_logs(log_dir: Path, keep: int) -> list[Path]:
    """Remove all but the newest ``keep`` flight logs (``keep`` 0: keep all); the removed.

    A file that cannot be removed is logged and skipped: pruning never fails a mission.
    """
    if keep <= 0:
        return []
    removed: list[Path] = []
    for path in station_logs(log_dir)[:-keep]:
        try:
            path.unlink()
        except FileNotFoundError:
            continue
        except OSError as exc:
            log.warning("cannot remove old flight log %s: %s", path, exc)
            continue
        removed.append(path)
    if removed:
        log.info("removed %d old flight log(s), keeping the newest %d", len(removed), keep)
    return removed
