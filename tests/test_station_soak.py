"""A station flies mission after mission in simulated time: batteries are swapped on the ground.

The station runs in-process without a bus on a ``SimClock`` with one ``sim://`` fleet whose
vehicles fly 35 s on a battery; each mission takes about a third of it. Without battery swaps
the third start is refused for the battery; with them the station flies eight in a row, and its
tasks, open files and threads do not grow from the third mission to the eighth.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from gcs.clock import SimClock
from gcs.station.remote import Command, Reply
from gcs.station.service import Station
from tests.support.missions import SOAK_IDS, SOAK_MISSION, resources, soak_config
from tests.support.station import Events, running_station


async def start(station: Station, k: int) -> Reply:
    cmd = Command(id=f"soak-{k}", cmd="start", args={"document": SOAK_MISSION})
    return await station.commands.handle_command(cmd)


async def fly(station: Station, events: Events, k: int) -> dict[str, Any]:
    """Start mission ``k`` once the station is idle; its end event's detail."""
    await station.idle.wait()
    after = len(events.seen)
    reply = await start(station, k)
    assert reply.ok, reply
    end = await events.wait("mission_end", after=after, timeout=60.0)
    await station.idle.wait()
    return dict(end.detail)


async def test_without_battery_swaps_the_third_start_is_refused(tmp_path: Path) -> None:
    async with running_station(soak_config(tmp_path / "logs", "off"), SimClock()) as station:
        events = Events(station)
        for k in range(2):
            assert (await fly(station, events, k))["state"] == "done"
            await station.clock.sleep(10.0)
        refused = await start(station, 2)
        assert not refused.ok
        assert re.fullmatch(
            r"UAV 's1' has \d+% battery: the mission needs about \d+% and 15% must remain",
            refused.reason,
        ), refused.reason
        assert not events.of("battery_swapped")


async def test_battery_swaps_let_the_station_fly_mission_after_mission(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "notes.txt").write_text("not a flight log: left alone")
    async with running_station(soak_config(logs, "5", keep_logs=3), SimClock()) as station:
        events = Events(station)
        seen: dict[int, tuple[int, int, int]] = {}
        flown: list[str] = []
        for k in range(1, 9):
            end = await fly(station, events, k)
            assert end["state"] == "done", (k, end)
            assert station.last_mission is not None
            flown.append(station.last_mission["log"])
            # on the ground, disarmed: 5 s later a fresh pack, which the station notices
            after = len(events.seen)
            for uav in SOAK_IDS:
                swap = await events.wait("battery_swapped", uav, timeout=30.0, after=after)
                assert swap.detail["battery"] > 0.95 and swap.detail["before"] < 0.75
            if k in (3, 8):
                await station.clock.sleep(1.0)  # a quiet moment between missions
                seen[k] = resources()
        assert station.missions_flown == 8
        assert len(events.of("battery_swapped")) == 8 * len(SOAK_IDS)
        # the station keeps its newest three flight logs (missions 6-8), nothing else touched
        kept = sorted(p.name for p in logs.iterdir())
        assert len(kept) == 4 and "notes.txt" in kept, kept
        assert set(flown[-3:]) == {str(logs / k) for k in kept if k != "notes.txt"}
        tasks, fds, threads = (b - a for a, b in zip(seen[3], seen[8], strict=True))
        assert tasks <= 0 and fds <= 0 and threads <= 0, (seen[3], seen[8])
