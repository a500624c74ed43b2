"""The log service of a simulated Crazyflie (CRTP port 5): TOC, log blocks and LogData.

Channel 0 is the TOC (v2), channel 1 the block control (v1 and v2 commands, as the firmware),
channel 2 carries LogData ``u8 block, u24 timestamp_ms, values`` at each block's period. Limits
as in the firmware: 16 blocks, 128 variables in all, 26 bytes of values per block.
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from sim.crtp import MalformedPacket
from sim.crtp_toc import LOG_TYPES, Toc

CHAN_TOC, CHAN_CONTROL, CHAN_DATA = 0, 1, 2
CREATE, APPEND, DELETE, START, STOP, RESET, CREATE_V2, APPEND_V2, START_V2 = range(9)

MAX_BLOCKS = 16
MAX_OPS = 128
MAX_BLOCK_BYTES = 26
MIN_PERIOD_MS = 10

_INT_RANGES = {
    "<B": (0, 0xFF), "<H": (0, 0xFFFF), "<I": (0, 0xFFFFFFFF),
    "<b": (-0x80, 0x7F), "<h": (-0x8000, 0x7FFF), "<i": (-0x80000000, 0x7FFFFFFF),
}  # fmt: skip


def pack_value(fmt: str, value: float) -> bytes:
    """Pack a number as a log type: integers rounded and saturated, FP16 saturated."""
    if fmt in _INT_RANGES:
        lo, hi = _INT_RANGES[fmt]
        v = 0 if not math.isfinite(value) else round(value)
        return struct.pack(fmt, min(max(v, lo), hi))
    if fmt == "<e":
        return struct.pack(fmt, min(max(value, -65504.0), 65504.0))
    return struct.pack(fmt, value)


@dataclass
class LogBlock:
    ident: int
    ops: list[tuple[int, str]] = field(default_factory=list)  # (variable id, fetch format)
    period_ms: int = 0
    running: bool = False
    next_due: float = 0.0  # simulation time (s) of the next LogData

    @property
    def nbytes(self) -> int:
        return sum(struct.calcsize(f) for _, f in self.ops)


class LogService:
    """One vehicle's log blocks. ``handle`` answers requests; ``due`` produces LogData."""

    def __init__(self, toc: Toc) -> None:
        self.toc = toc
        self.blocks: dict[int, LogBlock] = {}
        self.info_tail = struct.pack("<BB", MAX_BLOCKS, MAX_OPS)

    def handle(self, channel: int, data: bytes, now: float) -> bytes | None:
        """Reply payload to a request on ``channel`` (raises MalformedPacket to drop it)."""
        if channel == CHAN_TOC:
            return self.toc.handle(data, self.info_tail)
        if channel != CHAN_CONTROL:
            raise MalformedPacket(f"log channel {channel} takes no requests")
        if not data:
            raise MalformedPacket("empty log control request")
        cmd = data[0]
        if cmd == RESET:
            self.blocks.clear()
            return bytes((RESET, 0, 0))
        if len(data) < 2:
            raise MalformedPacket(f"log control command {cmd} needs a block id")
        blk = data[1]
        if cmd in (CREATE, CREATE_V2, APPEND, APPEND_V2):
            status = self._add_ops(cmd, blk, data[2:])
        elif cmd in (START, START_V2):
            status = self._start(cmd, blk, data[2:], now)
        elif cmd in (STOP, DELETE):
            if len(data) != 2:
                raise MalformedPacket(f"log control command {cmd} takes only a block id")
            block = self.blocks.get(blk)
            if block is None:
                status = errno.ENOENT
            else:
                block.running = False
                if cmd == DELETE:
                    del self.blocks[blk]
                status = 0
        else:
            raise MalformedPacket(f"unknown log control command {cmd}")
        return bytes((cmd, blk, status))

    def _add_ops(self, cmd: int, blk: int, raw: bytes) -> int:
        v2 = cmd in (CREATE_V2, APPEND_V2)
        width = 3 if v2 else 2
        # Whole records only, as the firmware: cflib leaves a stray type byte at the end of a
        # full create packet and sends that variable again in the append packet.
        ops: list[tuple[int, str]] = []
        for k in range(0, len(raw) - width + 1, width):
            fetch = raw[k] & 0x0F
            var = struct.unpack("<H", raw[k + 1 : k + 3])[0] if v2 else raw[k + 1]
            if var >= len(self.toc) or fetch not in LOG_TYPES:
                return errno.ENOENT
            ops.append((var, LOG_TYPES[fetch]))
        creating = cmd in (CREATE, CREATE_V2)
        block = self.blocks.get(blk)
        if creating and block is not None:
            return errno.EEXIST
        if not creating and block is None:
            return errno.ENOENT
        if creating and len(self.blocks) >= MAX_BLOCKS:
            return errno.ENOMEM
        if sum(len(b.ops) for b in self.blocks.values()) + len(ops) > MAX_OPS:
            return errno.ENOMEM
        current = block.nbytes if block is not None else 0
        if current + sum(struct.calcsize(f) for _, f in ops) > MAX_BLOCK_BYTES:
            return errno.E2BIG
        if block is None:
            block = self.blocks[blk] = LogBlock(blk)
        block.ops.extend(ops)
        return 0

    def _start(self, cmd: int, blk: int, raw: bytes, now: float) -> int:
        if cmd == START:
            if len(raw) != 1:
                raise MalformedPacket("log START needs a u8 period in 10 ms units")
            period_ms = raw[0] * 10
        else:
            if len(raw) != 2:
                raise MalformedPacket("log START_V2 needs a u16 period in ms")
            period_ms = struct.unpack("<H", raw)[0]
        block = self.blocks.get(blk)
        if block is None:
            return errno.ENOENT
        block.period_ms = max(period_ms, MIN_PERIOD_MS)
        block.running = True
        block.next_due = now + block.period_ms / 1000.0
        return 0

    def due(self, now: float, values: Callable[[], Mapping[str, float]]) -> list[bytes]:
        """LogData payloads of the running blocks whose period has elapsed (one per block).

        ``values()`` (name -> current value) is called only when some block is due.
        """
        out: list[bytes] = []
        snapshot: Mapping[str, float] | None = None
        stamp = struct.pack("<I", int(now * 1000.0) & 0xFFFFFF)[:3]
        for block in self.blocks.values():
            if not block.running or now < block.next_due:
                continue
            period = block.period_ms / 1000.0
            block.next_due += period
            if block.next_due <= now:  # fell behind (slow host): do not burst, resync
                block.next_due = now + period
            if snapshot is None:
                snapshot = values()
            body = b"".join(
                pack_value(fmt, snapshot.get(self.toc.entries[var].full_name, 0.0))
                for var, fmt in block.ops
            )
            out.append(bytes((block.ident,)) + stamp + body)
        return out
