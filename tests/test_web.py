"""The web console in a real headless Chromium, over a station flying simulated UAVs (no MQTT):
markers for every UAV that move, the phase, events, signed commands from the page (and the
refusals shown there), the replay of a flight log to its end, the HMAC of the page's own
SHA-256 against Python's, a stalled page that does not slow the control loop, a screenshot."""

from __future__ import annotations

import asyncio
import base64
import hashlib
import hmac
import json
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gcs.clock import ScaledClock, SimClock
from gcs.missionfile import parse_mission
from gcs.runtime.recorder import load_log
from gcs.runtime.runner import fly
from gcs.station import auth
from gcs.station.config import StationConfig, parse_config
from gcs.station.web.replay import replay_doc
from gcs.station.web.server import WebConsole
from tests.support.broker import Broker
from tests.support.browser import chromium, need_browser
from tests.support.missions import SQUARE_IDS, SQUARE_STARTS, square_doc
from tests.support.station import Events, running_station, until

ROOT = Path(__file__).resolve().parents[1]
IDS, STARTS = SQUARE_IDS, SQUARE_STARTS
SECRET = "sesame-7-of-the-cave"
SHOT = ROOT / "docs" / "img" / "console.png"


def config(
    tmp_path: Path, hold: float = 2.0, idle: int = 0, broker: Broker | None = None
) -> StationConfig:
    """The station: the four UAVs of the mission, and ``idle`` more on the ground beside it;
    with a broker, a bus with credentials and the command secret (so commands are signed)."""
    missions = tmp_path / "missions"
    missions.mkdir(exist_ok=True)
    ground = [[5.0 + 0.5 * (k % 10), 0.5 + 0.5 * (k // 10)] for k in range(idle)]
    arena = {"xmin": 0.0, "xmax": 10.0, "ymin": 0.0, "ymax": 10.0, "zmin": 0.0, "zmax": 3.0}
    (missions / "square.yaml").write_text(square_doc(hold))
    return parse_config(
        {
            "station": {
                "name": "web1",
                "log_dir": str(tmp_path / "logs"),
                "mission_dir": str(missions),
                "arena": arena,
            },
            "fleet": [{"uri": "sim://", "ids": IDS, "starts": STARTS, "lost_after": 3.0}]
            + (
                [
                    {
                        "uri": "sim://",
                        "ids": [f"g{k}" for k in range(idle)],
                        "starts": ground,
                        "telemetry_hz": 2.0,  # on the ground: little work, big frames
                        "lost_after": 3.0,
                    }
                ]
                if idle
                else []
            ),
            "web": {"listen": "127.0.0.1:0"},
            **(
                {
                    "mqtt": {
                        "url": broker.url,
                        "username": "station",
                        "password": "test",
                        "command_secret": SECRET,
                    }
                }
                if broker is not None
                else {}
            ),
        }
    )


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    need_browser()
    with chromium() as driver:
        yield driver


class Page:
    """The page in the browser; every call runs off the event loop (the station keeps flying)."""

    def __init__(self, driver: Any) -> None:
        self.d = driver

    async def js(self, script: str, *args: Any) -> Any:
        return await asyncio.to_thread(self.d.execute_script, script, *args)

    async def open(self, url: str) -> None:
        await asyncio.to_thread(self.d.get, url)

    async def until(self, script: str, timeout: float, what: str) -> Any:
        deadline = asyncio.get_running_loop().time() + timeout
        while True:
            value = await self.js(script)
            if value:
                return value
            if asyncio.get_running_loop().time() > deadline:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
            await asyncio.sleep(0.05)

    async def uavs(self) -> dict[str, dict[str, Any]]:
        rows = await self.js(
            "return [...document.querySelectorAll('[data-uav]')].map(r => ({id: r.dataset.uav,"
            " x: +r.dataset.x, y: +r.dataset.y, z: +r.dataset.z, status: r.dataset.status}))"
        )
        return {r["id"]: r for r in rows}

    async def mission(self) -> dict[str, str]:
        return dict(await self.js("return {...document.getElementById('mission').dataset}"))

    async def click(self, cmd: str, secret: str | None) -> str:
        """Set the secret field, press the control, return the reply shown on the page."""
        await self.js(
            "document.querySelector('input[name=token]').value = arguments[0];"
            "const r = document.getElementById('reply'); r.dataset.ok = ''; r.textContent = '';"
            "document.querySelector(`button[data-cmd=${arguments[1]}]`).click()",
            secret or "",
            cmd,
        )
        await self.until("return document.getElementById('reply').dataset.ok", 10.0, "a reply")
        return str(await self.js("return document.getElementById('reply').textContent"))


async def test_live_console_shows_the_flight_and_lands_it_with_the_right_secret(
    browser: Any, tmp_path: Path, broker: Broker
) -> None:
    cfg = config(tmp_path, hold=8.0, broker=broker)
    page = Page(browser)
    async with running_station(cfg, ScaledClock(3.0)) as station:
        events = Events(station)
        web = station.console
        await asyncio.wait_for(web.started.wait(), 10)
        await page.open(web.url)
        await page.until(
            "return document.querySelectorAll('[data-uav]').length === 4", 15, "4 markers"
        )
        before = await page.uavs()
        assert sorted(before) == IDS
        for uav, (x, y) in zip(IDS, STARTS, strict=True):
            assert before[uav]["x"] == pytest.approx(x, abs=0.05)
            assert before[uav]["y"] == pytest.approx(y, abs=0.05)
        assert (await page.mission())["state"] == "idle"

        # start from the station's catalogue, signed in the page
        reply = await page.click("start", SECRET)
        assert reply == "start: accepted", reply
        await page.until("return mission.dataset.state === 'running'", 15, "the mission")
        await page.until("return mission.dataset.phase === 'hold_start'", 20, "hold_start")
        await events.wait("phase_start", name="hold_start")
        await page.until(
            "return [...document.querySelectorAll('#events li')]"
            ".some(li => li.dataset.kind === 'phase_start'"
            " && li.textContent.includes('hold_start'))",
            10,
            "the phase_start event in the log",
        )
        during = await page.uavs()
        for uav in IDS:  # took off and went to the formation
            assert during[uav]["z"] > 0.5, during[uav]
            assert during[uav]["status"] == "flying"
        assert any(abs(during[u]["x"] - before[u]["x"]) > 0.1 for u in IDS)
        # slots of the phase and references are shown (drawn from the frame)
        assert await page.js("return state.slots.pos.length") == 4
        if not SHOT.exists():
            SHOT.parent.mkdir(parents=True, exist_ok=True)
            png = await asyncio.to_thread(browser.get_screenshot_as_png)
            SHOT.write_bytes(png)

        # land: refused without or with a wrong secret, the reason on the page; then accepted
        missing = await page.click("land", None)
        assert "refused" in missing and "not signed" in missing, missing
        wrong = await page.click("land", "open sesame")
        assert "refused" in wrong and "bad signature" in wrong, wrong
        assert station.mission is not None and station.mission.state == "running"
        landed = await page.click("land", SECRET)
        assert landed == "land: accepted", landed
        await page.until("return mission.dataset.state === 'landed'", 30, "the landing")
        await until(lambda: not station.airborne(), 30, "every UAV down")
        await page.until(
            "return [...document.querySelectorAll('[data-uav]')].every(r => +r.dataset.z < 0.1)",
            10,
            "the markers on the ground",
        )


async def test_page_hmac_matches_python(browser: Any, tmp_path: Path) -> None:
    cfg = config(tmp_path)
    async with running_station(cfg, ScaledClock(1.0)) as station:
        await asyncio.wait_for(station.console.started.wait(), 10)
        page = Page(browser)
        await page.open(station.console.url)
        for key, msg in (("k", ""), ("secret", "a" * 55), ("x" * 100, "b" * 64), ("é", "ü\n1")):
            got = await page.js(
                "const e = new TextEncoder(); return gcsCrypto.toHex("
                "gcsCrypto.hmacSha256(e.encode(arguments[0]), e.encode(arguments[1])))",
                key,
                msg,
            )
            assert got == hmac.new(key.encode(), msg.encode(), hashlib.sha256).hexdigest()


async def test_replay_reaches_the_end(browser: Any, tmp_path: Path) -> None:
    spec = parse_mission(square_doc(1.0), "square.yaml")
    report = await fly(spec, None, SimClock(), log_dir=tmp_path)
    flight = load_log(next(tmp_path.glob("*.jsonl")))
    web = WebConsole("127.0.0.1", 0, replay=replay_doc(flight))
    await web.start()
    try:
        page = Page(browser)
        await page.open(web.url + "?speed=10")
        await page.until(
            "return document.querySelectorAll('[data-uav]').length === 4", 10, "4 markers"
        )
        await page.js(
            "window.seen = new Set([mission.dataset.phase]); new MutationObserver(() =>"
            " seen.add(mission.dataset.phase)).observe(mission, {attributes: true});"
            "document.getElementById('play').click()"
        )
        await page.until("return mission.dataset.replay === 'ended'", 30, "the end")
        m = await page.mission()
        seen = set(await page.js("return [...seen]"))
        assert float(m["t"]) == pytest.approx(flight.times[-1], abs=1e-3)
        assert m["state"] == "done" and report.success
        assert {"takeoff", "hold_start", "land"} <= seen
        end = await page.uavs()
        last = flight.pos[-1]
        for k, uav in enumerate(flight.ids):
            assert end[uav]["x"] == pytest.approx(last[k, 0], abs=1e-3)
            assert end[uav]["z"] < 0.1
        marks = await page.js("return document.querySelectorAll('#marks span').length")
        assert marks >= len(flight.events_of("phase_start"))
    finally:
        await web.stop()


def stalled_client(port: int) -> socket.socket:
    """A WebSocket client that opens the feed and then never reads (tiny receive buffer)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(b"0123456789abcdef").decode()
    sock.sendall(
        (
            f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    sock.settimeout(10.0)
    assert b"101" in sock.recv(64)
    return sock


async def fly_square(station: Any) -> dict[str, Any]:
    from gcs.station.remote import Command

    events = Events(station)
    reply = await station.handle_command(Command("t-1", "start", {"mission": "square"}))
    assert reply.ok, reply
    await events.wait("mission_end", timeout=60)
    assert station.last_mission is not None
    return dict(station.last_mission)


async def test_a_stalled_page_does_not_slow_the_loop(tmp_path: Path) -> None:
    cfg = config(tmp_path, hold=1.0, idle=60)  # big frames: the stalled sockets fill up
    async with running_station(cfg, ScaledClock(1.5)) as station:
        web = station.console
        await asyncio.wait_for(web.started.wait(), 10)
        alone = await fly_square(station)
        socks = [await asyncio.to_thread(stalled_client, web.port) for _ in range(3)]
        try:
            built = web.feed.version
            stalled = await fly_square(station)
            assert web.feed.version - built > 20  # frames kept coming
            assert web.frames_skipped > 0  # the stalled pages dropped frames instead
        finally:
            for s in socks:
                s.close()
    assert alone["success"] and stalled["success"]
    a, s = alone["loop"], stalled["loop"]
    # the machine's load moves these a lot; a stalled page must not add a visible share
    share_alone, share_stalled = a["overruns"] / a["ticks"], s["overruns"] / s["ticks"]
    assert share_stalled <= share_alone + 0.3, (a, s)
    assert s["jitter_p50"] < max(3 * a["jitter_p50"], 0.01), (a, s)


async def test_a_station_without_a_bus_takes_signed_commands_from_its_console(
    tmp_path: Path,
) -> None:
    """The command secret's home is [station]: a station with no [mqtt] at all still has a
    console that lands the swarm on a signed command, and refuses unsigned or forged ones."""
    (tmp_path / "command.secret").write_text(SECRET + "\n")
    cfg = parse_config(
        {
            "station": {
                "name": "nobus",
                "log_dir": "logs",
                "command_secret_file": "command.secret",
            },
            "fleet": [{"uri": "sim://", "ids": IDS, "starts": STARTS}],
            "web": {"listen": "127.0.0.1:0"},
        },
        base_dir=tmp_path,
    )
    assert cfg.mqtt is None and cfg.command_secret == SECRET and SECRET not in repr(cfg)
    async with running_station(cfg, ScaledClock(1.0)) as station:
        console = station.console
        assert isinstance(console, WebConsole)

        def envelope(cmd: dict[str, Any], secret: str) -> bytes:
            return json.dumps(auth.sign(secret, json.dumps(cmd))).encode()

        land = {"id": "c1", "cmd": "land"}
        unsigned = await console.command(json.dumps(land).encode())
        forged = await console.command(envelope(land, "not-the-secret-of-this-one"))
        assert not unsigned.ok and not forged.ok
        signed = await console.command(envelope(land, SECRET))
        assert signed.ok, signed.reason
        status = await console.command(envelope({"id": "c2", "cmd": "status"}, SECRET))
        assert status.ok and status.detail["mode"] == "idle"
