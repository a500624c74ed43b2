"""Choose a link adapter by URI scheme.

``sim://``                                   in-process simulator (gcs.links.loopback)
``radio://`` ``usb://`` ``udp://``            Crazyflie through cflib (gcs.links.crazyflie)
``udpin:`` ``udpout:`` ``tcp:`` ``serial:``   MAVLink through pymavlink (gcs.links.mavlink)

Adapters are imported lazily so that a user without a radio library can still fly the simulator.
"""

from __future__ import annotations

import importlib

from gcs.clock import Clock
from gcs.links.base import Link, LinkOptions

_ADAPTERS: dict[str, str] = {
    "sim": "gcs.links.loopback:LoopbackLink",
    "radio": "gcs.links.crazyflie:CrazyflieLink",
    "usb": "gcs.links.crazyflie:CrazyflieLink",
    "udp": "gcs.links.crazyflie:CrazyflieLink",
    "udpin": "gcs.links.mavlink:MavlinkLink",
    "udpout": "gcs.links.mavlink:MavlinkLink",
    "tcp": "gcs.links.mavlink:MavlinkLink",
    "serial": "gcs.links.mavlink:MavlinkLink",
}


def scheme_of(uri: str) -> str:
    """``udp://h:p`` -> ``udp``; ``udpin:0.0.0.0:14550`` -> ``udpin``."""
    head, sep, _ = uri.partition(":")
    if not sep or not head:
        raise ValueError(f"link URI {uri!r} has no scheme; expected one of {sorted(_ADAPTERS)}")
    return head.lower()


def check_uri(uri: str) -> str:
    """The URI's scheme, if an adapter serves it; else ValueError (imports no adapter)."""
    scheme = scheme_of(uri)
    if scheme not in _ADAPTERS:
        known = ", ".join(sorted(_ADAPTERS))
        raise ValueError(f"unknown link scheme {scheme!r} in {uri!r}; known schemes: {known}")
    return scheme


def link_class(uri: str) -> type[Link]:
    target = _ADAPTERS[check_uri(uri)]
    module_name, _, cls_name = target.partition(":")
    module = importlib.import_module(module_name)
    cls: type[Link] = getattr(module, cls_name)
    return cls


def open_link(uri: str, clock: Clock, options: LinkOptions | None = None) -> Link:
    """Build (not yet connect) the adapter for ``uri``."""
    return link_class(uri)(uri, clock, options)
