"""The link set's roster: named ids first, then discovered ones, each once, in order."""

from __future__ import annotations

from gcs.clock import SimClock
from gcs.links.base import LinkOptions
from gcs.runtime.linkset import LinkSet, LinkSpec


def test_known_ids_keep_their_order_and_appear_once() -> None:
    specs = [
        LinkSpec("sim://?n=2", LinkOptions(ids=["a", "b"])),
        LinkSpec("udpin:127.0.0.1:14550"),  # names what it discovers
        LinkSpec("sim://?n=1", LinkOptions(ids=["c"])),
    ]
    links = LinkSet(specs, SimClock())
    links.handles[0].ids = ("a", "b")
    links.handles[1].ids = ("mav7", "a", "mav3", "mav7")  # seen again, and a named id
    links.handles[2].ids = ("c", "mav3")
    assert links.known_ids() == ("a", "b", "c", "mav7", "mav3")


def test_a_large_roster_is_listed_in_order() -> None:
    ids = [f"u{k:04d}" for k in range(3000)]
    links = LinkSet([LinkSpec("udpin:127.0.0.1:14550")], SimClock())
    links.handles[0].ids = tuple(ids + ids[::-1])
    assert links.known_ids() == tuple(ids)
