"""MAVLink benchmark: adapter decode throughput, and live fleets of simulated vehicles.

Run: .venv/bin/python bench/mavlink.py [--quick] [--sizes 10 50 100] [--window 8]
     .venv/bin/python bench/mavlink.py --flight 100 [--speed 0.5]

1. Decode and dispatch on one core, no sockets: datagrams of a realistic stream (the simulator's
   default PX4 mix, ~62 msg/s per vehicle, one message per datagram) fed to the adapter's receive
   path (framing, decode of used types, state update, Telemetry to a null sink), against the
   obvious baseline measured in the same run: stock pymavlink ``parse_buffer`` per source plus a
   dispatch by type name. Also the cost of encoding one setpoint (plain and signed).
2. Live fleets: ``python -m sim mavlink --count N`` in its own process (one UDP socket per
   vehicle, default stream rates) and the adapter in this process on ``udpin:``, setpoints for
   every vehicle at the 50 Hz loop rate. Over a measurement window: the GCS process CPU share
   (process time / wall; includes generating the setpoints), the simulator's share (from
   /proc), frames received per second, setpoint delivery (received by the simulator / sent) and
   telemetry delivery (LOCAL_POSITION_NED received / sent); then the arm round trip
   (COMMAND_LONG to COMMAND_ACK) of every vehicle, all at once, under that load, p50 and p99.
3. ``--flight N [N ...] [--speed F] [--rate HZ]``: a real flight instead. ``python -m sim mavlink
   --mission`` of N vehicles (one socket each) in its own process and ``gcs.runtime.runner.fly``
   in this one on ``udpin:``, a formation switch (grid, rings, grid; v_max 1 m/s). From the
   mission start to its end: setpoint delivery per vehicle (SET_POSITION_TARGET_LOCAL_NED frames
   the link sent to it / received by it, from the simulator's counters), telemetry delivery
   (LOCAL_POSITION_NED received / sent; the simulator's counters at the start come from SIGUSR1),
   NAV_LAND acknowledged, kernel drops and the largest receive-queue backlog of both sides'
   sockets (/proc/net/udp), CPU share of both processes, the GCS loop's overruns and the
   simulator's lag behind the wall clock.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _procstat import proc_cpu  # bench/_procstat.py

from gcs.clock import RealClock
from gcs.links.base import LinkOptions, SampleSink
from gcs.links.mavlink.codec import Encoder, SigningClock, mavlink
from gcs.links.mavlink.command import command_name
from gcs.links.mavlink.config import fleet_rates
from gcs.links.mavlink.link import MavlinkLink
from gcs.model.types import Setpoint, Telemetry
from sim.mavlink import MavlinkSim, SimConfig
from sim.mavlink_streams import BUILDERS

ROOT = Path(__file__).resolve().parents[1]
LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


class NullSink(SampleSink):
    def __init__(self) -> None:
        self.samples = 0

    def on_telemetry(self, sample: Telemetry) -> None:
        self.samples += 1

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        pass


def recorded_stream(n: int, seconds: float) -> list[tuple[bytes, tuple[str, int]]]:
    """What n simulated vehicles send in ``seconds``: (datagram, source address) in order."""
    sim = MavlinkSim(SimConfig(count=n, gcs_port=0, api_port_base=0))
    for k in range(n):
        sim.schedule.add_vehicle(k, 0.0)
    out = []
    t = 0.0
    while t < seconds:
        t += 0.02
        sim.world.advance_to(t)
        for k, msgid in sim.schedule.due(sim.world.t):
            ap = sim.autopilots[k]
            data = sim.encoders[k].encode(BUILDERS[msgid](ap, sim.snapshot()))
            out.append((data, ("127.0.0.1", 20000 + k)))
    return out


async def decode_ours(stream: list[tuple[bytes, tuple[str, int]]]) -> tuple[float, int]:
    link = MavlinkLink(
        "udpin:127.0.0.1:0",
        RealClock(),
        LinkOptions(extra={"stream_rates": "none", "expect": 0}),
    )
    sink = NullSink()
    link._sink = sink  # receive path only: no socket
    for data, addr in stream[:2000]:  # warm up (discovery, first decoders)
        link._on_data(data, addr)
    t0 = time.process_time()
    for data, addr in stream:
        link._on_data(data, addr)
    dt = time.process_time() - t0
    await asyncio.sleep(0)
    return dt, sink.samples


def decode_stock(stream: list[tuple[bytes, tuple[str, int]]]) -> float:
    """Baseline: stock pymavlink parser per source, dispatch on the type name."""
    parsers: dict[tuple[str, int], Any] = {}
    state: dict[tuple[int, str], Any] = {}
    wanted = {
        "HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "SYS_STATUS",
        "BATTERY_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "COMMAND_ACK",
    }  # fmt: skip

    def run(items: list[tuple[bytes, tuple[str, int]]]) -> None:
        for data, addr in items:
            p = parsers.get(addr)
            if p is None:
                p = parsers[addr] = mavlink.MAVLink(None)
                p.robust_parsing = True
            for m in p.parse_buffer(data) or ():
                kind = m.get_type()
                if kind in wanted:
                    state[(m.get_srcSystem(), kind)] = m

    run(stream[:2000])
    t0 = time.process_time()
    run(stream)
    return time.process_time() - t0


def encode_cost(signed: bool, count: int = 20000) -> float:
    enc = Encoder(255, 190, bytes(32) if signed else None, SigningClock() if signed else None)
    t0 = time.process_time()
    for k in range(count):
        enc.encode(
            mavlink.MAVLink_set_position_target_local_ned_message(
                k, 1, 1, 1, 2496, 1.0, 2.0, -1.0, 0.1, 0.2, 0.0, 0, 0, 0, 0.5, 0
            )
        )
    return (time.process_time() - t0) / count


# ------------------------------------------------------------------------------ live fleets
def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q / 100 * (len(s) - 1)))]


async def live(n: int, window: float, warmup: float, rate: float) -> dict[str, float]:
    port = free_udp_port()
    stats_file = Path(tempfile.mkstemp(suffix=".json")[1])
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim", "mavlink", "--count", str(n), "--gcs-port", str(port),
         "--api-port-base", "0", "--duration", "600", "--stats-file", str(stats_file)],
        cwd=str(ROOT), env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    link = MavlinkLink(
        f"udpin:127.0.0.1:{port}",
        RealClock(),
        LinkOptions(
            connect_timeout=30.0,
            extra={"stream_rates": "none", "expect": n, "setpoint_budget": 0},
        ),
    )
    sink = NullSink()
    try:
        await link.connect(sink)
        ids = sorted(link.vehicles(), key=lambda u: link.vehicle(u).sysid)
        stop = asyncio.Event()

        async def setpoints() -> None:
            loop = asyncio.get_running_loop()
            nxt = loop.time()
            while not stop.is_set():
                link.send_setpoints([Setpoint(u, (0.0, 0.0, 0.0)) for u in ids])
                nxt += 1.0 / rate
                await asyncio.sleep(max(0.0, nxt - loop.time()))

        task = asyncio.create_task(setpoints())
        await asyncio.sleep(warmup)
        st = link.stats
        c0, s0, w0 = time.process_time(), proc_cpu(sim.pid), time.monotonic()
        rx0, sp0 = st.rx_frames, st.setpoints_sent
        await asyncio.sleep(window)
        wall = time.monotonic() - w0
        gcs_cpu = (time.process_time() - c0) / wall
        sim_cpu = (proc_cpu(sim.pid) - s0) / wall
        rx_rate = (st.rx_frames - rx0) / wall
        sp_rate = (st.setpoints_sent - sp0) / wall
        rtts: list[float] = []
        for _ in range(3):
            for value in (1.0, 0.0):  # arm, then disarm on the ground

                async def one(u: str, value: float = value) -> None:
                    t0 = time.perf_counter()
                    await link.command(u, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, value)
                    rtts.append(time.perf_counter() - t0)

                async with asyncio.TaskGroup() as tg:
                    for u in ids:
                        tg.create_task(one(u))
        stop.set()
        await task
        await asyncio.sleep(0.3)  # let the last setpoints arrive
        sent_sp = st.setpoints_sent + st.keepalives_sent
        got_lpn = st.rx_by_id.get(LPN, 0)
    finally:
        await link.close()
        sim.terminate()
        sim.wait(timeout=30)
    counts = json.loads(stats_file.read_text())
    stats_file.unlink()
    recv_sp = sum(counts["setpoints"])
    sent_lpn = counts["telemetry"].get("LOCAL_POSITION_NED", 0)
    return {
        "n": n,
        "gcs_cpu": gcs_cpu,
        "sim_cpu": sim_cpu,
        "rx_rate": rx_rate,
        "sp_rate": sp_rate,
        "sp_delivery": recv_sp / max(sent_sp, 1),
        "telemetry_delivery": got_lpn / max(sent_lpn, 1),
        "rtt_p50": pct(rtts, 50),
        "rtt_p99": pct(rtts, 99),
        "bad": float(st.rx_bad_frames + st.bad_datagrams),
    }


# ------------------------------------------------------------------------------ a real flight
def flight_mission(n: int, path: Path) -> Path:
    """n UAVs on a 1 m grid of pads: up into the grid, into rings, back to the grid, land."""
    import math

    import yaml

    from gcs.planner.formations import reference_points

    half = math.ceil(math.sqrt(n)) / 2 + 3.0
    pads = reference_points("grid", n, 1.0, (half, half), 0.0)
    doc = {
        "type": "formation_switch", "name": f"mavlink flight {n}",
        "arena": {"x": [0, 2 * half], "y": [0, 2 * half], "z": [0, 6]},
        "limits": {"v_max": 1.0, "a_max": 1.0, "safety": 0.3, "endurance": 1000},
        "fleet": [{"id": f"u{k + 1:03d}", "start": [float(x), float(y), 0.0]}
                  for k, (x, y, _) in enumerate(pads)],
        "formation": {"kind": "grid", "spacing": 1.0, "altitude": 2.0, "center": [half, half]},
        "timing": {"takeoff": 4, "first_hold": 2, "hold": 2, "leg": 20, "landing": 4},
        "formation_switch": {"sequence": [{"kind": "rings"}, {"kind": "grid"}]},
        "solver": {"name": "auto", "seed": 0},
    }  # fmt: skip
    path.write_text(yaml.safe_dump(doc))
    return path


def _udp_rows(ports: set[int]) -> list[list[str]]:
    """The /proc/net/udp rows of the sockets bound to ``ports``, split into fields."""
    rows = [line.split() for line in Path("/proc/net/udp").read_text().splitlines()[1:]]
    return [f for f in rows if int(f[1].split(":")[1], 16) in ports]


def udp_queue(ports: set[int]) -> int:
    """Bytes waiting in the receive queues of the sockets bound to ``ports``."""
    return sum(int(f[4].split(":")[1], 16) for f in _udp_rows(ports))


def udp_drops(ports: set[int]) -> int:
    """Datagrams the kernel dropped on the sockets bound to ``ports`` (/proc/net/udp)."""
    return sum(int(f[-1]) for f in _udp_rows(ports))


async def fly_once(
    n: int, speed: float, rate: float, group: int = 1, query: str = ""
) -> dict[str, Any]:
    """``gcs fly`` (in this process, udpin link) against ``python -m sim mavlink`` of n."""
    from gcs.clock import ScaledClock
    from gcs.missionfile import load_mission
    from gcs.runtime.runner import fly

    tmp = Path(tempfile.mkdtemp())
    mission = flight_mission(n, tmp / "mission.yaml")
    port = free_udp_port()
    stats_file = tmp / "sim.json"
    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sim", "mavlink", "--mission", str(mission), "--gcs-port",
        str(port), "--api-port-base", "0", "--speed", str(speed), "--group", str(group),
        "--duration", "900", "--stats-file", str(stats_file),
        cwd=str(ROOT), env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    assert sim.stdout is not None
    sim_ports: set[int] = set()
    said: list[str] = []
    while len(sim_ports) < -(-n // (group or n)):
        line = (await sim.stdout.readline()).decode()
        if not line:  # the simulator ended before it was ready
            await sim.wait()
            raise RuntimeError(f"the simulator exited ({sim.returncode}): {''.join(said[-5:])}")
        said.append(line)
        if line.startswith("system "):
            sim_ports.add(int(line.rsplit(":", 1)[1]))
    drain = asyncio.create_task(sim.stdout.read())
    links: list[MavlinkLink] = []
    box: dict[str, Any] = {}

    def on_start(runner: Any) -> None:
        links.extend(lk for lk in runner.fleet.links if isinstance(lk, MavlinkLink))
        box["d0"] = udp_drops({port}), udp_drops(sim_ports)
        box["t0"] = time.process_time(), proc_cpu(sim.pid), time.monotonic()
        box["lpn0"] = links[0].stats.rx_by_id.get(LPN, 0) if links else 0
        sim.send_signal(signal.SIGUSR1)  # the simulator's counters at the start, to .usr1

    spec = load_mission(str(mission))
    queues: list[tuple[int, int]] = []

    async def sample() -> None:
        while True:
            queues.append((udp_queue({port}), udp_queue(sim_ports)))
            await asyncio.sleep(0.25)

    sampler = asyncio.create_task(sample())
    try:
        uri = f"udpin:127.0.0.1:{port}" + (f"?{query}" if query else "")
        report = await fly(spec, [uri], ScaledClock(speed), tmp / "log",
                           rate=rate, on_start=on_start)  # fmt: skip
    except BaseException:
        sim.kill()
        raise
    finally:
        sampler.cancel()
    c0, s0, w0 = box["t0"]
    wall = time.monotonic() - w0
    gcs_cpu, sim_cpu = (time.process_time() - c0) / wall, (proc_cpu(sim.pid) - s0) / wall
    drops = udp_drops({port}) - box["d0"][0], udp_drops(sim_ports) - box["d0"][1]
    (link,) = links
    by_sysid = sorted(link._by_sysid.values(), key=lambda v: v.sysid)
    sent = [v.setpoints_out for v in by_sysid]
    land = mavlink.MAV_CMD_NAV_LAND
    acked, unacked = link._tracker.accepted.get(land, 0), link._tracker.unacknowledged
    got_lpn = link.stats.rx_by_id.get(LPN, 0) - box["lpn0"]
    thinned = link.stats.setpoints_thinned
    cfg = link.config
    lpn_asked = fleet_rates(cfg.stream_rates, n, cfg.stream_budget).get(LPN, 0.0)
    sim.terminate()
    await sim.wait()
    sim_out = (await drain).decode(errors="replace").strip().splitlines()
    counts = json.loads(stats_file.read_text())
    got = counts["setpoints"]
    start = json.loads(Path(f"{stats_file}.usr1").read_text())
    shutil.rmtree(tmp, ignore_errors=True)  # the mission, the flight log, the counters
    lpn = "LOCAL_POSITION_NED"
    sent_lpn = counts["telemetry"].get(lpn, 0) - start["telemetry"].get(lpn, 0)
    sim_tx = counts["tx_datagrams"] - start["tx_datagrams"]
    return {
        "n": n, "ok": report.success, "reasons": report.reasons, "wall": wall,
        "ticks": report.ticks, "overruns": report.overruns,
        "gcs_cpu": gcs_cpu, "sim_cpu": sim_cpu,
        "sp_sent": sum(sent), "sp_recv": sum(got),
        "sp_min_ratio": min(g / max(s, 1) for g, s in zip(got, sent, strict=False)),
        "tlm_delivery": got_lpn / max(sent_lpn, 1), "thinned": thinned,
        "lpn_hz": (got_lpn / wall / n, sent_lpn / wall / n, lpn_asked),
        "sim_tx_rate": sim_tx / wall, "sp_rate": sum(sent) / wall,
        "sim_tx_errors": counts["tx_errors"], "sim_lag": counts["max_lag"],
        "sim_late": counts["late_ticks"] - start["late_ticks"],
        "sim_lags": counts["lags"][len(start["lags"]):], "sim_t0": start["sim_time"],
        "gcs_drops": drops[0], "sim_drops": drops[1],
        "land_acked": acked, "unacked": {command_name(k): v for k, v in unacked.items()},
        "sim_tx": counts["tx_datagrams"], "sim_rx": counts["rx_frames"],
        "sim_says": sim_out[-1:], "gcs_queue": max(q[0] for q in queues),
        "sim_queue": max(q[1] for q in queues), "gcs_tx": link.stats.tx_frames,
    }  # fmt: skip


def print_flight(r: dict[str, Any]) -> None:
    print(
        f"{r['n']:>4} vehicles: {'PASSED' if r['ok'] else 'FAILED ' + '; '.join(r['reasons'][:3])}"
        f"\n  setpoints {r['sp_recv']}/{r['sp_sent']} delivered"
        f" ({r['sp_recv'] / max(r['sp_sent'], 1):.2%},"
        f" worst vehicle {r['sp_min_ratio']:.2%}; {r['sp_rate']:.0f}/s, {r['thinned']} thinned);"
        f"\n  LOCAL_POSITION_NED per vehicle: {r['lpn_hz'][2]:.1f} Hz asked,"
        f" {r['lpn_hz'][0]:.1f} Hz received, {r['lpn_hz'][1]:.1f} Hz counted sent"
        f" ({r['tlm_delivery']:.2%}; a lagging"
        " simulator also counts what it sends after the flight)"
        f"\n  NAV_LAND acknowledged {r['land_acked']}/{r['n']}, never acknowledged: {r['unacked']}"
        f"\n  socket drops: GCS {r['gcs_drops']}, simulator {r['sim_drops']}; largest receive"
        f" queue: GCS {r['gcs_queue']} B, simulator {r['sim_queue']} B; sim sent"
        f" {r['sim_tx_rate']:.0f} datagrams/s in the flight ({r['sim_tx_errors']} send errors),"
        f" received {r['sim_rx']} frames of the GCS's {r['gcs_tx']}"
        f"\n  CPU over the flight ({r['wall']:.0f} s): GCS {r['gcs_cpu']:.0%}, simulator"
        f" {r['sim_cpu']:.0%}; GCS loop {r['ticks']} ticks, {r['overruns']} overruns; simulator"
        f" {r['sim_late']} late ticks, lagging at most {r['sim_lag'] * 1e3:.0f} ms",
        flush=True,
    )


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    ap.add_argument("--window", type=float, default=8.0, help="measurement window, s")
    ap.add_argument("--rate", type=float, default=50.0, help="setpoint rate per vehicle, Hz")
    ap.add_argument("--quick", action="store_true", help="sizes 10 50, 4 s window")
    ap.add_argument("--flight", type=int, nargs="*", help="fly N vehicles end to end instead")
    ap.add_argument("--speed", type=float, default=1.0, help="time factor of --flight")
    ap.add_argument("--group", type=int, default=1, help="vehicles per simulator socket")
    ap.add_argument("--options", default="", help="link URI query of --flight (stream_budget=0)")
    args = ap.parse_args()
    if args.flight:
        for n in args.flight:
            r = await fly_once(n, args.speed, min(args.rate, 50.0), args.group, args.options)
            print_flight(r)
        return
    if args.quick:
        args.sizes, args.window = [10, 50], 4.0
    print(f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cpus")

    stream = recorded_stream(20, 30.0)
    ours, telemetry = await decode_ours(stream)
    stock = decode_stock(stream)
    n_msgs = len(stream)
    print(f"\n1. receive path on one core: {n_msgs} datagrams of 20 vehicles (30 s of traffic)")
    print(f"{'path':<44}{'us/msg':>8}{'msg/s':>10}{'ratio':>8}")
    print(f"{'stock pymavlink parse_buffer + dispatch':<44}{stock / n_msgs * 1e6:>8.1f}"
          f"{n_msgs / stock:>10.0f}{1.0:>8.2f}")  # fmt: skip
    print(f"{'adapter (frame, decode used types, state)':<44}{ours / n_msgs * 1e6:>8.1f}"
          f"{n_msgs / ours:>10.0f}{stock / ours:>8.2f}")  # fmt: skip
    print(f"  ({telemetry} Telemetry samples emitted)")
    plain, signed = encode_cost(False), encode_cost(True)
    print(f"encode one setpoint: {plain * 1e6:.1f} us, signed {signed * 1e6:.1f} us")

    print(f"\n2. live fleets: simulator process + adapter, setpoints at {args.rate:g} Hz each")
    head = (f"{'N':>4}{'GCS cpu':>9}{'sim cpu':>9}{'rx msg/s':>10}{'sp/s':>8}{'sp deliv':>10}"
            f"{'tlm deliv':>10}{'arm p50':>9}{'arm p99':>9}")  # fmt: skip
    print(head)
    rows = []
    for n in args.sizes:
        r = await live(n, args.window, warmup=3.0, rate=args.rate)
        rows.append(r)
        print(
            f"{n:>4}{r['gcs_cpu']:>9.0%}{r['sim_cpu']:>9.0%}{r['rx_rate']:>10.0f}"
            f"{r['sp_rate']:>8.0f}{r['sp_delivery']:>10.2%}{r['telemetry_delivery']:>10.2%}"
            f"{r['rtt_p50'] * 1e3:>7.1f}ms{r['rtt_p99'] * 1e3:>7.1f}ms",
            flush=True,
        )
    big = rows[-1]
    per_vehicle = big["gcs_cpu"] / big["n"]
    per_msg = big["gcs_cpu"] / (big["rx_rate"] + big["sp_rate"])
    print(f"\nGCS cost at N={big['n']:.0f}: {per_vehicle * 100:.2f}% of a core per vehicle, "
          f"{per_msg * 1e6:.1f} us per message in or out")  # fmt: skip
    lean_in = 20 + 1 + 1 + 2  # LOCAL_POSITION_NED 20, HEARTBEAT, battery/status, attitude
    for label, msgs_in, sp_hz in (
        ("default streams, 50 Hz setpoints", big["rx_rate"] / big["n"], args.rate),
        (f"lean streams ({lean_in} msg/s), 20 Hz setpoints", lean_in, 20.0),
    ):
        cores = 1000 * (msgs_in + sp_hz) * per_msg
        print(f"1000 vehicles, {label}: {1000 * msgs_in:,.0f} msg/s in + {1000 * sp_hz:,.0f} out"
              f" ~ {cores:.1f} cores -> {max(1, int(cores / 0.5 + 0.999))} processes at half a"
              " core each")  # fmt: skip
    print(
        "  and: MAVLink system ids are 8 bit (1..255 per network), so 1000 vehicles need at least"
        " 4 links (ports) anyway;\n  one-message datagrams cost a syscall each: past ~25k/s per"
        " socket batch several messages per datagram\n  (a router/radio does) or spread the fleet"
        " over ports, one adapter per port, in several processes."
    )
    med = statistics.median(r["rtt_p50"] for r in rows)
    print(f"median arm round trip over sizes: {med * 1e3:.1f} ms")


if __name__ == "__main__":
    asyncio.run(main())
