"""Crazyflie link URIs: one or many cflib URIs, ranges, and the adapter's query options.

``radio://0/80/2M/E7E7E7E701``                  one Crazyflie through a Crazyradio
``radio://0/80/2M/E7E7E7E701-E7E7E7E705``       five, addresses ...01 to ...05 (``-05`` also works)
``usb://0``                                     one over USB
``udp://127.0.0.1:19850``                       one CrazySim / simulated Crazyflie
``udp://127.0.0.1:19850-19854``                 five on consecutive ports
``udp://127.0.0.1:19850,udp://10.0.0.2:19850``  a comma-separated list of any of the above

Options go after ``?`` (e.g. ``udp://127.0.0.1:19850-19854?rate=50&mode=hl``):

``rate``       state log rate in Hz (default ``LinkOptions.telemetry_hz``)
``mode``       ``stream`` (setpoints from the control loop at its rate, default) or ``hl``
               (the control loop's references become high-level ``go_to`` waypoints 0.5 s
               apart: 2 packets/s per vehicle instead of the loop rate, coarser tracking)
``setpoint``   ``full`` (full-state: position + velocity feed-forward, default) or ``position``
``lost``       seconds without log data before a vehicle is reported lost (``lost_after``)
``timeout``    connect timeout per vehicle in seconds (``connect_timeout``)
``reconnect``  ``1`` (default) or ``0``: try to reconnect lost vehicles with backoff
``partial``    ``0`` (default: connect fails unless every vehicle answers) or ``1``
``cache``      TOC cache directory (default: the user cache dir), ``none`` to disable
``budget``     packets/s of one Crazyradio, shared by the vehicles on it (default: from the
               data rate, 1000 at 2M; see :mod:`gcs.links.crazyflie.radio`), a data rate
               (``2M``, ``1M``, ``250K``) for its default, or ``0`` for none
``radio``      the simulated radio (an index) the ``udp://`` vehicles share; without it they
               have no shared budget (CrazySim: one UDP socket each)
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any
from urllib.parse import parse_qsl

from gcs.links.crazyflie.radio import parse_budget
from gcs.links.flags import parse_flag

OPTIONS = (
    "rate", "mode", "setpoint", "lost", "timeout", "reconnect", "partial", "cache", "budget",
    "radio",
)  # fmt: skip
MAX_VEHICLES = 100

_UDP = re.compile(r"^udp://(?P<host>[^:/?]+):(?P<first>\d+)(?:-(?P<last>\d+))?$")
_RADIO = re.compile(
    r"^radio://(?P<head>\d+/\d+/(?:250K|1M|2M))/(?P<first>[0-9A-Fa-f]{10})(?:-(?P<last>[0-9A-Fa-f]{1,10}))?$"
)
_RADIO_NOADDR = re.compile(r"^radio://\d+/\d+/(?:250K|1M|2M)$")
_USB = re.compile(r"^usb://(?P<first>\d+)(?:-(?P<last>\d+))?$")


def _count_ok(first: int, last: int, uri: str) -> None:
    if last < first:
        raise ValueError(f"range in {uri!r} ends ({last}) before it starts ({first})")
    if last - first + 1 > MAX_VEHICLES:
        raise ValueError(
            f"range in {uri!r} has {last - first + 1} vehicles (at most {MAX_VEHICLES})"
        )


def _expand_one(uri: str) -> list[str]:
    m = _UDP.match(uri)
    if m:
        first = int(m["first"])
        last = int(m["last"]) if m["last"] else first
        _count_ok(first, last, uri)
        if not 0 < first <= last <= 65535:
            raise ValueError(f"UDP port in {uri!r} must be within 1..65535")
        return [f"udp://{m['host']}:{p}" for p in range(first, last + 1)]
    m = _RADIO.match(uri)
    if m:
        first_s = m["first"].upper()
        last_s = (m["last"] or first_s).upper()
        last_s = first_s[: 10 - len(last_s)] + last_s  # "-05" replaces the last two digits
        first, last = int(first_s, 16), int(last_s, 16)
        _count_ok(first, last, uri)
        return [f"radio://{m['head']}/{a:010X}" for a in range(first, last + 1)]
    if _RADIO_NOADDR.match(uri):
        return [uri]  # default address E7E7E7E7E7
    m = _USB.match(uri)
    if m:
        first = int(m["first"])
        last = int(m["last"]) if m["last"] else first
        _count_ok(first, last, uri)
        return [f"usb://{k}" for k in range(first, last + 1)]
    raise ValueError(
        f"{uri!r} is not a Crazyflie URI; expected udp://HOST:PORT[-PORT], "
        "radio://DONGLE/CHANNEL/RATE/ADDRESS[-ADDRESS] or usb://N"
    )


def parse_crazyflie_uri(uri: str) -> tuple[list[str], dict[str, Any]]:
    """cflib URIs (in order) and the query options of a link URI; ValueError names the problem."""
    base, _, query = uri.strip().partition("?")
    uris: list[str] = []
    for part in (p.strip() for p in base.split(",")):
        if not part:
            raise ValueError(f"empty item in the Crazyflie URI list {uri!r}")
        uris.extend(_expand_one(part))
    if len(set(uris)) != len(uris):
        raise ValueError(f"{uri!r} names the same Crazyflie twice")
    if len(uris) > MAX_VEHICLES:
        raise ValueError(f"{uri!r} names {len(uris)} Crazyflies (at most {MAX_VEHICLES})")
    return uris, parse_options(query, uri)


def parse_options(query: str, uri: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in OPTIONS:
            raise ValueError(f"unknown option {key!r} in {uri!r}; known: {', '.join(OPTIONS)}")
        out[key] = value
    return normalize_options(out, uri)


def normalize_options(raw: dict[str, Any], uri: str = "") -> dict[str, Any]:
    """Validate and convert option values (strings or already typed)."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in OPTIONS:
            raise ValueError(f"unknown Crazyflie link option {key!r}; known: {', '.join(OPTIONS)}")
        if key in ("rate", "lost", "timeout"):
            try:
                num = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"option {key}={value!r} of {uri!r} is not a number") from None
            if not (math.isfinite(num) and num > 0):
                raise ValueError(f"option {key} of {uri!r} must be positive, got {value!r}")
            if key == "rate" and not 0.4 <= num <= 100.0:
                raise ValueError(f"option rate of {uri!r} must be 0.4..100 Hz, got {value!r}")
            out[key] = num
        elif key == "mode":
            if value not in ("stream", "hl"):
                raise ValueError(f"option mode of {uri!r} must be 'stream' or 'hl', got {value!r}")
            out[key] = value
        elif key == "setpoint":
            if value not in ("full", "position"):
                raise ValueError(
                    f"option setpoint of {uri!r} must be 'full' or 'position', got {value!r}"
                )
            out[key] = value
        elif key in ("reconnect", "partial"):
            flag = parse_flag(value)
            if flag is None:
                raise ValueError(f"option {key} of {uri!r} must be 0 or 1, got {value!r}")
            out[key] = flag
        elif key == "budget":
            try:
                out[key] = parse_budget(value)
            except ValueError as exc:
                raise ValueError(f"option budget of {uri!r}: {exc}") from None
        elif key == "radio":
            if not str(value).isdigit():
                raise ValueError(f"option radio of {uri!r} must be a radio index, got {value!r}")
            out[key] = int(value)
        else:  # cache
            out[key] = None if str(value).lower() == "none" else str(value)
    return out


def validate_uri(uri: str, options: Mapping[str, Any]) -> None:
    """The checks of ``CrazyflieLink(uri, ...)`` on the URI and its adapter options (which
    must be known options), without opening anything."""
    parse_crazyflie_uri(uri)
    normalize_options(dict(options), uri)
