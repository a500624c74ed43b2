"""Missions flown end to end over CRTP: ``gcs fly --link udp://...`` against simulated Crazyflies.

Real cflib on loopback UDP, the simulation and the GCS clock both twice as fast as real time,
holds shortened to 2 s so that each mission takes a few seconds (at 4x, the link's real-time
latency, stretched fourfold in mission time, alone took the vehicles 0.33 m off their plan). The
checks are those of the in-process simulator's flights (tests/test_fly.py), plus what the
simulated Crazyflies counted.
"""

from __future__ import annotations

import asyncio
import dataclasses
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs.clock import ScaledClock
from gcs.missionfile import load_mission
from gcs.runtime.loop import ControlLoop
from gcs.runtime.report import FlightReport
from gcs.runtime.runner import fly
from sim.crazyflie import CrazyflieSimServer
from sim.crtp_server import bind_port_range
from sim.world import World
from tests.support.output import Output

ROOT = Path(__file__).resolve().parent.parent
SPEED = 2.0
RATE = 20.0  # control loop, Hz of mission time
HOLD = 2.0
ONE_PER_TYPE = {
    "navigation": "navigation_pentagon.yaml",
    "formation_switch": "formation_switch.yaml",
    "remove_uav": "remove_uav_hold.yaml",
    "add_uav": "add_uav.yaml",
    "rotation": "rotation.yaml",
    "split_merge": "split_merge_rhombus.yaml",
    "trajectory": "trajectory_circle.yaml",
}


def shortened(obj: Any, limit: float = HOLD) -> Any:
    """The mission with every hold (and wait before a removal / join) cut to ``limit`` s."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.name in ("hold", "first_hold", "after") and isinstance(value, float | int):
                if value > limit:
                    changes[f.name] = limit
            elif dataclasses.is_dataclass(value) or isinstance(value, tuple):
                new = shortened(value, limit)
                if new is not value:
                    changes[f.name] = new
        return dataclasses.replace(obj, **changes) if changes else obj
    if isinstance(obj, tuple):
        items = tuple(shortened(x, limit) for x in obj)
        return items if any(a is not b for a, b in zip(items, obj, strict=True)) else obj
    return obj


OnStart = Callable[[ControlLoop, CrazyflieSimServer], None]


async def fly_over_crtp(
    spec: Any, tmp_path: Path, on_start: OnStart | None = None
) -> tuple[FlightReport, CrazyflieSimServer]:
    world = World(spec.starts, arena=spec.arena, seed=0)
    server = CrazyflieSimServer(world, base_port=0, speed=SPEED).start()
    try:
        uri = f"{server.uri_range}?cache={tmp_path / 'toc'}"
        started = None if on_start is None else (lambda r: on_start(r.loop, server))
        report = await fly(
            spec, [uri], ScaledClock(SPEED), tmp_path / "log", rate=RATE, on_start=started
        )
        server.call(lambda w: None)  # the simulator still answers
    finally:
        server.stop()
    return report, server


def assert_passed(report: FlightReport, spec: Any) -> None:
    assert report.success, report.reasons
    assert report.flown_time is not None
    assert report.min_separation >= report.safety
    assert all(p.met is not False for p in report.phases)
    assert any(p.met is True for p in report.phases)
    planned = report.final_planned_time
    assert planned - 1.0 / RATE <= report.flown_time <= planned + spec.timing.landing
    if spec.limits.model == "trapezoid" and spec.limits.v_max <= 1.5:
        assert report.max_deviation < spec.monitor.sm


@pytest.mark.parametrize("mission_type", list(ONE_PER_TYPE))
async def test_every_mission_type_flies_to_completion_over_crtp(
    mission_type: str, tmp_path: Path
) -> None:
    spec = shortened(load_mission(ROOT / "missions" / ONE_PER_TYPE[mission_type]))
    assert spec.type == mission_type
    report, server = await fly_over_crtp(spec, tmp_path)
    assert_passed(report, spec)
    if mission_type == "add_uav":
        assert report.joined == [spec.task.id]
    c = server.counters()
    assert c["malformed"] == 0 and c["unknown"] == 0
    assert c["watchdog_stops"] == 0  # every hand-over to the HL commander worked
    assert c["hl_preempted"] == 0
    assert c["setpoints"] > 100  # the control loop streamed setpoints
    assert np.all(server.world.pos[:, 2] < 0.05)  # everyone landed
    assert not report.events_of("link_lost")
    # the Crazyflies took off into formation: low-level setpoints lifted them from the pads
    take = next(p for p in report.phases if p.name == "takeoff")
    assert take.met is True and not any(p.name == "form" for p in report.phases)
    jury = report.takeoff_into_formation()
    assert jury is not None and jury <= spec.timing.takeoff


async def test_a_vehicle_killed_mid_flight_is_reported_lost_and_the_rest_hold(
    tmp_path: Path,
) -> None:
    spec = shortened(load_mission(ROOT / "missions" / "remove_uav_detected.yaml"))
    # The kill comes from the simulator. Its closed port makes cflib report the link lost at
    # once; a 3 s telemetry timeout (1.5 s of wall time at 2x) keeps the removal detector's
    # verdict from overtaking that report on a loaded machine.
    monitor = dataclasses.replace(spec.monitor, telemetry_timeout=3.0)
    spec = dataclasses.replace(spec, faults=(), monitor=monitor)
    kill_at = 5.0  # mission time: the swarm holds its formation

    def on_start(loop: ControlLoop, server: CrazyflieSimServer) -> None:
        async def kill() -> None:
            await loop.started.wait()  # t0 is known once the vehicles are armed
            await loop.clock.sleep_until(loop.t0 + kill_at)
            server.kill(2)

        tasks.append(asyncio.get_running_loop().create_task(kill()))

    tasks: list[asyncio.Task[None]] = []
    report, server = await fly_over_crtp(spec, tmp_path, on_start=on_start)
    assert tasks and tasks[0].done()
    assert report.removed == ["cf3"]
    (lost,) = report.events_of("link_lost")  # cflib's connection_lost, through the link
    assert lost.uav == "cf3"
    assert kill_at <= lost.t <= kill_at + 2.0
    assert not report.events_of("removal")  # the link's report came first
    assert report.success, report.reasons  # the four others held and landed
    z = server.world.pos[:, 2]
    assert np.all(z[[0, 1, 3, 4]] < 0.05)


def test_gcs_fly_command_against_the_simulator_process(tmp_path: Path) -> None:
    data = yaml.safe_load((ROOT / "missions" / "rotation.yaml").read_text())
    data.setdefault("timing", {})["first_hold"] = HOLD
    data["rotation"]["hold"] = HOLD
    mission = tmp_path / "rotation.yaml"
    mission.write_text(yaml.safe_dump(data))
    n = len(data["fleet"])
    socks = bind_port_range("127.0.0.1", 0, n)
    base = socks[0].getsockname()[1]
    for s in socks:
        s.close()
    with (tmp_path / "sim.log").open("w") as sim_log:
        sim = subprocess.Popen(
            [sys.executable, "-m", "sim", "crazyflie", "--mission", str(mission), "--speed",
             str(SPEED), "--base-port", str(base)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=sim_log, text=True,
        )  # fmt: skip
    with Output(sim) as sim_out:
        line = sim_out.wait_for("simulated Crazyflies", 30.0)
        assert f"{n} simulated Crazyflies: udp://127.0.0.1:{base}-{base + n - 1}" in line
        uri = f"udp://127.0.0.1:{base}-{base + n - 1}?cache={tmp_path / 'toc'}"
        fly_cmd = subprocess.run(
            [sys.executable, "-m", "gcs", "fly", str(mission), "--link", uri, "--speed",
             str(SPEED), "--rate", str(RATE), "--log", str(tmp_path / "log")],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert fly_cmd.returncode == 0, fly_cmd.stdout + fly_cmd.stderr
        assert "(rotation, 5 UAVs): PASSED" in fly_cmd.stdout
        assert " rotate (rotation, 5.00 s)" in fly_cmd.stdout
        sim.terminate()
        sim_out.finish(10.0)
