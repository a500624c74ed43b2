"""Station commands that change a running swarm, and fleets that fail, on simulated time.

The station runs in-process without a bus on a ``SimClock`` (two ``sim://`` fleets), so these
flights take a fraction of a second; commands go straight to ``Station.handle_command``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.clock import SimClock
from gcs.links.loopback import LoopbackLink
from gcs.model.types import VehicleStatus
from gcs.runtime.recorder import load_log
from gcs.station.config import StationConfig, parse_config
from gcs.station.remote import Command
from gcs.station.service import Station
from tests.support.station import Events, free_udp_port, running_station

IDS = ["s1", "s2", "s3", "s4", "s5"]
STARTS = [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [0.5, 2.5], [2.5, 2.5]]


def doc(
    ids: list[str] = IDS,
    *,
    kind: str = "pentagon",
    on_removal: str = "hold",
    hold: float = 6.0,
    extra: str = "",
) -> str:
    fleet = "\n".join(
        f"  - {{id: {u}, start: [{p[0]}, {p[1]}, 0.0]}}" for u, p in zip(ids, STARTS, strict=False)
    )
    return f"""\
type: navigation
name: commands
fleet:
{fleet}
formation: {{kind: {kind}, spacing: 1.0, center: [1.75, 1.75]}}
timing: {{first_hold: {hold}, hold: 3}}
monitor: {{on_removal: {on_removal}}}
navigation:
  landmarks: [[2.0, 2.0]]
  return: false
{extra}"""


def config(tmp_path: Path, *extra_fleets: dict[str, Any]) -> StationConfig:
    return parse_config(
        {
            "station": {"name": "cmds", "log_dir": str(tmp_path / "logs")},
            "fleet": [
                {"uri": "sim://", "ids": IDS[:3], "starts": STARTS[:3]},
                {"uri": "sim://", "ids": [*IDS[3:], "s6"], "starts": [*STARTS[3:], [3.2, 3.2]]},
                *extra_fleets,
            ],
        }
    )


async def command(station: Station, cmd: str, **args: Any) -> Any:
    return await station.handle_command(Command(id=f"c-{cmd}", cmd=cmd, args=args))


async def on_clock(station: Station, predicate: Any, timeout: float, what: str) -> None:
    """Let simulated time pass (up to ``timeout`` s of it) until ``predicate()`` holds."""
    clock = station.clock
    deadline = clock.now() + timeout
    while not predicate():
        assert clock.now() < deadline, f"{what}: not within {timeout} s of station time"
        await clock.sleep(0.1)


@pytest.mark.parametrize("on_removal", ["hold", "reform"])
async def test_remove_takes_a_uav_out_and_the_swarm_goes_on(
    tmp_path: Path, on_removal: str
) -> None:
    async with running_station(config(tmp_path), SimClock()) as station:
        events = Events(station)
        start = await command(station, "start", document=doc(on_removal=on_removal))
        assert start.ok, start
        await events.wait("phase_start", name="hold_start")
        reply = await command(station, "remove", uav="s3")
        assert reply.ok and reply.detail["on_removal"] == on_removal
        removal = await events.wait("removal", uav="s3")
        assert removal.detail["reason"] == "operator"
        if on_removal == "reform":
            replan = await events.wait("replan")
            assert replan.detail["members"] == ["s1", "s2", "s4", "s5"]
        again = await command(station, "remove", uav="s3")
        assert not again.ok and "already removed" in again.reason
        rejoin = await command(station, "add", uav="s3")
        assert not rejoin.ok and "cannot rejoin" in rejoin.reason
        outsider = await command(station, "remove", uav="s6")
        assert not outsider.ok and "not in mission" in outsider.reason
        outsider = await command(station, "add", uav="s6")
        assert not outsider.ok and "is not part of mission" in outsider.reason
        unknown = await command(station, "add", uav="zz")
        assert not unknown.ok and unknown.reason.startswith("unknown UAV 'zz'")
        end = await events.wait("mission_end")
        assert end.detail["state"] == "done", end
        snap = station.fleet.snapshot()
        assert np.all(snap.pos[:, 2] < 0.1)  # s3 landed where it left, the rest at the end
        last = station.last_mission
        assert last is not None and last["removed"] == ["s3"]
        flight = load_log(last["log"])
        assert flight.complete
        assert [e.uav for e in flight.events_of("removal")] == ["s3"]
        k = flight.index("s3")
        t_out = removal.t - (await events.wait("mission_start")).t
        assert not flight.active[flight.times > t_out + 0.1, k].any()  # out of the swarm


async def test_estop_one_uav_cuts_it_and_removes_it_from_the_swarm(tmp_path: Path) -> None:
    async with running_station(config(tmp_path), SimClock()) as station:
        events = Events(station)
        assert (await command(station, "start", document=doc())).ok
        await events.wait("phase_start", name="hold_start")
        reply = await command(station, "estop", uav="s2")
        assert reply.ok and reply.detail["uavs"] == ["s2"]
        removal = await events.wait("removal", uav="s2")
        assert removal.detail["reason"] == "estop"
        end = await events.wait("mission_end")
        assert end.detail["state"] in ("done", "failed")
        snap = station.fleet.snapshot()
        assert snap.status_of(snap.ids.index("s2")) is VehicleStatus.EMERGENCY
        assert np.all(snap.pos[:, 2] < 0.1)
        assert station.last_mission is not None and station.last_mission["removed"] == ["s2"]


async def test_estop_all_stops_the_mission_and_cuts_every_motor(tmp_path: Path) -> None:
    async with running_station(config(tmp_path), SimClock()) as station:
        events = Events(station)
        assert (await command(station, "start", document=doc())).ok
        await events.wait("phase_start", name="hold_start")  # every UAV in the air
        reply = await command(station, "estop")
        assert reply.ok and sorted(reply.detail["uavs"]) == sorted([*IDS, "s6"])
        end = await events.wait("mission_end")
        assert end.detail["state"] == "estopped"

        def cut() -> bool:
            snap = station.fleet.snapshot()
            emergency = all(snap.status_of(i) is VehicleStatus.EMERGENCY for i in range(snap.n))
            return emergency and bool(np.all(snap.pos[:, 2] < 0.1))

        await on_clock(station, cut, 10.0, "every motor cut and every UAV down")
        assert not events.of("hold")  # nothing is told to hold after an emergency stop


async def test_add_lets_the_joining_uav_of_the_plan_in(tmp_path: Path) -> None:
    add_doc = f"""\
type: add_uav
name: join
fleet:
  - {{id: s1, start: [0.5, 0.5, 0.0]}}
  - {{id: s2, start: [1.5, 0.5, 0.0]}}
  - {{id: s3, start: [2.5, 0.5, 0.0]}}
  - {{id: s4, start: [0.5, 2.5, 0.0]}}
formation: {{kind: square, spacing: 1.0, center: [1.75, 1.75]}}
timing: {{takeoff: 3.5, first_hold: 3, hold: 3}}
add_uav: {{id: s5, start: [{STARTS[4][0]}, {STARTS[4][1]}, 0.0], after: 3.0, hold: 3.0}}
"""
    async with running_station(config(tmp_path), SimClock()) as station:
        events = Events(station)
        assert (await command(station, "start", document=add_doc)).ok
        await events.wait("phase_start", name="hold_start")
        reply = await command(station, "add", uav="s5")
        assert reply.ok, reply
        # the loop was told (s5 sits on its pad since the start): it joins at its planned time
        appeared = await events.wait("appeared", uav="s5")
        joined = await events.wait("joined", uav="s5")
        t0 = (await events.wait("mission_start")).t
        assert joined.t - t0 >= appeared.detail["join_at"] - 0.05 and joined.t > appeared.t
        again = await command(station, "add", uav="s5")
        assert not again.ok and "already flies in the swarm" in again.reason
        end = await events.wait("mission_end")
        assert end.detail["state"] == "done", end
        assert station.last_mission is not None and station.last_mission["joined"] == ["s5"]
        flight = load_log(station.last_mission["log"])
        k = flight.index("s5")
        t_join = joined.t - t0
        assert flight.active[(flight.times > t_join + 2.0) & (flight.times < t_join + 4.0), k].all()


async def test_failed_and_crashed_fleets_do_not_stop_the_others(tmp_path: Path) -> None:
    port = free_udp_port()  # nothing answers there
    dead = {"uri": f"udpin:127.0.0.1:{port}", "ids": ["px4-9"], "connect_timeout": 0.5}
    async with running_station(config(tmp_path, dead), SimClock()) as station:
        events = Events(station)
        status = (await command(station, "status")).detail
        fleets = status["fleets"]
        assert [f["state"] for f in fleets] == ["connected", "connected", "failed"]
        assert fleets[2]["error"].startswith(f"udpin:127.0.0.1:{port}")
        assert sorted(status["connected"]) == sorted([*IDS, "s6"])
        refused = await command(station, "start", document=doc([*IDS[:4], "px4-9"]))
        assert not refused.ok and refused.reason == "UAV 'px4-9' of the mission is not connected"
        # a 14.7 s mission on vehicles that fly 15.5 s: feasible, but no battery reserve is left
        thirsty = await command(station, "start", document=doc(extra="limits: {endurance: 15.5}"))
        assert not thirsty.ok
        assert re.fullmatch(
            r"UAV 's1' has (100|9\d)% battery: the mission needs about 9\d% and 15% must remain",
            thirsty.reason,
        ), thirsty.reason

        assert (await command(station, "start", document=doc())).ok
        await events.wait("phase_start", name="hold_start")
        broken = station.fleet.link_of("s4")
        assert isinstance(broken, LoopbackLink)

        def fault(*_: Any) -> None:
            raise RuntimeError("simulated adapter fault")

        broken.world.advance_to = fault  # the adapter's simulator breaks
        crash = await events.wait("fleet_crashed")
        assert crash.detail["uavs"] == ["s4", "s5", "s6"]
        end = await events.wait("mission_end")
        assert end.detail["state"] in ("failed", "landed", "done")
        status = (await command(station, "status")).detail
        assert [f["state"] for f in status["fleets"]][:2] == ["connected", "crashed"]
        snap = station.fleet.snapshot()
        for uav in IDS[:3]:  # the healthy fleet landed under control
            assert snap.pos[snap.ids.index(uav), 2] < 0.1
        # the station still flies the healthy fleet
        after = len(events.seen)
        assert (await command(station, "start", document=doc(IDS[:3], kind="triangle"))).ok
        end = await events.wait("mission_end", after=after)
        assert end.detail["state"] == "done", end
