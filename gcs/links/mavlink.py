"""MAVLink fleets (PX4, ArduPilot Copter, SITL, radios) on pymavlink's codec over asyncio.

One transport (``udpin:`` ``udpout:`` ``tcp:`` ``serial:``, see gcs.links.mavlink_transport)
carries every vehicle. Each source address gets its own decoder; each vehicle its own encoder
(sequence numbers, signing) that sends only to that vehicle's address. Vehicles are discovered by
their HEARTBEAT and reported lost after ``heartbeat_timeout`` without one; a lost vehicle comes
back only after ``rejoin_heartbeats`` heartbeats (hysteresis against a flapping radio).

Runtime contract (gcs.links.base): ``arm`` -> ``takeoff`` -> ``send_setpoints`` ... -> ``land``.
PX4: NAV_TAKEOFF to the altitude (AMSL, as PX4 reads param 7), then OFFBOARD with setpoints
already streaming. ArduPilot: GUIDED, arm, NAV_TAKEOFF (relative altitude), setpoints in GUIDED.
The last setpoint of each vehicle is repeated at ``keepalive_hz`` whenever the runtime sends
none, as MAVSDK's offboard plugin does, so a pause of the control loop never trips PX4's
offboard-loss failsafe. Positions are converted ENU <-> NED here and nowhere else.

Options (``LinkOptions.extra`` or the URI query): see gcs.links.mavlink_config.OPTIONS.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from gcs.clock import Clock
from gcs.links.base import Link, LinkError, LinkOptions, TelemetrySink
from gcs.links.mavlink_codec import (
    Decoder,
    Encoder,
    Frame,
    MAVLinkMessage,
    SigningClock,
    make_signing,
    mavlink,
    split_frames,
)
from gcs.links.mavlink_command import CommandError, CommandTracker, RetryPolicy
from gcs.links.mavlink_config import MavlinkConfig
from gcs.links.mavlink_frames import enu_to_ned, yaw_enu_to_ned
from gcs.links.mavlink_modes import (
    HOLD_MODE,
    OFFBOARD_MODE,
    Flavour,
    custom_mode,
    set_mode_params,
)
from gcs.links.mavlink_tlog import TlogWriter
from gcs.links.mavlink_transport import Addr, Transport, make_transport, parse_uri
from gcs.links.mavlink_vehicle import Ramp, RemoteVehicle, decode_param, encode_param, param_name
from gcs.types import Setpoint, Vec3

log = logging.getLogger(__name__)

NAN = math.nan
FORCE_DISARM = 21196.0
# position + velocity + yaw; ignore acceleration and yaw rate
TYPE_MASK_POS_VEL_YAW = 64 | 128 | 256 | 2048
_IGNORED_TYPES = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
_MAX_STREAM_BUFFER = 1 << 16


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_frames: int = 0
    rx_decoded: int = 0
    rx_skipped: int = 0  # whole frames of types the adapter does not use (not decoded)
    rx_bad_frames: int = 0  # CRC, signature or payload errors
    bad_datagrams: int = 0  # datagrams (or stream chunks) holding bytes that are no frame
    bad_bytes: int = 0
    tx_frames: int = 0
    setpoints_sent: int = 0
    setpoints_dropped: int = 0
    keepalives_sent: int = 0
    telemetry: int = 0
    rx_by_id: dict[int, int] = field(default_factory=dict)  # frames received per message id


class _Peer:
    __slots__ = ("buf", "decoder")

    def __init__(self, decoder: Decoder) -> None:
        self.decoder = decoder
        self.buf = bytearray()


class MavlinkLink(Link):
    schemes = ("udpin", "udpout", "tcp", "serial")

    def __init__(self, uri: str, clock: Clock, options: LinkOptions | None = None) -> None:
        super().__init__(uri, clock, options)
        self.endpoint = parse_uri(uri)
        self.config = MavlinkConfig.build(
            self.endpoint.params, self.options.extra, self.options.telemetry_hz
        )
        cfg = self.config
        ids = list(self.options.ids or [])
        if len(set(ids)) != len(ids):
            raise ValueError(f"link {uri!r}: options.ids has duplicates: {ids}")
        if cfg.sysids is not None and len(cfg.sysids) != len(ids):
            raise ValueError(
                f"link {uri!r}: sysids has {len(cfg.sysids)} entries for {len(ids)} ids"
            )
        self._ids = ids
        self.stats = LinkStats()
        self._sign_clock = SigningClock() if cfg.signing_key is not None else None
        self._verify = make_signing(cfg.signing_key)
        self._tracker = CommandTracker(RetryPolicy(cfg.ack_timeout, cfg.retries))
        self._transport: Transport | None = None
        self._sink: TelemetrySink | None = None
        self._tlog: TlogWriter | None = None
        self._peers: dict[Addr, _Peer] = {}
        self._by_sysid: dict[int, RemoteVehicle] = {}
        self._by_uav: dict[str, RemoteVehicle] = {}
        self._assigned = not ids  # without ids every vehicle is named at discovery
        self._discovered = asyncio.Event()
        self._tasks: list[asyncio.Task[Any]] = []
        self._param_waiters: dict[tuple[int, str], asyncio.Future[float]] = {}
        self._default_encoder: Encoder | None = None
        self._t0 = time.monotonic()
        self._closed = False
        self._handlers: dict[
            int, Callable[[RemoteVehicle | None, MAVLinkMessage, Frame, Addr], None]
        ]
        self._handlers = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._on_local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._on_simple,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._on_simple,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._on_simple,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._on_simple,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._on_simple,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._on_home,
            mavlink.MAVLINK_MSG_ID_COMMAND_ACK: self._on_ack,
            mavlink.MAVLINK_MSG_ID_PARAM_VALUE: self._on_param,
            mavlink.MAVLINK_MSG_ID_STATUSTEXT: self._on_statustext,
        }
        self._simple = {
            "GLOBAL_POSITION_INT": RemoteVehicle.on_global_position,
            "ATTITUDE": RemoteVehicle.on_attitude,
            "SYS_STATUS": RemoteVehicle.on_sys_status,
            "BATTERY_STATUS": RemoteVehicle.on_battery_status,
            "EXTENDED_SYS_STATE": RemoteVehicle.on_extended_state,
        }

    # ================================================================ lifecycle
    async def connect(self, sink: TelemetrySink) -> None:
        if self._transport is not None:
            raise LinkError(f"link {self.uri} is already connected")
        self._sink = sink
        cfg = self.config
        transport = make_transport(self.endpoint)
        try:
            await transport.open(self._on_data)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open MAVLink link {self.uri}: {exc}") from exc
        self._transport = transport
        if cfg.tlog is not None:
            try:
                self._tlog = TlogWriter(cfg.tlog)
            except ValueError as exc:
                await transport.close()
                self._transport = None
                raise LinkError(str(exc)) from exc
        if transport.default_peer is not None:
            self._default_encoder = self._make_encoder()
        loop = asyncio.get_running_loop()
        self._tasks = [
            loop.create_task(self._heartbeat_loop(), name="mavlink-heartbeat"),
            loop.create_task(self._watchdog_loop(), name="mavlink-watchdog"),
            loop.create_task(self._keepalive_loop(), name="mavlink-keepalive"),
        ]
        expect = len(self._ids) if self._ids else (cfg.expect if cfg.expect is not None else 1)
        if expect > 0:
            try:
                await asyncio.wait_for(self._wait_for(expect), self.options.connect_timeout)
            except TimeoutError:
                seen = sorted(self._by_sysid)
                await self.close()
                raise LinkError(
                    f"MAVLink link {self.uri}: {len(seen)} of {expect} vehicles sent a heartbeat "
                    f"within {self.options.connect_timeout:g} s (system ids seen: {seen})"
                ) from None
        if not self._assigned:
            self._assign_ids()

    async def _wait_for(self, count: int) -> None:
        while True:
            wanted = self.config.sysids
            if wanted is not None:
                if all(s in self._by_sysid for s in wanted):
                    return
            elif len(self._by_sysid) >= count:
                return
            self._discovered.clear()
            await self._discovered.wait()

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks = []
        if self._transport is not None:
            await self._transport.close()
            self._transport = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def vehicles(self) -> list[str]:
        return [v.uav for v in self._by_uav.values() if v.present and v.uav is not None]

    def vehicle(self, uav: str) -> RemoteVehicle:
        """The adapter's view of one vehicle (mode, armed, flavour ...); LinkError if unknown."""
        v = self._by_uav.get(uav)
        if v is None:
            raise LinkError(
                f"unknown vehicle {uav!r} on link {self.uri}; known: {sorted(self._by_uav)}"
            )
        return v

    # ================================================================ receive path
    def _on_data(self, data: bytes, addr: Addr) -> None:
        stats = self.stats
        stats.rx_datagrams += 1
        stats.rx_bytes += len(data)
        peer = self._peers.get(addr)
        if peer is None:
            peer = self._peers[addr] = _Peer(Decoder(self._verify))
        transport = self._transport
        if transport is None or transport.datagram:
            frames, bad, _ = split_frames(data)
        else:
            peer.buf += data
            frames, bad, used = split_frames(bytes(peer.buf), final=False)
            del peer.buf[:used]
            if len(peer.buf) > _MAX_STREAM_BUFFER:
                bad += len(peer.buf)
                peer.buf.clear()
        if bad:
            stats.bad_datagrams += 1
            stats.bad_bytes += bad
        tlog = self._tlog
        handlers = self._handlers
        by_id = stats.rx_by_id
        now = time.time()
        for frame in frames:
            stats.rx_frames += 1
            by_id[frame.msgid] = by_id.get(frame.msgid, 0) + 1
            if tlog is not None:
                tlog.write(frame.raw, now)
            handler = handlers.get(frame.msgid)
            if handler is None:
                stats.rx_skipped += 1
                continue
            msg = peer.decoder.decode(frame)
            if msg is None:
                stats.rx_bad_frames += 1
                continue
            stats.rx_decoded += 1
            handler(self._by_sysid.get(frame.sysid), msg, frame, addr)

    def _on_heartbeat(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if msg.type in _IGNORED_TYPES or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        if frame.sysid == self.config.sysid:
            return
        if v is None:
            v = RemoteVehicle(frame.sysid, frame.compid, addr, self._make_encoder())
            v.offset_known = self.config.origin is None
            self._by_sysid[frame.sysid] = v
            log.info("MAVLink system %d discovered at %s", frame.sysid, addr)
            if self._assigned:
                self._name(v)
            self._discovered.set()
        elif frame.compid != v.compid:
            return  # another component of a known system (camera, gimbal ...)
        v.addr = addr
        v.on_heartbeat(msg)
        now = self.clock.now()
        if not v.present:
            if not v.ever_lost:
                self._set_present(v, True, "heartbeat")
            else:
                gap = now - v.last_heartbeat
                v.rejoin = v.rejoin + 1 if gap <= self.config.heartbeat_timeout else 1
                if v.rejoin >= self.config.rejoin_heartbeats:
                    self._set_present(v, True, f"{v.rejoin} heartbeats after a loss")
        v.last_heartbeat = now

    def _on_local_position(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if v is None:
            return
        v.on_local_position(msg)
        if v.present and v.uav is not None and v.offset_known and self._sink is not None:
            self.stats.telemetry += 1
            self._sink.on_telemetry(v.telemetry(self.clock.now()))

    def _on_simple(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if v is not None:
            self._simple[msg.get_type()](v, msg)

    def _on_home(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if v is not None:
            v.on_home(msg, self.config.origin)

    def _on_ack(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if msg.target_system not in (0, self.config.sysid):
            return
        self._tracker.on_ack(frame.sysid, msg.command, msg.result)

    def _on_param(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        if v is None:
            return
        name = param_name(msg.param_id)
        value = decode_param(v.flavour, msg.param_value, msg.param_type)
        v.params[name] = value
        fut = self._param_waiters.get((frame.sysid, name))
        if fut is not None and not fut.done():
            fut.set_result(value)

    def _on_statustext(
        self, v: RemoteVehicle | None, msg: MAVLinkMessage, frame: Frame, addr: Addr
    ) -> None:
        text = param_name(msg.text) if isinstance(msg.text, bytes) else str(msg.text)
        log.info("system %d says: %s", frame.sysid, text)

    # ================================================================ naming and presence
    def _make_encoder(self) -> Encoder:
        cfg = self.config
        return Encoder(cfg.sysid, cfg.compid, cfg.signing_key, self._sign_clock, cfg.link_id)

    def _assign_ids(self) -> None:
        sysids = self.config.sysids or sorted(self._by_sysid)[: len(self._ids)]
        for uav, sysid in zip(self._ids, sysids, strict=False):
            v = self._by_sysid[sysid]
            v.uav = uav
            self._by_uav[uav] = v
        self._assigned = True
        for v in sorted(self._by_sysid.values(), key=lambda x: x.sysid):
            if v.uav is None:
                self._name(v, announce=False)
            self._on_named(v)

    def _name(self, v: RemoteVehicle, announce: bool = True) -> None:
        uav = f"mav{v.sysid}"
        while uav in self._by_uav:
            uav += "_"
        v.uav = uav
        self._by_uav[uav] = v
        if announce:
            self._on_named(v)

    def _on_named(self, v: RemoteVehicle) -> None:
        if v.present and self._sink is not None and v.uav is not None:
            self._sink.on_presence(v.uav, True, "heartbeat")
        asyncio.get_running_loop().create_task(self._configure(v))

    def _set_present(self, v: RemoteVehicle, present: bool, reason: str) -> None:
        v.present = present
        if not present:
            v.ever_lost = True
            v.rejoin = 0
            v.hold = None
            v.ramp = None
            self._tracker.fail(v.sysid, reason)
        if v.uav is not None and self._sink is not None and self._assigned:
            log.info("%s (system %d) %s: %s", v.uav, v.sysid, "back" if present else "lost", reason)
            self._sink.on_presence(v.uav, present, reason)

    async def _configure(self, v: RemoteVehicle) -> None:
        """Per-vehicle stream rates; the home position when a geodetic origin is configured."""
        for msgid, hz in self.config.stream_rates.items():
            interval = 1e6 / hz if hz > 0 else -1.0
            try:
                await self._command(v, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval)
            except LinkError as exc:
                log.warning("stream rate not set: %s", exc)
        while not v.offset_known and not self._closed:
            with contextlib.suppress(LinkError):
                await self._command(
                    v, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION
                )
            await asyncio.sleep(0.5)

    # ================================================================ periodic tasks
    async def _heartbeat_loop(self) -> None:
        period = 1.0 / self.config.gcs_heartbeat_hz
        while True:
            msg_args = (mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
            if self._by_sysid:
                for v in list(self._by_sysid.values()):
                    self._send(v, mavlink.MAVLink_heartbeat_message(*msg_args))
            elif self._default_encoder is not None and self._transport is not None:
                data = self._default_encoder.encode(mavlink.MAVLink_heartbeat_message(*msg_args))
                self._transport.send(data)
                self._record_out(data)
            await self.clock.sleep(period)

    async def _watchdog_loop(self) -> None:
        timeout = self.config.heartbeat_timeout
        while True:
            now = self.clock.now()
            for v in list(self._by_sysid.values()):
                if v.present and now - v.last_heartbeat > timeout:
                    self._set_present(v, False, f"no heartbeat for {timeout:g} s")
            await self.clock.sleep(min(0.25, timeout / 4))

    async def _keepalive_loop(self) -> None:
        period = 1.0 / self.config.keepalive_hz
        while True:
            await self.clock.sleep(period)
            now = self.clock.now()
            for v in list(self._by_sysid.values()):
                if v.present and v.hold is not None and not v.sent_since_tick:
                    if v.ramp is not None:
                        pos, vel = v.ramp.sample(now)
                        self._send_setpoint(v, pos, vel, v.hold.yaw)
                    else:
                        self._send_setpoint(v, v.hold.pos, (0.0, 0.0, 0.0), v.hold.yaw)
                    self.stats.keepalives_sent += 1
                v.sent_since_tick = False

    # ================================================================ send path
    def _record_out(self, data: bytes) -> None:
        self.stats.tx_frames += 1
        if self._tlog is not None:
            self._tlog.write(data)

    def _send(self, v: RemoteVehicle, msg: MAVLinkMessage) -> None:
        if self._transport is None:
            return
        data = v.encoder.encode(msg)
        self._transport.send(data, v.addr)
        self._record_out(data)

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF

    def _send_setpoint(self, v: RemoteVehicle, pos: Vec3, vel: Vec3, yaw: float) -> None:
        x, y, z = enu_to_ned(v.to_local(pos))
        vx, vy, vz = enu_to_ned(vel)
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            self._boot_ms(), v.sysid, v.compid, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_YAW, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0,
            yaw_enu_to_ned(yaw), 0.0,
        )  # fmt: skip
        self._send(v, msg)
        v.sent_since_tick = True

    def send_setpoints(self, setpoints: Sequence[Setpoint]) -> None:
        by_uav = self._by_uav
        stats = self.stats
        for sp in setpoints:
            v = by_uav.get(sp.uav)
            if v is None or not v.present:
                stats.setpoints_dropped += 1
                continue
            self._send_setpoint(v, sp.pos, sp.vel, sp.yaw)
            v.hold = sp
            v.ramp = None
            stats.setpoints_sent += 1

    async def _command(
        self,
        v: RemoteVehicle,
        command: int,
        *params: float,
        policy: RetryPolicy | None = None,
    ) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        uav = v.uav or f"system {v.sysid}"

        def send(confirmation: int) -> None:
            self._send(
                v,
                mavlink.MAVLink_command_long_message(v.sysid, v.compid, command, confirmation, *p),
            )

        await self._tracker.run(uav, v.sysid, command, send, policy)

    async def _set_mode(self, v: RemoteVehicle, name: str) -> None:
        flavour = v.flavour or Flavour.PX4
        if v.custom_mode == custom_mode(flavour, name) and v.heartbeats:
            return
        p1, p2, p3 = set_mode_params(flavour, name)
        await self._command(v, mavlink.MAV_CMD_DO_SET_MODE, p1, p2, p3)

    def _resolve(self, ids: Sequence[str]) -> list[RemoteVehicle]:
        out = []
        for uav in ids:
            v = self.vehicle(uav)
            if not v.present:
                raise LinkError(f"{uav} (system {v.sysid}) is not connected: no recent heartbeat")
            out.append(v)
        return out

    async def _each(
        self, ids: Sequence[str], fn: Callable[[RemoteVehicle], Awaitable[None]]
    ) -> None:
        """Run fn for every vehicle concurrently; one LinkError listing every failure.

        A vehicle that is unknown or not connected is a failure too, but does not keep the
        command from the others (landing the rest of a fleet matters more).
        """
        errors: list[LinkError] = []
        vehicles: list[RemoteVehicle] = []
        for uav in ids:
            try:
                vehicles.extend(self._resolve([uav]))
            except LinkError as exc:
                errors.append(exc)

        async def one(v: RemoteVehicle) -> None:
            try:
                await fn(v)
            except LinkError as exc:
                errors.append(exc)

        async with asyncio.TaskGroup() as tg:
            for v in vehicles:
                tg.create_task(one(v))
        if len(errors) == 1:
            raise errors[0]
        if errors:
            raise LinkError("; ".join(str(e) for e in errors))

    # ================================================================ commands
    async def arm(self, ids: Sequence[str]) -> None:
        async def one(v: RemoteVehicle) -> None:
            if v.flavour is Flavour.ARDUPILOT:
                await self._set_mode(v, "GUIDED")
            await self._command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
            v.armed = True  # accepted; the next heartbeat confirms it

        await self._each(ids, one)

    async def disarm(self, ids: Sequence[str]) -> None:
        """Disarm on the ground (autopilots deny it in the air)."""

        async def one(v: RemoteVehicle) -> None:
            await self._command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0)

        await self._each(ids, one)

    async def takeoff(self, ids: Sequence[str], altitude: float, duration: float) -> None:
        if not (math.isfinite(altitude) and altitude > 0):
            raise ValueError(
                f"takeoff altitude must be a positive number of metres, got {altitude}"
            )

        async def one(v: RemoteVehicle) -> None:
            climb = altitude - v.pos[2]
            if v.flavour is Flavour.ARDUPILOT:
                await self._set_mode(v, "GUIDED")
                await self._command(v, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, climb)
            elif v.amsl is not None:
                target_amsl = v.amsl + (altitude - (v.amsl_local_up + v.offset[2]))
                await self._command(
                    v, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, target_amsl
                )
            else:
                await self.set_param(v.uav or "", "MIS_TAKEOFF_ALT", climb)
                await self._command(v, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
            await self._await_altitude(v, altitude, duration)
            x, y, _ = v.pos
            await self._hold_with_setpoints(v, Setpoint(v.uav or "", (x, y, altitude), yaw=v.yaw))

        await self._each(ids, one)

    async def _await_altitude(self, v: RemoteVehicle, altitude: float, duration: float) -> None:
        tol = max(0.1, 0.05 * altitude)
        start = self.clock.now()
        limit = 2.0 * max(duration, 0.0) + self.config.takeoff_timeout
        disarmed_since: float | None = None
        while v.pos[2] < altitude - tol:
            now = self.clock.now()
            if v.armed:
                disarmed_since = None
            elif disarmed_since is None:
                disarmed_since = now
            # a heartbeat sent before the take-off may still say disarmed: allow 1.5 s
            if not v.present or (disarmed_since is not None and now - disarmed_since > 1.5):
                raise LinkError(
                    f"{v.uav} (system {v.sysid}) stopped its take-off: "
                    f"{'lost' if not v.present else 'disarmed'} in mode {v.mode}"
                )
            if now - start > limit:
                raise LinkError(
                    f"{v.uav} (system {v.sysid}) did not reach {altitude:g} m within {limit:g} s "
                    f"of take-off (at {v.pos[2]:.2f} m, mode {v.mode})"
                )
            await self.clock.sleep(0.05)

    async def _hold_with_setpoints(self, v: RemoteVehicle, hold: Setpoint) -> None:
        """Stream ``hold`` and switch to the offboard mode (OFFBOARD / GUIDED) if not in it."""
        v.hold = hold
        v.ramp = None
        self._send_setpoint(v, hold.pos, hold.vel, hold.yaw)
        await self._set_mode(v, OFFBOARD_MODE[v.flavour or Flavour.PX4])

    async def land(self, ids: Sequence[str], duration: float) -> None:
        async def one(v: RemoteVehicle) -> None:
            v.hold = None
            v.ramp = None
            if v.flavour is Flavour.ARDUPILOT:
                await self._set_mode(v, "LAND")
            else:
                await self._command(v, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)

        await self._each(ids, one)

    async def go_to(self, targets: Mapping[str, Vec3], duration: float) -> None:
        async def one(v: RemoteVehicle) -> None:
            target = targets[v.uav or ""]
            now = self.clock.now()
            v.hold = Setpoint(v.uav or "", target, yaw=v.yaw)
            v.ramp = Ramp(v.pos, tuple(target), now, max(duration, 0.0))  # type: ignore[arg-type]
            pos, vel = v.ramp.sample(now)
            self._send_setpoint(v, pos, vel, v.yaw)
            await self._set_mode(v, OFFBOARD_MODE[v.flavour or Flavour.PX4])

        await self._each(list(targets), one)

    async def stop(self, ids: Sequence[str]) -> None:
        async def one(v: RemoteVehicle) -> None:
            flavour = v.flavour or Flavour.PX4
            if v.custom_mode == custom_mode(flavour, OFFBOARD_MODE[flavour]):
                await self._hold_with_setpoints(v, Setpoint(v.uav or "", v.pos, yaw=v.yaw))
            else:
                v.hold = None
                v.ramp = None
                await self._set_mode(v, HOLD_MODE[flavour])

        await self._each(ids, one)

    async def emergency_stop(self, ids: Sequence[str]) -> None:
        async def one(v: RemoteVehicle) -> None:
            v.hold = None
            v.ramp = None
            await self._command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM)

        await self._each(ids, one)

    async def set_mode(self, ids: Sequence[str], mode: str) -> None:
        """Switch vehicles to a named flight mode of their autopilot (``LOITER``, ``RTL`` ...)."""

        async def one(v: RemoteVehicle) -> None:
            try:
                await self._set_mode(v, mode)
            except ValueError as exc:
                raise LinkError(f"{v.uav}: {exc}") from exc

        await self._each(ids, one)

    async def command(self, uav: str, command: int, *params: float) -> None:
        """Send any COMMAND_LONG to one vehicle and await its ACCEPTED acknowledgement."""
        (v,) = self._resolve([uav])
        await self._command(v, command, *params)

    # ================================================================ parameters
    async def get_param(self, uav: str, name: str) -> float:
        (v,) = self._resolve([uav])

        def send() -> None:
            self._send(
                v,
                mavlink.MAVLink_param_request_read_message(
                    v.sysid, v.compid, name.encode("ascii"), -1
                ),
            )

        return await self._param_round_trip(v, name, send)

    async def set_param(self, uav: str, name: str, value: float, int_type: bool = False) -> float:
        """Set a parameter; returns the value the vehicle echoes back."""
        (v,) = self._resolve([uav])
        ptype = mavlink.MAV_PARAM_TYPE_INT32 if int_type else mavlink.MAV_PARAM_TYPE_REAL32
        wire = encode_param(v.flavour, value, ptype)

        def send() -> None:
            self._send(
                v,
                mavlink.MAVLink_param_set_message(
                    v.sysid, v.compid, name.encode("ascii"), wire, ptype
                ),
            )

        return await self._param_round_trip(v, name, send)

    async def _param_round_trip(
        self, v: RemoteVehicle, name: str, send: Callable[[], None]
    ) -> float:
        key = (v.sysid, name)
        pol = self._tracker.policy
        loop = asyncio.get_running_loop()
        for _ in range(pol.retries + 1):
            fut: asyncio.Future[float] = loop.create_future()
            self._param_waiters[key] = fut
            send()
            try:
                return await asyncio.wait_for(fut, pol.timeout)
            except TimeoutError:
                continue
            finally:
                self._param_waiters.pop(key, None)
        raise LinkError(f"{v.uav} (system {v.sysid}) did not answer for parameter {name}")


__all__ = ["CommandError", "LinkStats", "MavlinkLink"]
