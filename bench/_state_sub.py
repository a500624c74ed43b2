"""A state subscriber in its own process, as a console would be: ``bench/bus.py`` runs it.

Usage: python bench/_state_sub.py PORT TOPIC OUT. Subscribes (QoS 0) and, for every message,
keeps the payload's ``t`` (or, for a swarm message, its ``t`` once per UAV in it) and the
receive time on ``time.monotonic()``, the clock the station's ``RealClock`` counts from. Prints
``ready`` once subscribed; on SIGTERM writes ``[[t, received, uavs], ...]`` as JSON to OUT.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from typing import Any

import paho.mqtt.client as mqtt


def main() -> None:
    port, topic, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    rows: list[tuple[float, float, int]] = []
    done = threading.Event()
    subscribed = threading.Event()

    def on_message(_c: Any, _u: Any, msg: mqtt.MQTTMessage) -> None:
        now = time.monotonic()
        doc = json.loads(msg.payload)
        rows.append((doc["t"], now, len(doc["ids"]) if "ids" in doc else 1))

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    client.on_message = on_message
    client.on_subscribe = lambda *_a: subscribed.set()
    client.connect("127.0.0.1", port)
    client.subscribe(topic, qos=0)
    client.loop_start()
    signal.signal(signal.SIGTERM, lambda *_a: done.set())
    subscribed.wait(10)
    print("ready", flush=True)
    done.wait()
    client.loop_stop()
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(rows, fh)


if __name__ == "__main__":
    main()
