"""Options of the MAVLink adapter, from ``LinkOptions.extra`` and the URI's query string.

``udpin:0.0.0.0:14550?signing_key=<64 hex>&tlog=flight.tlog`` and
``LinkOptions(extra={"signing_key": ..., "tlog": ...})`` are equivalent; ``extra`` wins when
both set an option. Every option has a default; a bad value is a ValueError naming it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.links.flags import parse_flag
from gcs.links.mavlink.codec import mavlink, parse_signing_key
from gcs.links.mavlink.command import ACK_TIMEOUT, RETRIES
from gcs.links.mavlink.frames import GeoOrigin

OPTIONS: dict[str, str] = {
    "signing_key": "64 hex digits: sign everything sent, reject unsigned and forged frames",
    "link_id": "signing link id 0..255 (default 0)",
    "tlog": "path of a .tlog recording every frame in and out",
    "heartbeat_timeout": "s without heartbeat before a vehicle is reported lost (default 5)",
    "rejoin_heartbeats": "heartbeats a lost vehicle must send to come back (default 3)",
    "gcs_heartbeat_hz": "rate of the station's own HEARTBEAT (default 2)",
    "ack_timeout": f"s to wait for a COMMAND_ACK per attempt (default {ACK_TIMEOUT:g})",
    "retries": f"command attempts after the first (default {RETRIES})",
    "keepalive_hz": "rate at which the last setpoint is repeated when none is sent (default 10)",
    "stream_rates": "NAME=HZ,... rates requested with SET_MESSAGE_INTERVAL, or 'none'",
    "setpoint_budget": "setpoints/s the link sends to the whole fleet: each vehicle gets at most "
    "its share (not below 10 Hz), later ones of the runtime replace the pending one "
    "(default 2500; 0: every setpoint is sent)",
    "stream_budget": "telemetry messages/s asked of the whole fleet: per-vehicle stream rates "
    "are scaled down to fit (default 1000; 0: no scaling)",
    "origin": "lat,lon[,alt] of the world ENU origin: vehicles' local frames placed by HOME",
    "sysid": "the station's system id (default 255)",
    "compid": "the station's component id (default 190, MAV_COMP_ID_MISSIONPLANNER)",
    "expect": "vehicles to wait for in connect() when no ids are given (default 1)",
    "n": "how many vehicles this link carries (same as expect; for multi-link flights)",
    "sysids": "system ids of options.ids, in order (default: ascending discovery order)",
    "takeoff_timeout": "extra s allowed for a take-off to reach its altitude (default 15)",
    "require_failsafes": "true (default): a vehicle whose link-loss failsafes could not be set "
    "and read back is not armed; false: it is armed anyway (the error is logged)",
}


def _stream_rates(value: Any, telemetry_hz: float) -> dict[int, float]:
    if value is None:
        value = {
            "LOCAL_POSITION_NED": telemetry_hz,
            "ATTITUDE": min(telemetry_hz, 10.0),  # yaw only
            "EXTENDED_SYS_STATE": 2.0,
            "GLOBAL_POSITION_INT": 2.0,
            "GPS_RAW_INT": 0.0,  # not used: off
        }
    if isinstance(value, str):
        text = value.strip()
        if text.lower() in ("", "none", "off"):
            return {}
        pairs: dict[str, Any] = {}
        for item in text.split(","):
            name, eq, hz = item.partition("=")
            if not eq:
                raise ValueError(f"stream_rates item {item!r} must be NAME=HZ")
            pairs[name.strip()] = hz
        value = pairs
    if not isinstance(value, Mapping):
        raise ValueError(f"stream_rates must be NAME=HZ pairs, got {value!r}")
    rates: dict[int, float] = {}
    for name, hz in value.items():
        key = str(name).upper()
        msgid = getattr(mavlink, f"MAVLINK_MSG_ID_{key}", None)
        if msgid is None:
            raise ValueError(f"stream_rates names an unknown MAVLink message {name!r}")
        rate = _number("stream_rates", hz)
        rates[int(msgid)] = rate
    return rates


def _number(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"MAVLink option {name} must be a number, got {value!r}") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"MAVLink option {name} must be in [{lo:g}, {hi:g}], got {value!r}")
    return x


def _ints(name: str, value: Any) -> list[int]:
    items = value.split(",") if isinstance(value, str) else list(value)
    try:
        out = [int(v) for v in items]
    except (TypeError, ValueError):
        raise ValueError(f"MAVLink option {name} must be integers, got {value!r}") from None
    if any(not 1 <= v <= 255 for v in out):
        raise ValueError(f"MAVLink option {name} must hold system ids 1..255, got {out}")
    return out


@dataclass(frozen=True)
class MavlinkConfig:
    signing_key: bytes | None = None
    link_id: int = 0
    tlog: Path | None = None
    heartbeat_timeout: float = 5.0
    rejoin_heartbeats: int = 3
    # 2 Hz, not the usual 1: the vehicles' GCS-loss failsafe (COM_DL_LOSS_T / FS_GCS_TIMEOUT, 5 s)
    # then needs 10 heartbeats lost in a row, not 5 (20 % loss: 1e-7 instead of 3e-4 a second)
    gcs_heartbeat_hz: float = 2.0
    ack_timeout: float = ACK_TIMEOUT
    retries: int = RETRIES
    keepalive_hz: float = 10.0
    stream_rates: dict[int, float] = field(default_factory=dict)
    stream_budget: float = 1000.0
    setpoint_budget: float = 2500.0
    origin: GeoOrigin | None = None
    sysid: int = 255
    compid: int = 190
    expect: int | None = None
    sysids: list[int] | None = None
    takeoff_timeout: float = 15.0
    require_failsafes: bool = True

    @classmethod
    def build(
        cls, query: Mapping[str, str], extra: Mapping[str, Any], telemetry_hz: float
    ) -> MavlinkConfig:
        raw: dict[str, Any] = dict(query)
        raw.update(extra)
        if "n" in raw:
            raw.setdefault("expect", raw.pop("n"))
        unknown = sorted(set(raw) - set(OPTIONS))
        if unknown:
            raise ValueError(
                f"unknown MAVLink option {unknown[0]!r}; known options: {', '.join(OPTIONS)}"
            )
        kw: dict[str, Any] = {}
        if raw.get("signing_key") not in (None, ""):
            kw["signing_key"] = parse_signing_key(raw["signing_key"])
        if "link_id" in raw:
            kw["link_id"] = int(_number("link_id", raw["link_id"], 0, 255))
        if raw.get("tlog") not in (None, ""):
            kw["tlog"] = Path(str(raw["tlog"]))
        for name, lo, hi in (
            ("heartbeat_timeout", 0.1, 3600.0),
            ("gcs_heartbeat_hz", 0.01, 100.0),
            ("ack_timeout", 0.01, 60.0),
            ("keepalive_hz", 0.5, 100.0),
            ("takeoff_timeout", 0.0, 3600.0),
            ("stream_budget", 0.0, 1e7),
            ("setpoint_budget", 0.0, 1e7),
        ):
            if name in raw:
                kw[name] = _number(name, raw[name], lo, hi)
        for name, lo, hi in (
            ("rejoin_heartbeats", 1, 100),
            ("retries", 0, 100),
            ("sysid", 1, 255),
            ("compid", 0, 255),
            ("expect", 0, 10000),
        ):
            if name in raw:
                value = _number(name, raw[name], lo, hi)
                if value != int(value):
                    raise ValueError(f"MAVLink option {name} must be an integer, got {raw[name]!r}")
                kw[name] = int(value)
        kw["stream_rates"] = _stream_rates(raw.get("stream_rates"), telemetry_hz)
        if raw.get("origin") not in (None, ""):
            o = raw["origin"]
            kw["origin"] = (
                o
                if isinstance(o, GeoOrigin)
                else (GeoOrigin.parse(o) if isinstance(o, str) else GeoOrigin(*map(float, o)))
            )
        if raw.get("sysids") not in (None, ""):
            kw["sysids"] = _ints("sysids", raw["sysids"])
        if "require_failsafes" in raw:
            flag = parse_flag(raw["require_failsafes"])
            if flag is None:
                raise ValueError(
                    "MAVLink option require_failsafes must be true or false, "
                    f"got {raw['require_failsafes']!r}"
                )
            kw["require_failsafes"] = flag
        return cls(**kw)


def fleet_rates(rates: Mapping[int, float], n: int, budget: float) -> dict[int, float]:
    """The per-vehicle ``rates`` scaled so that n vehicles together send at most ``budget``
    messages/s (0: unscaled); no stream goes below 1 Hz (or its own rate, if lower) nor off.

    One socket and one event loop decode everything the fleet sends: 100 vehicles at the
    single-vehicle rates (~70 messages/s each) are 7,000 datagrams/s, more than a station
    process that also runs the control loop drains, and the backlog in the socket buffer
    delays telemetry and acknowledgements by seconds before it overflows.
    """
    total = n * sum(hz for hz in rates.values() if hz > 0)
    if budget <= 0 or total <= budget:
        return dict(rates)
    f = budget / total
    return {m: (max(hz * f, min(hz, 1.0)) if hz > 0 else hz) for m, hz in rates.items()}


def setpoint_period(n: int, budget: float) -> float:
    """Least time between two setpoints to one of n vehicles under ``budget`` setpoints/s of
    the fleet (0: none); never more than 0.1 s (10 Hz: PX4 needs 2 Hz, MAVSDK streams 20)."""
    if budget <= 0 or n <= 0:
        return 0.0
    return min(n / budget, 0.1)


def validate(query: Mapping[str, str], extra: Mapping[str, Any]) -> None:
    """The option checks of ``MavlinkConfig.build`` (no telemetry rate needed)."""
    MavlinkConfig.build(query, extra, 10.0)


__all__ = ["OPTIONS", "MavlinkConfig", "fleet_rates", "setpoint_period", "validate"]
