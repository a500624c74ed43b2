"""The links table of bench/scale.py: setpoints and states delivered at n UAVs, in real time.

Each column comes from the benchmark of its link, run here on the same n: bench/mavlink.py's
flight, bench/crazyflie.py's radio stream and bench/bus.py's state flights (see bench/scale.py).
"""

from __future__ import annotations

import asyncio
import math
import tempfile
from pathlib import Path
from typing import Any

import bus
import crazyflie
import mavlink

from gcs.links.base import LinkError
from gcs.links.crazyflie.radio import ceiling, parse_budget

RADIO = "2M"
MAVLINK_IDS = 255  # vehicles one MAVLink network can tell apart (system ids 1..255)
LOOP_HZ = 50.0


async def crazyflie_row(n: int, seconds: float, cache: Path) -> str:
    per_radio = ceiling(parse_budget(RADIO), LOOP_HZ)
    if n > per_radio:
        return f"needs {math.ceil(n / per_radio)} radios ({per_radio} per {RADIO} radio)"
    try:
        mean, low, ratio, _ = await crazyflie.radio_delivery(
            n, RADIO, RADIO, LOOP_HZ, seconds, cache
        )
    except LinkError as exc:
        return f"failed: {exc}"
    return f"{100 * ratio:.0f} % ({mean:.0f}/s each, lowest {low:.0f})"


async def mavlink_row(n: int) -> tuple[str, dict[str, Any] | None]:
    if n > MAVLINK_IDS:
        return f"needs {math.ceil(n / MAVLINK_IDS)} links ({MAVLINK_IDS} system ids each)", None
    r = await mavlink.fly_once(n, 1.0, LOOP_HZ)
    verdict = "" if r["ok"] else " FAILED"
    text = (
        f"{100 * r['sp_recv'] / max(r['sp_sent'], 1):.1f} % ({r['sp_rate'] / n:.0f}/s each); "
        f"CPU {r['gcs_cpu']:.0%} + sim {r['sim_cpu']:.0%}; {r['overruns']} overruns; "
        f"land {r['land_acked']}/{n}{verdict}"
    )
    return text, r


async def mqtt_row(n: int, hold: float) -> tuple[str, dict[str, Any]]:
    rows = await bus.measure([n], hold, topics=(bus.SWARM_TOPIC,))
    base, swarm = rows
    text = (
        f"{swarm['rate']:.0f}/s of {n * bus.STATE_RATE:.0f}; {swarm['lat_p50'] * 1e3:.1f} / "
        f"{swarm['lat_p99'] * 1e3:.1f} ms; CPU {swarm['cpu']:.0%} (no bus {base['cpu']:.0%}), "
        f"broker {swarm['broker_cpu']:.0%}"
    )
    return text, swarm


def links_table(sizes: list[int], quick: bool) -> list[dict[str, Any]]:
    print()
    print("| n | sim:// setpoints | MAVLink flight: setpoints delivered; CPU GCS + simulator; "
          "overruns; land acked | Crazyflie (cflib, CRTP sim, one 2M radio): setpoints "
          "delivered | MQTT swarm state at 10 Hz: UAV states/s; p50 / p99; CPU |")  # fmt: skip
    print("|---|---|---|---|---|")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            mav, mav_r = asyncio.run(mavlink_row(n))
            cf = asyncio.run(crazyflie_row(n, 2.0 if quick else 4.0, Path(tmp) / "cf"))
            mq, mq_r = asyncio.run(mqtt_row(n, 1.0 if quick else 2.0))
            print(f"| {n} | all (in-process) | {mav} | {cf} | {mq} |", flush=True)
            out.append({"n": n, "mavlink": mav_r, "crazyflie": cf, "mqtt": mq_r})
    return out
