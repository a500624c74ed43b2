"""Tables of contents (TOC) of the log and parameter services, protocol v2 (u16 ids).

The CRC identifies a TOC in cflib's cache (``<CRC>.json``, one namespace for log and param
TOCs), so it is computed from the contents and from the kind: any change to a name, type or
flag changes it, and a log TOC never shares a CRC with a param TOC.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

from sim.crtp import MalformedPacket

CMD_GET_ITEM_V2 = 2
CMD_GET_INFO_V2 = 3
MAX_NAME_CHARS = 24  # group + name, so that an item reply fits in 30 bytes

# Log variable types (low nibble of the TOC type byte) -> struct format.
LOG_TYPES: dict[int, str] = {1: "<B", 2: "<H", 3: "<I", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = range(1, 9)

# Parameter types (low nibble) -> struct format; flags in the high nibble.
PARAM_TYPES: dict[int, str] = {
    0x08: "<B", 0x09: "<H", 0x0A: "<I", 0x0B: "<Q",
    0x00: "<b", 0x01: "<h", 0x02: "<i", 0x03: "<q",
    0x05: "<e", 0x06: "<f", 0x07: "<d",
}  # fmt: skip
PARAM_UINT8, PARAM_UINT16, PARAM_UINT32 = 0x08, 0x09, 0x0A
PARAM_INT8, PARAM_FLOAT = 0x00, 0x06
PARAM_EXTENDED, PARAM_CORE, PARAM_RONLY = 0x10, 0x20, 0x40


@dataclass(frozen=True, slots=True)
class TocEntry:
    group: str
    name: str
    type_code: int  # low nibble: type; high nibble: flags (params only)

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


class Toc:
    """An ordered TOC; ids are positions in ``entries``."""

    def __init__(self, kind: str, entries: Sequence[TocEntry], types: dict[int, str]) -> None:
        if kind not in ("log", "param"):
            raise ValueError(f"TOC kind must be 'log' or 'param', got {kind!r}")
        seen: set[str] = set()
        for e in entries:
            if len(e.group) + len(e.name) > MAX_NAME_CHARS:
                raise ValueError(f"TOC name {e.full_name!r} is longer than {MAX_NAME_CHARS} chars")
            if (e.type_code & 0x0F) not in types:
                raise ValueError(f"TOC entry {e.full_name!r} has unknown type {e.type_code:#x}")
            if e.full_name in seen:
                raise ValueError(f"TOC entry {e.full_name!r} appears twice")
            seen.add(e.full_name)
        self.kind = kind
        self.entries: tuple[TocEntry, ...] = tuple(entries)
        self._types = types
        self.ids: dict[str, int] = {e.full_name: i for i, e in enumerate(self.entries)}
        self.crc = self._crc()

    def __len__(self) -> int:
        return len(self.entries)

    def fmt(self, ident: int) -> str:
        return self._types[self.entries[ident].type_code & 0x0F]

    def size(self, ident: int) -> int:
        return struct.calcsize(self.fmt(ident))

    def _crc(self) -> int:
        crc = zlib.crc32(self.kind.encode())
        for e in self.entries:
            record = bytes((e.type_code,)) + e.group.encode() + b"\0" + e.name.encode()
            crc = zlib.crc32(record, crc)
        return crc & 0xFFFFFFFF

    def item_reply(self, ident: int) -> bytes:
        """``02 u16 id, u8 type, group\\0 name\\0`` (exactly one trailing NUL)."""
        e = self.entries[ident]
        names = e.group.encode("ascii") + b"\0" + e.name.encode("ascii") + b"\0"
        return struct.pack("<BHB", CMD_GET_ITEM_V2, ident, e.type_code) + names

    def handle(self, data: bytes, info_tail: bytes) -> bytes:
        """Answer a TOC-channel request; ``info_tail`` follows count and CRC in GET_INFO_V2."""
        if not data:
            raise MalformedPacket(f"empty {self.kind} TOC request")
        cmd = data[0]
        if cmd == CMD_GET_INFO_V2:
            if len(data) != 1:
                raise MalformedPacket(f"{self.kind} TOC GET_INFO_V2 takes no argument")
            return struct.pack("<BHI", CMD_GET_INFO_V2, len(self.entries), self.crc) + info_tail
        if cmd == CMD_GET_ITEM_V2:
            if len(data) != 3:
                raise MalformedPacket(f"{self.kind} TOC GET_ITEM_V2 needs a u16 id")
            (ident,) = struct.unpack("<H", data[1:3])
            if ident >= len(self.entries):
                return bytes((CMD_GET_ITEM_V2,))  # firmware: out of range -> bare command
            return self.item_reply(ident)
        raise MalformedPacket(f"unknown {self.kind} TOC command {cmd}")
