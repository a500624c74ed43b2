"""UDP endpoints of simulated MAVLink vehicles, addressed like PX4's multi-vehicle SITL.

Each socket serves one vehicle (the default) or a group. A vehicle sends everything to its fixed
destinations (the GCS port, 14550, and its API port 14540 + system id) and to every peer that
sent it valid MAVLink in the last ``peer_ttl`` seconds (a ``udpout`` station, MAVSDK ...), as
PX4 learns its partner's address. Frames are cut by header, decoded per source address, and
verified against the group's signing state when a key is set (unsigned and forged frames are
dropped and counted). ``loss = (up, down)`` drops that fraction of the datagrams received
(uplink: the station's commands and setpoints) and of those sent, each destination on its own
(downlink: telemetry), drawn from ``rng``; counted in ``rx_lost`` and ``tx_lost``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.links.mavlink.codec import Decoder, Frame, MAVLinkMessage, make_signing, split_frames

log = logging.getLogger(__name__)

Addr = tuple[Any, ...]
READ_BATCH = 256  # datagrams read per reader wake-up


@dataclass
class NetStats:
    rx_datagrams: int = 0
    rx_frames: int = 0
    rx_ignored: int = 0  # frames of types the simulator does not handle
    rx_rejected: int = 0  # bad CRC, unsigned or forged when signing, undecodable
    bad_datagrams: int = 0  # datagrams with bytes that are no MAVLink frame
    tx_datagrams: int = 0
    tx_errors: int = 0
    rx_lost: int = 0  # datagrams received and dropped by the loss option
    tx_lost: int = 0  # datagrams not sent by the loss option
    rejected_by_reason: dict[str, int] = field(default_factory=dict)


Dispatch = Callable[["VehicleSocket", MAVLinkMessage, Frame, Addr], None]


class VehicleSocket:
    """One bound UDP socket for the vehicles ``members`` (keys of the simulator).

    Read on the event loop's reader callback, every queued datagram (up to ``READ_BATCH``) per
    wake-up: asyncio's datagram transport reads one per loop iteration, and a simulator whose
    iterations are slow (100 vehicles stepped per tick on a busy machine) then drains each
    socket at its iteration rate, so setpoints and commands wait seconds in the socket buffer.
    Sends are plain ``sendto`` (a full send buffer drops the datagram, counted in tx_errors).
    """

    def __init__(
        self,
        members: list[int],
        destinations: dict[int, list[Addr]],
        handled: frozenset[int],
        dispatch: Dispatch,
        stats: NetStats,
        key: bytes | None = None,
        peer_ttl: float = 10.0,
        loss: tuple[float, float] = (0.0, 0.0),
        rng: np.random.Generator | None = None,
    ) -> None:
        self.members = members
        self.destinations = destinations
        self._handled = handled
        self._dispatch = dispatch
        self.stats = stats
        self._signing = make_signing(key)
        self._decoders: dict[Addr, Decoder] = {}
        self._peers: dict[Addr, float] = {}
        self._peer_ttl = peer_ttl
        self._cache: dict[int, tuple[Addr, ...]] = {}
        self._loss = loss
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.sock: socket.socket | None = None
        self.address: Addr = ()

    @classmethod
    async def bind(cls, host: str, port: int, **kw: Any) -> VehicleSocket:
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
            sock.bind((host, port))
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise OSError(f"cannot bind a vehicle socket on {host}:{port}: {exc.strerror}") from exc
        proto = cls(**kw)
        proto.sock = sock
        proto.address = tuple(sock.getsockname())
        loop.add_reader(sock.fileno(), proto.read)
        return proto

    def read(self) -> None:
        """Take in every queued datagram (up to READ_BATCH)."""
        sock = self.sock
        if sock is None:
            return
        for _ in range(READ_BATCH):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # an ICMP error reported on the socket
                self.stats.tx_errors += 1
                continue
            self.datagram_received(data, addr)

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        stats = self.stats
        if self._loss[0] > 0 and self._rng.random() < self._loss[0]:
            stats.rx_lost += 1
            return
        stats.rx_datagrams += 1
        frames, bad, _ = split_frames(data)
        if bad:
            stats.bad_datagrams += 1
        if not frames:
            return
        decoder = self._decoders.get(addr)
        if decoder is None:
            if len(self._decoders) > 1024:  # a flood of sources: forget the old ones
                self._decoders.clear()
            decoder = self._decoders[addr] = Decoder(self._signing)
        learned = False
        for frame in frames:
            stats.rx_frames += 1
            if frame.msgid not in self._handled:
                stats.rx_ignored += 1
                continue
            msg = decoder.decode(frame)
            if msg is None:
                stats.rx_rejected += 1
                reason = decoder.last_error.split(" in ")[0][:40] or "unknown message"
                stats.rejected_by_reason[reason] = stats.rejected_by_reason.get(reason, 0) + 1
                continue
            if not learned:
                if addr not in self._peers:
                    self._cache.clear()
                self._peers[addr] = time.monotonic()
                learned = True
            self._dispatch(self, msg, frame, addr)

    def send(self, k: int, data: bytes) -> None:
        sock = self.sock
        if sock is None:
            return
        dests = self._cache.get(k)
        if dests is None:
            both = (*self.destinations.get(k, []), *self._peers)
            dests = self._cache[k] = tuple(dict.fromkeys(both))
        stats = self.stats
        down = self._loss[1]
        for dest in dests:
            if down > 0 and self._rng.random() < down:
                stats.tx_lost += 1
                continue
            try:
                sock.sendto(data, dest)
                stats.tx_datagrams += 1
            except OSError:
                stats.tx_errors += 1

    def maintain(self) -> None:
        """Forget peers silent for longer than peer_ttl (call about once a second)."""
        now = time.monotonic()
        stale = [a for a, seen in self._peers.items() if now - seen > self._peer_ttl]
        for a in stale:
            del self._peers[a]
        if stale:
            self._cache.clear()

    def close(self) -> None:
        sock = self.sock
        if sock is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closed already
                asyncio.get_running_loop().remove_reader(sock.fileno())
            sock.close()
            self.sock = None


__all__ = ["NetStats", "VehicleSocket"]
