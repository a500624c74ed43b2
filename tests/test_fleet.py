"""Fleet: registry order, latest state as arrays, presence changes, per-link command grouping."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.links.base import LinkError, LinkOptions
from gcs.links.loopback import LoopbackLink
from gcs.model.status import status_code
from gcs.model.types import Setpoint, Telemetry, VehicleStatus
from gcs.runtime.fleet import Fleet


class CountingLink(LoopbackLink):
    """A simulator link that counts the setpoint calls it gets."""

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.calls: list[list[str]] = []
        self.slow_calls: list[list[str]] = []

    def send_setpoint_arrays(self, ids, pos, vel, yaw=None):  # type: ignore[no-untyped-def]
        self.calls.append(list(ids))
        super().send_setpoint_arrays(ids, pos, vel, yaw)

    def send_setpoints(self, setpoints: Sequence[Setpoint]) -> None:
        self.slow_calls.append([s.uav for s in setpoints])
        super().send_setpoints(setpoints)


def tel(uav: str, t: float, x: float, status: VehicleStatus = VehicleStatus.FLYING) -> Telemetry:
    return Telemetry(uav, t, (x, 0.0, 1.0), (0.1, 0.0, 0.0), 0.5, 0.9, None, status)


def test_order_is_first_seen_and_state_is_latest() -> None:
    fleet = Fleet(capacity=1)  # forces growth
    fleet.on_telemetry(tel("b", 0.0, 1.0))
    fleet.on_telemetry(tel("a", 0.0, 2.0))
    fleet.on_telemetry(tel("c", 0.1, 3.0))
    fleet.on_telemetry(tel("b", 0.2, 4.0, VehicleStatus.LANDING))
    snap = fleet.snapshot()
    assert snap.ids == ("b", "a", "c")
    assert snap.pos[:, 0].tolist() == [4.0, 2.0, 3.0]
    assert snap.stamp.tolist() == [0.2, 0.0, 0.1]
    assert snap.status_of(0) is VehicleStatus.LANDING
    assert snap.present.all()
    assert snap.airborne().all()
    assert fleet.indices(["c", "zz", "b"]).tolist() == [2, -1, 0]
    with pytest.raises(KeyError, match="unknown UAV 'zz'"):
        fleet.index("zz")


def test_snapshot_is_a_copy() -> None:
    fleet = Fleet()
    fleet.on_telemetry(tel("a", 0.0, 1.0))
    snap = fleet.snapshot()
    fleet.on_telemetry(tel("a", 1.0, 9.0))
    assert snap.pos[0, 0] == 1.0
    assert fleet.snapshot().pos[0, 0] == 9.0


def test_registered_vehicle_without_telemetry_is_nan_and_absent() -> None:
    fleet = Fleet()
    fleet.add("a")
    snap = fleet.snapshot()
    assert np.isnan(snap.pos).all() and snap.stamp[0] == -np.inf and not snap.present[0]
    assert not fleet.has_telemetry(["a"])
    with pytest.raises(ValueError, match="non-empty"):
        fleet.add("")


def test_presence_changes_are_reported_once() -> None:
    fleet = Fleet()
    fleet.on_presence("a", True, "connected")
    fleet.on_telemetry(tel("a", 0.0, 1.0))
    fleet.on_presence("a", False, "timeout")
    fleet.on_presence("a", False, "timeout")
    fleet.on_presence("ghost", False, "never seen")
    assert fleet.drain_changes() == [("a", True, "connected"), ("a", False, "timeout")]
    assert fleet.snapshot().status[0] == status_code(VehicleStatus.LOST)
    fleet.on_telemetry(tel("a", 1.0, 1.0))  # back
    assert fleet.drain_changes() == [("a", True, "telemetry")]
    assert "ghost" not in fleet


def test_batch_telemetry_equals_single_samples() -> None:
    single, batch = Fleet(), Fleet()
    ids = ["a", "b"]
    pos = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    vel = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    for i, u in enumerate(ids):
        single.on_telemetry(
            Telemetry(u, 0.5, tuple(pos[i]), tuple(vel[i]), 0.0, 0.8, None, VehicleStatus.FLYING)  # type: ignore[arg-type]
        )
    code = status_code(VehicleStatus.FLYING)
    batch.on_telemetry_arrays(
        ids, 0.5, pos, vel, np.zeros(2), np.full(2, 0.8), np.array([code, code], dtype=np.int8)
    )
    a, b = single.snapshot(), batch.snapshot()
    for name in ("pos", "vel", "yaw", "battery", "stamp", "status", "present"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert batch.drain_changes() == [("a", True, "telemetry"), ("b", True, "telemetry")]


def test_remove_shifts_rows() -> None:
    fleet = Fleet()
    for i, u in enumerate("abc"):
        fleet.on_telemetry(tel(u, 0.0, float(i)))
    v = fleet.version
    fleet.remove("b")
    assert fleet.ids == ("a", "c")
    assert fleet.snapshot().pos[:, 0].tolist() == [0.0, 2.0]
    assert fleet.version > v
    fleet.on_telemetry(tel("d", 0.0, 7.0))
    assert fleet.snapshot().pos[:, 0].tolist() == [0.0, 2.0, 7.0]


async def two_links(
    clock: SimClock, fleet: Fleet, first: type[LoopbackLink], second: type[LoopbackLink]
) -> tuple[Any, Any]:
    """Simulator links of UAVs a, b and of c, connected to ``fleet``."""
    one = first("sim://", clock, LinkOptions(ids=["a", "b"], starts=[(0, 0, 0), (1, 0, 0)]))
    two = second("sim://", clock, LinkOptions(ids=["c"], starts=[(2, 0, 0)]))
    await one.connect(fleet.sink_for(one))
    await two.connect(fleet.sink_for(two))
    return one, two


async def test_setpoints_grouped_one_call_per_link() -> None:
    clock = SimClock()
    fleet = Fleet()
    one, two = await two_links(clock, fleet, CountingLink, CountingLink)
    assert fleet.link_of("c") is two
    assert fleet.by_link(["c", "a", "b"]) == {two: ["c"], one: ["a", "b"]}
    rows = fleet.indices(["c", "a", "b"])
    goal = np.array([[2.0, 1.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    fleet.send_setpoints(rows, goal, np.zeros((3, 3)))
    assert one.calls == [["a", "b"]] and two.calls == [["c"]]
    await clock.sleep(4.0)
    assert np.allclose(one.world.pos, goal[1:], atol=0.02)
    assert np.allclose(two.world.pos, goal[:1], atol=0.02)
    await one.close()
    await two.close()


class RefusingLink(LoopbackLink):
    """A simulator link whose vehicles refuse to arm (a failsafe not set, a pre-arm check)."""

    async def arm(self, ids: Sequence[str]) -> None:
        raise LinkError(f"{', '.join(ids)} refused to arm")


async def test_a_link_that_cannot_arm_leaves_no_vehicle_armed() -> None:
    clock = SimClock()
    fleet = Fleet()
    one, two = await two_links(clock, fleet, LoopbackLink, RefusingLink)
    try:
        with pytest.raises(LinkError, match=r"sim://: arming c failed: c refused to arm"):
            await fleet.arm(["a", "b", "c"])
        await clock.sleep(3.0)
        assert not one.world.armed.any()  # a and b had armed: disarmed again
        assert np.allclose(one.world.pos[:, 2], 0.0)  # nothing left its pad
        await fleet.arm(["a", "b"])  # the link itself is fine
        assert one.world.armed.all()
    finally:
        await one.close()
        await two.close()
