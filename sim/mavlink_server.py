"""The simulated MAVLink vehicles as a server: sockets, the stepped world, faults, dispatch.

``MavlinkSim(SimConfig(...))``: ``start()`` binds the sockets (one per vehicle or per group)
and steps the world on the running event loop in sub-steps of ``1 / step_hz`` simulated
seconds (exact stream rates at any ``speed``); ``stop()``; faults ``kill``, ``silence``,
``resume`` by system id. The command line is in ``sim.mavlink``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.links.mavlink.codec import Encoder, Frame, MAVLinkMessage, mavlink
from gcs.links.mavlink.frames import DEFAULT_HOME, GeoOrigin
from gcs.links.mavlink.modes import Flavour
from gcs.model.faults import parse_fault
from gcs.model.types import Vec3
from sim.dynamics import VehicleParams
from sim.mavlink_autopilot import Autopilot
from sim.mavlink_commands import Requests
from sim.mavlink_net import Addr, NetStats, VehicleSocket
from sim.mavlink_streams import BUILDERS, Snapshot, StreamSchedule
from sim.world import World

log = logging.getLogger(__name__)

M = mavlink
FAULT_KINDS = ("kill", "silence", "resume", "mute", "carry_away", "gust", "slow")
_TARGETED = {
    M.MAVLINK_MSG_ID_COMMAND_LONG,
    M.MAVLINK_MSG_ID_COMMAND_INT,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    M.MAVLINK_MSG_ID_PARAM_SET,
    M.MAVLINK_MSG_ID_PING,
    M.MAVLINK_MSG_ID_SET_MODE,
}
_HANDLED = frozenset(_TARGETED | {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_TIMESYNC})


@dataclass(frozen=True)
class Fault:
    """``KIND:SYSID@T[=ARGS]``: at simulated time T, to system SYSID (see ``parse``)."""

    kind: str
    sysid: int
    at: float
    value: tuple[float, float, float] | None = None  # carry_away: to; gust: acceleration
    duration: float = 1.0  # gust, mute: s; slow: s (0: for good)
    speed: float | None = None  # carry_away: m/s along a straight line (None: a jump); slow: cap

    @classmethod
    def parse(cls, text: str) -> Fault:
        """The shared syntax (``gcs.model.faults.parse_fault``: kill, mute=DURATION,
        carry_away=X,Y,Z[,SPEED], gust=AX,AY,AZ,DURATION, slow=SPEED[,DURATION]) with the vehicle
        a system id, plus this simulator's ``silence`` and ``resume`` (its link goes down / comes
        back) and a gust of three numbers (1 s)."""
        kind, colon, rest = text.partition(":")
        if kind not in FAULT_KINDS:
            raise ValueError(
                f"fault {text!r} must be KIND:SYSID@T[=ARGS] with KIND in {', '.join(FAULT_KINDS)}"
            )
        shared = text
        if kind in _LINK_KINDS:
            shared = "kill" + colon + rest  # same syntax, no arguments
        elif kind == "gust" and len(text.partition("=")[2].split(",")) == 3:
            shared = text + ",1"
        try:
            f = parse_fault(shared)
            vec = f.to if f.to is not None else f.accel
            if vec is not None and not all(math.isfinite(x) for x in vec):
                raise ValueError(f"fault {shared!r}: the numbers after '=' must be finite")
        except ValueError as exc:  # name what was written, and the vehicle a system id
            msg = str(exc).replace(repr(shared), repr(text)).replace("VEHICLE", "SYSID")
            raise ValueError(msg) from None
        default = 0.0 if kind == "slow" else 1.0  # a slow fault without a duration: for good
        return cls(kind, int(f.uav), f.at, vec, f.duration or default, f.speed)


_LINK_KINDS = ("silence", "resume")


@dataclass
class SimConfig:
    count: int = 1
    flavour: Flavour = Flavour.PX4
    host: str = "127.0.0.1"  # bind address of the vehicle sockets
    gcs_host: str | None = None  # where the GCS listens (default: host)
    gcs_port: int = 14550  # 0: no fixed GCS destination
    api_port_base: int = 14540  # system id s also sends to this + s - 1 (PX4); 0: none
    bind_port_base: int = 0  # socket k binds this + k (0: ephemeral ports)
    group: int = 1  # vehicles per socket (0: all behind one)
    speed: float = 1.0  # simulated seconds per wall second
    tick_hz: float = 50.0  # wall-clock rate of the simulation loop
    step_hz: float = 50.0  # simulated-time rate of the flight logic and stream schedule
    starts: Sequence[Sequence[float]] | None = None  # ENU; default a row 2 m apart along x
    home: GeoOrigin = DEFAULT_HOME  # geodetic position of the world origin
    local_origin: str = "shared"  # "shared": every local frame = world; "start": at each start
    signing_key: bytes | None = None
    faults: Sequence[Fault] = ()
    fault_epoch: str = "start"  # fault times count from "start" or from the first "arm"
    params: VehicleParams = field(default_factory=VehicleParams)
    arena: Any = None
    seed: int = 0
    loss: tuple[float, float] = (0.0, 0.0)  # fractions of datagrams lost: uplink, downlink

    def __post_init__(self) -> None:
        try:
            self.flavour = Flavour(self.flavour)
        except ValueError:
            raise ValueError(f"flavour must be px4 or ardupilot, got {self.flavour!r}") from None
        if not 1 <= self.count <= 255:
            raise ValueError(
                f"count must be 1..255 vehicles (MAVLink system ids), got {self.count}"
            )
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive factor, got {self.speed}")
        if self.group < 0:
            raise ValueError(f"group must be >= 0 vehicles per socket, got {self.group}")
        if self.fault_epoch not in ("start", "arm"):
            raise ValueError(f"fault epoch must be 'start' or 'arm', got {self.fault_epoch!r}")
        if self.local_origin not in ("shared", "start"):
            raise ValueError(f"local origin must be 'shared' or 'start', got {self.local_origin!r}")
        if self.starts is not None and len(self.starts) != self.count:
            raise ValueError(f"{len(self.starts)} start positions given for {self.count} vehicles")
        if len(self.loss) != 2 or not all(math.isfinite(v) and 0 <= v <= 1 for v in self.loss):
            raise ValueError(f"loss must be two fractions 0..1 (uplink, downlink), got {self.loss}")
        for f in self.faults:
            if not 1 <= f.sysid <= self.count:
                raise ValueError(f"fault {f.kind} names system {f.sysid}; ids are 1..{self.count}")


class MavlinkSim:
    """N simulated vehicles on UDP sockets, stepped on the running event loop."""

    def __init__(self, config: SimConfig) -> None:
        cfg = self.config = config
        starts = (
            np.asarray(cfg.starts, dtype=float)
            if cfg.starts is not None
            else np.array([[2.0 * k, 0.0, 0.0] for k in range(cfg.count)])
        )
        self.world = World(starts, cfg.params, cfg.arena, cfg.seed, auto_arm=False)
        self.stats = NetStats()
        self._loss_rng = np.random.default_rng([cfg.seed, 0x1055])  # the loss option's draws
        self.schedule = StreamSchedule(cfg.seed)
        self.autopilots: list[Autopilot] = []
        self.requests: list[Requests] = []
        self.encoders: list[Encoder] = []
        self.sockets: list[VehicleSocket] = []
        self._socket_of: list[VehicleSocket] = []
        self._snap: Snapshot | None = None
        self._task: asyncio.Task[None] | None = None
        self._faults = sorted(cfg.faults, key=lambda f: f.at)
        self._fault_t0: float | None = 0.0 if cfg.fault_epoch == "start" else None
        self._t0_wall = 0.0
        self._sent_by_type: dict[int, int] = {}
        self._positions: dict[int, tuple[Vec3, Vec3, float]] = {}  # latest target per vehicle
        self.max_lag = 0.0  # the loop's largest lag behind the wall clock, s
        self.late_ticks = 0  # loop iterations that started more than two periods late
        self.lags: list[tuple[float, float]] = []  # (sim time, lag) of those over 0.1 s
        for k in range(cfg.count):
            sysid = k + 1
            origin = starts[k] if cfg.local_origin == "start" else np.zeros(3)
            ap = Autopilot(sysid, k, cfg.flavour, self.world, cfg.home, origin, self._sender(k))
            ap.position_sink = self._queue_position
            self.autopilots.append(ap)
            self.requests.append(Requests(ap, k, self.schedule, self.snapshot))
            self.encoders.append(Encoder(sysid, 1, cfg.signing_key))

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        cfg = self.config
        gcs_host = cfg.gcs_host or cfg.host
        size = cfg.count if cfg.group == 0 else cfg.group
        groups = [list(range(s, min(s + size, cfg.count))) for s in range(0, cfg.count, size)]
        for g, members in enumerate(groups):
            dests: dict[int, list[Addr]] = {}
            for k in members:
                d: list[Addr] = []
                if cfg.gcs_port:
                    d.append((gcs_host, cfg.gcs_port))
                if cfg.api_port_base:
                    d.append((gcs_host, cfg.api_port_base + k))  # PX4 instance k
                dests[k] = d
            port = cfg.bind_port_base + g if cfg.bind_port_base else 0
            sock = await VehicleSocket.bind(
                cfg.host,
                port,
                members=members,
                destinations=dests,
                handled=_HANDLED,
                dispatch=self._dispatch,
                stats=self.stats,
                key=cfg.signing_key,
                loss=(float(cfg.loss[0]), float(cfg.loss[1])),
                rng=self._loss_rng,
            )
            self.sockets.append(sock)
            self._socket_of.extend([sock] * len(members))
        self._t0_wall = time.monotonic()
        for k in range(cfg.count):
            self.schedule.add_vehicle(k, 0.0)
        self._task = asyncio.get_running_loop().create_task(self._loop(), name="mavlink-sim")
        log.info(
            "%d %s vehicles on %s", cfg.count, cfg.flavour.value,
            ", ".join(f"{s.address[0]}:{s.address[1]}" for s in self.sockets),
        )  # fmt: skip

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for s in self.sockets:
            s.close()

    async def __aenter__(self) -> MavlinkSim:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def ports(self) -> list[int]:
        """Bound UDP port of each vehicle (index = system id - 1)."""
        return [int(s.address[1]) for s in self._socket_of]

    # ------------------------------------------------------------------ faults
    def kill(self, sysid: int) -> None:
        """The vehicle dies: motors off, no more heartbeats or telemetry."""
        ap = self._ap(sysid)
        self.world.kill(ap.i)
        ap.silent = True

    def silence(self, sysid: int) -> None:
        """Its link goes down (it keeps flying and failsafes like a real vehicle)."""
        self._ap(sysid).silent = True

    def resume(self, sysid: int) -> None:
        self._ap(sysid).silent = False

    def _ap(self, sysid: int) -> Autopilot:
        if not 1 <= sysid <= len(self.autopilots):
            raise ValueError(f"no simulated vehicle with system id {sysid}")
        return self.autopilots[sysid - 1]

    def _apply(self, f: Fault) -> None:
        log.info("fault %s on system %d at t=%.2f", f.kind, f.sysid, self.world.t)
        i = f.sysid - 1
        if f.kind == "kill":
            self.kill(f.sysid)
        elif f.kind == "silence":
            self.silence(f.sysid)
        elif f.kind == "resume":
            self.resume(f.sysid)
        elif f.kind == "mute":  # silent for a while, then back
            self.silence(f.sysid)
            self._faults.append(Fault("resume", f.sysid, f.at + f.duration))
            self._faults.sort(key=lambda x: x.at)
        elif f.kind == "carry_away":
            assert f.value is not None  # parse() requires it
            self.world.carry_away(i, f.value, f.speed)
        elif f.kind == "gust":
            assert f.value is not None
            self.world.gust(i, f.value, f.duration)
        elif f.kind == "slow":
            if f.speed is None:
                raise ValueError(f"a slow fault on system {f.sysid} needs a speed (m/s)")
            self.world.slow(i, f.speed, f.duration or None)

    # ------------------------------------------------------------------ traffic
    def _sender(self, k: int) -> Any:
        def send(msg: MAVLinkMessage) -> None:
            ap = self.autopilots[k]
            if ap.silent or not self._socket_of:
                return
            data = self.encoders[k].encode(msg)
            self._socket_of[k].send(k, data)

        return send

    def _queue_position(self, i: int, target: Vec3, vel: Vec3, yaw: float) -> None:
        self._positions[i] = (target, vel, yaw)

    def apply_positions(self) -> None:
        """Every vehicle's latest position target since the last step, in one world call
        (one call per setpoint costs ~0.3 ms of numpy indexing: 100 vehicles at 25 Hz would
        take most of a core). A vehicle that left the offboard mode meanwhile (a land
        command, a failsafe) ignores its target, as it would have on arrival."""
        pending = self._positions
        if not pending:
            return
        aps = self.autopilots
        alive = self.world.alive
        rows = [
            (i, *v) for i, v in pending.items() if aps[i].is_mode(aps[i].offboard_mode) and alive[i]
        ]
        pending.clear()
        if rows:
            idx, targets, vels, yaws = zip(*rows, strict=True)
            w = self.world
            w.set_position(np.array(idx), np.array(targets), np.array(vels), np.array(yaws))

    def snapshot(self) -> Snapshot:
        w = self.world
        if self._snap is None or self._snap.t != w.t:
            pos, vel, yaw, battery = w.measure()
            self._snap = Snapshot(w.t, pos, vel, yaw, battery, w.voltage)
        return self._snap

    def _dispatch(self, sock: VehicleSocket, msg: MAVLinkMessage, frame: Frame, addr: Addr) -> None:
        msgid = frame.msgid
        if msgid not in _TARGETED:
            if msgid == M.MAVLINK_MSG_ID_HEARTBEAT and msg.type == M.MAV_TYPE_GCS:
                for k in sock.members:
                    if not self.autopilots[k].silent:
                        self.autopilots[k].on_gcs_heartbeat()
            elif msgid == M.MAVLINK_MSG_ID_TIMESYNC and msg.tc1 == 0:
                for k in sock.members:
                    now_ns = int((time.monotonic() - self._t0_wall) * 1e9)
                    self.autopilots[k].send(M.MAVLink_timesync_message(now_ns, msg.ts1))
            return
        target = msg.target_system
        comp = getattr(msg, "target_component", 0)
        if comp not in (0, 1):
            return
        for k in sock.members:
            ap = self.autopilots[k]
            if target not in (0, ap.sysid) or ap.silent:
                continue
            self._handle(k, msgid, msg, frame)

    def _handle(self, k: int, msgid: int, msg: MAVLinkMessage, frame: Frame) -> None:
        ap = self.autopilots[k]
        req = self.requests[k]
        if msgid == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if msg.target_system == ap.sysid:
                ap.on_setpoint(msg)
        elif msgid == M.MAVLINK_MSG_ID_COMMAND_LONG:
            req.command_long(msg, frame.sysid, frame.compid)
        elif msgid == M.MAVLINK_MSG_ID_COMMAND_INT:
            req.command_int(msg, frame.sysid, frame.compid)
        elif msgid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            req.param_request_list(msg)
        elif msgid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            req.param_request_read(msg)
        elif msgid == M.MAVLINK_MSG_ID_PARAM_SET:
            req.param_set(msg)
        elif msgid == M.MAVLINK_MSG_ID_SET_MODE:  # legacy: no acknowledgement
            c = msg.custom_mode
            if ap.flavour is Flavour.PX4:
                p2, p3 = float((c >> 16) & 0xFF), float((c >> 24) & 0xFF)
            else:
                p2, p3 = float(c), 0.0
            req.execute(M.MAV_CMD_DO_SET_MODE, [float(msg.base_mode), p2, p3, 0, 0, 0, 0], None)
        elif msgid == M.MAVLINK_MSG_ID_PING and msg.target_system == 0:
            ap.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, frame.sysid, frame.compid))

    # ------------------------------------------------------------------ the loop
    async def _loop(self) -> None:
        cfg = self.config
        period = 1.0 / cfg.tick_hz
        loop = asyncio.get_running_loop()
        next_tick = loop.time()
        last_maintain = next_tick
        w = self.world
        sent = self._sent_by_type
        while True:
            target = (time.monotonic() - self._t0_wall) * cfg.speed
            lag = (target - w.t) / cfg.speed  # wall seconds of simulation still to step
            if lag > self.max_lag:
                self.max_lag = lag
            if lag > 2.0 * period:
                self.late_ticks += 1
                if lag > 0.1 and len(self.lags) < 1000:
                    self.lags.append((round(w.t, 3), round(lag, 3)))
            # sub-steps of at most 1/step_hz simulated seconds: exact rates at any speed
            first = True
            while target - w.t >= w.dt - 1e-9:
                if not first:  # catching up (a slow tick): take in what arrived meanwhile,
                    for s in self.sockets:  # or a late step sees no setpoints for a while
                        s.read()
                first = False
                self.apply_positions()
                w.advance_to(min(target, w.t + 1.0 / cfg.step_hz))
                self._step(w.t, sent)
            now = loop.time()
            if now - last_maintain > 1.0:
                last_maintain = now
                for s in self.sockets:
                    s.maintain()
            next_tick += period
            if next_tick < now - 1.0:  # far behind (a stalled machine): do not burst
                next_tick = now
            await asyncio.sleep(max(next_tick - loop.time(), 0.0))

    def _step(self, t: float, sent: dict[int, int]) -> None:
        if self._fault_t0 is None and self.world.armed.any():
            self._fault_t0 = t  # a mission starts when its first vehicle arms
        while (
            self._faults and self._fault_t0 is not None and self._faults[0].at <= t - self._fault_t0
        ):
            self._apply(self._faults.pop(0))
        codes = self.world.status_codes()  # once for all vehicles (it builds an array)
        for ap in self.autopilots:
            try:
                ap.tick(codes)
            except Exception:  # one vehicle's bug must not stop the others
                log.exception("system %d: tick failed", ap.sysid)
        for k, msgid in self.schedule.due(t):
            ap = self.autopilots[k]
            if ap.silent:
                continue
            ap.send(BUILDERS[msgid](ap, self.snapshot()))
            sent[msgid] = sent.get(msgid, 0) + 1

    def messages_sent(self) -> dict[str, int]:
        """Telemetry messages sent so far by type name (not counting replies)."""
        return {M.mavlink_map[k].msgname: v for k, v in sorted(self._sent_by_type.items())}


__all__ = ["FAULT_KINDS", "Fault", "MavlinkSim", "SimConfig"]
