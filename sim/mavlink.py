"""Simulated PX4 / ArduPilot multicopters speaking MAVLink 2 over UDP, like multi-vehicle SITL.

``python -m sim mavlink --count 3`` starts system ids 1..3, each on its own UDP socket, sending to
the GCS port (14550) and to its API port (14540 + id - 1), as PX4's multi-vehicle SITL does
(instance i = system id i + 1 sends to 14540 + i), so QGroundControl, MAVSDK (``udpin://
0.0.0.0:14540`` for system 1), pymavlink tools and ``gcs fly --link udpin:0.0.0.0:14550`` all
find them. ``--group K`` puts K vehicles behind each socket.

In process (tests, benchmarks)::

    sim = MavlinkSim(SimConfig(count=3, gcs_port=port, api_port_base=0))
    await sim.start(); ...; sim.kill(2); ...; await sim.stop()

The server is ``sim.mavlink_server``; dynamics and faults come from ``sim.world.World``, the
flight logic from ``sim.mavlink_autopilot`` and ``sim.mavlink_commands``, telemetry from
``sim.mavlink_streams``, parameters from ``sim.mavlink_params``, sockets from ``sim.mavlink_net``.
This module is the command line.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import signal
from pathlib import Path
from typing import Any

from gcs.links.mavlink.codec import parse_signing_key
from gcs.links.mavlink.frames import DEFAULT_HOME, GeoOrigin
from gcs.links.mavlink.modes import Flavour
from sim.mavlink_server import FAULT_KINDS, Fault, MavlinkSim, SimConfig

log = logging.getLogger(__name__)


def _starts(text: str) -> list[list[float]]:
    out = []
    for item in text.replace(" ", "").split(";"):
        if not item:
            continue
        try:
            vals = [float(v) for v in item.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"start {item!r} must be x,y,z numbers") from None
        if len(vals) != 3:
            raise argparse.ArgumentTypeError(f"start {item!r} must be three numbers x,y,z")
        out.append(vals)
    return out


def _loss(text: str) -> tuple[float, float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if not 1 <= len(vals) <= 2 or not all(0.0 <= v <= 1.0 for v in vals):
        raise argparse.ArgumentTypeError(
            f"--loss {text!r} must be a fraction 0..1 of lost datagrams, or UP,DOWN: one each way"
        )
    return (vals[0], vals[-1])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Simulated PX4 / ArduPilot multicopters speaking MAVLink 2 over UDP, addressed like "
        "PX4 multi-vehicle SITL: vehicle i (system id i) sends to --gcs-port and to "
        "--api-port-base + i - 1."
    )
    parser.add_argument("--count", type=int, default=1, help="number of vehicles (ids 1..N)")
    parser.add_argument("--flavour", choices=[f.value for f in Flavour], default="px4")
    parser.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    parser.add_argument("--gcs-host", default=None, help="GCS address (default: --host)")
    parser.add_argument("--gcs-port", type=int, default=14550, help="GCS UDP port (0: none)")
    parser.add_argument(
        "--api-port-base", type=int, default=14540,
        help="system id s also sends to this port + s - 1 (PX4 instance s - 1), for "
        "MAVSDK/MAVROS (0: none)",
    )  # fmt: skip
    parser.add_argument(
        "--bind-port-base", type=int, default=0,
        help="socket k binds this port + k, for udpout stations (default: ephemeral)",
    )  # fmt: skip
    parser.add_argument("--group", type=int, default=1, help="vehicles per socket (0: all in one)")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated time factor")
    parser.add_argument("--starts", type=_starts, help="'x,y,z;x,y,z;...' ENU start positions")
    parser.add_argument("--mission", help="take the starts (and arena) from a mission file")
    parser.add_argument("--home", default=None, help="lat,lon,alt of the world origin")
    parser.add_argument(
        "--local-origin", choices=("shared", "start"), default="shared",
        help="local NED origin: the world origin for all (shared) or each vehicle's start",
    )  # fmt: skip
    parser.add_argument("--signing-key", help="64 hex digits: require MAVLink 2 signing")
    parser.add_argument(
        "--fault", action="append", default=[], metavar="KIND:SYSID@T[=ARGS]",
        help=f"inject a fault at simulated time T (from the first arming with --mission); "
        f"KIND in {', '.join(FAULT_KINDS)}",
    )  # fmt: skip
    parser.add_argument("--duration", type=float, default=None, help="stop after N wall seconds")
    parser.add_argument("--stats-file", default=None, help="write traffic counters (JSON) at exit")
    parser.add_argument(
        "--loss", type=_loss, default=(0.0, 0.0), metavar="UP[,DOWN]",
        help="fraction 0..1 of datagrams lost toward the vehicles (commands, setpoints) and, "
        "after the comma, from them (telemetry); one number: both ways (seeded by --seed)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)


def config_from_args(args: argparse.Namespace) -> SimConfig:
    starts = args.starts
    arena = None
    count = args.count
    faults = [Fault.parse(f) for f in args.fault]
    if args.mission:
        from gcs.missionfile import load_mission

        spec = load_mission(args.mission)
        starts = [list(p) for p in spec.starts]
        arena = spec.arena
        if args.count in (None, 1) or args.count == len(starts):
            count = len(starts)
        faults.extend(mission_faults(spec))
    key = parse_signing_key(args.signing_key) if args.signing_key else None
    return SimConfig(
        count=count,
        flavour=Flavour(args.flavour),
        host=args.host,
        gcs_host=args.gcs_host,
        gcs_port=args.gcs_port,
        api_port_base=args.api_port_base,
        bind_port_base=args.bind_port_base,
        group=args.group,
        speed=args.speed,
        starts=starts,
        home=GeoOrigin.parse(args.home) if args.home else DEFAULT_HOME,
        local_origin=args.local_origin,
        signing_key=key,
        faults=faults,
        fault_epoch="arm" if args.mission else "start",
        arena=arena,
        seed=args.seed,
        loss=args.loss,
    )


def mission_faults(spec: Any) -> list[Fault]:
    """A mission file's simulator faults, timed from the first arming (the mission start)."""
    ids = list(spec.uav_ids)
    out = []
    for f in spec.faults:
        if f.kind == "add" or f.uav not in ids:
            log.warning("mission fault %s on %s is not simulated over MAVLink", f.kind, f.uav)
            continue
        sysid = ids.index(f.uav) + 1
        if f.kind == "carry_away":
            out.append(Fault("carry_away", sysid, f.at, tuple(f.to), speed=f.speed))
        elif f.kind == "gust":
            out.append(Fault("gust", sysid, f.at, tuple(f.accel), f.duration or 1.0))
        elif f.kind == "mute":
            out.append(Fault("mute", sysid, f.at, duration=f.duration or 1.0))
        elif f.kind == "slow":
            out.append(Fault("slow", sysid, f.at, duration=f.duration or 0.0, speed=f.speed))
        else:
            out.append(Fault(f.kind, sysid, f.at))
    return out


def traffic_stats(sim: MavlinkSim) -> dict[str, Any]:
    """Counters of a simulator run (for benchmarks and logs)."""
    s = sim.stats
    return {
        "tx_datagrams": s.tx_datagrams,
        "tx_errors": s.tx_errors,
        "tx_lost": s.tx_lost,
        "rx_lost": s.rx_lost,
        "rx_datagrams": s.rx_datagrams,
        "rx_frames": s.rx_frames,
        "rx_rejected": s.rx_rejected,
        "bad_datagrams": s.bad_datagrams,
        "telemetry": sim.messages_sent(),
        "setpoints": [ap.counts["setpoints"] for ap in sim.autopilots],
        "commands": [ap.counts["commands"] for ap in sim.autopilots],
        "sim_time": sim.world.t,
        "status": [str(x) for x in sim.world.statuses()],
        "z": [round(float(z), 3) for z in sim.world.pos[:, 2]],
        "max_lag": sim.max_lag,
        "late_ticks": sim.late_ticks,
        "lags": sim.lags,
    }


async def _serve(cfg: SimConfig, duration: float | None, stats_file: str | None = None) -> None:
    sim = MavlinkSim(cfg)
    await sim.start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    if stats_file:  # SIGUSR1: the counters so far, into STATS_FILE.usr1 (a benchmark's start)
        snap = Path(f"{stats_file}.usr1")
        with contextlib.suppress(NotImplementedError, RuntimeError, AttributeError):
            loop.add_signal_handler(
                signal.SIGUSR1, lambda: snap.write_text(json.dumps(traffic_stats(sim)))
            )
    for k, port in enumerate(sim.ports()):
        print(f"system {k + 1}: udp {cfg.host}:{port}", flush=True)
    try:
        if duration is None:
            await stop.wait()
        else:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), duration)
    finally:
        await sim.stop()
        if stats_file:
            Path(stats_file).write_text(json.dumps(traffic_stats(sim)))
        s = sim.stats
        print(
            f"sent {s.tx_datagrams} datagrams, received {s.rx_frames} frames "
            f"({s.rx_rejected} rejected, {s.bad_datagrams} garbage datagrams)",
            flush=True,
        )


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"python -m sim mavlink: {exc}", flush=True)
        return 2
    try:
        asyncio.run(_serve(cfg, args.duration, args.stats_file))
    except OSError as exc:
        print(f"python -m sim mavlink: {exc}", flush=True)
        return 1
    return 0


__all__ = ["Fault", "MavlinkSim", "SimConfig", "add_arguments", "config_from_args", "run"]
