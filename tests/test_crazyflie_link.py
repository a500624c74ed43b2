"""CrazyflieLink over the real cflib 0.1.34 against simulated Crazyflies on loopback UDP."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from collections.abc import AsyncIterator, Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs.clock import RealClock, ScaledClock
from gcs.links.base import LinkError, LinkOptions
from gcs.links.crazyflie import CrazyflieLink
from gcs.types import Setpoint, Telemetry, VehicleStatus
from sim.crazyflie import CrazyflieSimServer
from sim.crtp_toc import PARAM_FLOAT, PARAM_TYPES, Toc, TocEntry
from sim.crtp_vehicle import PARAMETERS, SimCrazyflie
from sim.world import World

STARTS = np.array([[0.6 * i, 0.0, 0.0] for i in range(5)])
TIMEOUT = 15.0  # generous: a loaded 2-core machine


class Sink:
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


async def test_killed_vehicle_is_reported_lost_and_the_rest_fly_on(flying: tuple) -> None:
    server, link, sink, _ = flying
    server.kill(2)  # its port closes, as when a CrazySim instance dies
    t0 = time.monotonic()
    await until(lambda: ("cf3", False) in [(u, p) for u, p, _ in sink.presence], "loss")
    assert time.monotonic() - t0 < 3.0
    reason = next(r for u, p, r in sink.presence if u == "cf3" and not p)
    assert "lost" in reason or "no log data" in reason
    assert link.vehicles() == ["cf1", "cf2", "cf4", "cf5"]
    n = sink.count("cf1")
    await until(lambda: sink.count("cf1") > n + 10, "telemetry of the others")
    await link.land(["cf1", "cf2", "cf4", "cf5"], 1.0)
    await until(lambda: bool(np.all(server.positions()[[0, 1, 3, 4], 2] < 0.02)), "landing")


async def test_silent_vehicle_is_lost_after_lost_after_then_reconnects(
    server: CrazyflieSimServer, tmp_path: Path
) -> None:
    link = make_link(server, tmp_path, lost_after=0.5, connect_timeout=2.0)
    sink = Sink()
    await link.connect(sink)
    try:
        await until(lambda: sink.count("cf2") >= 5, "telemetry")
        server.mute(1, 1.0)  # radio silent: no ICMP, no replies
        t0 = time.monotonic()
        await until(lambda: ("cf2", False) in [(u, p) for u, p, _ in sink.presence], "loss")
        assert 0.4 < time.monotonic() - t0 < 3.0  # lost_after, plus slack for a loaded machine
        assert any("no log data" in r for u, p, r in sink.presence if u == "cf2" and not p)
        await until(
            lambda: sink.presence[-1][:2] == ("cf2", True) and "cf2" in link.vehicles(),
            "reconnect",
            timeout=20.0,
        )
        n = sink.count("cf2")
        await until(lambda: sink.count("cf2") > n + 5, "telemetry after the reconnect")
    finally:
        await link.close()


# ------------------------------------------------------------------ bad peers and input


def silent_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


async def test_silent_listener_times_out_with_the_uri_named(tmp_path: Path) -> None:
    sock = silent_socket()
    port = sock.getsockname()[1]
    try:
        link = CrazyflieLink(
            f"udp://127.0.0.1:{port}", RealClock(),
            LinkOptions(connect_timeout=1.0, extra={"cache": str(tmp_path)}),
        )  # fmt: skip
        t0 = time.monotonic()
        with pytest.raises(
            LinkError, match=rf"udp://127\.0\.0\.1:{port} \(cf1\): no answer within"
        ):
            await link.connect(Sink())
        assert time.monotonic() - t0 < 4.0
        await link.close()
    finally:
        sock.close()


async def test_no_listener_fails_fast_with_connection_refused(tmp_path: Path) -> None:
    sock = silent_socket()
    port = sock.getsockname()[1]
    sock.close()  # nothing listens there any more
    link = CrazyflieLink(
        f"udp://127.0.0.1:{port}", RealClock(),
        LinkOptions(connect_timeout=5.0, extra={"cache": str(tmp_path)}),
    )  # fmt: skip
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=rf"{port} \(cf1\): connection failed \(.*refused"):
        await link.connect(Sink())
    assert time.monotonic() - t0 < 3.0


async def test_partial_connect_reports_the_missing_vehicle(
    server: CrazyflieSimServer, tmp_path: Path
) -> None:
    sock = silent_socket()
    port = sock.getsockname()[1]
    try:
        uri = f"{server.uris[0]},udp://127.0.0.1:{port}?partial=1&reconnect=0"
        link = CrazyflieLink(
            uri, RealClock(), LinkOptions(connect_timeout=1.2, extra={"cache": str(tmp_path)})
        )
        sink = Sink()
        await link.connect(sink)
        assert link.vehicles() == ["cf1"]
        assert ("cf2", False) in [(u, p) for u, p, _ in sink.presence]
        await link.close()
        strict = CrazyflieLink(
            f"{server.uris[0]},udp://127.0.0.1:{port}", RealClock(),
            LinkOptions(connect_timeout=1.2, extra={"cache": str(tmp_path)}),
        )  # fmt: skip
        with pytest.raises(LinkError, match=r"could not connect 1 of 2 Crazyflies"):
            await strict.connect(Sink())
    finally:
        sock.close()


def malformed(rng: np.random.Generator) -> bytes:
    """A datagram no Crazyflie would act on: wrong size, no such port, truncated command."""
    kind = int(rng.integers(0, 5))
    if kind == 0:
        return b""
    if kind == 1:
        return rng.integers(0, 256, int(rng.integers(32, 200)), dtype=np.uint8).tobytes()
    if kind == 2:  # ports 1, 10, 11, 12, 14 do not exist
        port = int(rng.choice([1, 10, 11, 12, 14]))
        body = rng.integers(0, 256, int(rng.integers(0, 30)), dtype=np.uint8).tobytes()
        return bytes((port << 4 | int(rng.integers(0, 16)),)) + body
    if kind == 3:  # a known command cut short
        short = [b"\x8c\x07\x00", b"\x7c\x07\x01\x02", b"\x5d\x06", b"\x2d\x01", b"\x9c"]
        return short[int(rng.integers(0, len(short)))]
    return bytes((0x7C, 200)) + bytes(8)  # unknown setpoint type


async def test_garbage_datagrams_do_not_stop_the_simulator(
    server: CrazyflieSimServer, tmp_path: Path
) -> None:
    rng = np.random.default_rng(5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        for k in range(2000):  # random bytes before anyone connects
            data = rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes()
            junk.sendto(data, ("127.0.0.1", server.ports[k % 5]))
            if k % 100 == 99:  # bursts that fit in the socket buffers
                await asyncio.sleep(0.01)
        link = make_link(server, tmp_path)
        sink = Sink()
        await link.connect(sink)
        try:
            await until(lambda: all(sink.count(u) >= 3 for u in link.vehicles()), "telemetry")
            dropped = server.counters()
            for k in range(2000):  # malformed datagrams from another socket while connected
                junk.sendto(malformed(rng), ("127.0.0.1", server.ports[k % 5]))
                if k % 100 == 99:
                    await asyncio.sleep(0.01)
            n = sink.count("cf5")
            await until(lambda: sink.count("cf5") > n + 10, "telemetry after the garbage")
            base = dropped["malformed"] + dropped["unknown"]

            def counted() -> int:
                c = server.counters()
                return c["malformed"] + c["unknown"] - base

            await until(lambda: counted() >= 2000, "the garbage to be counted")
            assert counted() == 2000
            await link.takeoff(link.vehicles(), 0.5, 0.5)
            await until(lambda: bool(np.all(server.positions()[:, 2] > 0.45)), "take-off")
        finally:
            await link.close()
    assert server.counters()["rx"] >= 4000


# ------------------------------------------------------------------------- TOC cache


async def test_toc_cache_files_differ_for_log_and_param_and_follow_toc_changes(
    tmp_path: Path,
) -> None:
    world = World(STARTS[:1])
    srv = CrazyflieSimServer(world, base_port=0).start()
    try:
        link = make_link(srv, tmp_path)
        await link.connect(Sink())
        await link.close()
        files = sorted(p.name for p in (tmp_path / "toc").glob("*.json"))
        assert len(files) == 2  # one log TOC, one param TOC, different CRCs
        kinds = {
            name: next(
                iter(
                    next(iter(json.loads((tmp_path / "toc" / name).read_text()).values())).values()
                )
            )["__class__"]
            for name in files
        }
        assert sorted(kinds.values()) == ["LogTocElement", "ParamTocElement"]
        rx_first = srv.counters()["rx"]
        link = make_link(srv, tmp_path)
        await link.connect(Sink())  # from the cache: no TOC items requested
        await link.close()
        rx_second = srv.counters()["rx"] - rx_first
        n_items = len(srv.vehicles[0].log.toc) + len(srv.vehicles[0].params.toc)
        assert rx_second < rx_first - n_items + 5
    finally:
        srv.stop()
    # A vehicle with one more parameter: new CRC, new cache file, connects fine.
    entries = [TocEntry(g, n, t) for g, n, t, _ in PARAMETERS] + [
        TocEntry("ring", "effect2", PARAM_FLOAT)
    ]
    defaults = {f"{g}.{n}": v for g, n, _, v in PARAMETERS} | {"ring.effect2": 1.5}
    world = World(STARTS[:1])
    srv = CrazyflieSimServer(world, base_port=0)
    srv.vehicles[0] = SimCrazyflie(
        world, 0, param_toc=(Toc("param", entries, PARAM_TYPES), defaults)
    )
    srv.start()
    try:
        link = make_link(srv, tmp_path)
        await link.connect(Sink())
        await link.close()
        assert len(list((tmp_path / "toc").glob("*.json"))) == 3
    finally:
        srv.stop()
