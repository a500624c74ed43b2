"""The station as a service: a broker outage mid-flight, SIGTERM mid-flight, bad configs.

The SIGTERM and config tests run the real ``gcs serve`` command in a subprocess.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from gcs.clock import ScaledClock
from gcs.runtime.recorder import load_log
from gcs.station.config import parse_config
from tests.support.broker import Broker
from tests.support.missions import SQUARE_IDS, SQUARE_STARTS, square_doc
from tests.support.mqtt_watch import console
from tests.support.station import Events, running_station, until

ROOT = Path(__file__).resolve().parents[1]
IDS, STARTS = SQUARE_IDS, SQUARE_STARTS
SPEED = 4.0
SECRET = "a-secret-of-the-service-tests"


async def test_broker_restart_mid_flight_leaves_the_flight_unaffected(tmp_path: Path) -> None:
    workdir = tmp_path / "broker"
    workdir.mkdir()
    broker = Broker(workdir, persistent=True)  # the console's session survives the restart
    broker.start()
    try:
        cfg = parse_config(
            {
                "station": {"name": "outage", "log_dir": str(tmp_path / "logs")},
                "fleet": [{"uri": "sim://", "ids": IDS, "starts": STARTS, "lost_after": 3.0}],
                "mqtt": {
                    "url": broker.url,
                    "keepalive": 2,
                    "command_secret": SECRET,
                    "insecure": True,  # the test broker takes anyone
                },
            }
        )
        session: dict[str, Any] = {"identifier": "outage-console", "clean_session": False}
        async with running_station(cfg, ScaledClock(SPEED)) as station:
            truth = Events(station)
            bus = station.bus
            assert bus is not None
            async with console(broker.port, "outage", SECRET, **session) as before:
                reply = await before.command("start", document=square_doc(8.0, hold=2))
                assert reply["ok"], reply
                await before.event("phase_start", name="hold_start")
                broker.stop()
                await until(lambda: not bus.connected.is_set(), 20.0, "the bus to notice")
            outage_t = station.clock.now()
            seen_before = before.messages
            await truth.wait("phase_start", name="leg_1")  # the flight goes on meanwhile
            broker.start()
            async with console(broker.port, "outage", SECRET, **session) as after:
                await asyncio.wait_for(bus.connected.wait(), 30.0)
                end = await after.event("mission_end", timeout=60.0)
                done = await after.retained("mission", lambda d: d.get("state") == "done")
                for uav in IDS:  # telemetry resumed
                    await after.wait_for(
                        lambda m, u=uav: (
                            m[0] == after.topic(f"uav/{u}/state") and m[1]["t"] > outage_t
                        )
                    )
        assert bus.stats.disconnects >= 1 and bus.stats.connects >= 2
        assert end["detail"]["state"] == "done" and done["success"] is True
        # the flight passed the same checks as any flight: every window met, no removal
        flight = load_log(done["log"])
        assert flight.complete and not flight.events_of("removal")
        assert done["min_separation"] >= 0.3 and done["reasons"] == []
        # every event of the mission reached the console once the broker was back, in order
        received = [
            (d["kind"], d["t"])
            for t, d in [*seen_before, *after.messages]
            if t == "gcs/outage/events" and "mission" in d
        ]
        unique = list(dict.fromkeys(received))  # QoS 1 may deliver twice
        kinds = [e.kind for e in truth.seen]
        first, last = kinds.index("mission_start"), kinds.index("mission_end")
        expected = [(e.kind, round(e.t, 4)) for e in truth.seen[first : last + 1]]
        assert unique == expected
        # takeoff (into formation), hold_start, leg_1, hold_1, land
        assert [k for k, _ in unique].count("phase_start") == 5
    finally:
        broker.stop()


def write_config(tmp_path: Path, broker: Broker, name: str) -> Path:
    missions = tmp_path / "missions"
    missions.mkdir()
    (missions / "square.yaml").write_text(square_doc(30.0, hold=2))
    starts = ", ".join(f"[{x}, {y}]" for x, y in STARTS)
    ids = ", ".join(f'"{u}"' for u in IDS)
    path = tmp_path / "gcs.toml"
    path.write_text(
        f"""\
[station]
name = "{name}"
log_dir = "logs"
mission_dir = "missions"
speed = {SPEED}

[[fleet]]
uri = "sim://"
ids = [{ids}]
starts = [{starts}]
lost_after = 3.0

[mqtt]
url = "{broker.url}"
keepalive = 2
command_secret_file = "command.secret"
insecure = true
"""
    )
    (tmp_path / "command.secret").write_text(SECRET + "\n")
    return path


async def test_sigterm_mid_flight_lands_the_swarm_and_closes_the_log(
    broker: Broker, tmp_path: Path
) -> None:
    cfg = write_config(tmp_path, broker, "sig")
    out = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "-v", "serve", "--config", str(cfg)],
        cwd=ROOT,
        stdout=out,
        stderr=subprocess.STDOUT,
    )
    try:
        async with console(broker.port, "sig", SECRET) as con:
            await con.retained("status", lambda d: d.get("mode") == "idle", timeout=60.0)
            reply = await con.command("start", mission="square")
            assert reply["ok"], reply
            await con.event("phase_start", name="hold_start", timeout=60.0)
            airborne = await con.retained("status", lambda d: len(d.get("airborne", [])) == 4)
            assert airborne["mission"] == "square"
            proc.send_signal(signal.SIGTERM)
            land = await con.event("land_all", timeout=30.0)
            assert land["detail"]["reason"] == "shutdown"
            end = await con.event("mission_end", timeout=60.0)
            assert end["detail"]["state"] == "landed"
            offline = await con.retained("status", lambda d: d.get("state") == "offline")
            assert offline["mode"] == "stopping" and offline["airborne"] == []
            loop = asyncio.get_running_loop()
            code = await asyncio.wait_for(loop.run_in_executor(None, proc.wait), 60.0)
        assert code == 0, (tmp_path / "serve.log").read_text()[-3000:]
        flight = load_log(tmp_path / "logs" / Path(reply["detail"]["log"]).name)
        assert flight.complete and not flight.truncated
        assert np.all(flight.pos[-1, :, 2] < 0.1)  # every UAV landed before the log closed
        assert flight.events[-1].kind == "mission_end"
        assert [e.detail.get("reason") for e in flight.events_of("land_all")] == ["shutdown"]
        assert flight.header["mission"] == "square" and flight.header["station"] == "sig"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        out.close()


def test_bad_config_is_one_sentence_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fleet]]\nuri = "sim://"\ncolour = "red"\n')
    speedy = tmp_path / "speedy.toml"
    speedy.write_text('[[fleet]]\nuri = "sim://"\n')
    port = tmp_path / "port.toml"
    port.write_text('[[fleet]]\nuri = "udpin:0.0.0.0:99999"\n')
    name = tmp_path / "name.toml"
    name.write_text('[station]\nname = "a/#"\n[[fleet]]\nuri = "sim://"\n')
    count = tmp_path / "count.toml"
    count.write_text('[[fleet]]\nuri = "sim://?n=-3"\n')
    keepalive = tmp_path / "keepalive.toml"
    keepalive.write_text('[[fleet]]\nuri = "sim://"\n[mqtt]\nurl = "mqtt://h"\nkeepalive = 1e12\n')
    cases = [
        ([str(port)], "fleet[0]: MAVLink URI 'udpin:0.0.0.0:99999' has port 99999 outside"),
        ([str(name)], "station.name must be one MQTT topic level"),
        ([str(count)], "fleet[0]: option n in 'sim://?n=-3' must be at least 1"),
        ([str(keepalive)], "mqtt.keepalive must be whole seconds 1..65535, got 1e+12"),
        ([str(bad)], "fleet[0].colour is not a known key"),
        ([str(tmp_path / "missing.toml")], "cannot read config file"),
        ([str(speedy), "--speed", "max"], "--speed 'max' (simulated time) cannot drive"),
    ]
    for args, needle in cases:
        done = subprocess.run(
            [sys.executable, "-m", "gcs", "serve", "--config", *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2, done
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], done.stderr
        assert lines[0].startswith("gcs serve: ")
    assert not (tmp_path / "logs").exists()  # nothing flew
