"""End to end: every mission type flown by ``gcs fly MISSION --link udpin:127.0.0.1:PORT``
against ``python -m sim mavlink --mission MISSION`` (both separate processes, real UDP).

Each mission is flown twice at once: PX4 vehicles on one socket each (multi-vehicle SITL
addressing) and ArduPilot vehicles all behind one socket. Holds are shortened to 1.5 s and both
sides run at 3x real time so that the whole file stays near a minute; the checks are those of
``gcs fly`` itself (windows, separation, deviation, landing: exit status 0 and PASSED).
"""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.test_mavlink_support import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
SPEED = 3.0
HOLD_CAP = 1.5
MISSIONS = [
    "navigation_triangle",
    "formation_switch",
    "remove_uav_hold",
    "add_uav",
    "rotation",
    "split_merge_rhombus",
    "trajectory_circle",
]
_HOLD_KEYS = ("hold", "after")


def shortened(src: Path, dst: Path) -> Path:
    """The mission with every hold (and 'after' wait) capped at HOLD_CAP seconds."""
    data: dict[str, Any] = yaml.safe_load(src.read_text())
    timing = dict(data.get("timing") or {})
    timing["first_hold"] = min(float(timing.get("first_hold", 15.0)), HOLD_CAP)
    timing["hold"] = min(float(timing.get("hold", 20.0)), HOLD_CAP)
    data["timing"] = timing

    def cap(x: Any) -> Any:
        if isinstance(x, dict):
            return {
                k: min(float(v), HOLD_CAP)
                if k in _HOLD_KEYS and isinstance(v, int | float)
                else cap(v)
                for k, v in x.items()
            }
        if isinstance(x, list):
            return [cap(v) for v in x]
        return x

    for key in ("navigation", "formation_switch", "remove_uav", "add_uav", "rotation",
                "split_merge", "trajectory"):  # fmt: skip
        if key in data:
            data[key] = cap(data[key])
    dst.write_text(yaml.safe_dump(data))
    return dst


async def _run(*args: str, timeout: float) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, *args, cwd=str(ROOT), env=env,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), timeout)
    except TimeoutError:
        proc.kill()
        out, _ = await proc.communicate()
        return -1, out.decode(errors="replace") + f"\n[timed out after {timeout:g} s]"
    return int(proc.returncode or 0), out.decode(errors="replace")


async def fly_over_mavlink(
    mission: Path, flavour: str, group: int, log_dir: Path, sim_args: tuple[str, ...] = ()
) -> tuple[int, str, str]:
    """(gcs fly exit status, its output, the simulator's output)."""
    port = free_udp_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sim", "mavlink", "--mission", str(mission),
        "--flavour", flavour, "--group", str(group), "--gcs-port", str(port),
        "--api-port-base", "0", "--speed", str(SPEED), "--duration", "240", *sim_args,
        cwd=str(ROOT), env=env, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    try:
        rc, out = await _run(
            "-m", "gcs", "fly", str(mission), "--link", f"udpin:127.0.0.1:{port}",
            "--speed", str(SPEED), "--rate", "20", "--log", str(log_dir),
            timeout=150.0,
        )  # fmt: skip
    finally:
        if sim.returncode is None:
            sim.terminate()
        sim_out, _ = await sim.communicate()
    return rc, out, sim_out.decode(errors="replace")


@pytest.mark.parametrize("name", MISSIONS)
async def test_mission_flies_over_mavlink_in_both_flavours(name: str, tmp_path: Path) -> None:
    mission = shortened(ROOT / "missions" / f"{name}.yaml", tmp_path / f"{name}.yaml")
    results = await asyncio.gather(
        fly_over_mavlink(mission, "px4", 1, tmp_path / "px4"),
        fly_over_mavlink(mission, "ardupilot", 0, tmp_path / "ardupilot"),
    )
    for flavour, (rc, out, sim_out) in zip(("px4", "ardupilot"), results, strict=True):
        assert rc == 0 and "PASSED" in out, f"{name} over {flavour}:\n{out}\n--- sim:\n{sim_out}"
        assert "0 rejected, 0 garbage datagrams" in sim_out, sim_out


async def test_a_vehicle_that_dies_is_reported_lost_and_the_mission_reacts(
    tmp_path: Path,
) -> None:
    src = shortened(ROOT / "missions" / "navigation_triangle.yaml", tmp_path / "short.yaml")
    data = yaml.safe_load(src.read_text())
    data["monitor"] = {**(data.get("monitor") or {}), "telemetry_timeout": 8.0}
    data["timing"]["first_hold"] = 10.0  # the vehicle dies in this hold, no window is open
    mission = tmp_path / "navigation_triangle.yaml"
    mission.write_text(yaml.safe_dump(data))  # the link's heartbeat timeout (5 s) comes first
    rc, out, sim_out = await fly_over_mavlink(
        mission, "px4", 1, tmp_path / "log", sim_args=("--fault", "kill:3@5")
    )
    assert "fault kill on system 3" in sim_out, sim_out
    (line,) = [ln for ln in out.splitlines() if "link_lost cf3" in ln] or [out]
    t = float(line.split("]")[0].strip("[ s"))
    # the 5 s heartbeat timeout after the kill (5 s after the first arming, about mission t0)
    assert 5.0 + 5.0 - 3.0 <= t <= 5.0 + 5.0 + 1.5, out
    before = out.split("link_lost cf3")[0]
    assert "removal" not in before and "window_missed" not in before, out  # the link first
    assert rc == 0, out  # the others flew on and landed; the lost one is no failsafe
    assert "land (land" in out, out
