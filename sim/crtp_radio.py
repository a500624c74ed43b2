"""One simulated Crazyradio: a packet budget shared by the vehicles on it, in simulation time.

A real Crazyradio makes one transaction at a time: a packet out, the vehicle's ack back, which
can carry one packet of the vehicle's own. The model (budget from
:mod:`gcs.links.crazyflie.radio`, e.g. 1000/s at 2M):

* every datagram to a vehicle on the radio is a transaction and takes one of the radio's
  ``budget`` transactions per simulated second (a token bucket holding ``BURST_S`` of them:
  a burst waits in a real radio's queues, up to a second of them is not lost here either);
  it leaves the vehicle one ack to fill (at most ``ACKS`` pending);
* every datagram from a vehicle (a reply, LogData) rides on such an ack, or without one takes a
  transaction of its own (the null-packet poll that fetches it);
* when the radio has no transaction left, streamed setpoints and LogData are lost, as the air
  would lose them: a real link falls behind and sends the newest setpoint later (the link's
  command thread coalesces them), and the firmware's full queue drops log data. Everything
  else (connecting, commands, replies) still gets through on time and spends what budget is
  left: a real radio would deliver it too, later (this model does not slow a connect down).

The budget is in simulation time, so that a simulation run ``speed`` times faster than real
time shows what the same flight would get of a real radio in real time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from sim.crtp import Port
from sim.crtp_commander import SP_STOP
from sim.crtp_log import CHAN_DATA

BURST_S = 1.0  # seconds of budget the radio holds: the budget is kept per second, and a
# simulator that fell behind its real-time schedule for a moment serves the backlog
ACKS = 2  # acks a vehicle can have pending for its own packets


def streamed_setpoint(datagram: bytes) -> bool:
    """A streamed setpoint (legacy RPYT or a generic setpoint other than stop)?"""
    if not datagram:
        return False
    port, channel = datagram[0] >> 4, datagram[0] & 0x03
    if port == Port.COMMANDER:
        return True
    return port == Port.GENERIC_SETPOINT and channel == 0 and datagram[1:2] != bytes((SP_STOP,))


def log_data(datagram: bytes) -> bool:
    return bool(datagram) and datagram[0] >> 4 == Port.LOG and datagram[0] & 0x03 == CHAN_DATA


@dataclass
class RadioCounters:
    uplink: int = 0  # datagrams to vehicles that got through
    rode: int = 0  # datagrams from vehicles carried on an ack
    polls: int = 0  # datagrams from vehicles that took a transaction of their own
    setpoints_lost: int = 0
    logs_lost: int = 0


class SimRadio:
    """The shared budget of one radio; ``uplink``/``downlink`` say whether a datagram passes."""

    def __init__(self, name: str, budget: float) -> None:
        if not budget > 0:
            raise ValueError(f"radio budget must be positive packets/s, got {budget!r}")
        self.name = name
        self.budget = float(budget)
        self.capacity = max(1.0, budget * BURST_S)
        self.tokens = self.capacity
        self.vehicles: list[int] = []
        self._t: float | None = None
        self._acks: dict[int, int] = {}
        self.counters = RadioCounters()

    def _refill(self, now: float) -> None:
        if self._t is not None and now > self._t:
            self.tokens = min(self.capacity, self.tokens + (now - self._t) * self.budget)
        self._t = now if self._t is None else max(self._t, now)

    def _spend(self) -> None:
        self.tokens = max(0.0, self.tokens - 1.0)

    def uplink(self, index: int, datagram: bytes, now: float) -> bool:
        """Does this datagram to vehicle ``index`` reach it?"""
        self._refill(now)
        if self.tokens < 1.0 and streamed_setpoint(datagram):
            self.counters.setpoints_lost += 1
            return False
        self._spend()
        self._acks[index] = min(ACKS, self._acks.get(index, 0) + 1)
        self.counters.uplink += 1
        return True

    def downlink(self, index: int, datagram: bytes, now: float) -> bool:
        """Does this datagram from vehicle ``index`` reach the station?"""
        self._refill(now)
        acks = self._acks.get(index, 0)
        if acks > 0:
            self._acks[index] = acks - 1
            self.counters.rode += 1
            return True
        if self.tokens < 1.0 and log_data(datagram):
            self.counters.logs_lost += 1
            return False
        self._spend()
        self.counters.polls += 1
        return True

    def report(self) -> dict[str, float]:
        return {"budget": self.budget, "vehicles": len(self.vehicles), **asdict(self.counters)}


def assign(n: int, budget: float, per_radio: int | None) -> list[SimRadio | None]:
    """The radio of each of n vehicles: ``per_radio`` to a radio (None: all on radio 0);
    a budget of 0 puts them on none (every vehicle its own unlimited link, like CrazySim)."""
    if budget <= 0:
        return [None] * n
    size = n if per_radio is None else per_radio
    if size < 1:
        raise ValueError(f"vehicles per radio must be at least 1, got {per_radio}")
    radios = [SimRadio(f"radio {k}", budget) for k in range((n + size - 1) // size)]
    out: list[SimRadio | None] = []
    for i in range(n):
        radio = radios[i // size]
        radio.vehicles.append(i)
        out.append(radio)
    return out
