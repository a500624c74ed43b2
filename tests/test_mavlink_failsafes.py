"""A MAVLink vehicle whose link-loss failsafes cannot be set is not armed (unless told to)."""

from __future__ import annotations

import pytest

from gcs.clock import ScaledClock
from gcs.links.base import LinkError, LinkOptions
from gcs.links.mavlink.link import MavlinkLink
from gcs.links.registry import open_link
from tests.test_mavlink_support import Collect, free_udp_port, running_sim

SPEED = 4.0
STARTS = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]


async def _fleet_without(param: str, flavour: str, require: str | None) -> list[bool]:
    """Two vehicles, the first without ``param``: connect, then arm both; which are armed."""
    port = free_udp_port()
    async with running_sim(
        gcs_port=port, speed=SPEED, count=2, starts=STARTS, flavour=flavour
    ) as sim:
        sim.autopilots[0].params.remove(param)  # a firmware without that failsafe
        extra = {"ack_timeout": 0.2, "retries": 2}
        if require is not None:
            extra["require_failsafes"] = require
        link = open_link(
            f"udpin:127.0.0.1:{port}",
            ScaledClock(SPEED),
            LinkOptions(ids=["a", "b"], telemetry_hz=20.0, connect_timeout=10.0, extra=extra),
        )
        assert isinstance(link, MavlinkLink)
        await link.connect(Collect())
        try:
            assert param not in link.failsafes("a") and param in link.failsafes("b")
            try:
                await link.arm(["a", "b"])
            finally:
                armed = list(sim.world.armed)
            return armed
        except LinkError:
            assert armed == [False, False]  # neither armed: nothing flies half a fleet
            raise
        finally:
            await link.close()


@pytest.mark.parametrize(
    ("flavour", "param"), [("px4", "NAV_DLL_ACT"), ("ardupilot", "FS_GCS_ENABLE")]
)
async def test_a_vehicle_without_its_failsafe_is_not_armed(flavour: str, param: str) -> None:
    with pytest.raises(LinkError) as err:
        await _fleet_without(param, flavour, None)
    text = str(err.value)
    assert f"a (system 1) is not armed: its failsafe {param} could not be set" in text
    assert "require_failsafes=false" in text


async def test_require_failsafes_false_arms_it_anyway() -> None:
    assert await _fleet_without("COM_OF_LOSS_T", "px4", "false") == [True, True]


async def test_an_arducopter_without_fs_gcs_timeout_is_armed() -> None:
    # ArduCopter before 4.1 has no FS_GCS_TIMEOUT (a fixed 5 s): the action is what matters
    assert await _fleet_without("FS_GCS_TIMEOUT", "ardupilot", None) == [True, True]


def test_require_failsafes_takes_true_or_false() -> None:
    with pytest.raises(ValueError, match="require_failsafes must be true or false, got 'maybe'"):
        open_link(
            "udpin:127.0.0.1:0?require_failsafes=maybe", ScaledClock(1.0), LinkOptions(ids=["a"])
        )
