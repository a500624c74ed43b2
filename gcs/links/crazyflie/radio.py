"""The packet budget of one Crazyradio, shared by every Crazyflie on it (docs/crazyflie.md).

A Crazyradio PA talks to one Crazyflie at a time: each packet is a radio transaction (the
packet out, the Crazyflie's acknowledgement back, which may carry one packet of its own: log
data and replies ride on acks). cflib 0.1.34 makes every link on one dongle share it through
one thread (``cflib.crtp.radiodriver._SharedRadio``): for each packet it sets the channel, the
address and the data rate (a USB control transfer each time the address changes, i.e. every
packet when it alternates between vehicles), writes the packet and reads the ack, one after
the other. So a dongle has a number of transactions per second for all its vehicles together.

The budget assumed here: 1000 transactions/s at 2 Mbit/s, the practical figure commonly quoted
for one Crazyradio PA with acks. It is read as a fixed cost per transaction (the USB round trip
and the radio's turnaround, ``FIXED_S``) plus the air time of a full packet and a full ack
(``FRAME_BITS`` each way); the fixed cost is what makes 2M come out at 1000/s, and the same
cost gives 1M and 250K their budgets (752 and 303/s). ``HEADROOM`` of it is kept free for
commands, parameter traffic and the radio's retries; the rest is shared out evenly.

One vehicle needs max(setpoints/s, log packets/s) transactions per second: a log packet rides
on the ack of a setpoint, or needs a null-packet poll of its own when there are fewer
setpoints. So a radio carries ``ceiling(budget, hz)`` vehicles streaming at ``hz`` with their
state log at ``hz`` or less. Broadcast (one packet, no ack, heard by every vehicle on the
channel) would send a command to all of them in one transaction; cflib 0.1.34 has no API for
it, and this link sends none.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

log = logging.getLogger(__name__)

FRAME_BITS = 8 + 40 + 9 + 32 * 8 + 16  # nRF24 frame: preamble, address, control, payload, CRC
BITRATE = {"2M": 2_000_000.0, "1M": 1_000_000.0, "250K": 250_000.0}
FIXED_S = 1e-3 - 2 * FRAME_BITS / BITRATE["2M"]  # s per transaction besides the air time
HEADROOM = 0.1  # share of a radio's budget kept for commands, parameters and retries
BUCKET = 2.0  # setpoints a vehicle may send back to back within its share
MIN_LOG_HZ = 1.0

_RADIO = re.compile(r"^radio://(?P<dongle>\d+)/\d+/(?P<rate>250K|1M|2M)(?:/|$)")


def datarate_budget(datarate: str) -> float:
    """Transactions per second of one Crazyradio at ``datarate`` (``2M``, ``1M``, ``250K``)."""
    if datarate not in BITRATE:
        raise ValueError(f"unknown Crazyradio data rate {datarate!r}; known: 2M, 1M, 250K")
    return float(round(1.0 / (FIXED_S + 2 * FRAME_BITS / BITRATE[datarate])))


def parse_budget(value: object) -> float:
    """A ``budget`` option: packets/s (0: no budget) or a data rate whose budget is meant."""
    text = str(value).strip().upper()
    if text in BITRATE:
        return datarate_budget(text)
    try:
        num = float(text)
    except ValueError:
        raise ValueError(
            f"radio budget {value!r} is neither packets/s nor a data rate (2M, 1M, 250K)"
        ) from None
    if not (math.isfinite(num) and num >= 0):
        raise ValueError(f"radio budget must be 0 (none) or positive packets/s, got {value!r}")
    return num


def usable(budget: float) -> float:
    """Transactions/s of a radio shared out to its vehicles (the rest is headroom)."""
    return budget * (1.0 - HEADROOM)


def ceiling(budget: float, hz: float, log_hz: float | None = None, blocks: int = 1) -> int:
    """Vehicles one radio carries with ``hz`` setpoints/s each and ``blocks`` log blocks at
    ``log_hz`` (default ``hz``)."""
    need = max(hz, blocks * (hz if log_hz is None else log_hz))
    return int(usable(budget) / need + 1e-9) if need > 0 else 0


def log_period_ms(rate: float, limit: float | None = None) -> int:
    """cflib's log period (10 ms units) for ``rate`` Hz, rounded up when ``limit`` Hz caps it."""
    if limit is None or limit >= rate:
        return max(10, min(2540, round(100.0 / rate) * 10))
    return max(10, min(2540, math.ceil(100.0 / max(limit, 1e-3) - 1e-9) * 10))


def radio_of(uri: str, sim_radio: int | None) -> tuple[str, float] | None:
    """(radio name, its default budget) of one cflib URI: the dongle of ``radio://``, the
    simulated radio ``sim_radio`` of ``udp://``; None without a shared radio (USB, CrazySim)."""
    m = _RADIO.match(uri)
    if m:
        return f"radio://{m['dongle']}", datarate_budget(m["rate"])
    if uri.startswith("udp://") and sim_radio is not None:
        return f"simulated radio {sim_radio}", datarate_budget("2M")
    return None


@dataclass(frozen=True)
class RadioShare:
    """What each vehicle of one radio gets of its budget."""

    radio: str
    budget: float  # transactions/s of the radio
    vehicles: int
    asked_hz: float  # state log rate the link was asked for

    @property
    def per_vehicle(self) -> float:
        """Transactions/s of each vehicle: its setpoint ceiling (log packets ride on them)."""
        return usable(self.budget) / self.vehicles

    def log_hz(self, blocks: int = 1) -> float:
        """The state log rate each vehicle gets with ``blocks`` log blocks (<= the asked one)."""
        return min(self.asked_hz, max(MIN_LOG_HZ, self.per_vehicle / blocks))

    def period_ms(self, blocks: int = 1) -> int:
        return log_period_ms(self.asked_hz, self.log_hz(blocks))

    @property
    def rate_limit(self) -> int:
        """cflib's ``rate_limit`` for a ``radio://`` URI: transactions/s of one link's driver
        thread, polls included (without it each link polls 100+ times/s even when idle)."""
        return max(1, int(self.per_vehicle))

    def describe(self) -> str:
        ceilings = ", ".join(f"{ceiling(self.budget, hz)} at {hz:g} Hz" for hz in (100, 50, 20))
        log_hz = 100.0 / (self.period_ms() / 10)
        return (
            f"{self.radio}: budget {self.budget:g} packets/s ({usable(self.budget):g} shared), "
            f"{self.vehicles} vehicle(s) at up to {self.per_vehicle:.1f} setpoints/s each, "
            f"state log {log_hz:.3g} Hz (asked {self.asked_hz:g}); this radio carries "
            f"{ceilings} (setpoints and log at that rate)"
        )


def plan(
    uris: Sequence[str], asked_hz: float, budget: float | None, sim_radio: int | None
) -> list[RadioShare | None]:
    """Each URI's share of its radio (None: no shared radio, or ``budget`` 0). ``budget``
    None takes each radio's default from its data rate (the slowest, if they differ)."""
    keys = [radio_of(u, sim_radio) for u in uris]
    count: dict[str, int] = {}
    least: dict[str, float] = {}
    for key in keys:
        if key is not None:
            count[key[0]] = count.get(key[0], 0) + 1
            least[key[0]] = min(least.get(key[0], math.inf), key[1])
    if budget == 0:
        return [None] * len(uris)
    shares = {
        name: RadioShare(name, least[name] if budget is None else budget, n, asked_hz)
        for name, n in count.items()
    }
    return [None if key is None else shares[key[0]] for key in keys]


def announce(
    link: str, shares: Sequence[RadioShare | None], rate: float, lost_after: float
) -> None:
    """Log each radio's share and ceiling (a warning when a vehicle gets under 20 packets/s
    or under the asked rate), and a log rate too low for ``lost_after``."""
    distinct = {s.radio: s for s in shares if s is not None}
    for share in distinct.values():
        short = share.per_vehicle < min(rate, 20.0)
        (log.warning if short else log.info)("%s: %s", link, share.describe())
    hz = min([rate, *(1000.0 / s.period_ms() for s in distinct.values())])
    if lost_after < 2.5 / hz:
        log.warning(
            "%s: lost after %.2f s is under 2.5 log periods at %.0f Hz: expect false losses",
            link, lost_after, hz,
        )  # fmt: skip


def driver_uri(uri: str, share: RadioShare | None) -> str:
    """The URI handed to cflib: ``radio://`` gets its share as cflib's ``rate_limit``."""
    if share is None or not uri.startswith("radio://") or share.vehicles < 2:
        return uri
    return f"{uri}?rate_limit={share.rate_limit}"


class SetpointBucket:
    """At most ``rate`` setpoints/s on average, ``BUCKET`` back to back (a token bucket)."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.tokens = BUCKET
        self.last: float | None = None

    def take(self, now: float) -> bool:
        if self.last is not None:
            self.tokens = min(BUCKET, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False
