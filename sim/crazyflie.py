"""Simulated Crazyflies speaking CRTP over UDP: ``python -m sim crazyflie --count N``.

Vehicle i listens on ``udp://HOST:BASE_PORT+i`` (CrazySim's layout), so that real cflib, the
cfclient and this project's ``udp://`` link connect to it unchanged. Dynamics and faults come
from ``sim.world.World``. The protocol layer lives in ``sim.crtp*``; this module is the entry
point and re-exports :class:`CrazyflieSimServer`.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import sys

import numpy as np

from gcs.links.crazyflie.radio import parse_budget
from sim.crtp_faults import Fault, from_mission, parse_fault
from sim.crtp_server import CrazyflieSimServer
from sim.world import VehicleParams, World

log = logging.getLogger(__name__)

__all__ = ["CrazyflieSimServer", "add_arguments", "default_starts", "parse_starts", "run"]


def default_starts(n: int, spacing: float = 0.6) -> np.ndarray:
    """n vehicles on the ground in rows of 5, ``spacing`` metres apart."""
    return np.array([[spacing * (i % 5), spacing * (i // 5), 0.0] for i in range(n)], dtype=float)


def parse_starts(text: str) -> np.ndarray:
    """``"x,y,z;x,y,z"`` -> (n, 3) array."""
    rows = []
    for k, item in enumerate(p for p in text.split(";") if p.strip()):
        try:
            vals = [float(v) for v in item.split(",")]
        except ValueError:
            raise ValueError(f"--starts item {k + 1} ({item!r}) is not three numbers") from None
        if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
            raise ValueError(f"--starts item {k + 1} ({item!r}) must be x,y,z")
        rows.append(vals)
    if not rows:
        raise ValueError("--starts lists no position")
    return np.array(rows, dtype=float)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "Simulated Crazyflies serving CRTP over UDP (one port per vehicle)."
    parser.add_argument("--count", type=int, default=None, help="number of vehicles (default 1)")
    parser.add_argument("--base-port", type=int, default=19850, help="port of vehicle 0")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--speed", type=float, default=1.0, help="simulation time / real time")
    parser.add_argument("--rate", type=float, default=100.0, help="stepping rate, real Hz")
    parser.add_argument("--starts", default=None, help='start positions "x,y,z;x,y,z;..."')
    parser.add_argument(
        "--mission", default=None, help="take the fleet (and its faults) from a mission file"
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:INDEX@T[=ARGS]",
        help="kill:2@10, mute:1@5=3, carry_away:0@8=1,2,0, gust:3@4=0.5,0,0,2, "
        "slow:1@6=0.4,5 (repeatable)",
    )
    parser.add_argument(
        "--kill-mode",
        choices=("close", "silent"),
        default="close",
        help="what a killed vehicle's port does: close it (ICMP), or stay silent",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument(
        "--radio-budget",
        default="0",
        metavar="PACKETS|RATE",
        help="put the vehicles on simulated Crazyradios of this many packets/s, or of a data "
        "rate's budget (2M: 1000, 1M: 752, 250K: 303); 0 (default): no shared radio",
    )
    parser.add_argument(
        "--per-radio", type=int, default=None, help="vehicles per simulated radio (default all)"
    )


def build_server(args: argparse.Namespace) -> CrazyflieSimServer:
    """The server the command-line arguments describe (ValueError on bad input)."""
    faults: list[Fault] = [parse_fault(f) for f in args.fault]
    arena = None
    if args.mission:
        from gcs.missionfile import load_mission

        spec = load_mission(args.mission)
        starts = np.asarray(spec.starts, dtype=float)
        faults += from_mission(spec.faults, list(spec.uav_ids))
        arena = spec.arena
        log.info("fleet of %s: %s", args.mission, ", ".join(spec.uav_ids))
    elif args.starts:
        starts = parse_starts(args.starts)
    else:
        starts = default_starts(args.count or 1)
    if args.count is not None and args.count != len(starts):
        if args.count < 1:
            raise ValueError(f"--count must be at least 1, got {args.count}")
        if args.starts or args.mission:
            raise ValueError(
                f"--count {args.count} does not match the {len(starts)} start positions given"
            )
    if not 0 < args.base_port <= 65535 - len(starts):
        raise ValueError(f"--base-port {args.base_port} leaves no room for {len(starts)} ports")
    world = World(starts, VehicleParams(), arena=arena, seed=args.seed)
    return CrazyflieSimServer(
        world, args.host, args.base_port, args.speed, rate=args.rate, faults=faults,
        kill_mode=args.kill_mode, radio_budget=parse_budget(args.radio_budget),
        per_radio=args.per_radio,
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    try:
        server = build_server(args)
        server.bind()
    except (ValueError, OSError) as exc:
        print(f"python -m sim crazyflie: {exc}", file=sys.stderr)
        return 2
    print(
        f"{server.world.n} simulated Crazyflies: {server.uri_range} (speed {server.speed:g}x)",
        flush=True,
    )
    for k, radio in enumerate(server.radios):
        first, last = server.ports[radio.vehicles[0]], server.ports[radio.vehicles[-1]]
        print(f"radio {k}: {radio.budget:g} packets/s, udp://{server.host}:{first}-{last}"
              f"?radio={k}&budget={radio.budget:g}", flush=True)  # fmt: skip
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(server.serve())
    return 0
