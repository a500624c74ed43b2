"""The MQTT bus against a real mosquitto broker."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import aiomqtt
import numpy as np
import pytest

from gcs.model.types import Event
from gcs.station import auth
from gcs.station.bus import Bus
from gcs.station.config import MqttConfig
from gcs.station.remote import Command, Reply, accepted, refused
from tests.support.broker import Broker


class Recorder:
    """A command handler that accepts everything but 'remove' of unknown UAVs."""

    def __init__(self) -> None:
        self.seen: list[Command] = []

    async def handle_command(self, cmd: Command) -> Reply:
        self.seen.append(cmd)
        if cmd.cmd == "remove" and cmd.args["uav"] != "cf1":
            return refused(cmd, f"unknown UAV {cmd.args['uav']!r}")
        if cmd.cmd == "add":
            raise RuntimeError("handler bug")
        return accepted(cmd)


class Watcher:
    """A subscriber collecting JSON messages per topic."""

    def __init__(self, client: aiomqtt.Client) -> None:
        self.client = client
        self.messages: list[tuple[str, Any]] = []
        self._new = asyncio.Condition()

    async def pump(self) -> None:
        async for msg in self.client.messages:
            payload = msg.payload if isinstance(msg.payload, bytes) else b""
            async with self._new:
                self.messages.append((str(msg.topic), json.loads(payload)))
                self._new.notify_all()

    async def wait_for(self, predicate: Any, timeout: float = 10.0) -> list[tuple[str, Any]]:
        async def check() -> list[tuple[str, Any]]:
            async with self._new:
                while True:
                    hits = [m for m in self.messages if predicate(m)]
                    if hits:
                        return hits
                    await self._new.wait()

        return await asyncio.wait_for(check(), timeout)

    def on(self, topic: str) -> list[Any]:
        return [doc for t, doc in self.messages if t == topic]


@contextlib.asynccontextmanager
async def watching(broker: Broker, *topics: str) -> AsyncIterator[Watcher]:
    async with aiomqtt.Client("127.0.0.1", broker.port) as client:
        for topic in topics:
            await client.subscribe(topic, qos=1)
        watcher = Watcher(client)
        task = asyncio.create_task(watcher.pump())
        try:
            yield watcher
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


@contextlib.asynccontextmanager
async def running(bus: Bus) -> AsyncIterator[Bus]:
    task = asyncio.create_task(bus.run())
    try:
        await asyncio.wait_for(bus.connected.wait(), 10)
        yield bus
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def make_bus(broker: Broker, station: str, **kw: Any) -> tuple[Bus, Recorder]:
    handler = Recorder()
    cfg = MqttConfig(host="127.0.0.1", port=broker.port, state_rate=10.0, keepalive=2, **kw)
    return Bus(cfg, station, handler, client_id=f"test-{station}"), handler


def state_arrays(n: int, t: float) -> dict[str, Any]:
    pos = np.column_stack([np.arange(n, dtype=float), np.full(n, t), np.ones(n)])
    return dict(
        ids=[f"u{i}" for i in range(n)],
        pos=pos,
        vel=np.zeros((n, 3)),
        battery=np.full(n, 0.9),
        status=["flying"] * n,
        active=np.ones(n, bool),
    )


async def test_state_is_published_per_uav_and_rate_limited(broker: Broker) -> None:
    bus, _ = make_bus(broker, "s1")
    async with watching(broker, "gcs/s1/uav/+/state") as w, running(bus):
        for tick in range(50):  # 1 s of ticks at 50 Hz -> 10 state samples at 10 Hz
            t = tick * 0.02
            bus.publish_state(t, **state_arrays(3, t))
            await asyncio.sleep(0.005)
        await w.wait_for(lambda m: m[0].endswith("u2/state") and m[1]["t"] >= 0.9)
    docs = w.on("gcs/s1/uav/u1/state")
    assert 8 <= len(docs) <= 11
    last = docs[-1]
    assert last["id"] == "u1" and last["pos"][0] == 1.0 and last["status"] == "flying"
    assert set(last) == {"t", "id", "pos", "vel", "battery", "status", "active"}
    assert [d["t"] for d in docs] == sorted(d["t"] for d in docs)


async def test_swarm_topic_carries_every_uav_of_each_sample(broker: Broker) -> None:
    bus, _ = make_bus(broker, "s5")
    n = 4
    async with watching(broker, "gcs/s5/swarm", "gcs/s5/uav/+/state") as w, running(bus):
        for k in range(5):
            t = 0.1 * k
            arrays = state_arrays(n, t)
            arrays["pos"][2, 1] = np.nan  # no fix yet: null, never NaN on the wire
            bus.publish_state(t, **arrays)
            await asyncio.sleep(0.05)
        await w.wait_for(lambda m: m[0] == "gcs/s5/swarm" and m[1]["t"] >= 0.4)
        await w.wait_for(lambda m: m[0] == "gcs/s5/uav/u3/state" and m[1]["t"] >= 0.4)
    swarm = w.on("gcs/s5/swarm")
    assert [d["t"] for d in swarm] == [0.0, 0.1, 0.2, 0.3, 0.4]
    last = swarm[-1]
    assert set(last) == {"t", "ids", "pos", "vel", "battery", "status", "active"}
    assert last["ids"] == ["u0", "u1", "u2", "u3"]
    assert last["pos"][1] == [1.0, 0.4, 1.0] and last["pos"][2] == [2.0, None, 1.0]
    for k, uid in enumerate(last["ids"]):  # the per-UAV documents say the same, row by row
        one = w.on(f"gcs/s5/uav/{uid}/state")[-1]
        assert one["t"] == last["t"]
        for key in ("pos", "vel", "battery", "status", "active"):
            assert one[key] == last[key][k], (uid, key)
    assert bus.stats.swarm_sent == 5 and bus.stats.states_sent == 5 * n


async def test_per_uav_states_keep_their_budget_in_turn(broker: Broker) -> None:
    # 10 UAVs at 10 Hz would be 100 messages/s: a budget of 30/s sends 3 UAVs per sample
    bus, _ = make_bus(broker, "s6", state_budget=30)
    quiet, _ = make_bus(broker, "s7", state_budget=0)
    topics = ("gcs/s6/swarm", "gcs/s6/uav/+/state", "gcs/s7/swarm", "gcs/s7/uav/+/state")
    async with watching(broker, *topics) as w, running(bus), running(quiet):
        for k in range(10):
            t = 0.1 * k
            bus.publish_state(t, **state_arrays(10, t))
            quiet.publish_state(t, **state_arrays(10, t))
            await asyncio.sleep(0.05)
        await w.wait_for(lambda m: m[0] == "gcs/s6/swarm" and m[1]["t"] >= 0.9)
        await w.wait_for(lambda m: m[0] == "gcs/s7/swarm" and m[1]["t"] >= 0.9)
        await asyncio.sleep(0.2)
    per_uav = [(t, d["t"]) for t, d in w.messages if t.startswith("gcs/s6/uav/")]
    assert len(per_uav) == 30  # 3 per sample, 10 samples
    counts = {f"gcs/s6/uav/u{i}/state": 0 for i in range(10)}
    for topic, _ in per_uav:
        counts[topic] += 1
    assert sorted(counts.values()) == [3] * 10  # every UAV in turn, none starved
    assert len(w.on("gcs/s6/swarm")) == 10  # the swarm topic keeps every sample
    assert not [t for t, _ in w.messages if t.startswith("gcs/s7/uav/")]
    assert len(w.on("gcs/s7/swarm")) == 10 and quiet.stats.states_sent == 0


async def test_events_survive_a_broker_outage(tmp_path: Path) -> None:
    broker = Broker(tmp_path, persistent=True)
    broker.start()
    try:
        # a watcher with a persistent session: the broker queues QoS 1 messages for it
        async with aiomqtt.Client(
            "127.0.0.1", broker.port, identifier="w", clean_session=False
        ) as c:
            await c.subscribe("gcs/s2/events", qos=1)
            await c.subscribe("gcs/s2/uav/+/state", qos=1)
        bus, _ = make_bus(broker, "s2")
        async with running(bus):
            broker.stop()
            for k in range(5):
                bus.publish_event(Event(t=float(k), kind="separation", uav="u1", detail={"d": 0.2}))
                bus.publish_state(float(k), **state_arrays(2, float(k)))
            await asyncio.sleep(0.3)
            broker.start()
            await asyncio.wait_for(bus.connected.wait(), 15)
            bus.publish_event(Event(t=9.0, kind="phase_start", detail={"phase": "hold"}))
            async with aiomqtt.Client(
                "127.0.0.1", broker.port, identifier="w", clean_session=False
            ) as client:
                w = Watcher(client)
                task = asyncio.create_task(w.pump())
                await w.wait_for(lambda m: m[1].get("kind") == "phase_start")
                await w.wait_for(lambda m: m[0].endswith("u1/state"))
                task.cancel()
        times = [doc["t"] for doc in w.on("gcs/s2/events")]
        assert times == [0.0, 1.0, 2.0, 3.0, 4.0, 9.0]  # every event, in order, after the outage
        assert bus.stats.disconnects >= 1 and bus.stats.connects >= 2
        # stale telemetry is dropped instead of replayed: only the newest sample is sent
        assert [d["t"] for d in w.on("gcs/s2/uav/u1/state")] == [4.0]
        assert bus.stats.states_dropped == 8
    finally:
        broker.stop()


SECRET = "open-sesame-0123456789"


def signed(doc: dict[str, Any], secret: str = SECRET, **kw: Any) -> bytes:
    return json.dumps(auth.sign(secret, json.dumps(doc), **kw)).encode()


async def test_signed_commands_get_replies_and_refusals(broker: Broker) -> None:
    bus, handler = make_bus(broker, "s3", command_secret=SECRET, insecure=True)
    land = signed({"id": "d", "cmd": "land"})
    async with watching(broker, "gcs/s3/reply/#") as w, running(bus):
        pub = w.client
        sends: list[bytes] = [
            b"{not json",  # unverifiable: not answered
            json.dumps({"id": "b", "cmd": "land"}).encode(),  # unsigned: not answered
            signed({"id": "c", "cmd": "land"}, secret="a-guess-of-the-secret"),  # forged
            signed({"id": "a", "cmd": "fly-to-moon"}),
            land,
            signed({"id": "e", "cmd": "remove", "uav": "zz"}),
            signed({"id": "f", "cmd": "add", "uav": "cf1"}),
            signed({"id": "g", "cmd": "start"}),
            land,  # a replay of d
            signed({"id": "s", "cmd": "land"}, ts=auth.now_ms() - 31_000),  # stale
            signed({"id": "t", "cmd": "land", "token": SECRET}),  # the old scheme
            signed({"id": "h", "cmd": "status", "reply_to": "gcs/s3/reply/me"}),
        ]
        for payload in sends:
            await pub.publish("gcs/s3/cmd", payload, qos=1)
        await w.wait_for(lambda m: m[1].get("id") == "h")
        await asyncio.sleep(0.3)  # nothing else is on its way
    ids = [doc["id"] for _, doc in w.messages]
    assert sorted(ids) == sorted(["a", "d", "e", "f", "g", "d", "s", "t", "h"])
    replies = {doc["id"]: (topic, doc) for topic, doc in w.messages}
    assert "unknown command" in replies["a"][1]["reason"]
    d_replies = [doc for _, doc in w.messages if doc["id"] == "d"]
    assert sorted(doc["ok"] for doc in d_replies) == [False, True]
    assert [doc["reason"] for doc in d_replies if not doc["ok"]] == [
        "replayed command: its nonce was already used"
    ]
    assert replies["e"][1] == {
        "id": "e",
        "cmd": "remove",
        "ok": False,
        "reason": "unknown UAV 'zz'",
    }
    assert "internal error" in replies["f"][1]["reason"]
    assert "exactly one of" in replies["g"][1]["reason"]
    assert replies["s"][1]["reason"].startswith("stale command: its ts is -31")
    assert "carry no 'token'" in replies["t"][1]["reason"]
    assert replies["h"][0] == "gcs/s3/reply/me" and replies["h"][1]["ok"]
    assert sorted(c.id for c in handler.seen) == ["d", "e", "f", "h"]  # refusals never reach it
    assert bus.stats.commands == 12 and bus.stats.refused == 10 and bus.stats.unanswered == 3


async def test_unsigned_commands_when_the_station_has_no_secret(broker: Broker) -> None:
    insecure, handler = make_bus(broker, "s3u", insecure=True)
    locked, locked_handler = make_bus(broker, "s3l")
    assert insecure.policy.insecure and locked.policy.locked
    async with watching(broker, "gcs/+/reply/#") as w, running(insecure), running(locked):
        pub = w.client
        await pub.publish("gcs/s3u/cmd", b"{not json", qos=1)
        await pub.publish("gcs/s3u/cmd", signed({"id": "env", "cmd": "land"}), qos=1)
        await pub.publish("gcs/s3u/cmd", b'{"id": "u", "cmd": "land"}', qos=1)
        await pub.publish("gcs/s3l/cmd", b'{"id": "l", "cmd": "land"}', qos=1)
        await pub.publish("gcs/s3l/cmd", b'{"id": "q", "cmd": "status"}', qos=1)
        await w.wait_for(lambda m: m[1].get("id") == "q")
        await w.wait_for(lambda m: m[1].get("id") == "u")
    replies = {doc["id"]: doc for _, doc in w.messages}
    anonymous = sorted(doc["reason"] for _, doc in w.messages if doc["id"] is None)
    assert len(anonymous) == 2
    assert anonymous[0].startswith("command is not valid JSON")
    assert anonymous[1] == "this station has no command secret: send commands unsigned"
    assert replies["u"]["ok"] is True
    assert not replies["l"]["ok"] and "without authentication" in replies["l"]["reason"]
    assert replies["q"]["ok"] is True  # reading the status moves nothing
    assert [c.id for c in handler.seen] == ["u"] and [c.id for c in locked_handler.seen] == ["q"]


async def test_status_is_retained_and_goes_offline_on_shutdown(broker: Broker) -> None:
    bus, _ = make_bus(broker, "s4")
    async with running(bus):
        bus.set_status(mission="navigation", uavs=3)
        await asyncio.sleep(0.2)
        async with watching(broker, "gcs/s4/status") as w:  # subscribes after: retained
            hits = await w.wait_for(lambda m: m[1].get("mission") == "navigation")
            assert hits[0][1]["state"] == "online"
    async with watching(broker, "gcs/s4/status") as w:
        hits = await w.wait_for(lambda m: True)
        assert hits[-1][1]["state"] == "offline"


async def test_credentials_are_passed_to_the_broker(tmp_path: Path) -> None:
    secured = Broker(tmp_path, users={"station": "s3cret"})
    secured.start()
    try:
        good, _ = make_bus(secured, "s5", username="station", password="s3cret")
        async with running(good):
            assert good.stats.connects == 1
        bad, _ = make_bus(secured, "s6", username="station", password="nope")
        task = asyncio.create_task(bad.run())
        for _ in range(100):
            if bad.stats.disconnects >= 2:
                break
            await asyncio.sleep(0.1)
        assert not bad.connected.is_set() and bad.stats.disconnects >= 2
        assert bad.stats.connects == 0
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    finally:
        secured.stop()


@pytest.mark.parametrize("payload", [b"", b"[]", b"\xff\xfe", b'{"id": 5, "cmd": "land"}'])
async def test_malformed_payloads_never_stop_the_bus(broker: Broker, payload: bytes) -> None:
    bus, handler = make_bus(broker, "s7", insecure=True)
    async with watching(broker, "gcs/s7/reply") as w, running(bus):
        await w.client.publish("gcs/s7/cmd", payload, qos=1)
        await w.client.publish("gcs/s7/cmd", b'{"id": "ok", "cmd": "abort"}', qos=1)
        await w.wait_for(lambda m: m[1].get("id") == "ok")
    assert [doc["ok"] for _, doc in w.messages] == [False, True]
    assert [c.id for c in handler.seen] == ["ok"]
