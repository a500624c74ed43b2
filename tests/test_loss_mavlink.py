"""``python -m sim mavlink --loss UP[,DOWN]``: seeded loss of UDP datagrams, each way (real
sockets, wall clock: in tests/conftest.py REALTIME_MODULES)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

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


async def test_a_mission_over_mavlink_with_a_fifth_lost_each_way_passes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``gcs fly`` against ``python -m sim mavlink --loss 0.2`` (both processes, real UDP, in
    real time): commands and parameters are retried until acknowledged and the telemetry gaps
    are short, so the mission passes with no removal and no link loss. (At 3x real time it does
    not: a lost command waits for the link's 1 s wall-clock acknowledgement timeout, 3 s of
    mission time, and the take-off window of 3 s is missed.)"""
    monkeypatch.setattr(mavlink_fly, "SPEED", 1.0)
    mission = shortened(ROOT / "missions" / "navigation_triangle.yaml", tmp_path / "m.yaml")
    stats = tmp_path / "sim.json"
    rc, out, sim_out = await fly_over_mavlink(
        mission, "px4", 1, tmp_path / "log",
        sim_args=("--loss", "0.2", "--seed", "5", "--stats-file", str(stats)),
    )  # fmt: skip
    assert rc == 0 and "PASSED" in out, f"{out}\n--- sim:\n{sim_out}"
    assert "removal" not in out and "link_lost" not in out, out
    counts = json.loads(stats.read_text())
    assert 0.15 <= counts["tx_lost"] / (counts["tx_lost"] + counts["tx_datagrams"]) <= 0.25
    assert 0.15 <= counts["rx_lost"] / (counts["rx_lost"] + counts["rx_datagrams"]) <= 0.25
