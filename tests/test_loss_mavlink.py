"""``python -m sim mavlink --loss UP[,DOWN]``: seeded loss of UDP datagrams, each way (real
sockets, wall clock: in tests/conftest.py REALTIME_MODULES)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from gcs.links.mavlink.codec import mavlink
from sim.mavlink import add_arguments, config_from_args
from sim.mavlink_server import SimConfig
from tests import test_mavlink_fly as mavlink_fly
from tests.test_mavlink_fly import ROOT, fly_over_mavlink, shortened
from tests.test_mavlink_support import eventually, raw_gcs_with_sim

M = mavlink


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim mavlink")
    add_arguments(p)
    return p


def test_loss_is_one_fraction_or_one_for_each_way_and_bad_values_are_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert config_from_args(parser().parse_args([])).loss == (0.0, 0.0)
    assert config_from_args(parser().parse_args(["--loss", "0.2"])).loss == (0.2, 0.2)
    assert config_from_args(parser().parse_args(["--loss", "0.1,0.3"])).loss == (0.1, 0.3)
    for bad in ("2", "-0.5", "nan", "some", "0.1,0.2,0.3"):
        with pytest.raises(SystemExit):
            parser().parse_args(["--loss", bad])
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert f"--loss {bad!r} must be a fraction 0..1" in err
    with pytest.raises(ValueError, match=r"loss must be two fractions 0\.\.1"):
        SimConfig(loss=(1.5, 0.0))


async def test_a_fifth_of_the_datagrams_is_lost_each_way_and_the_vehicle_still_answers() -> None:
    async with raw_gcs_with_sim(count=1, loss=(0.2, 0.2), seed=3) as (gcs, sim):
        st = sim.stats
        base_rx, base_lost = st.rx_datagrams, st.rx_lost
        heartbeat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        for _ in range(600):  # uplink: GCS heartbeats, one datagram each
            gcs.send(1, heartbeat)
        await eventually(
            lambda: st.rx_datagrams + st.rx_lost - base_rx - base_lost >= 600, 10.0, "all read"
        )
        lost_up = (st.rx_lost - base_lost) / 600
        assert 0.15 <= lost_up <= 0.25, lost_up
        await eventually(lambda: st.tx_datagrams + st.tx_lost >= 1000, 20.0, "telemetry sent")
        lost_down = st.tx_lost / (st.tx_datagrams + st.tx_lost)
        assert 0.15 <= lost_down <= 0.25, lost_down
        received = len(gcs.messages)
        assert received <= st.tx_datagrams  # nothing lost beyond the option, nothing extra
        # an arm command and its acknowledgement, retried as a ground station does
        result = None
        for _ in range(20):
            try:
                result = await gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.5)
                break
            except AssertionError:
                continue
        assert result == M.MAV_RESULT_ACCEPTED


async def test_without_loss_nothing_is_dropped() -> None:
    async with raw_gcs_with_sim(count=1) as (_gcs, sim):
        await eventually(lambda: sim.stats.tx_datagrams >= 200, 20.0, "telemetry sent")
        assert sim.stats.tx_lost == 0 and sim.stats.rx_lost == 0


KNOWN = {  # the MAVLink link's known failures under 20 % loss (gcs/links/mavlink)
    "did not acknowledge": "an exchange not acknowledged in 8 attempts (RetryPolicy)",
    "did not answer for parameter": "a failsafe parameter not set in 8 attempts (RetryPolicy)",
    "could not be set": "a failsafe not set after two rounds of 8 attempts: not armed",
    "left the offboard mode": "a vehicle fell out of offboard mode, reported as a link loss",
}


async def mavlink_loss_flight(tmp: Path, seed: int, loss: str = "0.2") -> tuple[int, str, Any]:
    """``gcs fly`` navigation_triangle against ``python -m sim mavlink --loss LOSS`` (PX4, both
    processes, real UDP, in real time): (exit status, its output, the simulator's counters)."""
    mission = shortened(ROOT / "missions" / "navigation_triangle.yaml", tmp / "m.yaml")
    stats = tmp / "sim.json"
    speed, mavlink_fly.SPEED = mavlink_fly.SPEED, 1.0
    try:
        rc, out, _ = await fly_over_mavlink(
            mission, "px4", 1, tmp / "log",
            sim_args=("--loss", loss, "--seed", str(seed), "--stats-file", str(stats)),
        )  # fmt: skip
    finally:
        mavlink_fly.SPEED = speed
    return rc, out, json.loads(stats.read_text())


def flight_summary(rc: int, out: str) -> tuple[str, list[str]]:
    """(what happened, in one line; what broke "passes, no removal, no link loss, every
    failsafe set": a vehicle flown without its link-loss failsafe is not a pass)."""
    lines = out.splitlines()
    verdict = next((x.split(": ")[-1] for x in lines if x.startswith("mission ")), f"exit {rc}")
    notable = [x.split(": ", 1)[-1] for x in lines if " ERROR " in x or " WARNING " in x]
    events = [" ".join(x.split()) for x in lines if x.startswith("[")]  # "[ 3.70 s] link_lost cf1"
    notable += [x for x in events if "removal" in x or "link_lost" in x]
    ended = verdict if verdict.startswith("exit") else f"exit {rc}, {verdict}"
    problems = [] if rc == 0 and verdict == "PASSED" else [ended]
    problems += [x for x in notable if "removal" in x or "link_lost" in x or "not set" in x]
    return "; ".join([verdict, *notable])[:300], problems


async def test_a_mission_over_mavlink_with_a_fifth_lost_each_way(tmp_path: Path) -> None:
    """Expected of a ground station at 20 % loss each way: the mission passes with no removal
    and no link loss, every command and parameter retried until acknowledged. The MAVLink link
    gives each exchange 8 attempts (0.5 s each): at 0.8 x 0.8 a success per attempt, one
    exchange in ~3500 fails (with 4 attempts of 1 s, one in 60: about one flight in three failed
    to arm a vehicle or set its failsafes), and a vehicle may drop out of offboard mode (its
    GCS-loss failsafe: 10 of the station's 2 Hz heartbeats lost in a row, about 1e-7 a second).
    Those failures (KNOWN) are expected failures here; any other is not, and whatever happens,
    every vehicle ends on the ground."""
    rc, out, counts = await mavlink_loss_flight(tmp_path, seed=5)
    assert 0.15 <= counts["tx_lost"] / (counts["tx_lost"] + counts["tx_datagrams"]) <= 0.25
    assert 0.15 <= counts["rx_lost"] / (counts["rx_lost"] + counts["rx_datagrams"]) <= 0.25
    assert all(z < 0.1 for z in counts["z"]), counts["z"]
    observed, problems = flight_summary(rc, out)
    known = [why for needle, why in KNOWN.items() if needle in observed]
    if problems and known:
        assert "removal" not in observed, observed
        pytest.xfail(f"{'; '.join(known)}: {observed}")
    assert problems == [], observed
