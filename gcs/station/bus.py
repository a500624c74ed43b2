"""MQTT bridge (aiomqtt): telemetry and events out, commands in.

Topics, under ``gcs/<station>/`` (payloads are JSON, SI units, ENU metres; see docs/bus.md):

- ``status``            retained station status; the broker publishes ``{"state": "offline"}``
                        as our last will when the station vanishes.
- ``swarm``             every UAV's state in one message at ``state_rate`` (QoS 0; stale
                        samples are dropped); ``gcs.station.statefeed``.
- ``uav/<id>/state``    the same per UAV, within ``state_budget`` messages/s (QoS 0).
- ``events``            removal, join, link loss, separation, phase start/finish (QoS 1, queued
                        across broker outages, never dropped while the queue has room).
- ``mission``           retained mission progress.
- ``cmd``               commands in (see gcs.station.remote); replies on ``reply`` or ``reply_to``.

The control loop only calls the non-blocking ``publish_*`` methods: they store the latest state
or queue an event and wake the sender task, so a slow or absent broker never slows a tick.

Commands are verified (signed envelopes, gcs.station.auth, when there is a secret; retained ones
ignored), checked against the ``Policy`` (docs/security.md) and each handled in its own task,
so a start being planned never delays land or estop; no message can stop the receiver.
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import ssl
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import aiomqtt
import numpy as np

from gcs.model.types import Event
from gcs.runtime.recorder import to_jsonable
from gcs.station import auth
from gcs.station.config import MqttConfig
from gcs.station.remote import (
    MOVES,
    Command,
    CommandRefused,
    Reply,
    check_size,
    decode_json,
    parse_command,
    parse_document,
)
from gcs.station.statefeed import RoundRobin, Snapshot, finite, swarm_doc, uav_doc

log = logging.getLogger(__name__)


class CommandHandler(Protocol):
    async def handle_command(self, cmd: Command) -> Reply:
        """Act on a command and return at once (long work runs in the background)."""
        ...


@dataclass(slots=True)
class BusStats:
    connects: int = 0
    disconnects: int = 0
    states_sent: int = 0  # per-UAV state messages
    swarm_sent: int = 0  # swarm state messages (every UAV of a sample in one)
    states_dropped: int = 0  # stale samples replaced before they could be sent
    events_sent: int = 0
    events_dropped: int = 0  # only when the event queue overflows
    commands: int = 0
    refused: int = 0
    unanswered: int = 0  # refused without a reply: unverifiable (unsigned, forged) or retained
    retained_ignored: int = 0


@dataclass(frozen=True, slots=True)
class Policy:
    """What the bus takes: signed commands (a secret), moving commands at all (``locked``)."""

    signed: bool
    insecure: bool
    locked: str | None  # why commands that move vehicles are refused (None: they are taken)

    @property
    def mode(self) -> str:
        return "insecure" if self.insecure else "locked" if self.locked else "authenticated"


def command_policy(cfg: MqttConfig) -> Policy:
    """Secure by default: moving commands need broker credentials and a command secret, or
    ``insecure = true`` (see docs/security.md)."""
    authenticated = bool(cfg.command_secret and cfg.username and cfg.password)
    if authenticated:
        return Policy(True, False, None)
    if cfg.insecure:
        return Policy(cfg.command_secret is not None, True, None)
    return Policy(
        cfg.command_secret is not None,
        False,
        "the station takes no commands that move vehicles without authentication: configure "
        "mqtt.username, mqtt.password and station.command_secret_file, or station.insecure = true",
    )


def tls_context_of(cfg: MqttConfig) -> ssl.SSLContext | None:
    """The TLS context of the broker connection (None: plain TCP)."""
    if cfg.tls is None:
        return None
    context = ssl.create_default_context(cafile=cfg.tls.ca_file)
    if cfg.tls.cert_file:
        context.load_cert_chain(cfg.tls.cert_file, cfg.tls.key_file)
    if cfg.tls.insecure:
        context.check_hostname = False
        context.verify_mode = ssl.CERT_NONE
    return context


def _plain(doc: Any) -> Any:
    """JSON-ready data (NaN -> null); whatever cannot be converted is sent as its text."""
    try:
        return to_jsonable(doc, "payload")
    except ValueError:
        return str(doc)


def _json(doc: Any) -> bytes:
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


class Bus:
    def __init__(
        self,
        cfg: MqttConfig,
        station: str,
        handler: CommandHandler,
        *,
        max_events: int = 10_000,
        client_id: str | None = None,
    ) -> None:
        self.cfg = cfg
        self.prefix = f"gcs/{station}"
        self.handler = handler
        self.stats = BusStats()
        self.connected = asyncio.Event()
        self._client_id = client_id or f"gcs-{station}"
        self._wake = asyncio.Event()
        self._events: deque[bytes] = deque()
        self._max_events = max_events
        self._replies: deque[tuple[str, bytes]] = deque()
        self._snapshot: Snapshot | None = None
        self._next_state_t = float("-inf")
        self._per_uav = RoundRobin(cfg.state_budget, cfg.state_rate)
        self._retained: dict[str, bytes] = {}
        self.policy = command_policy(cfg)
        self._status: dict[str, Any] = {
            "state": "online",
            "insecure": self.policy.insecure,
            "commands": self.policy.mode,
        }
        self.nonces = auth.NonceCache()
        self._tasks: set[asyncio.Task[None]] = set()
        self._progress_sent = False  # this station published mission progress already
        self._warned_at = float("-inf")
        self._unwarned = 0
        self.max_in_flight = 32

    # --- called from the control loop: never block ---------------------------------------

    def publish_state(
        self,
        t: float,
        ids: Sequence[str],
        pos: np.ndarray,
        vel: np.ndarray,
        battery: np.ndarray,
        status: Sequence[str],
        active: np.ndarray,
    ) -> None:
        """Offer the swarm's state at tick time t; kept only at ``state_rate``, latest wins.

        Samples are taken on a grid of the state period (a sample up to a quarter period early
        counts), so a caller ticking at that rate with jitter keeps every tick; after a pause
        the grid restarts from the next sample.
        """
        period = 1.0 / self.cfg.state_rate
        due = self._next_state_t
        if t < due - 0.25 * period:
            return
        self._next_state_t = due + period if t < due + period else t + period
        if self._snapshot is not None:
            self.stats.states_dropped += len(self._snapshot.ids)
        self._snapshot = Snapshot(
            t, tuple(ids), pos.copy(), vel.copy(), battery.copy(), tuple(status), active.copy()
        )
        self._wake.set()

    def publish_event(
        self, event: Event, *, mission: str | None = None, mission_t: float | None = None
    ) -> None:
        """Queue an event (``t`` station time); ``mission``/``mission_t`` when a mission runs."""
        if len(self._events) >= self._max_events:
            self._events.popleft()
            self.stats.events_dropped += 1
        doc: dict[str, Any] = {
            "t": finite(event.t),
            "kind": event.kind,
            "uav": event.uav,
            "detail": _plain(event.detail),
        }
        if mission is not None:
            doc["mission"] = mission
            doc["mission_t"] = None if mission_t is None else finite(mission_t)
        self._events.append(_json(doc))
        self._wake.set()

    def publish_progress(self, progress: dict[str, Any]) -> None:
        self._progress_sent = True
        topic = f"{self.prefix}/mission"
        self._retained[topic] = self._sealed(topic, _plain(progress))
        self._wake.set()

    def set_status(self, **fields: Any) -> None:
        self._status.update(_plain(fields))
        topic = f"{self.prefix}/status"
        self._retained[topic] = self._sealed(topic, self._status)
        self._wake.set()

    def _sealed(self, topic: str, doc: dict[str, Any]) -> bytes:
        """A retained document as published: sealed when the station has a command secret, so
        that readers holding it can tell it from one anybody else wrote (``auth.seal``)."""
        secret = self.cfg.command_secret
        return _json(auth.seal(secret, topic, doc) if secret else doc)

    # --- the service task -------------------------------------------------------------------

    def _client(self) -> aiomqtt.Client:
        cfg = self.cfg
        tls_context = tls_context_of(cfg)
        topic = f"{self.prefix}/status"
        will = aiomqtt.Will(topic, self._sealed(topic, {"state": "offline"}), qos=1, retain=True)
        return aiomqtt.Client(
            cfg.host,
            cfg.port,
            username=cfg.username,
            password=cfg.password,
            identifier=self._client_id,
            will=will,
            keepalive=cfg.keepalive,
            timeout=5.0,
            tls_context=tls_context,
            tls_insecure=cfg.tls.insecure if cfg.tls else None,
            # small messages go out at once (Nagle + delayed ACKs held some for 40 ms)
            socket_options=((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),),
        )

    async def run(self) -> None:
        """Serve until cancelled, reconnecting with backoff; says 'offline' when cancelled."""
        backoff = 0.2
        while True:
            try:
                async with self._client() as client:
                    backoff = 0.2
                    self.stats.connects += 1
                    await client.subscribe(f"{self.prefix}/cmd", qos=1)
                    if not self._progress_sent:  # a mission left "running" by a dead station?
                        await client.subscribe(f"{self.prefix}/mission", qos=1)
                    self.set_status(state="online")
                    self.connected.set()
                    log.info("bus connected to %s:%d", self.cfg.host, self.cfg.port)
                    try:
                        async with asyncio.TaskGroup() as tg:
                            tg.create_task(self._sender(client))
                            tg.create_task(self._receiver(client))
                    except asyncio.CancelledError:
                        await self._goodbye(client)
                        raise
            except* aiomqtt.MqttError as group:
                log.warning("bus disconnected: %s", group.exceptions[0])
            self.connected.clear()
            self.stats.disconnects += 1
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, 5.0)

    async def _goodbye(self, client: aiomqtt.Client) -> None:
        try:
            await asyncio.wait_for(self._flush(client), 2.0)
            topic = f"{self.prefix}/status"
            doc = self._sealed(topic, dict(self._status, state="offline"))
            await client.publish(topic, doc, qos=1, retain=True, timeout=2)
        except (aiomqtt.MqttError, TimeoutError) as exc:
            log.warning("bus could not say goodbye: %s", exc)

    async def _flush(self, client: aiomqtt.Client) -> None:
        """Send everything pending: replies and events first (reliable), then the rest."""
        while self._replies:
            topic, payload = self._replies[0]
            await client.publish(topic, payload, qos=1)
            self._replies.popleft()
        while self._events:
            await client.publish(f"{self.prefix}/events", self._events[0], qos=1)
            self._events.popleft()
            self.stats.events_sent += 1
        while self._retained:
            topic, payload = next(iter(self._retained.items()))
            await client.publish(topic, payload, qos=1, retain=True)
            if self._retained.get(topic) is payload:
                del self._retained[topic]
        snap, self._snapshot = self._snapshot, None
        if snap is not None:
            await client.publish(f"{self.prefix}/swarm", _json(swarm_doc(snap)), qos=0)
            self.stats.swarm_sent += 1
            for j, k in enumerate(self._per_uav.rows(len(snap.ids))):
                topic = f"{self.prefix}/uav/{snap.ids[k]}/state"
                await client.publish(topic, _json(uav_doc(snap, k)), qos=0)
                self.stats.states_sent += 1
                if j % 20 == 19:
                    await asyncio.sleep(0)  # let the control loop in between

    async def _sender(self, client: aiomqtt.Client) -> None:
        task = asyncio.current_task()
        while True:
            # aiomqtt waits for acknowledgements with asyncio.wait_for, which on Python 3.11 can
            # swallow a cancellation that arrives as the acknowledgement does: re-raise it.
            if task is not None and task.cancelling():
                raise asyncio.CancelledError
            await self._wake.wait()
            self._wake.clear()
            await self._flush(client)

    async def _receiver(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            try:
                if message.topic.matches(f"{self.prefix}/mission"):
                    self._stale_mission(message)
                    # one look is enough (the retained one, or the first of our own)
                    await client.unsubscribe(f"{self.prefix}/mission")
                else:
                    self._on_command(message)
            except Exception:  # nothing a message holds may stop the bus
                log.exception("a message on %s could not be handled", message.topic)

    def _stale_mission(self, message: aiomqtt.Message) -> None:
        """A retained "running" mission found at start: its station died; say so (retained)."""
        if not message.retain or self._progress_sent:
            return
        payload = message.payload
        try:
            doc = json.loads(payload) if isinstance(payload, bytes | str) else None
        except ValueError:
            doc = None
        if isinstance(doc, dict) and doc.get("state") in ("running", "preparing"):
            log.warning(
                "mission %s was left running by the last run; marked unknown", doc.get("mission")
            )
            self.publish_progress(
                {
                    **doc,
                    "state": "unknown",
                    "success": None,
                    "reasons": ["the station stopped while the mission ran; its end is unknown"],
                }
            )

    def _warn(self, text: str, *args: Any) -> None:
        """A refusal warning, at most one a second (a flood must not flood the log)."""
        now = asyncio.get_running_loop().time()
        if now - self._warned_at < 1.0:
            self._unwarned += 1
            return
        more = f" (and {self._unwarned} more refusals)" if self._unwarned else ""
        self._warned_at, self._unwarned = now, 0
        log.warning(text + more, *args)

    def _on_command(self, message: aiomqtt.Message) -> None:
        self.stats.commands += 1
        if message.retain:  # a retained command would act again at every (re)connect
            self.stats.refused += 1
            self.stats.unanswered += 1
            self.stats.retained_ignored += 1
            self._warn("ignored a retained message on the command topic")
            return
        payload = message.payload
        data = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
        default_topic = f"{self.prefix}/reply"
        try:
            cmd = self._admit(bytes(data), default_topic)
        except CommandRefused as exc:
            self.stats.refused += 1
            self._warn("refused command: %s", exc.reason)
            if exc.silent:
                self.stats.unanswered += 1
            else:
                self._reply(
                    exc.reply_to or default_topic, Reply(exc.corr_id, exc.cmd, False, exc.reason)
                )
            return
        if len(self._tasks) >= self.max_in_flight:
            self.stats.refused += 1
            reason = f"the station is busy: {len(self._tasks)} commands are in progress"
            self._reply(cmd.reply_to or default_topic, Reply(cmd.id, cmd.cmd, False, reason))
            return
        # each command on its own: a start being planned never delays land, estop or status
        task = asyncio.get_running_loop().create_task(self._run_command(cmd, default_topic))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _admit(self, payload: bytes, reply_prefix: str) -> Command:
        """The command of a payload, verified when the station has a secret; CommandRefused."""
        check_size(payload)
        secret = self.cfg.command_secret
        if secret is None:
            doc = decode_json(payload)
            if auth.is_envelope(doc):
                raise CommandRefused("this station has no command secret: send commands unsigned")
            cmd = parse_document(doc, reply_prefix=reply_prefix)
        else:
            cmd = self._verified(secret, payload, reply_prefix)
        if cmd.cmd in MOVES and self.policy.locked:
            raise CommandRefused(self.policy.locked, cmd.id, cmd.cmd, cmd.reply_to)
        return cmd

    def _verified(self, secret: str, payload: bytes, reply_prefix: str) -> Command:
        try:
            doc = decode_json(payload, "command envelope")
            if not auth.is_envelope(doc):
                raise CommandRefused("unauthorised: this station takes signed commands only")
            command = auth.verify(secret, doc, nonces=self.nonces)
        except CommandRefused as exc:
            exc.silent = True
            raise
        except auth.AuthRefused as exc:
            if not exc.verified:
                refusal = CommandRefused(exc.reason)
                refusal.silent = True
                raise refusal from None
            try:  # signed by the secret, but stale or replayed: answer its sender
                inner = parse_command(doc["command"], reply_prefix=reply_prefix)
            except CommandRefused as bad:
                raise CommandRefused(exc.reason, bad.corr_id, bad.cmd, bad.reply_to) from None
            raise CommandRefused(exc.reason, inner.id, inner.cmd, inner.reply_to) from None
        return parse_command(command, reply_prefix=reply_prefix)

    async def _run_command(self, cmd: Command, default_topic: str) -> None:
        try:
            reply = await self.handler.handle_command(cmd)
        except Exception as exc:  # a handler bug must not stop the bus
            log.exception("command %s failed", cmd.cmd)
            reply = Reply(cmd.id, cmd.cmd, False, f"internal error: {type(exc).__name__}: {exc}")
        if not reply.ok:
            self.stats.refused += 1
        self._reply(cmd.reply_to or default_topic, reply)

    def _reply(self, topic: str, reply: Reply) -> None:
        self._replies.append((topic, reply.to_json()))
        self._wake.set()

    def stats_dict(self) -> dict[str, int]:
        return asdict(self.stats)
