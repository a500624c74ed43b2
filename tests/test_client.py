"""gcs status / gcs send against a real broker and a running bus."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import aiomqtt
import pytest

from gcs.cli.main import main
from gcs.station.bus import Bus
from gcs.station.config import MqttConfig
from gcs.station.remote import Command, Reply, accepted, refused
from tests.support.broker import Broker, free_port


class Handler:
    async def handle_command(self, cmd: Command) -> Reply:
        if cmd.cmd == "remove" and cmd.args["uav"] != "cf1":
            return refused(cmd, f"unknown UAV {cmd.args['uav']!r}")
        return accepted(cmd, echo=cmd.cmd)


async def run_cli(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "gcs",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env=None if env is None else {**os.environ, **env},
    )
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


@contextlib.asynccontextmanager
async def serving(cfg: MqttConfig, station: str) -> AsyncIterator[Bus]:
    """A station's bus (answering with ``Handler``) running and connected; cancelled after."""
    bus = Bus(cfg, station, Handler())
    task = asyncio.create_task(bus.run())
    try:
        await asyncio.wait_for(bus.connected.wait(), 10)
        yield bus
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_send_and_status_talk_to_a_running_station(broker: Broker) -> None:
    cfg = MqttConfig(host="127.0.0.1", port=broker.port, insecure=True)
    async with serving(cfg, "cli1") as bus:
        bus.set_status(mode="idle", uavs=["cf1"])
        conn = ("--broker", broker.url, "--station", "cli1", "--timeout", "20")
        rc, out, _ = await run_cli("send", "land", *conn)
        assert rc == 0 and json.loads(out) | {"id": None} == {
            "id": None,
            "cmd": "land",
            "ok": True,
            "reason": "accepted",
            "detail": {"echo": "land"},
        }
        rc, out, _ = await run_cli("send", "remove", "zz", *conn)
        assert rc == 1 and json.loads(out)["reason"] == "unknown UAV 'zz'"
        t0 = time.monotonic()
        rc, out, _ = await run_cli("status", "--json", *conn)
        assert rc == 0 and json.loads(out)["status"]["mode"] == "idle"
        # the station never flew (no retained mission): the answer comes once the status is
        # in, not after the 20 s --timeout
        assert time.monotonic() - t0 < 10.0
    rc, out, _ = await run_cli("status", "--broker", broker.url, "--station", "cli1")
    assert rc == 1 and "offline" in out  # the station said goodbye


@pytest.mark.parametrize("command", [["status"], ["send", "land"]])
def test_unreachable_broker_is_one_sentence(
    command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"mqtt://127.0.0.1:{free_port()}"
    assert main([*command, "--broker", url, "--timeout", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"gcs {command[0]}: cannot reach the broker at 127.0.0.1:")
    assert "\n" not in err


def test_send_needs_its_target(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["send", "remove", "--broker", "mqtt://127.0.0.1:1"]) == 2
    assert "remove needs a UAV id" in capsys.readouterr().err
    assert main(["send", "land"]) == 2
    assert "no broker" in capsys.readouterr().err


async def test_send_signs_with_a_secret_file_or_the_environment(
    broker: Broker, tmp_path: Path
) -> None:
    secret = "the-signing-secret-of-cli2"
    cfg = MqttConfig(host="127.0.0.1", port=broker.port, command_secret=secret, insecure=True)
    async with serving(cfg, "cli2") as bus:
        conn = ("--broker", broker.url, "--station", "cli2", "--timeout", "20")
        secret_file = tmp_path / "secret"
        secret_file.write_text(secret + "\n")
        rc, out, _ = await run_cli("send", "land", *conn, "--secret-file", str(secret_file))
        assert rc == 0 and json.loads(out)["ok"] is True
        rc, out, _ = await run_cli("send", "abort", *conn, env={"GCS_COMMAND_SECRET": secret})
        assert rc == 0 and json.loads(out)["detail"] == {"echo": "abort"}
        # unsigned, or signed with another secret: the station does not answer at all
        quick = ("--broker", broker.url, "--station", "cli2", "--timeout", "2")
        rc, _, err = await run_cli("send", "land", *quick)
        assert rc == 2 and "no reply from station 'cli2'" in err
        rc, _, err = await run_cli(
            "send", "land", *quick, env={"GCS_COMMAND_SECRET": "not-the-secret-at-all"}
        )
        assert rc == 2 and "no reply" in err
        assert bus.stats.unanswered == 2 and bus.stats.commands == 4
        short = tmp_path / "short"
        short.write_text("abc")
        rc, _, err = await run_cli("send", "land", *quick, "--secret-file", str(short))
        assert rc == 2 and "--secret-file must be at least 16 bytes" in err


async def test_status_tells_the_stations_own_from_a_forged_retained_status(
    broker: Broker, tmp_path: Path
) -> None:
    secret = "the-signing-secret-of-cli3"
    cfg = MqttConfig(host="127.0.0.1", port=broker.port, command_secret=secret, insecure=True)
    secret_file = tmp_path / "secret"
    secret_file.write_text(secret + "\n")
    conn = ("--broker", broker.url, "--station", "cli3", "--timeout", "20")
    checked = (*conn, "--secret-file", str(secret_file))
    async with serving(cfg, "cli3") as bus:
        bus.set_status(mode="idle")
        rc, out, _ = await run_cli("status", *checked)
        assert rc == 0 and "signed by the station (status verified" in out, out
        rc, out, _ = await run_cli("status", "--json", *checked)
        assert rc == 0 and json.loads(out)["signature"] == {"status": "verified"}
        rc, out, _ = await run_cli("status", *conn)  # no secret: said, not judged
        assert rc == 0 and "status not verified: give --secret-file" in out, out
    rc, out, _ = await run_cli("status", *checked)  # the goodbye is sealed too
    assert rc == 1 and "offline" in out and "signed by the station" in out, out
    # anybody who may publish on the topic writes a retained "online" status
    fake = json.dumps({"state": "online", "mode": "idle", "commands": "signed"})
    for doc in (fake, json.dumps({**json.loads(fake), "sig": "0" * 64, "signed_at": 1})):
        async with aiomqtt.Client("127.0.0.1", broker.port) as attacker:
            await attacker.publish("gcs/cli3/status", doc, qos=1, retain=True)
        rc, out, _ = await run_cli("status", *checked)
        assert rc == 1 and "WARNING: status" in out and "may not come from the station" in out


async def test_the_broker_password_comes_from_a_file_or_the_environment_never_the_line(
    tmp_path: Path,
) -> None:
    workdir = tmp_path / "broker"
    workdir.mkdir()
    users = {"station": "station-pw-123", "console": "console-pw-456"}
    broker = Broker(workdir, users=users)
    broker.start()
    cfg = MqttConfig(
        host="127.0.0.1", port=broker.port, username="station", password="station-pw-123",
        insecure=True,
    )  # fmt: skip
    try:
        async with serving(cfg, "cli3") as bus:
            bus.set_status(mode="idle", uavs=[])
            conn = ("--broker", broker.url, "--station", "cli3", "--timeout", "5")
            as_console = (*conn, "--username", "console")
            good, bad = tmp_path / "pw", tmp_path / "wrong"
            good.write_text("console-pw-456\n")
            bad.write_text("guess\n")
            rc, out, err = await run_cli(
                "status", "--json", *as_console, "--password-file", str(good)
            )
            assert rc == 0 and json.loads(out)["status"]["mode"] == "idle", err
            rc, out, _ = await run_cli(
                "status", "--json", *as_console, env={"GCS_MQTT_PASSWORD": "console-pw-456"}
            )
            assert rc == 0 and json.loads(out)["status"]["mode"] == "idle"
            rc, _, err = await run_cli("status", *as_console, "--password-file", str(bad))
            assert rc == 2 and err.count("\n") == 1 and "broker" in err
            rc, _, err = await run_cli("status", *as_console, "--password", "console-pw-456")
            assert rc == 2 and "--password is not taken" in err and "--password-file" in err
            rc, _, err = await run_cli(
                "status", *as_console, "--password-file", str(tmp_path / "no")
            )
            assert rc == 2 and "--password-file cannot be read" in err
    finally:
        broker.stop()
