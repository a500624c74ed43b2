"""A small MQTT client for terminal users: read a station's status, send it a command."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import uuid
from pathlib import Path
from typing import Any

import aiomqtt

from gcs.station import auth
from gcs.station.bus import tls_context_of
from gcs.station.config import ConfigError, MqttConfig, load_config, parse_config

SECRET_ENV = "GCS_COMMAND_SECRET"
PASSWORD_ENV = "GCS_MQTT_PASSWORD"


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="station config (gcs.toml): broker and station name")
    parser.add_argument("--broker", help="broker URL, e.g. mqtt://127.0.0.1:1883")
    parser.add_argument("--station", help="station name (default: from --config, else 'gcs')")
    parser.add_argument("--username")
    parser.add_argument(
        "--password-file",
        metavar="FILE",
        help=f"the broker password, read from FILE (or set {PASSWORD_ENV})",
    )
    parser.add_argument("--password", help=argparse.SUPPRESS)  # refused: see _password_from
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait (default 5)")
    parser.add_argument(
        "--secret-file",
        metavar="FILE",
        help=f"the station's command secret, to sign commands (or set {SECRET_ENV}; "
        "default: the --config's)",
    )


def connection_from_args(args: argparse.Namespace) -> tuple[MqttConfig, str]:
    """The broker settings and station name from --config and/or --broker/--station."""
    station = "gcs"
    mqtt: MqttConfig | None = None
    if args.config:
        cfg = load_config(args.config)
        station, mqtt = cfg.name, cfg.mqtt
    if args.broker:
        doc: dict[str, Any] = {"url": args.broker}
        if args.username:
            doc["username"] = args.username
        password = _password_from(args)
        if password is not None:
            doc["password"] = password
        mqtt = parse_config({"fleet": [{"uri": "sim://"}], "mqtt": doc}).mqtt
    if mqtt is None:
        raise ConfigError("no broker: give --broker mqtt://host:port or a --config with [mqtt]")
    secret = _secret_from(args)
    if secret is not None:
        mqtt = dataclasses.replace(mqtt, command_secret=secret)
    return mqtt, args.station or station


def _password_from(args: argparse.Namespace) -> str | None:
    """The broker password of --password-file, else of the environment; never the command
    line, which every user of the machine reads in ``ps``."""
    if getattr(args, "password", None):
        raise ConfigError(
            f"--password is not taken (the command line is visible to every user in ps): "
            f"use --password-file FILE or set {PASSWORD_ENV}"
        )
    path = getattr(args, "password_file", None)
    if path:
        try:
            return Path(path).read_text(encoding="utf-8").rstrip("\r\n")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--password-file cannot be read: {path}: {exc}") from None
    return os.environ.get(PASSWORD_ENV) or None


def _secret_from(args: argparse.Namespace) -> str | None:
    """The command secret of --secret-file, else of the environment (never the command line,
    which other users see in ``ps``)."""
    path = getattr(args, "secret_file", None)
    if path:
        try:
            secret = Path(path).read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--secret-file cannot be read: {path}: {exc}") from None
        key = "--secret-file"
    elif os.environ.get(SECRET_ENV):
        secret, key = os.environ[SECRET_ENV].strip(), SECRET_ENV
    else:
        return None
    try:
        return auth.check_secret(secret, key)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _client(mqtt: MqttConfig) -> aiomqtt.Client:
    return aiomqtt.Client(
        mqtt.host,
        mqtt.port,
        username=mqtt.username,
        password=mqtt.password,
        timeout=5.0,
        tls_context=tls_context_of(mqtt),
        tls_insecure=mqtt.tls.insecure if mqtt.tls else None,
    )


def command_payload(command: dict[str, Any], secret: str | None) -> bytes:
    """The payload of a command: its JSON, in a signed envelope when there is a secret."""
    text = json.dumps(command, separators=(",", ":"))
    if secret is None:
        return text.encode()
    return json.dumps(auth.sign(secret, text), separators=(",", ":")).encode()


# Retained messages come right after the subscription: once the status is in, a mission
# (which a station that never flew has not published) gets this long more.
MISSION_GRACE = 0.3


async def read_status(mqtt: MqttConfig, station: str, timeout: float) -> dict[str, Any]:
    """The retained status and mission progress of a station (empty dicts if none), and under
    ``signature`` whether each was sealed by the station (checked with the command secret);
    returns as soon as both are in, or ``MISSION_GRACE`` s after the status, or after
    ``timeout``."""
    prefix = f"gcs/{station}"
    found: dict[str, Any] = {"status": {}, "mission": {}}
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    async with _client(mqtt) as client:
        await client.subscribe(f"{prefix}/status", qos=1)
        await client.subscribe(f"{prefix}/mission", qos=1)
        messages = aiter(client.messages)
        while not (found["status"] and found["mission"]):
            left = deadline - loop.time()
            if left <= 0:
                break
            try:
                msg = await asyncio.wait_for(anext(messages), left)
            except (TimeoutError, StopAsyncIteration):
                break
            key = str(msg.topic).rsplit("/", 1)[-1]
            try:
                doc = json.loads(_payload_bytes(msg.payload))
            except ValueError:
                continue
            found[key] = doc if isinstance(doc, dict) else {}
            if key == "status" and found["status"]:
                deadline = min(deadline, loop.time() + MISSION_GRACE)
    found["signature"] = _seals(mqtt.command_secret, prefix, found)
    return found


def _seals(secret: str | None, prefix: str, found: dict[str, Any]) -> dict[str, str]:
    """Per retained document: "verified", "not checked" (no secret) or why it is not."""
    out: dict[str, str] = {}
    for key in ("status", "mission"):
        if not found[key]:
            continue
        if secret is None:
            out[key] = "not checked"
        else:
            out[key] = auth.check_seal(secret, f"{prefix}/{key}", found[key]) or "verified"
    return out


async def send_command(
    mqtt: MqttConfig, station: str, command: dict[str, Any], timeout: float
) -> dict[str, Any]:
    """Publish one command and wait for its reply (matched on the correlation id)."""
    prefix = f"gcs/{station}"
    corr = command.setdefault("id", uuid.uuid4().hex[:12])
    reply_topic = f"{prefix}/reply/{corr}"
    command["reply_to"] = reply_topic
    async with _client(mqtt) as client:
        await client.subscribe(reply_topic, qos=1)
        payload = command_payload(command, mqtt.command_secret)
        await client.publish(f"{prefix}/cmd", payload, qos=1)

        async def wait() -> dict[str, Any]:
            async for msg in client.messages:
                try:
                    doc = json.loads(_payload_bytes(msg.payload))
                except ValueError:
                    continue
                if isinstance(doc, dict) and doc.get("id") == corr:
                    return doc
            raise ConnectionError("disconnected before the reply")

        return await asyncio.wait_for(wait(), timeout)


def _payload_bytes(payload: object) -> bytes:
    """An MQTT payload as bytes (aiomqtt types it as bytes, str, a number or None)."""
    if isinstance(payload, bytes | bytearray):
        return bytes(payload)
    return b"" if payload is None else str(payload).encode("utf-8")
