"""Parameters of a simulated autopilot: a handful of real PX4 / ArduPilot Copter names.

They are the ones a ground station or MAVSDK touches when flying a multicopter, and the simulated
autopilot obeys them (take-off altitude and speed, landing speed, offboard-loss timeout and
action, auto-disarm delays, guided timeout). Units are the autopilots' own (ArduPilot: cm, cm/s).

Wire encoding: PX4 puts integers bytewise into PARAM_VALUE's float (it advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts them (PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.links.mavlink.codec import mavlink
from gcs.links.mavlink.modes import Flavour
from gcs.links.mavlink.vehicle import decode_param, encode_param

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8

PX4_PARAMS: dict[str, tuple[float, int]] = {
    "MIS_TAKEOFF_ALT": (2.5, REAL32),  # m above home
    "MPC_TKO_SPEED": (1.5, REAL32),  # m/s climb in take-off
    "MPC_LAND_SPEED": (0.7, REAL32),  # m/s descent in land
    "MPC_XY_VEL_MAX": (12.0, REAL32),  # m/s horizontal speed limit (reposition, RTL)
    "MPC_Z_VEL_MAX_UP": (3.0, REAL32),
    "COM_OF_LOSS_T": (1.0, REAL32),  # s without offboard setpoints before the failsafe
    # offboard-loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold,
    # 6 Terminate, 7 Disarm (PX4's default 0; without stick input the simulator holds)
    "COM_OBL_RC_ACT": (0, INT32),
    "COM_OBL_ACT": (1, INT32),  # the pre-1.13 name: kept readable, no longer obeyed
    "COM_FAIL_ACT_T": (5.0, REAL32),  # s in Hold before a failsafe action
    "NAV_DLL_ACT": (0, INT32),  # GCS loss: 0 none, 1 Hold, 2 Return, 3 Land, 5 Term., 6 Disarm
    "COM_DL_LOSS_T": (10, INT32),  # s without a GCS heartbeat before NAV_DLL_ACT
    "MPC_ACC_HOR": (3.0, REAL32),  # m/s^2 horizontal acceleration limit
    "COM_DISARM_LAND": (2.0, REAL32),  # s on the ground after landing before auto-disarm
    "COM_DISARM_PRFLT": (10.0, REAL32),  # s armed on the ground without take-off
    "RTL_RETURN_ALT": (30.0, REAL32),  # m above home for the return leg
    "MAV_SYS_ID": (1, INT32),
    "SYS_AUTOSTART": (4001, INT32),
}

ARDUPILOT_PARAMS: dict[str, tuple[float, int]] = {
    "PILOT_TKOFF_ALT": (0.0, REAL32),  # cm
    "WPNAV_SPEED": (500.0, REAL32),  # cm/s
    "WPNAV_SPEED_UP": (250.0, REAL32),  # cm/s
    "WPNAV_SPEED_DN": (150.0, REAL32),  # cm/s
    "LAND_SPEED": (50.0, REAL32),  # cm/s final descent
    "RTL_ALT": (1500.0, REAL32),  # cm
    "GUID_TIMEOUT": (3.0, REAL32),  # s a guided velocity target is obeyed
    "DISARM_DELAY": (10, INT8),  # s armed on the ground before auto-disarm
    # GCS-loss action: 0 none, 1 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Land, 6 ..., 7 ...
    "FS_GCS_ENABLE": (0, INT8),
    "FS_GCS_TIMEOUT": (5.0, REAL32),  # s without a GCS heartbeat before FS_GCS_ENABLE
    "WPNAV_ACCEL": (250.0, REAL32),  # cm/s^2 horizontal acceleration
    "SYSID_THISMAV": (1, INT16),
    "FRAME_CLASS": (1, INT8),
    "ARMING_CHECK": (1, INT32),
}


@dataclass
class Param:
    name: str
    value: float
    ptype: int


class ParamStore:
    """Name -> value with the autopilot's types, in a fixed index order."""

    def __init__(self, flavour: Flavour, sysid: int) -> None:
        self.flavour = flavour
        table = PX4_PARAMS if flavour is Flavour.PX4 else ARDUPILOT_PARAMS
        self._params = {name: Param(name, float(v), t) for name, (v, t) in table.items()}
        self._params["MAV_SYS_ID" if flavour is Flavour.PX4 else "SYSID_THISMAV"].value = sysid
        self._order = list(self._params)

    def __len__(self) -> int:
        return len(self._params)

    def __getitem__(self, name: str) -> float:
        return self._params[name].value

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def by_index(self, i: int) -> Param | None:
        return self._params[self._order[i]] if 0 <= i < len(self._order) else None

    def get(self, name: str) -> Param | None:
        return self._params.get(name)

    def remove(self, name: str) -> None:
        """Forget a parameter, as a firmware that has none of that name (for tests)."""
        self._params.pop(name)
        self._order.remove(name)

    def set_wire(self, name: str, wire_value: float, wire_type: int) -> Param | None:
        """Apply a PARAM_SET (value as on the wire); None for an unknown name or a bad value."""
        p = self._params.get(name)
        if p is None:
            return None
        value = decode_param(self.flavour, wire_value, wire_type)
        if not math.isfinite(value):
            return None
        p.value = float(int(value)) if p.ptype != REAL32 else value
        return p

    def wire_value(self, p: Param) -> float:
        return encode_param(self.flavour, p.value, p.ptype)


__all__ = ["ARDUPILOT_PARAMS", "PX4_PARAMS", "Param", "ParamStore"]
