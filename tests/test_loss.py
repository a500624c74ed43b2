"""sim://?loss=UP[,DOWN]: seeded packet loss on the in-process simulator link, each way.

Downlink: each vehicle's telemetry sample is lost on its own. Uplink: each vehicle's setpoint is
lost on its own; commands are acknowledged exchanges, retried until they got through.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.links.base import LinkError, LinkOptions
from gcs.links.loopback import COMMAND_ATTEMPTS, COMMAND_RETRY, LoopbackLink, parse_sim_uri
from gcs.links.registry import open_link
from gcs.model.types import Setpoint
from tests.test_loopback import Collect

IDS = ["a", "b", "c", "d", "e"]
STARTS = [(0.5 + k, 0.5, 0.0) for k in range(5)]


def make(uri: str, seed: int = 0) -> tuple[SimClock, LoopbackLink]:
    clock = SimClock()
    opts = LinkOptions(ids=IDS, starts=STARTS, telemetry_hz=50.0, seed=seed, lost_after=0.5)
    link = open_link(uri, clock, opts)
    assert isinstance(link, LoopbackLink)
    return clock, link


def test_loss_option_is_one_fraction_or_one_for_each_way() -> None:
    assert parse_sim_uri("sim://?loss=0.2") == {"loss": (0.2, 0.2)}
    assert parse_sim_uri("sim://?loss=0.2,0") == {"loss": (0.2, 0.0)}
    assert parse_sim_uri("sim://?loss=0,1&seed=4") == {"loss": (0.0, 1.0), "seed": 4}
    for bad in ("1.5", "-0.1", "nan", "inf", "often", "", "0.1,0.2,0.3", "0.1,"):
        with pytest.raises(ValueError) as err:
            parse_sim_uri(f"sim://?loss={bad}")
        text = str(err.value)
        assert text.startswith(f"option loss={bad!r} in ") and "must be a fraction 0..1" in text
        assert "\n" not in text and text.count(". ") == 0  # one sentence naming the option


async def samples_per_vehicle(uri: str, seed: int = 0, seconds: float = 10.0) -> dict[str, int]:
    clock, link = make(uri, seed)
    sink = Collect()
    await link.connect(sink)
    await clock.sleep(seconds + 0.001)
    await link.close()
    assert sink.presence == [(u, True, "connected") for u in IDS]  # nobody reported gone
    counts = {u: sum(1 for s in sink.samples if s.uav == u) for u in IDS}
    assert sum(counts.values()) + link.lost["down"] == 5 * (1 + 50 * seconds)
    assert link.lost["up"] == 0
    return counts


async def test_downlink_loss_drops_that_fraction_of_each_vehicles_telemetry() -> None:
    full = await samples_per_vehicle("sim://")
    assert set(full.values()) == {501}
    lossy = await samples_per_vehicle("sim://?loss=0,0.2")
    assert all(0.74 * 501 <= n <= 0.86 * 501 for n in lossy.values()), lossy
    assert lossy == await samples_per_vehicle("sim://?loss=0,0.2")  # seeded
    assert lossy != await samples_per_vehicle("sim://?loss=0,0.2", seed=1)
    assert await samples_per_vehicle("sim://?loss=0.2,0") == full  # uplink loss only


async def test_a_vehicle_whose_every_sample_is_lost_is_reported_gone() -> None:
    clock, link = make("sim://?loss=0,1")
    sink = Collect()
    await link.connect(sink)
    await clock.sleep(1.0)
    await link.close()
    assert sink.samples == []
    assert sorted(u for u, present, why in sink.presence if not present) == IDS


async def test_uplink_loss_drops_setpoints_per_vehicle_and_the_rest_fly() -> None:
    clock, link = make("sim://?loss=0.2,0&noise=0")
    await link.connect(Collect())
    await link.arm(IDS)
    await link.takeoff(IDS, 1.0, 2.0)
    await clock.sleep(2.5)
    before = link.lost["up"]
    for k in range(1000):  # 20 s of 50 Hz setpoints: every vehicle 1 m along y
        y = 0.5 + min(k / 100.0, 1.0)
        link.send_setpoints([Setpoint(u, (0.5 + i, y, 1.0)) for i, u in enumerate(IDS)])
        await clock.sleep(0.02)
    dropped = link.lost["up"] - before
    assert 0.17 * 5000 <= dropped <= 0.23 * 5000
    assert np.allclose(link.world.pos[:, 1], 1.5, atol=0.02)  # the next setpoint got through
    await link.close()


async def test_commands_are_retried_until_they_get_through() -> None:
    clock, link = make("sim://?loss=0.2&noise=0")
    await link.connect(Collect())
    t0 = clock.now()
    await link.arm(IDS)
    await link.takeoff(IDS, 1.0, 2.0)
    spent = clock.now() - t0
    assert spent > 0 and spent == pytest.approx(round(spent / COMMAND_RETRY) * COMMAND_RETRY)
    assert link.lost["up"] > 0 and link.lost["down"] > 0
    await clock.sleep(3.0)
    assert np.allclose(link.world.pos[:, 2], 1.0, atol=0.05)  # every vehicle took off
    await link.close()


async def test_a_command_never_acknowledged_fails_naming_the_vehicles() -> None:
    clock, link = make("sim://?loss=1,0")
    await link.connect(Collect())
    t0 = clock.now()
    with pytest.raises(LinkError, match=f"no acknowledgement from a, b after {COMMAND_ATTEMPTS}"):
        await link.arm(["a", "b"])
    assert clock.now() - t0 == pytest.approx((COMMAND_ATTEMPTS - 1) * COMMAND_RETRY)
    assert not np.any(link.world.armed)
    await link.close()


async def test_without_loss_nothing_is_dropped_or_delayed() -> None:
    clock, link = make("sim://?noise=0")
    await link.connect(Collect())
    await link.arm(IDS)
    await link.takeoff(IDS, 1.0, 2.0)
    assert clock.now() == 0.0
    assert link.lost == {"up": 0, "down": 0}
    await link.close()
