"""The parameter service of a simulated Crazyflie (CRTP port 2), protocol v2 (u16 ids).

Channel 0 TOC, 1 read (``id, status, value``), 2 write (echo ``id, value``; no reply for
read-only params, as the firmware), 3 misc (set by name, extended types, persistence, defaults).
Reply lengths are exact: cflib unpacks them with no slack.
"""

from __future__ import annotations

import errno
import struct
from collections.abc import Callable, Mapping

from sim.crtp import MalformedPacket
from sim.crtp_toc import PARAM_EXTENDED, PARAM_RONLY, PARAM_TYPES, Toc

CHAN_TOC, CHAN_READ, CHAN_WRITE, CHAN_MISC = 0, 1, 2, 3
MISC_SETBYNAME = 0
MISC_VALUE_UPDATED = 1
MISC_GET_EXTENDED_TYPE = 2
MISC_PERSISTENT_STORE = 3
MISC_PERSISTENT_GET_STATE = 4
MISC_PERSISTENT_CLEAR = 5
MISC_GET_DEFAULT_VALUE = 6
MISC_GET_EXTENDED_TYPE_V2 = 7
MISC_GET_DEFAULT_VALUE_V2 = 8
EXTENDED_PERSISTENT = 1

OnChange = Callable[[str, float], None]


class ParamService:
    """Values of one vehicle's parameters; ``on_change(name, value)`` after each write."""

    def __init__(
        self, toc: Toc, defaults: Mapping[str, float], on_change: OnChange | None = None
    ) -> None:
        missing = [e.full_name for e in toc.entries if e.full_name not in defaults]
        if missing:
            raise ValueError(f"parameters without a default value: {', '.join(missing)}")
        self.toc = toc
        self.defaults = dict(defaults)
        self.values: dict[str, float] = {e.full_name: defaults[e.full_name] for e in toc.entries}
        self.stored: set[str] = set()
        self.on_change = on_change
        self.rejected_writes = 0

    def get(self, name: str) -> float:
        return self.values[name]

    def _packed(self, ident: int, value: float) -> bytes:
        fmt = self.toc.fmt(ident)
        return struct.pack(fmt, int(value) if fmt[1] not in "efd" else float(value))

    def _id(self, data: bytes, what: str) -> int:
        if len(data) < 2:
            raise MalformedPacket(f"param {what} needs a u16 id")
        return int(struct.unpack("<H", data[:2])[0])

    def _set(self, ident: int, value: float) -> None:
        name = self.toc.entries[ident].full_name
        self.values[name] = value
        if self.on_change is not None:
            self.on_change(name, value)

    def handle(self, channel: int, data: bytes) -> bytes | None:
        """Reply payload (None: no reply, as the firmware); MalformedPacket drops the request."""
        if channel == CHAN_TOC:
            return self.toc.handle(data, b"")
        if channel == CHAN_READ:
            if len(data) != 2:
                raise MalformedPacket("param read needs exactly a u16 id")
            ident = self._id(data, "read")
            if ident >= len(self.toc):
                return data[:2] + bytes((errno.ENOENT,))
            name = self.toc.entries[ident].full_name
            return data[:2] + b"\0" + self._packed(ident, self.values[name])
        if channel == CHAN_WRITE:
            ident = self._id(data, "write")
            if ident >= len(self.toc):
                raise MalformedPacket(f"param write to unknown id {ident}")
            fmt = self.toc.fmt(ident)
            if len(data) != 2 + struct.calcsize(fmt):
                raise MalformedPacket(f"param write to id {ident}: wrong value size")
            if self.toc.entries[ident].type_code & PARAM_RONLY:
                self.rejected_writes += 1
                return None
            (value,) = struct.unpack(fmt, data[2:])
            self._set(ident, value)
            return bytes(data)
        if channel == CHAN_MISC:
            return self._misc(data)
        raise MalformedPacket(f"param channel {channel} does not exist")

    def _misc(self, data: bytes) -> bytes:
        if not data:
            raise MalformedPacket("empty param misc request")
        cmd = data[0]
        if cmd == MISC_SETBYNAME:
            return self._set_by_name(data)
        if cmd in (
            MISC_GET_EXTENDED_TYPE, MISC_GET_EXTENDED_TYPE_V2, MISC_PERSISTENT_STORE,
            MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR, MISC_GET_DEFAULT_VALUE,
            MISC_GET_DEFAULT_VALUE_V2,
        ):  # fmt: skip
            if len(data) != 3:
                raise MalformedPacket(f"param misc command {cmd} needs exactly a u16 id")
            ident = self._id(data[1:], f"misc command {cmd}")
            head = data[:3]
            if ident >= len(self.toc):
                return head + bytes((errno.ENOENT,))
            entry = self.toc.entries[ident]
            persistent = bool(entry.type_code & PARAM_EXTENDED)
            ext = EXTENDED_PERSISTENT if persistent else 0
            default = self._packed(ident, self.defaults[entry.full_name])
            if cmd == MISC_GET_EXTENDED_TYPE:
                return head + bytes((ext,))
            if cmd == MISC_GET_EXTENDED_TYPE_V2:
                return head + bytes((0, ext))
            if cmd == MISC_GET_DEFAULT_VALUE:
                return head + default
            if cmd == MISC_GET_DEFAULT_VALUE_V2:
                return head + b"\0" + default
            if not persistent:
                return head + bytes((errno.EINVAL,))
            if cmd == MISC_PERSISTENT_STORE:
                self.stored.add(entry.full_name)
                return head + b"\0"
            if cmd == MISC_PERSISTENT_CLEAR:
                self.stored.discard(entry.full_name)
                return head + b"\0"
            # MISC_PERSISTENT_GET_STATE: is_stored, default[, stored]
            if entry.full_name in self.stored:
                return head + b"\1" + default + self._packed(ident, self.values[entry.full_name])
            return head + b"\0" + default
        raise MalformedPacket(f"unknown param misc command {cmd}")

    def _set_by_name(self, data: bytes) -> bytes:
        """``00 group\\0 name\\0 u8 type value`` -> ``00 group\\0 name\\0 u8 result``."""
        try:
            g_end = data.index(0, 1)
            n_end = data.index(0, g_end + 1)
        except ValueError:
            raise MalformedPacket("param set-by-name without NUL-terminated names") from None
        if n_end + 1 >= len(data):
            raise MalformedPacket("param set-by-name without a type byte")
        head = data[: n_end + 1]
        name = f"{data[1:g_end].decode('latin-1')}.{data[g_end + 1 : n_end].decode('latin-1')}"
        type_code = data[n_end + 1]
        raw = data[n_end + 2 :]
        ident = self.toc.ids.get(name)
        if ident is None:
            return head + bytes((errno.ENOENT,))
        entry = self.toc.entries[ident]
        fmt = PARAM_TYPES.get(type_code & 0x0F)
        if (type_code & 0x0F) != (entry.type_code & 0x0F) or fmt is None:
            return head + bytes((errno.EINVAL,))
        if len(raw) != struct.calcsize(fmt):
            raise MalformedPacket(f"param set-by-name {name}: wrong value size")
        if entry.type_code & PARAM_RONLY:
            self.rejected_writes += 1
            return head + bytes((errno.EACCES,))
        (value,) = struct.unpack(fmt, raw)
        self._set(ident, value)
        return head + b"\0"
