"""What the Crazyflie link knows of one vehicle, and the Crazyflie <-> GCS conversions.

On the wire: ``stateEstimateZ`` position in mm and velocity in mm/s (or ``stateEstimate`` in m),
``stateEstimate.yaw`` in degrees, ``pm.vbat`` in volts, ``pm.batteryLevel`` in percent,
``pm.state`` 3 = low power, ``supervisor.info`` the supervisor bit field; position setpoints
take yaw in degrees, full-state setpoints a quaternion. In the GCS: metres, radians, 0..1.
The Crazyflie's world frame is taken as the GCS frame (ENU).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.links.base import LinkError
from gcs.links.crazyflie.radio import RadioShare, SetpointBucket
from gcs.model.status import GROUND_Z  # above: flying, without supervisor bits
from gcs.model.types import Telemetry, Vec3, VehicleLimits, VehicleStatus

BIT_ARMED, BIT_FLYING, BIT_LOCKED, BIT_CRASHED, BIT_HL_ACTIVE = 1, 4, 6, 7, 8
PM_LOW_POWER = 3
LOW_POWER_BATTERY = 0.1  # reported charge at most this while pm.state says low power

# Crazyflie firmware battery table (pm_stm32f4.c): voltage at 0 %, 10 %, ... 90 % charge.
_CHARGE_VOLTS = (3.00, 3.78, 3.83, 3.87, 3.89, 3.92, 3.96, 4.00, 4.04, 4.10)


def battery_from_voltage(volt: float) -> float:
    """State of charge 0..1 from a 1S LiPo voltage, as the firmware's ``pm.batteryLevel``."""
    if volt <= _CHARGE_VOLTS[0]:
        return 0.0
    if volt >= _CHARGE_VOLTS[-1]:
        return 1.0
    k = int(np.searchsorted(_CHARGE_VOLTS, volt)) - 1
    lo, hi = _CHARGE_VOLTS[k], _CHARGE_VOLTS[k + 1]
    return 0.1 * (k + (volt - lo) / (hi - lo))


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw radians about +z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def setpoint_packet(
    kind: str, pos: Sequence[float], vel: Sequence[float], yaw: float
) -> Callable[[Any], None]:
    """The cflib call that sends one streamed setpoint: ``kind`` "position" or "full"."""
    x, y, z = (float(c) for c in pos)
    if kind == "position":
        deg = math.degrees(yaw)

        def position(cf: Any) -> None:
            cf.commander.send_position_setpoint(x, y, z, deg)

        return position
    vx, vy, vz = (float(c) for c in vel)
    quat = yaw_quaternion(float(yaw))

    def full_state(cf: Any) -> None:
        cf.commander.send_full_state_setpoint(
            (x, y, z), (vx, vy, vz), (0.0, 0.0, 0.0), quat, 0.0, 0.0, 0.0
        )

    return full_state


@dataclass
class VehicleState:
    """One Crazyflie of a link: session, presence, latest log values, flight phase."""

    id: str
    uri: str
    session: Any = None  # CrazyflieSession
    present: bool = False
    last_log: float = -math.inf
    values: dict[str, float] = field(default_factory=dict)
    phase: str = "idle"  # idle armed takeoff flying landing landed emergency
    altitude: float = 0.0
    phase_until: float = 0.0
    streaming: bool = False  # last flight command was a streamed setpoint
    samples: int = 0
    last_waypoint: float = -math.inf  # mode=hl: time of the last go_to waypoint
    reconnect: asyncio.Task[None] | None = None
    dropped: int = 0  # malformed packets dropped by this vehicle's earlier sessions
    share: RadioShare | None = None  # its share of a radio's packet budget (None: no radio)
    bucket: SetpointBucket | None = None  # at most share.per_vehicle setpoints/s
    thinned: int = 0  # streamed setpoints not sent: over the radio share

    @property
    def garbage(self) -> int:
        """Malformed packets dropped for this vehicle, over all its sessions."""
        return self.dropped + (self.session.guard.dropped if self.session is not None else 0)

    @property
    def bits(self) -> int | None:
        b = self.values.get("supervisor.info")
        return None if b is None else int(b)

    @property
    def z(self) -> float:
        if "stateEstimateZ.z" in self.values:
            return self.values["stateEstimateZ.z"] / 1000.0
        return float(self.values.get("stateEstimate.z", 0.0))

    @property
    def yaw(self) -> float:
        return math.radians(self.values.get("stateEstimate.yaw", 0.0))

    def telemetry(self, t: float) -> Telemetry:
        """The latest log values as a GCS telemetry sample at GCS time t."""
        vals = self.values
        if "stateEstimateZ.x" in vals:
            pos = _vec3(vals, "stateEstimateZ.", "", 1e-3)
            vel = _vec3(vals, "stateEstimateZ.v", "", 1e-3)
        else:
            pos = _vec3(vals, "stateEstimate.", "", 1.0)
            vel = _vec3(vals, "stateEstimate.v", "", 1.0)
        volt = vals.get("pm.vbat")
        if "pm.batteryLevel" in vals:
            battery = min(max(vals["pm.batteryLevel"] / 100.0, 0.0), 1.0)
        elif volt is not None:
            battery = battery_from_voltage(volt)
        else:
            battery = 1.0
        if int(vals.get("pm.state", 0)) == PM_LOW_POWER:
            battery = min(battery, LOW_POWER_BATTERY)
        return Telemetry(
            uav=self.id, t=t, pos=pos, vel=vel, yaw=self.yaw,
            battery=battery, voltage=volt, status=self.status(t),
        )  # fmt: skip

    def status(self, t: float) -> VehicleStatus:
        """Flight status from the supervisor bits and the commanded phase (advances the phase)."""
        bits = self.bits
        flying = bool(bits & (1 << BIT_FLYING)) if bits is not None else self.z > GROUND_Z
        if bits is not None and bits & ((1 << BIT_LOCKED) | (1 << BIT_CRASHED)):
            self.phase = "emergency"
        if self.phase == "emergency":
            return VehicleStatus.EMERGENCY
        if self.phase == "takeoff":
            if flying and (self.z >= self.altitude - 0.1 or t >= self.phase_until):
                self.phase = "flying"
            else:
                return VehicleStatus.TAKEOFF
        if self.phase == "landing":
            if not flying and self.z < 0.1:
                self.phase = "landed"
            else:
                return VehicleStatus.LANDING
        if flying:
            self.phase = "flying"
            return VehicleStatus.FLYING
        if self.phase == "flying":
            self.phase = "landed"
        if self.phase == "landed":
            return VehicleStatus.LANDED
        if bits is not None and bits & (1 << BIT_ARMED):
            return VehicleStatus.ARMED
        return VehicleStatus.IDLE


def _vec3(vals: dict[str, float], prefix: str, suffix: str, scale: float) -> Vec3:
    x, y, z = (float(vals[f"{prefix}{a}{suffix}"]) * scale for a in "xyz")
    return (x, y, z)


class LinkCounters:
    """Counters of a Crazyflie link, per vehicle (a mixin of CrazyflieLink)."""

    _vehicles: dict[str, VehicleState]
    _worker: Any  # CommandWorker | None

    def setpoints_sent(self) -> dict[str, int]:
        """Streamed setpoints handed to cflib, per vehicle (current sessions)."""
        return {u: v.session.setpoints_sent if v.session else 0 for u, v in self._vehicles.items()}

    @property
    def stream_coalesced(self) -> int:
        """Streamed setpoints replaced by a newer one before the command thread sent them."""
        return 0 if self._worker is None else int(self._worker.coalesced)

    def thinned_setpoints(self) -> dict[str, int]:
        """Streamed setpoints not sent: the vehicle was over its share of its radio's budget."""
        return {u: v.thinned for u, v in self._vehicles.items()}

    def radio_shares(self) -> dict[str, RadioShare | None]:
        """Each vehicle's share of its radio's packet budget (None: no shared radio)."""
        return {u: v.share for u, v in self._vehicles.items()}

    def log_packets(self) -> dict[str, int]:
        return {u: (v.session.log_packets if v.session else 0) for u, v in self._vehicles.items()}

    def garbage(self) -> dict[str, int]:
        """Malformed packets dropped per vehicle (since connect, over reconnects)."""
        return {u: v.garbage for u, v in self._vehicles.items()}

    def vehicle_limits(self) -> VehicleLimits:
        """The slowest vehicle's position-controller limits (posCtlPid, read at connect): speed
        xyVelMax / zVelMax, acceleration g tan(rLimit, pLimit); the firmware's defaults (1 m/s,
        20 degrees) for a vehicle not connected."""
        v_max, a_max = [], []
        for v in self._vehicles.values():
            p = v.session.limits if v.session is not None else {}
            v_max.append(min(p.get("posCtlPid.xyVelMax", 1.0), p.get("posCtlPid.zVelMax", 1.0)))
            tilt = min(p.get("posCtlPid.rLimit", 20.0), p.get("posCtlPid.pLimit", 20.0))
            a_max.append(9.81 * math.tan(math.radians(tilt)))
        return VehicleLimits(v_max=min(v_max, default=1.0), a_max=min(a_max, default=3.57))

    def garbage_reasons(self) -> dict[str, int]:
        """Why packets were dropped (current sessions, all vehicles)."""
        out: dict[str, int] = {}
        for v in self._vehicles.values():
            if v.session is not None:
                for why, n in dict(v.session.guard.reasons).items():
                    out[why] = out.get(why, 0) + n
        return out


async def await_bits(
    clock: Clock, uri: str, vehicles: Sequence[VehicleState], ok: Callable[[int], bool],
    what: str, rate: float,
) -> None:  # fmt: skip
    """Wait until fresh supervisor bits of every vehicle satisfy ``ok`` (if they are logged)
    within max(2 s, 10 log periods at ``rate`` Hz); else LinkError names the late ones."""
    timeout = max(2.0, 10.0 / rate)
    start = {v.id: v.samples for v in vehicles}
    deadline = clock.now() + timeout
    checked = [v for v in vehicles if v.session is not None and v.session.logs("supervisor.info")]

    def pending() -> list[VehicleState]:
        return [
            v for v in checked
            if not (v.samples > start[v.id] and v.bits is not None and ok(v.bits))
        ]  # fmt: skip

    while pending() and clock.now() < deadline:
        await clock.sleep(min(0.02, 1.0 / rate))
    late = pending()
    if late:
        detail = ", ".join(
            f"{v.id} (supervisor bits {'none' if v.bits is None else f'{v.bits:#06x}'})"
            for v in late
        )
        raise LinkError(f"{uri}: {detail} {what}")
