"""``gcs status``: print a station's retained status and mission progress."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

import aiomqtt

from gcs.station.client import add_connection_arguments, connection_from_args, read_status
from gcs.station.config import ConfigError

NAME = "status"
HELP = "show a running station's status over MQTT"


def register(parser: argparse.ArgumentParser) -> None:
    add_connection_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        mqtt, station = connection_from_args(args)
        found = asyncio.run(read_status(mqtt, station, args.timeout))
    except ConfigError as exc:
        print(f"gcs status: {exc}", file=sys.stderr)
        return 2
    except (OSError, aiomqtt.MqttError) as exc:
        print(
            f"gcs status: cannot reach the broker at {mqtt.host}:{mqtt.port}: {exc}",
            file=sys.stderr,
        )
        return 2
    seals: dict[str, str] = found["signature"]
    if args.json:
        print(json.dumps(found))
    elif not found["status"]:
        print(f"station {station!r}: no status on the broker (never started?)")
    else:
        status, mission = found["status"], found["mission"]
        print(f"station {station!r}: {status.get('state', '?')}")
        _print_seal("status", seals.get("status"))
        if status.get("insecure"):
            print("  warning: this station takes commands without authentication (insecure)")
        for key, value in sorted(status.items()):
            if key not in ("state", "sig"):
                print(f"  {key}: {value}")
        if mission:
            print("mission:")
            _print_seal("mission", seals.get("mission"))
            for key, value in sorted(mission.items()):
                if key != "sig":
                    print(f"  {key}: {value}")
    if any(s not in ("verified", "not checked") for s in seals.values()):
        return 1  # a document the station did not write: do not report it as the station's
    return 0 if found["status"].get("state") not in (None, "offline") else 1


def _print_seal(what: str, seal: str | None) -> None:
    if seal == "verified":
        print(f"  signed by the station ({what} verified with the command secret)")
    elif seal == "not checked":
        print(f"  {what} not verified: give --secret-file (or --config) to check who wrote it")
    elif seal is not None:
        print(f"  WARNING: {what} {seal}: it may not come from the station")
