"""MAVSDK 4 (an independent ground-station library) flies a simulated vehicle.

This is the evidence that the simulator behaves like an autopilot and not only like the
adapter of this project expects: MAVSDK discovers it, arms it, takes off, flies offboard,
lands, and reads its telemetry, with its own MAVLink implementation (C++ libmavsdk).
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest

from tests.test_mavlink_support import free_udp_port, running_sim

try:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw
except (ImportError, OSError) as exc:  # the native libmavsdk could not be loaded
    pytest.skip(f"mavsdk cannot load here: {exc}", allow_module_level=True)

SPEED = 2.0


async def until(fn: Any, pred: Any, timeout: float, what: str) -> Any:
    """Poll a MAVSDK getter until pred(value); AssertionError naming ``what``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        value = await fn()
        if pred(value):
            return value
        if loop.time() > deadline:
            raise AssertionError(f"MAVSDK: timed out waiting for {what} (last: {value})")
        await asyncio.sleep(0.05)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_mavsdk_arms_takes_off_flies_offboard_and_lands(flavour: str) -> None:
    port = free_udp_port()
    async with (
        asyncio.timeout(120),
        running_sim(count=1, flavour=flavour, gcs_port=port, speed=SPEED) as sim,
    ):
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=30.0)
            assert system is not None, "MAVSDK found no autopilot"
            assert await system.get_system_id() == 1
            action, offboard = ActionAsync(system), OffboardAsync(system)
            tel = TelemetryAsync(system)
            await action.set_takeoff_altitude(2.0)
            await action.arm()
            await until(tel.armed, bool, 10.0, "armed")
            await action.takeoff()
            await until(
                tel.position_velocity_ned, lambda pv: pv.position.down_m < -1.8, 20.0, "2 m up"
            )
            assert sim.world.pos[0, 2] == pytest.approx(2.0, abs=0.2)

            await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
            await offboard.start()
            await offboard.set_position_ned(PositionNedYaw(3.0, 1.0, -2.5, 90.0))
            await until(
                tel.position_velocity_ned,
                lambda pv: (
                    math.dist(
                        (pv.position.north_m, pv.position.east_m, pv.position.down_m), (3, 1, -2.5)
                    )
                    < 0.1
                ),
                20.0,
                "the offboard setpoint",
            )
            # MAVSDK's NED view and the simulator's ENU truth agree
            assert tuple(sim.world.pos[0]) == pytest.approx((1.0, 3.0, 2.5), abs=0.12)
            assert math.degrees(float(sim.world.yaw[0])) == pytest.approx(0.0, abs=5)  # 90 NED
            await offboard.stop()
            await action.land()
            await until(tel.armed, lambda armed: not armed, 30.0, "disarmed after landing")
            assert not await tel.in_air()
            assert sim.world.pos[0, 2] == pytest.approx(0.0, abs=0.02)
    assert sim.stats.rx_rejected == 0
