"""One Crazyradio's packet budget: the arithmetic, the simulated radio, and flights of as many
simulated Crazyflies as one radio carries (and more) through real cflib over loopback UDP."""

from __future__ import annotations

import argparse
import asyncio
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from gcs.clock import RealClock, ScaledClock
from gcs.links.base import LinkOptions, SampleSink
from gcs.links.crazyflie.link import CrazyflieLink
from gcs.links.crazyflie.radio import (
    RadioShare,
    SetpointBucket,
    announce,
    ceiling,
    datarate_budget,
    driver_uri,
    log_period_ms,
    parse_budget,
    plan,
    usable,
)
from gcs.links.crazyflie.uri import parse_crazyflie_uri
from gcs.model.types import Setpoint, Telemetry
from sim.crazyflie import CrazyflieSimServer, add_arguments, build_server, default_starts
from sim.crtp import Port, encode
from sim.crtp_log import CHAN_DATA
from sim.crtp_radio import SimRadio, assign, streamed_setpoint
from sim.world import World

# ------------------------------------------------------------------------------ arithmetic


def test_the_budget_of_each_data_rate_follows_from_one_transaction_cost() -> None:
    assert datarate_budget("2M") == 1000.0  # the figure assumed for a Crazyradio PA
    assert datarate_budget("1M") == 752.0  # the same fixed cost, twice the air time
    assert datarate_budget("250K") == 303.0
    assert parse_budget("250k") == 303.0 and parse_budget("400") == 400.0
    assert parse_budget(0) == 0.0
    for bad in ("-1", "fast", "nan"):
        with pytest.raises(ValueError):
            parse_budget(bad)


def test_the_ceiling_per_radio_at_the_usual_rates() -> None:
    assert usable(1000.0) == pytest.approx(900.0)
    assert [ceiling(1000.0, hz) for hz in (100, 50, 20)] == [9, 18, 45]
    assert [ceiling(303.0, hz) for hz in (100, 50, 20)] == [2, 5, 13]
    # the state log rides on setpoint acks: a 20 Hz log costs nothing beside 50 Hz setpoints,
    # but two log blocks at 50 Hz need 100 transactions per vehicle
    assert ceiling(1000.0, 50, log_hz=20) == 18
    assert ceiling(1000.0, 50, log_hz=50, blocks=2) == 9


def test_vehicles_on_one_dongle_share_its_budget_and_others_do_not() -> None:
    uris, _ = parse_crazyflie_uri(
        "radio://0/80/2M/E7E7E7E701-04,radio://1/90/250K/E7E7E7E705-06,usb://0"
    )
    shares = plan(uris, 50.0, None, None)
    a, b, none = shares[0], shares[4], shares[6]
    assert all(s is a for s in shares[:4]) and shares[5] is b and none is None
    assert isinstance(a, RadioShare) and isinstance(b, RadioShare)
    assert (a.radio, a.budget, a.vehicles) == ("radio://0", 1000.0, 4)
    assert a.per_vehicle == pytest.approx(225.0) and a.log_hz() == 50.0
    assert (b.radio, b.budget, b.vehicles) == ("radio://1", 303.0, 2)
    assert plan(uris, 50.0, 0.0, None) == [None] * 7  # budget=0: none
    assert plan(uris, 50.0, 500.0, None)[0].budget == 500.0  # type: ignore[union-attr]
    # cflib's rate_limit caps each link's driver thread at its share, polls included
    assert driver_uri(uris[0], a) == "radio://0/80/2M/E7E7E7E701?rate_limit=225"
    assert driver_uri("usb://0", None) == "usb://0"


def test_udp_vehicles_share_a_simulated_radio_only_when_they_declare_it() -> None:
    uris, query = parse_crazyflie_uri("udp://127.0.0.1:19850-19869?radio=0&budget=2M&rate=50")
    assert query == {"radio": 0, "budget": 1000.0, "rate": 50.0}
    assert plan(uris, 50.0, None, None) == [None] * 20  # CrazySim: no shared radio
    share = plan(uris, 50.0, query["budget"], query["radio"])[0]
    assert share is not None and share.vehicles == 20
    assert share.per_vehicle == pytest.approx(45.0)
    assert share.log_hz() == pytest.approx(45.0)
    assert share.period_ms() == 30  # rounded up: 33 Hz, not the 50 Hz of 20 ms
    assert driver_uri(uris[0], share) == uris[0]  # cflib's UDP driver has no rate_limit
    for bad in ("radio=x", "budget=fast", "budget=-3"):
        with pytest.raises(ValueError):
            parse_crazyflie_uri(f"udp://127.0.0.1:19850?{bad}")


def test_the_link_shares_each_radio_and_says_so(caplog: pytest.LogCaptureFixture) -> None:
    link = CrazyflieLink("radio://0/80/2M/E7E7E7E701-0C,usb://0?rate=50", RealClock())
    shares = link.radio_shares()
    assert shares["cf13"] is None and len({id(s) for s in list(shares.values())[:12]}) == 1
    share = shares["cf1"]
    assert share is not None and share.per_vehicle == pytest.approx(75.0)
    with caplog.at_level(logging.INFO, logger="gcs.links.crazyflie.radio"):
        announce("L", list(shares.values()), 50.0, 1.0)
    (said,) = [r.getMessage() for r in caplog.records]
    assert said == (
        "L: radio://0: budget 1000 packets/s (900 shared), 12 vehicle(s) at up to 75.0 "
        "setpoints/s each, state log 50 Hz (asked 50); this radio carries 9 at 100 Hz, "
        "18 at 50 Hz, 45 at 20 Hz (setpoints and log at that rate)"
    )
    caplog.clear()
    crowded = plan(parse_crazyflie_uri("radio://0/80/2M/E7E7E7E701-64")[0], 50.0, None, None)
    with caplog.at_level(logging.INFO, logger="gcs.links.crazyflie.radio"):
        announce("L", crowded, 50.0, 0.2)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2  # 9 packets/s each; and an 8 Hz log is slow for a 0.2 s loss
    assert "100 vehicle(s) at up to 9.0 setpoints/s each, state log 8.33 Hz" in (
        warnings[0].getMessage()
    )
    assert "expect false losses" in warnings[1].getMessage()


def test_log_period_rounds_up_only_under_a_cap() -> None:
    assert log_period_ms(50.0) == 20 and log_period_ms(30.0) == 30  # cflib's own rounding
    assert log_period_ms(50.0, 45.0) == 30
    assert log_period_ms(50.0, 50.0) == 20
    assert log_period_ms(20.0, 0.5) == 2000
    two_blocks = RadioShare("r", 1000.0, 18, 50.0)  # 50 transactions each, 2 blocks: 25 Hz
    assert two_blocks.period_ms(2) == 40
    assert RadioShare("r", 1000.0, 2, 0.5).period_ms() == 2000  # never above the asked rate
    assert RadioShare("r", 10.0, 100, 20.0).log_hz() == 1.0  # nor under 1 Hz (with a warning)


def test_a_vehicle_sends_at_most_its_share_of_setpoints_per_second() -> None:
    bucket = SetpointBucket(30.0)
    sent = sum(bucket.take(k / 50.0) for k in range(500))  # a 50 Hz loop for 10 s
    assert 300 <= sent <= 302
    assert sum(SetpointBucket(60.0).take(k / 50.0) for k in range(500)) == 500


# ------------------------------------------------------------------------ simulated radio

SETPOINT = encode(Port.GENERIC_SETPOINT, 0, bytes((7,)) + bytes(16))
LOGDATA = encode(Port.LOG, CHAN_DATA, bytes(8))
PARAM = encode(Port.PARAM, 1, b"\x00\x00")


def test_the_simulated_radio_passes_its_budget_and_loses_setpoints_beyond_it() -> None:
    radio = SimRadio("r", 100.0)
    assert streamed_setpoint(SETPOINT) and not streamed_setpoint(PARAM)
    got = [radio.uplink(0, SETPOINT, t / 200.0) for t in range(800)]  # 200/s for 4 s
    assert 498 <= sum(got) <= 501  # the budget, plus the second of it the radio holds
    assert radio.counters.setpoints_lost == 800 - sum(got)
    assert all(radio.uplink(0, PARAM, 2.0) for _ in range(50))  # commands always get through
    assert radio.tokens == 0.0 and not radio.uplink(0, SETPOINT, 2.0)  # ... and spend it


def test_log_data_rides_on_acks_and_needs_polls_without_them() -> None:
    radio = SimRadio("r", 100.0)
    for k in range(50):  # 50 setpoints and 50 log packets per second: 50 transactions
        t = k / 50.0
        assert radio.uplink(0, SETPOINT, t) and radio.downlink(0, LOGDATA, t + 0.001)
    assert radio.counters.rode == 50 and radio.counters.polls == 0
    polled = [radio.downlink(1, LOGDATA, 1.0 + k / 300.0) for k in range(300)]
    assert 198 <= sum(polled) <= 201 and radio.counters.logs_lost == 300 - sum(polled)


def test_vehicles_are_assigned_to_radios_in_groups() -> None:
    radios = assign(7, 1000.0, 3)
    assert [r.name if r else None for r in radios] == ["radio 0"] * 3 + ["radio 1"] * 3 + [
        "radio 2"
    ]
    assert assign(3, 0.0, None) == [None, None, None]
    with pytest.raises(ValueError):
        assign(3, 100.0, 0)


def test_the_command_line_puts_the_vehicles_on_radios() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--count", "5", "--radio-budget", "250K", "--per-radio", "2"])
    server = build_server(args)
    assert [(r.budget, r.vehicles) for r in server.radios] == [
        (303.0, [0, 1]),
        (303.0, [2, 3]),
        (303.0, [4]),
    ]
    assert build_server(parser.parse_args(["--count", "2"])).radios == []
    with pytest.raises(ValueError):
        build_server(parser.parse_args(["--count", "2", "--radio-budget", "fast"]))


# ---------------------------------------------------------------------------- flights

SPEED = 2.0
LOOP_HZ = 50.0
BUDGET = "250K"  # 303 packets/s: 5 vehicles at 50 Hz, so that the flights stay light
STREAM_S = 3.0  # simulated seconds of streaming


class Counting(SampleSink):
    def __init__(self) -> None:
        self.samples: dict[str, int] = {}
        self.lost: list[str] = []

    def on_telemetry(self, sample: Telemetry) -> None:
        self.samples[sample.uav] = self.samples.get(sample.uav, 0) + 1

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        if not present:
            self.lost.append(f"{uav}: {reason}")


@dataclass
class Delivery:
    given: int  # setpoints the loop gave the link, per vehicle (up to LOOP_HZ * STREAM_S)
    sent: list[int]  # handed to cflib, per vehicle
    received: list[int]  # counted by the simulated vehicles
    logs: list[float]  # state samples per simulated second, per vehicle
    thinned: int
    radio: dict[str, float]


async def fly_on_one_radio(
    server: CrazyflieSimServer, n: int, tmp_path: Path, link_budget: str
) -> Delivery:
    """Take off n vehicles of the server's radio, stream LOOP_HZ setpoints for STREAM_S, land."""
    clock = ScaledClock(SPEED)
    uri = f"udp://{server.host}:{server.ports[0]}-{server.ports[n - 1]}"
    query = f"?radio=0&budget={link_budget}&rate={LOOP_HZ:g}&cache={tmp_path / 'toc'}"
    options = LinkOptions(connect_timeout=20.0, lost_after=3.0)
    link = CrazyflieLink(uri + query, clock, options)
    sink = Counting()
    await link.connect(sink)
    try:
        ids = link.vehicles()
        await link.takeoff(ids, 1.0, 1.0)
        await clock.sleep(1.2)
        starts = default_starts(n)
        sent0 = link.setpoints_sent()
        recv0 = [server.counters(i)["setpoints"] for i in range(n)]
        logs0 = dict(sink.samples)
        t0, ticks = clock.now(), 0
        while (now := clock.now()) < t0 + STREAM_S:  # a late tick is skipped, not caught up
            link.send_setpoints([Setpoint(u, (float(p[0]), float(p[1]), 1.0))
                                 for u, p in zip(ids, starts, strict=True)])  # fmt: skip
            ticks += 1
            await clock.sleep_until(t0 + (int((now - t0) * LOOP_HZ) + 1) / LOOP_HZ)
        span = clock.now() - t0
        logs = [(sink.samples.get(u, 0) - logs0.get(u, 0)) / span for u in ids]
        await link.land(ids, 1.0)  # ends the stream: pending setpoints are dropped or sent
        await clock.sleep(1.5)
        sent = [link.setpoints_sent()[u] - sent0[u] for u in ids]
    finally:
        await link.close()
    await drained(server)  # nothing more comes in
    received = [server.counters(i)["setpoints"] - recv0[i] for i in range(n)]
    assert not sink.lost, sink.lost
    thinned = sum(link.thinned_setpoints().values())
    return Delivery(ticks, sent, received, logs, thinned, server.radio_report()[0])


async def drained(server: CrazyflieSimServer) -> None:
    """Until the simulator has read every datagram (a loaded one lags behind its sockets)."""
    last = -1
    while (rx := server.counters()["rx"]) != last:
        last = rx
        await asyncio.sleep(0.25)


def radio_server(n: int) -> CrazyflieSimServer:
    world = World(default_starts(n), seed=5)
    return CrazyflieSimServer(
        world, base_port=0, speed=SPEED, radio_budget=parse_budget(BUDGET)
    ).start()


async def test_as_many_crazyflies_as_one_radio_carries_get_every_setpoint(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    n = ceiling(parse_budget(BUDGET), LOOP_HZ)
    assert n == 5
    server = radio_server(n)
    try:
        with caplog.at_level(logging.INFO, logger="gcs.links.crazyflie.radio"):
            d = await fly_on_one_radio(server, n, tmp_path, BUDGET)
    finally:
        server.stop()
    said = [r.getMessage() for r in caplog.records if "simulated radio 0" in r.getMessage()]
    assert said and "5 vehicle(s) at up to 54.5 setpoints/s each" in said[0]
    assert "this radio carries 2 at 100 Hz, 5 at 50 Hz, 13 at 20 Hz" in said[0]
    # The link keeps every setpoint within the share (its command thread coalesces some only
    # when the machine is loaded, which is no radio matter).
    assert d.thinned <= 0.02 * n * d.given and min(d.sent) >= 0.7 * d.given
    assert d.received == d.sent  # the radio delivered every setpoint sent
    assert d.radio["setpoints_lost"] == 0 and d.radio["logs_lost"] == 0  # and all log data
    assert min(d.logs) >= 0.5 * LOOP_HZ  # asked 50 Hz (a late simulator tick skips a sample)


async def test_twice_as_many_share_the_radio_and_get_half_the_rate_each(tmp_path: Path) -> None:
    n = 2 * ceiling(parse_budget(BUDGET), LOOP_HZ)
    server = radio_server(n)
    try:
        shared = await fly_on_one_radio(server, n, tmp_path, BUDGET)
        blind = await fly_on_one_radio(server, n, tmp_path, "0")  # a link that ignores it
    finally:
        server.stop()
    share = usable(parse_budget(BUDGET)) / n  # 27 setpoints/s of the loop's 50
    rates = np.array(shared.received) / STREAM_S
    assert np.all(rates > 0.7 * share) and np.all(rates < 1.1 * share)
    assert shared.thinned > 0 and shared.received == shared.sent  # thinned by the link: none lost
    assert shared.radio["setpoints_lost"] == 0
    assert min(shared.logs) >= 0.5 * (1000.0 / 40)  # log period 40 ms: 25 Hz
    # A link that ignores the budget sends all it can (its command thread coalesces only when
    # the machine is loaded); the radio loses what does not fit, and nothing else is lost.
    lost = blind.radio["setpoints_lost"] - shared.radio["setpoints_lost"]
    assert blind.thinned == 0 and lost > 0
    assert sum(blind.received) == sum(blind.sent) - lost
    assert np.mean(blind.received) / STREAM_S < 0.8 * LOOP_HZ  # the first in its order get most
