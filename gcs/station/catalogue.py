"""Which missions a station may fly: by name from its mission directory, or inline documents.

``load_requested`` turns a ``start`` command's arguments into a validated ``MissionSpec``
(``gcs.missionfile.parse_mission`` / ``load_mission``); ``check_against_station`` refuses a
mission the station cannot fly: UAVs it does not have or that are not connected, an arena
outside the station's geofence, a safety distance below the station's. Every refusal is one
sentence.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gcs.missionfile import MissionError, load_mission, parse_mission
from gcs.model.mission import MissionSpec
from gcs.station.config import StationConfig

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
SUFFIXES = (".yaml", ".yml")


class Refusal(ValueError):
    """A start the station refuses; the message is the reply's reason."""


def available(mission_dir: Path) -> list[str]:
    """Names of the mission files in ``mission_dir`` (sorted)."""
    try:
        return sorted(p.stem for p in mission_dir.iterdir() if p.suffix in SUFFIXES and p.is_file())
    except OSError:
        return []


def mission_file(mission_dir: Path, name: str) -> Path:
    """The file of mission ``name``; Refusal for a bad or unknown name."""
    if not _NAME.fullmatch(name) or ".." in name or "/" in name or "\\" in name:
        raise Refusal(
            f"mission name {name!r} must be a plain file name from the mission directory "
            "(letters, digits, _ . -; no path separators)"
        )
    stem = name
    for suffix in SUFFIXES:
        if name.endswith(suffix):
            stem = name[: -len(suffix)]
    for suffix in SUFFIXES:
        path = mission_dir / f"{stem}{suffix}"
        if path.is_file():
            return path
    names = available(mission_dir)
    shown = ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")
    raise Refusal(f"unknown mission {name!r} (available: {shown or 'none'})")


def load_requested(args: Mapping[str, Any], cfg: StationConfig) -> tuple[MissionSpec, str]:
    """The validated mission of a ``start`` command and its display name."""
    if "mission" in args:
        name = str(args["mission"])
        path = mission_file(cfg.mission_dir, name)
        try:
            spec = load_mission(path)
        except MissionError as exc:
            raise Refusal(f"mission {name!r} is invalid: {exc}") from None
        return spec, path.stem
    document = args["document"]
    try:
        spec = parse_mission(document, source="<inline>")
    except MissionError as exc:
        raise Refusal(f"invalid mission document: {exc}") from None
    return spec, _slug(spec.name) or "inline"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.")[:40]


def _inside(spec: MissionSpec, cfg: StationConfig) -> bool:
    a, s = spec.arena, cfg.arena
    tol = 1e-9
    return (
        a.xmin >= s.xmin - tol
        and a.xmax <= s.xmax + tol
        and a.ymin >= s.ymin - tol
        and a.ymax <= s.ymax + tol
        and a.zmin >= s.zmin - tol
        and a.zmax <= s.zmax + tol
    )


def check_against_station(
    spec: MissionSpec,
    cfg: StationConfig,
    station_ids: Sequence[str],
    connected: Callable[[str], bool],
    landing: Callable[[str], bool] = lambda _: False,
) -> None:
    """Refusal when the station cannot fly ``spec`` (see the module docstring)."""
    known = set(station_ids)
    for uav in spec.uav_ids:
        if uav not in known:
            raise Refusal(
                f"unknown UAV {uav!r} in the mission's fleet; the station has "
                f"{', '.join(station_ids) or 'no UAVs'}"
            )
    for uav in spec.ids:  # a joining UAV (add_uav) may appear later
        if not connected(uav):
            raise Refusal(f"UAV {uav!r} of the mission is not connected")
        if landing(uav):
            raise Refusal(f"UAV {uav!r} of the mission is still landing")
    if not _inside(spec, cfg):
        s = cfg.arena
        station = f"x {s.xmin:g}..{s.xmax:g}, y {s.ymin:g}..{s.ymax:g}, z {s.zmin:g}..{s.zmax:g}"
        raise Refusal(
            f"the mission's arena ({spec.arena.describe()}) is not inside the station's arena "
            f"({station})"
        )
    if spec.limits.safety < cfg.safety_distance - 1e-12:
        raise Refusal(
            f"the mission's limits.safety {spec.limits.safety:g} m is below the station's "
            f"safety distance {cfg.safety_distance:g} m"
        )
