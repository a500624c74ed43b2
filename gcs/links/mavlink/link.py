"""MAVLink fleets (PX4, ArduPilot Copter, SITL, radios) on pymavlink's codec over asyncio.

One transport (``udpin:`` ``udpout:`` ``tcp:`` ``serial:``, see gcs.links.mavlink.transport)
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

Options (``LinkOptions.extra`` or the URI query): see gcs.links.mavlink.config.OPTIONS.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable, Mapping, Sequence

from gcs.links.base import LinkError, TelemetrySink
from gcs.links.mavlink.codec import mavlink
from gcs.links.mavlink.command import CommandError
from gcs.links.mavlink.modes import (
    HOLD_MODE,
    OFFBOARD_MODE,
    Flavour,
    custom_mode,
    set_mode_params,
)
from gcs.links.mavlink.vehicle import Ramp, RemoteVehicle, encode_param
from gcs.links.mavlink.wire import LinkStats, MavlinkWire
from gcs.model.types import Setpoint, Vec3, VehicleLimits

log = logging.getLogger(__name__)

NAN = math.nan
FORCE_DISARM = 21196.0
# Failsafes set on every vehicle at connect, so that it lands whatever happens to the station:
# (name, value, integer). PX4: offboard loss (setpoints stop) -> Land after COM_OF_LOSS_T, GCS
# link loss (heartbeats stop) -> Land after COM_DL_LOSS_T (5 s: PX4's minimum). ArduPilot: GCS
# heartbeat loss -> Land (FS_GCS_ENABLE 5) after FS_GCS_TIMEOUT.
FAILSAFES: dict[Flavour, tuple[tuple[str, float, bool], ...]] = {
    Flavour.PX4: (
        ("COM_OF_LOSS_T", 1.0, False),
        ("COM_OBL_RC_ACT", 4, True),
        ("NAV_DLL_ACT", 3, True),
        ("COM_DL_LOSS_T", 5, True),
    ),
    Flavour.ARDUPILOT: (("FS_GCS_ENABLE", 5, True), ("FS_GCS_TIMEOUT", 5.0, False)),
}
# without these a vehicle is not armed (require_failsafes): ArduCopter before 4.1 has no
# FS_GCS_TIMEOUT (its timeout is a fixed 5 s), so only the action is required there
REQUIRED_FAILSAFES: dict[Flavour, tuple[str, ...]] = {
    Flavour.PX4: tuple(name for name, _, _ in FAILSAFES[Flavour.PX4]),
    Flavour.ARDUPILOT: ("FS_GCS_ENABLE",),
}
# (speed parameters, acceleration parameter, scale to SI): the vehicles' declared limits
LIMIT_PARAMS: dict[Flavour, tuple[tuple[str, ...], str, float]] = {
    Flavour.PX4: (("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP"), "MPC_ACC_HOR", 1.0),
    Flavour.ARDUPILOT: (("WPNAV_SPEED", "WPNAV_SPEED_UP"), "WPNAV_ACCEL", 0.01),
}
# commands after which a mode change or disarm of the vehicle is the station's own doing
_LEAVING_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink.MAV_CMD_DO_SET_MODE,
        mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_DO_REPOSITION,
    }
)


class MavlinkLink(MavlinkWire):
    """A MAVLink fleet behind one URI (see the module doc)."""

    # ================================================================ connect: failsafes, limits
    async def connect(self, sink: TelemetrySink) -> None:
        self._setups: dict[int, asyncio.Task[None]] = {}
        await super().connect(sink)
        vehicles = [v for v in self._by_uav.values() if v.present]
        await asyncio.gather(*(self._vehicle_setup(v) for v in vehicles))

    async def _vehicle_setup(self, v: RemoteVehicle) -> None:
        """Once per vehicle: its failsafes set and read back, its limits read (both logged)."""
        task = self._setups.get(v.sysid)
        if task is None:
            task = asyncio.get_running_loop().create_task(self._setup_once(v))
            self._setups[v.sysid] = task
        await asyncio.shield(task)

    async def _setup_once(self, v: RemoteVehicle) -> None:
        flavour = v.flavour or Flavour.PX4
        await self._set_failsafes(v)
        speeds, accel, _ = LIMIT_PARAMS[flavour]
        for name in (*speeds, accel):
            try:
                await self.get_param(v.uav or "", name)
            except LinkError as exc:
                log.info("%s: limit %s not read: %s", v.uav, name, exc)

    async def _set_failsafes(self, v: RemoteVehicle) -> None:
        """Set and read back the failsafes the vehicle has not confirmed yet (errors logged)."""
        for name, value, integer in FAILSAFES[v.flavour or Flavour.PX4]:
            if name in v.failsafes:
                continue
            try:
                echoed = await self.set_param(v.uav or "", name, value, int_type=integer)
            except LinkError as exc:
                log.error("%s: failsafe %s not set: %s", v.uav, name, exc)
                continue
            if abs(echoed - value) > 1e-3:
                log.error("%s: failsafe %s reads back %g, not %g", v.uav, name, echoed, value)
            else:
                v.failsafes[name] = echoed

    async def _check_failsafes(self, v: RemoteVehicle) -> None:
        """Before arming: every failsafe confirmed (one more try for the missing ones), or a
        LinkError, unless ``require_failsafes`` is off."""
        if not self.config.require_failsafes:
            return
        wanted = REQUIRED_FAILSAFES[v.flavour or Flavour.PX4]
        if any(name not in v.failsafes for name in wanted):
            await self._set_failsafes(v)
        missing = [name for name in wanted if name not in v.failsafes]
        if missing:
            raise LinkError(
                f"{v.uav} (system {v.sysid}) is not armed: its failsafe {', '.join(missing)} "
                "could not be set, so it would not land by itself if the station were lost "
                "(require_failsafes=false arms it anyway)"
            )

    async def _configure(self, v: RemoteVehicle) -> None:
        if self.registry.assigned and v.uav is not None and v.present:
            await self._vehicle_setup(v)
        await super()._configure(v)

    def failsafes(self, uav: str) -> dict[str, float]:
        """The failsafe parameters the vehicle confirmed at connect (name -> value)."""
        return dict(self.vehicle(uav).failsafes)

    def vehicle_limits(self) -> VehicleLimits | None:
        """The slowest vehicle's speed and acceleration limits, from its own parameters."""
        v_max: list[float] = []
        a_max: list[float] = []
        for v in self._by_uav.values():
            speeds, accel, scale = LIMIT_PARAMS[v.flavour or Flavour.PX4]
            got = [v.params[n] * scale for n in speeds if n in v.params]
            if got:
                v_max.append(min(got))
            if accel in v.params:
                a_max.append(v.params[accel] * scale)
        if not v_max and not a_max:
            return None
        return VehicleLimits(
            v_max=min(v_max) if v_max else None, a_max=min(a_max) if a_max else None
        )

    # ================================================================ helpers
    async def _set_mode(self, v: RemoteVehicle, name: str) -> None:
        flavour = v.flavour or Flavour.PX4
        offboard = name == OFFBOARD_MODE[flavour]
        if not offboard:
            v.expect_mode = None  # a mode change of ours is not a surprise
        if v.custom_mode != custom_mode(flavour, name) or not v.heartbeats:
            p1, p2, p3 = set_mode_params(flavour, name)
            await self._command(v, mavlink.MAV_CMD_DO_SET_MODE, p1, p2, p3)
        if offboard and v.expect_mode is None:
            v.expect_mode = custom_mode(flavour, name)
            v.mode_seen = False

    @staticmethod
    def _leaving(v: RemoteVehicle) -> None:
        """The station lands or disarms ``v``: mode changes and the disarm are expected."""
        v.hold = None
        v.ramp = None
        v.expect_mode = None
        v.disarm_commanded = True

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
            v.disarm_commanded = False
            v.armed = True  # accepted; the next heartbeat confirms it

        await self._each(ids, self._check_failsafes)  # none is armed unless all can be
        await self._each(ids, one)

    async def disarm(self, ids: Sequence[str]) -> None:
        """Disarm on the ground (autopilots deny it in the air)."""

        async def one(v: RemoteVehicle) -> None:
            self._leaving(v)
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
        seen_takeoff_mode = False
        while v.pos[2] < altitude - tol:
            now = self.clock.now()
            # PX4 ends its take-off in Hold, sometimes a little short of the altitude
            seen_takeoff_mode |= v.mode == "TAKEOFF"
            settled = abs(v.vel[2]) < 0.1 and v.pos[2] > 0.7 * altitude
            if seen_takeoff_mode and v.mode == "LOITER" and v.in_air() and settled:
                return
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
            self._leaving(v)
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
            end = (float(target[0]), float(target[1]), float(target[2]))
            v.ramp = Ramp(v.pos, end, now, max(duration, 0.0))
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
            self._leaving(v)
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
        if command in _LEAVING_COMMANDS:
            self._leaving(v)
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
