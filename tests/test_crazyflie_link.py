"""CrazyflieLink over the real cflib 0.1.34 against simulated Crazyflies on loopback UDP."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs.clock import RealClock, ScaledClock
from gcs.links.base import LinkError, LinkOptions, SampleSink
from gcs.links.crazyflie.link import CrazyflieLink
from gcs.model.types import Setpoint, Telemetry, VehicleStatus
from sim.crazyflie import CrazyflieSimServer
from sim.world import World

STARTS = np.array([[0.6 * i, 0.0, 0.0] for i in range(5)])
TIMEOUT = 15.0  # generous: a loaded 2-core machine


class Sink(SampleSink):
    def __init__(self) -> None:
        self.samples: dict[str, list[Telemetry]] = {}
        self.presence: list[tuple[str, bool, str]] = []

    def on_telemetry(self, sample: Telemetry) -> None:
        self.samples.setdefault(sample.uav, []).append(sample)

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        self.presence.append((uav, present, reason))

    def last(self, uav: str) -> Telemetry:
        if not self.samples.get(uav):
            return Telemetry(uav, -1.0, (float("nan"),) * 3)  # type: ignore[arg-type]
        return self.samples[uav][-1]

    def count(self, uav: str) -> int:
        return len(self.samples.get(uav, []))


async def rate_of(sink: Sink, uav: str, seconds: float = 1.0) -> float:
    """Samples per second of wall time that reach the sink, over about ``seconds``."""
    n0, t0 = sink.count(uav), time.monotonic()
    await asyncio.sleep(seconds)
    return (sink.count(uav) - n0) / (time.monotonic() - t0)


async def until(cond: Callable[[], bool], what: str, timeout: float = TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


SPEED = 3.0  # flight tests run the simulation (and the link's clock) 3 times faster


@pytest.fixture
def server() -> Iterator[CrazyflieSimServer]:
    srv = CrazyflieSimServer(World(STARTS, seed=3), base_port=0).start()
    yield srv
    srv.stop()


@pytest.fixture
def fast() -> Iterator[CrazyflieSimServer]:
    srv = CrazyflieSimServer(World(STARTS, seed=4), base_port=0, speed=SPEED).start()
    yield srv
    srv.stop()


async def sim_sleep(srv: CrazyflieSimServer, seconds: float) -> None:
    await asyncio.sleep(seconds / srv.speed)


def make_link(
    srv: CrazyflieSimServer, tmp_path: Path, query: str = "", **kw: object
) -> CrazyflieLink:
    options = LinkOptions(
        connect_timeout=float(kw.pop("connect_timeout", 8.0)),  # type: ignore[arg-type]
        lost_after=float(kw.pop("lost_after", 1.0)),  # type: ignore[arg-type]
        extra={"cache": str(tmp_path / "toc")},
        **kw,  # type: ignore[arg-type]
    )
    clock = RealClock() if srv.speed == 1.0 else ScaledClock(srv.speed)
    return CrazyflieLink(srv.uri_range + query, clock, options)


@pytest.fixture
async def flying(fast: CrazyflieSimServer, tmp_path: Path) -> AsyncIterator[tuple]:
    server = fast
    link = make_link(server, tmp_path)
    sink = Sink()
    await link.connect(sink)
    ids = link.vehicles()
    await link.arm(ids)
    await link.takeoff(ids, 1.0, 1.0)
    await until(lambda: bool(np.all(server.positions()[:, 2] > 0.95)), "take-off")
    yield server, link, sink, ids
    await link.close()


# ---------------------------------------------------------------------------- connect


async def test_five_vehicles_connect_in_parallel_and_stream_telemetry(
    server: CrazyflieSimServer, tmp_path: Path
) -> None:
    link = make_link(server, tmp_path, ids=["a", "b", "c", "d", "e"])
    sink = Sink()
    t0 = time.monotonic()
    await link.connect(sink)
    connect_time = time.monotonic() - t0
    try:
        assert link.vehicles() == ["a", "b", "c", "d", "e"]
        assert [(u, p) for u, p, _ in sink.presence] == [(u, True) for u in "abcde"]
        await until(lambda: all(sink.count(u) >= 10 for u in "abcde"), "telemetry")
        for k, u in enumerate("abcde"):
            s = sink.last(u)
            assert np.allclose(s.pos, STARTS[k], atol=0.03)
            assert s.status == VehicleStatus.IDLE
            assert s.battery == pytest.approx(1.0, abs=0.02)
            assert s.voltage == pytest.approx(4.2, abs=0.05)
        # 20 Hz by default: about 20 samples a second per vehicle
        assert 12 <= await rate_of(sink, "c") <= 26
        # the link enabled the high-level commander on every vehicle
        enabled = server.call(
            lambda w: [v.params.get("commander.enHighLevel") for v in server.vehicles]
        )
        assert enabled == [1] * 5
        assert server.counters()["malformed"] == 0 and server.counters()["unknown"] == 0
        assert connect_time < 8.0
    finally:
        await link.close()
    await link.close()  # idempotent
    assert link.vehicles() == []


async def test_log_rate_option(server: CrazyflieSimServer, tmp_path: Path) -> None:
    link = make_link(server, tmp_path, "?rate=50")
    sink = Sink()
    await link.connect(sink)
    try:
        await until(lambda: sink.count("cf1") >= 5, "telemetry")
        assert 35 <= await rate_of(sink, "cf1") <= 60
    finally:
        await link.close()


# ---------------------------------------------------------------------- flight commands


async def test_takeoff_go_to_land_move_the_simulated_vehicles(
    fast: CrazyflieSimServer, tmp_path: Path
) -> None:
    server = fast
    link = make_link(server, tmp_path)
    sink = Sink()
    await link.connect(sink)
    ids = link.vehicles()
    try:
        await link.arm(ids)
        await link.takeoff(ids, 0.8, 1.0)
        await until(
            lambda: any(sink.last(u).status == VehicleStatus.TAKEOFF for u in ids), "TAKEOFF"
        )
        await until(lambda: bool(np.allclose(server.positions()[:, 2], 0.8, atol=0.04)), "climb")
        await until(lambda: all(sink.last(u).status == VehicleStatus.FLYING for u in ids), "FLYING")
        targets = {u: (0.6 * k + 0.3, 0.5, 1.0) for k, u in enumerate(ids)}
        await link.go_to(targets, 1.0)
        await until(
            lambda: bool(np.allclose(server.positions(), list(targets.values()), atol=0.05)),
            "go_to",
        )
        await until(
            lambda: all(np.allclose(sink.last(u).pos, targets[u], atol=0.05) for u in ids),
            "telemetry at the targets",
        )
        await link.land(ids, 1.0)
        await until(
            lambda: any(sink.last(u).status == VehicleStatus.LANDING for u in ids), "LANDING"
        )
        await until(lambda: all(sink.last(u).status == VehicleStatus.LANDED for u in ids), "LANDED")
        assert np.allclose(server.positions()[:, 2], 0.0, atol=0.01)
        assert np.allclose(server.positions()[:, :2], [t[:2] for t in targets.values()], atol=0.05)
    finally:
        await link.close()


@pytest.mark.parametrize("kind", ["full", "position"])
async def test_streamed_setpoints_move_the_vehicles(
    fast: CrazyflieSimServer, tmp_path: Path, kind: str
) -> None:
    server = fast
    link = make_link(server, tmp_path, f"?setpoint={kind}")
    sink = Sink()
    await link.connect(sink)
    ids = link.vehicles()
    try:
        await link.takeoff(ids, 1.0, 1.0)
        await until(lambda: bool(np.all(server.positions()[:, 2] > 0.95)), "take-off")
        sent = 0
        for step in range(60):  # 3 s at 20 Hz: x moves by 0.9 m at 0.3 m/s
            dx = min(0.015 * step, 0.9)
            link.send_setpoints(
                [
                    Setpoint(u, (0.6 * k + dx, 0.2, 1.0), (0.3, 0.0, 0.0), 0.5)
                    for k, u in enumerate(ids)
                ]
            )
            sent += len(ids)
            await sim_sleep(server, 0.05)
        goal = np.array([[0.6 * k + 0.9, 0.2, 1.0] for k in range(5)])
        await until(lambda: bool(np.allclose(server.positions(), goal, atol=0.08)), "tracking")
        yaws = server.call(lambda w: np.array(w.yaw))
        assert np.allclose(yaws, 0.5, atol=0.05)  # yaw went through as degrees / quaternion
        await until(
            lambda: sum(link.setpoints_sent().values()) + link.stream_coalesced == sent,
            "every setpoint sent (or replaced by a newer one if the machine is slow)",
        )
        assert server.counters()["setpoints"] == sum(link.setpoints_sent().values())  # no loss
        assert link.stream_coalesced <= sent // 10
        # the high-level commander takes over again for the landing (notify-setpoint-stop)
        await link.land(ids, 1.0)
        await until(lambda: bool(np.all(server.positions()[:, 2] < 0.02)), "landing")
        assert server.counters()["watchdog_stops"] == 0
    finally:
        await link.close()


async def test_setpoints_lift_a_crazyflie_from_its_pad_only_once_armed(
    fast: CrazyflieSimServer, tmp_path: Path
) -> None:
    server = fast
    link = make_link(server, tmp_path, "")
    await link.connect(Sink())
    ids = link.vehicles()
    assert link.takes_off_by_setpoints  # the runtime takes off into formation over it
    assert not make_link(server, tmp_path, "?mode=hl").takes_off_by_setpoints
    pads = server.positions().copy()
    try:

        def up(z: float) -> list[Setpoint]:
            return [Setpoint(u, (pads[k, 0], pads[k, 1], z)) for k, u in enumerate(ids)]

        link.send_setpoints(up(0.5))  # not armed: not ours to lift
        assert link.ignored_setpoints == len(ids)
        await sim_sleep(server, 0.5)
        assert np.all(server.positions()[:, 2] < 0.02)
        await link.arm(ids)
        await link.disarm(ids)  # an arm the flight did not use (another link failed to arm)
        link.send_setpoints(up(0.5))
        assert link.ignored_setpoints == 2 * len(ids)
        await sim_sleep(server, 0.5)
        assert np.all(server.positions()[:, 2] < 0.02)
        await link.arm(ids)
        for step in range(40):  # 2 s at 20 Hz, rising to 0.8 m
            link.send_setpoints(up(min(0.02 * step, 0.8)))
            await sim_sleep(server, 0.05)
        await until(lambda: bool(np.all(server.positions()[:, 2] > 0.7)), "lifted by setpoints")
        assert link.ignored_setpoints == 2 * len(ids)
        await link.land(ids, 1.0)
        await until(lambda: bool(np.all(server.positions()[:, 2] < 0.02)), "landing")
    finally:
        await link.close()


async def test_hl_mode_turns_references_into_go_to_waypoints(
    fast: CrazyflieSimServer, tmp_path: Path
) -> None:
    server = fast
    link = make_link(server, tmp_path, "?mode=hl")
    await link.connect(Sink())
    ids = link.vehicles()
    try:
        await link.takeoff(ids, 1.0, 1.0)
        await until(lambda: bool(np.all(server.positions()[:, 2] > 0.95)), "take-off")
        hl0 = server.counters()["hl_commands"]
        t0 = link.clock.now()
        for step in range(40):  # 2 s of mission time at 20 Hz
            dy = min(0.025 * step, 0.5)
            vy = 0.5 if dy < 0.5 else 0.0
            link.send_setpoints(
                [Setpoint(u, (0.6 * k, dy, 1.0), (0.0, vy, 0.0)) for k, u in enumerate(ids)]
            )
            await link.clock.sleep_until(t0 + 0.05 * (step + 1))  # drift-free: 2 s in all
        goal = np.array([[0.6 * k, 0.5, 1.0] for k in range(5)])
        await until(lambda: bool(np.allclose(server.positions(), goal, atol=0.1)), "waypoints")
        c = server.counters()
        assert c["setpoints"] == 0  # nothing streamed
        per_vehicle = (c["hl_commands"] - hl0) / 5
        assert 3 <= per_vehicle <= 6  # one go_to per 0.5 s instead of 40 setpoints
        assert link.coalesced_setpoints >= 150
    finally:
        await link.close()


async def test_hold_and_emergency_stop(flying: tuple) -> None:
    server, link, sink, ids = flying
    await link.go_to({ids[0]: (0.0, 2.0, 1.0)}, 4.0)
    await until(lambda: server.positions()[0, 1] > 0.5, "moving")
    await link.stop([ids[0]])
    await sim_sleep(server, 1.2)
    held = server.positions()[0]
    await sim_sleep(server, 1.0)
    assert np.allclose(server.positions()[0], held, atol=0.03)
    assert held[1] < 1.6  # stopped short of the go_to target
    await link.emergency_stop([ids[1]])
    await until(lambda: server.positions()[1, 2] < 0.01, "fall")
    await until(lambda: sink.last(ids[1]).status == VehicleStatus.EMERGENCY, "EMERGENCY status")
    await link.go_to({ids[2]: (1.2, 0.0, 1.2)}, 0.5)  # the others still obey
    await until(lambda: server.positions()[2, 2] > 1.15, "climb")


async def test_takeoff_raises_when_the_high_level_commander_is_disabled(
    fast: CrazyflieSimServer, tmp_path: Path
) -> None:
    server = fast
    link = make_link(server, tmp_path)
    await link.connect(Sink())
    try:

        def disable(w: World) -> None:
            server.vehicles[3].params.values["commander.enHighLevel"] = 0
            server.vehicles[3].commander.hl_enabled = False

        server.call(disable)
        with pytest.raises(LinkError, match=r"cf4 .*did not start the take-off"):
            await link.takeoff(["cf3", "cf4"], 1.0, 1.0)
        with pytest.raises(LinkError, match="no Crazyflie with id 'cf9'"):
            await link.land(["cf9"], 1.0)
    finally:
        await link.close()


# -------------------------------------------------------------------------- link loss
